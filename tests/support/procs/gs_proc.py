"""A minimal ground station for the failsafe tests: connect, announce, optionally send a setpoint, idle.

Prints "ready" once its presence is declared and its setpoint (if any) was sent; then waits to be
signalled (the tests SIGKILL or SIGSTOP it).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))

from groundstation.infra import protocol  # noqa: E402
from groundstation.infra.bus import BusConfig, open_session  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--gs-id", required=True)
    ap.add_argument("--vid", default=protocol.DEFAULT_VID)
    ap.add_argument("--no-heartbeat", action="store_true", help="declare only the liveliness token")
    ap.add_argument("--roll-deg", type=float, default=None, help="send one roll_hold setpoint")
    ap.add_argument("--lease-ms", type=int, default=1000)
    a = ap.parse_args()
    bus = open_session(BusConfig(listen=(), connect=(a.connect,), lease_ms=a.lease_ms))
    if a.no_heartbeat:
        bus.declare_token(protocol.gs_alive_key(a.gs_id))
    else:
        bus.announce_ground_station(a.gs_id)
    # the vehicle must see us: wait for its liveliness token
    deadline = time.monotonic() + 30
    while not bus.alive(protocol.vehicle_alive_key(a.vid)) and time.monotonic() < deadline:
        time.sleep(0.05)
    if a.roll_deg is not None:
        bus.put(protocol.setpoint_key(a.vid), protocol.Setpoint(
            gs_id=a.gs_id, seq=1, mode="roll_hold", roll_ref=math.radians(a.roll_deg), stamp_ns=time.time_ns()))
    print("ready", flush=True)
    while True:
        time.sleep(1.0)


if __name__ == "__main__":
    sys.exit(main())
