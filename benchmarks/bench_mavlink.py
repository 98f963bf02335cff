"""Cost of the MAVLink path: what the SITL and the bridge pay per frame, and the bridge's added latency.

Figures (medians over repeats):
- parse_frame_us: DatagramParser, per frame, datagrams of 10 telemetry frames.
- parse_garbage_datagram_us: DatagramParser on one random 200-byte datagram (nothing valid in it).
- pack_signed_frame_us: encode + sign one ATTITUDE (what the SITL pays per telemetry frame).
- verify_signed_frame_us: Verifier.check on one signed frame (after decoding).
- udp_rtt_us: loopback UDP round trip of one frame between two MavLink endpoints in this process.
- bridge_attitude_to_state_ms: ATTITUDE sent to an in-process Bridge on loopback UDP -> State
  received from the bus by an in-process subscriber (zenoh peer over loopback TCP).
"""

from __future__ import annotations

import logging
import os
import random
import socket
import statistics
import threading
import time

from groundstation.vehicle.mavlink import dialect as d
from groundstation.vehicle.mavlink.framing import DatagramParser
from groundstation.vehicle.mavlink.link import MavLink
from groundstation.vehicle.mavlink.signing import Verifier, wall_timestamp

REPEATS = 7


def _median_us(fn, n: int, repeats: int = REPEATS) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        times.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(times)


def _encoder(key: bytes | None = None) -> d.MAVLink:
    mav = d.MAVLink(None, srcSystem=1, srcComponent=1)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = wall_timestamp()
    return mav


def _parse_figures() -> dict[str, float]:
    mav = _encoder()
    frames = b"".join(mav.attitude_encode(i, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(mav) for i in range(10))
    parser = DatagramParser()
    per_datagram = _median_us(lambda: parser.parse(frames), 300)
    rng = random.Random(0)
    junk = [rng.randbytes(200) for _ in range(64)]
    it = iter(range(10**9))
    garbage = _median_us(lambda: parser.parse(junk[next(it) % 64]), 500)
    return {"parse_frame_us": per_datagram / 10.0, "parse_garbage_datagram_us": garbage}


def _signing_figures() -> dict[str, float]:
    key = os.urandom(32)
    mav = _encoder(key)
    msg = mav.attitude_encode(0, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    pack = _median_us(lambda: msg.pack(mav), 2000)
    frames = [mav.attitude_encode(i, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(mav) for i in range(REPEATS * 2000)]
    ver = Verifier(key)
    it = iter(frames)
    verify = _median_us(lambda: ver.check(next(it)), 2000)
    return {"pack_signed_frame_us": pack, "verify_signed_frame_us": verify}


def _rtt_figure() -> float:
    a = MavLink("udpin:127.0.0.1:0", system_id=1, component_id=1)
    b = MavLink(f"udpout:127.0.0.1:{a.transport.local_address[1]}", system_id=2, component_id=1)
    try:
        hb = b.mav.heartbeat_encode(d.MAV_TYPE_GCS, 0, 0, 0, 0)
        b.send(hb)
        a.poll(1.0)  # b becomes a's peer
        rtts = []
        for _ in range(300):
            t0 = time.perf_counter()
            b.send(hb)
            while not a.poll(0.5):
                pass
            a.send(a.mav.heartbeat_encode(d.MAV_TYPE_SUBMARINE, 0, 0, 0, 0))
            while not b.poll(0.5):
                pass
            rtts.append((time.perf_counter() - t0) * 1e6)
        return statistics.median(rtts)
    finally:
        a.close()
        b.close()


def _bridge_latency_ms() -> float:
    from groundstation.infra import protocol
    from groundstation.infra.bus import BusConfig, open_session
    from groundstation.vehicle.mavlink.bridge import Bridge, BridgeConfig

    with socket.socket() as s:  # a free loopback TCP port for the subscriber's zenoh peer
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    bus_a = open_session(BusConfig(listen=(f"tcp/127.0.0.1:{port}",)))
    bus_b = open_session(BusConfig(connect=(f"tcp/127.0.0.1:{port}",)))
    bridge = Bridge(BridgeConfig(mavlink="udpin:127.0.0.1:0"), bus_b)
    veh = MavLink(f"udpout:127.0.0.1:{bridge.link.transport.local_address[1]}", system_id=1, component_id=1)
    stop = threading.Event()
    th = threading.Thread(target=bridge.run, args=(stop,), daemon=True)
    arrivals: dict[int, float] = {}
    lock = threading.Lock()

    def on_state(m: protocol.State, key: str) -> None:
        with lock:
            arrivals[round(m.t * 1000)] = time.perf_counter()

    try:
        bus_a.subscribe(protocol.state_key(protocol.DEFAULT_VID), protocol.State, on_state)
        th.start()
        hb = veh.mav.heartbeat_encode(d.MAV_TYPE_SUBMARINE, d.MAV_AUTOPILOT_GENERIC, 0, 0, 0)
        deadline = time.monotonic() + 10.0
        while not bridge.link_up and time.monotonic() < deadline:
            veh.send(hb)
            time.sleep(0.05)
        time.sleep(0.5)
        sent: dict[int, float] = {}
        for i in range(200):
            ms = 100_000 + i
            if i % 25 == 0:
                veh.send(hb)
            sent[ms] = time.perf_counter()
            veh.send(veh.mav.attitude_encode(ms, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0))
            time.sleep(0.02)
        time.sleep(0.3)
        with lock:
            lat = [(arrivals[k] - t) * 1e3 for k, t in sent.items() if k in arrivals]
        return statistics.median(lat) if lat else float("nan")
    finally:
        stop.set()
        th.join(5.0)
        veh.close()
        bus_b.close()
        bus_a.close()


def run() -> dict[str, float]:
    logging.getLogger("groundstation").setLevel(logging.ERROR)  # the bridge's link log is not a figure
    out: dict[str, float] = {}
    out.update(_parse_figures())
    out.update(_signing_figures())
    out["udp_rtt_us"] = _rtt_figure()
    out["bridge_attitude_to_state_ms"] = _bridge_latency_ms()
    return out
