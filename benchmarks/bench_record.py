"""Recording, replay and export throughput, and the wall time of the paper report.

- recorder: State messages pushed as fast as a BLOCK publisher goes, through loopback zenoh, until the
  recorder has written them all (messages/s), and the writer's own cost per message (convert + write).
- replay at --speed 0 into a subscriber (messages/s); CSV export (rows/s); bytes per State in the file.
- `boxfish paper` full and --quick, in a subprocess (budget: under 2 minutes on 2 cores).
Medians over repeats; shared, noisy machines: compare ratios, not absolutes.
"""

from __future__ import annotations

import io
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import zenoh
from mcap.writer import Writer

from groundstation.infra import protocol as P
from groundstation.infra.bus import BusConfig, open_session, wait_for
from groundstation.offline.recording import Recorder, Replayer, encode_for_storage, export_csv

ROOT = Path(__file__).resolve().parent.parent
N = 20_000


def _state(i: int) -> P.State:
    return P.State(vid="bench1", source="sim", seq=i, t=i * 0.02, stamp_ns=1_700_000_000_000_000_000 + i,
                   mode="roll_hold", roll=0.001 * i, pitch=-0.5 / (i + 1), yaw=1.0, p=0.1, q=0.2, r=0.3,
                   u=0.25, true_roll=0.001 * i + 1e-4, x=1.0, y=0.5, z=0.3)


def _sessions(port: int):
    a = open_session(BusConfig(listen=(f"tcp/127.0.0.1:{port}",)))
    b = open_session(BusConfig(listen=(), connect=(f"tcp/127.0.0.1:{port}",)))
    return a, b


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _record_once(path: Path, payloads: list[bytes]) -> float:
    a, b = _sessions(_free_port())
    try:
        rec = Recorder(b, path)
        block = zenoh.CongestionControl.BLOCK
        pub = a.session.declare_publisher(P.state_key("bench1"), congestion_control=block)
        wait_for(lambda: pub.matching_status.matching, 20.0)
        t0 = time.perf_counter()
        for data in payloads:
            pub.put(data)
        wait_for(lambda: rec.stats.written >= len(payloads), 120.0, interval=0.002)
        dt = time.perf_counter() - t0
        stats = rec.close()
        if stats.written != len(payloads) or stats.dropped:
            raise RuntimeError(f"recorder lost samples: {stats}")
        return len(payloads) / dt
    finally:
        a.close()
        b.close()


def _writer_cost_us(payloads: list[bytes]) -> float:
    """Per-message cost of what the writer thread does: JSON conversion + exactness check + MCAP write."""
    w = Writer(io.BytesIO())
    w.start()
    cid = w.register_channel("boxfish/bench1/tel/state", "json", 0)
    t0 = time.perf_counter()
    for i, data in enumerate(payloads):
        st = encode_for_storage("boxfish/bench1/tel/state", data)
        w.add_message(cid, log_time=i, data=st.data, publish_time=i)
    dt = time.perf_counter() - t0
    w.finish()
    return dt / len(payloads) * 1e6


def _replay_once(path: Path, n: int) -> float:
    a, b = _sessions(_free_port())
    try:
        got = [0]
        b.subscribe_raw(P.state_key("bench1"), lambda k, p: got.__setitem__(0, got[0] + 1))
        rep = Replayer(a, path, speed=0.0)
        rep.wait_for_subscribers(20.0)
        t0 = time.perf_counter()
        rep.start()
        wait_for(lambda: got[0] >= n, 120.0, interval=0.002)
        dt = time.perf_counter() - t0
        rep.close()
        return n / dt
    finally:
        a.close()
        b.close()


def _paper_wall(quick: bool) -> float:
    with tempfile.TemporaryDirectory() as d:
        argv = [sys.executable, "-m", "groundstation.cli", "paper", "--out", d]
        if quick:
            argv.append("--quick")
        t0 = time.perf_counter()
        subprocess.run(argv, cwd=str(ROOT), check=True, capture_output=True, timeout=900)
        return time.perf_counter() - t0


def run() -> dict[str, float]:
    payloads = [P.encode(_state(i)) for i in range(N)]
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "bench.mcap"
        out["record_state_msgs_per_s"] = statistics.median(_record_once(path, payloads) for _ in range(3))
        out["record_writer_us_per_msg"] = statistics.median(_writer_cost_us(payloads) for _ in range(3))
        out["record_bytes_per_state"] = path.stat().st_size / N
        out["replay_speed0_msgs_per_s"] = statistics.median(_replay_once(path, N) for _ in range(3))
        t0 = time.perf_counter()
        export_csv(path, Path(d) / "csv")
        out["export_csv_rows_per_s"] = N / (time.perf_counter() - t0)
    out["paper_quick_wall_s"] = _paper_wall(quick=True)
    out["paper_full_wall_s"] = _paper_wall(quick=False)
    return out


if __name__ == "__main__":
    for name, value in run().items():
        print(f"{name}: {value:.4g}")
