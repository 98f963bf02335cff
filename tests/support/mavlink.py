"""A raw MAVLink 2 ground-station endpoint for the MAVLink tests."""

from __future__ import annotations

import bisect
import sys
import time
from collections.abc import Callable
from typing import Any

from groundstation.vehicle.mavlink import dialect as d
from groundstation.vehicle.mavlink.link import MavLink, Received
from groundstation.vehicle.mavlink.signing import wall_timestamp

PYTHON = sys.executable


class Client:
    """A raw MAVLink 2 ground-station endpoint for tests, with a log of everything received."""

    def __init__(self, endpoint: str = "udpin:127.0.0.1:0", *, sysid: int = 255, compid: int = 190,
                 key: bytes | None = None) -> None:
        self.link = MavLink(endpoint, system_id=sysid, component_id=compid, key=key)
        self.mav = self.link.mav
        self.log: list[Received] = []

    @property
    def port(self) -> int:
        return self.link.transport.local_address[1]

    def pump(self, seconds: float) -> list[Received]:
        out: list[Received] = []
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                break
            got = self.link.poll(min(0.02, left))
            out += got
        self.log += out
        return out

    def wait(self, mtype: str, pred: Callable[[Any], bool] = lambda m: True, timeout: float = 5.0,
             after: float | None = None) -> Any | None:
        """The first `mtype` message (received after monotonic time `after`) that satisfies `pred`."""
        end = time.monotonic() + timeout
        start = time.monotonic() if after is None else after
        for r in self.log[bisect.bisect_left(self.log, start, key=lambda r: r.t):]:
            if r.msg.get_type() == mtype and pred(r.msg):
                return r.msg
        while time.monotonic() < end:
            for r in self.pump(0.02):
                if r.t >= start and r.msg.get_type() == mtype and pred(r.msg):
                    return r.msg
        return None

    def drain(self) -> None:
        """Discard everything queued in the socket (telemetry that piled up while nobody listened)."""
        while self.link.poll(0.0):
            pass

    def send(self, *msgs: Any) -> None:
        self.link.send(*msgs)

    def command(self, command: int, *params: float, target: int = 1, timeout: float = 3.0) -> Any | None:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        t0 = time.monotonic()
        self.send(self.mav.command_long_encode(target, 1, command, 0, *p))
        return self.wait("COMMAND_ACK", lambda m: m.command == command, timeout, after=t0)

    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE))

    def close(self) -> None:
        self.link.close()


def encoder(key: bytes | None = None, sysid: int = 1, compid: int = 1, link_id: int = 0) -> d.MAVLink:
    mav = d.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = wall_timestamp()
    return mav


def frames(mav: d.MAVLink, n: int) -> list[bytes]:
    out = []
    for i in range(n):
        msg = mav.attitude_encode(i, 0.001 * i, 0.0, 0.0, 0.0, 0.0, 0.0) if i % 2 else mav.heartbeat_encode(
            d.MAV_TYPE_SUBMARINE, d.MAV_AUTOPILOT_GENERIC, 0, i % 6, 0)
        out.append(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
    return out
