"""Bus figures: sim -> subscriber latency across processes at 50 Hz, and what a State costs on the wire.

Figures (medians over repeats):
- state_latency_p50_ms / state_latency_p99_ms: `boxfish sim` in a child process publishing tel/state
  at 50 Hz, a subscriber here; latency = arrival wall clock - State.stamp_ns (same host, same clock).
  Aim: p99 <= 2 ms on loopback.
- udp_baseline_p50_ms / udp_baseline_p99_ms: the same 50 Hz pattern with plain UDP datagrams between two
  Python processes, no zenoh: the machine's own scheduling noise, for comparison.
- state_rate_hz: States received per second of wall time.
- state_bytes_sim: median encoded size of the States the sim published; state_bytes_worst: a State
  with 16-character ids and 64-bit counters (the largest the contract allows). Aim: <= 300 bytes.
- imu_bytes_sim: median size of the 4-sample Imu batch.
- state_encode_us / state_decode_us: protocol.encode / protocol.decode (strict + validation) of a State.
"""

from __future__ import annotations

import os
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from groundstation.infra import protocol as P
from groundstation.infra.bus import BusConfig, open_session, wait_for

ROOT = Path(__file__).resolve().parent.parent
REPEATS = 3
WINDOW_S = 5.0
VID = "bench1"


def _free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _percentiles(lat_ns: list[int]) -> tuple[float, float]:
    a = np.asarray(lat_ns, dtype=float) / 1e6
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def _zenoh_latency() -> dict[str, float]:
    port = _free_port()
    child = subprocess.Popen(
        [sys.executable, "-m", "groundstation.cli", "sim", "--listen", f"tcp/127.0.0.1:{port}",
         "--vehicle-id", VID], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL,
        env=_env(), cwd=str(ROOT), text=True, start_new_session=True)
    bus = None
    try:
        assert child.stdout is not None
        line = child.stdout.readline()  # "boxfish sim: ... listening on ..."
        if "listening" not in line:
            raise RuntimeError(f"sim did not start: {line!r}")
        threading.Thread(target=lambda: [None for _ in child.stdout], daemon=True).start()  # drain
        bus = open_session(BusConfig(listen=(), connect=(f"tcp/127.0.0.1:{port}",)))
        lock = threading.Lock()
        lat: list[int] = []
        sizes: list[int] = []
        imu_sizes: list[int] = []

        def on_state(key: str, payload: bytes) -> None:
            now = time.time_ns()
            msg = P.decode(payload, P.State)
            with lock:
                lat.append(now - msg.stamp_ns)
                sizes.append(len(payload))

        bus.subscribe_raw(P.state_key(VID), on_state)
        bus.subscribe_raw(P.imu_key(VID), lambda k, p: imu_sizes.append(len(p)))
        if not wait_for(lambda: len(lat) > 0, 60.0):
            raise RuntimeError("no State from the sim")
        time.sleep(2.0)  # past the start-up
        p50s, p99s, rates = [], [], []
        for _ in range(REPEATS):
            with lock:
                lat.clear()
            time.sleep(WINDOW_S)
            with lock:
                window = list(lat)
            p50, p99 = _percentiles(window)
            p50s.append(p50)
            p99s.append(p99)
            rates.append(len(window) / WINDOW_S)
        return {"state_latency_p50_ms": statistics.median(p50s), "state_latency_p99_ms": statistics.median(p99s),
                "state_rate_hz": statistics.median(rates), "state_bytes_sim": float(statistics.median(sizes)),
                "imu_bytes_sim": float(statistics.median(imu_sizes))}
    finally:
        if bus is not None:
            bus.close()
        child.terminate()
        try:
            child.wait(timeout=10)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()


_UDP_SENDER = """
import socket, sys, time
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
port, n = int(sys.argv[1]), int(sys.argv[2])
t = time.monotonic()
for _ in range(n):
    s.sendto(time.time_ns().to_bytes(8, "little") + bytes(280), ("127.0.0.1", port))
    t += 0.02
    time.sleep(max(0.0, t - time.monotonic()))
"""


def _udp_baseline() -> dict[str, float]:
    n = int(WINDOW_S * 50)
    p50s, p99s = [], []
    for _ in range(REPEATS):
        port = _free_port(socket.SOCK_DGRAM)
        rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rx.bind(("127.0.0.1", port))
        rx.settimeout(5.0)
        child = subprocess.Popen([sys.executable, "-c", _UDP_SENDER, str(port), str(n)],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        lat: list[int] = []
        try:
            for _ in range(n):
                data = rx.recv(512)
                lat.append(time.time_ns() - int.from_bytes(data[:8], "little"))
        except TimeoutError:
            pass
        finally:
            rx.close()
            child.kill()
            child.wait()
        p50, p99 = _percentiles(lat)
        p50s.append(p50)
        p99s.append(p99)
    return {"udp_baseline_p50_ms": statistics.median(p50s), "udp_baseline_p99_ms": statistics.median(p99s)}


def _worst_state() -> P.State:
    big = 2**63 - 1
    return P.State(vid="v" * 16, source="mavlink", seq=big, t=1e9, stamp_ns=big, mode="roll_sine",
                   flags=2**16 - 1, roll=0.1, pitch=0.1, yaw=0.1, p=0.1, q=0.1, r=0.1, roll_ref=0.1, yaw_ref=0.1,
                   u=0.1, u_exc=0.1, beta_l=0.1, beta_r=0.1, amp_l=0.1, amp_r=0.1, speed=0.1, rejected=big,
                   commands=big, last_cmd_from="g" * 16, true_roll=0.1, true_pitch=0.1, true_yaw=0.1,
                   true_p=0.1, true_q=0.1, true_r=0.1, x=0.1, y=0.1, z=0.1)


def _codec() -> dict[str, float]:
    msg = _worst_state()
    data = P.encode(msg)
    n = 20_000
    enc, dec = [], []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            P.encode(msg)
        t1 = time.perf_counter()
        for _ in range(n):
            P.decode(data, P.State)
        t2 = time.perf_counter()
        enc.append((t1 - t0) / n * 1e6)
        dec.append((t2 - t1) / n * 1e6)
    return {"state_bytes_worst": float(len(data)), "state_encode_us": statistics.median(enc),
            "state_decode_us": statistics.median(dec)}


def run() -> dict[str, float]:
    out: dict[str, float] = {}
    out.update(_zenoh_latency())
    out.update(_udp_baseline())
    out.update(_codec())
    return out
