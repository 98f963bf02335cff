"""Fleet figures: 20 simulated vehicles at 50 Hz through one `boxfish router` to one dashboard process.

Processes (all on loopback, all zenoh clients of the one router): the router
(`boxfish router`), SIM_PROCESSES simulator processes with VEHICLES / SIM_PROCESSES
`SimNode`s each (one vehicle per process would need 20 interpreters on a 2-core machine), and one
headless dashboard process (the dashboard's bus side, `groundstation.ground.ui.gateway.VehicleLink`: presence,
heartbeats and the fleet view of groundstation.ground.telemetry) that
measures. The measurement is WINDOWS windows of WINDOW_S seconds; every figure is the median over the
windows.

Figures:
- fleet_min_rate_hz: the slowest vehicle's States per second at the dashboard (aim: >= 45 Hz);
  fleet_median_rate_hz: the median vehicle's.
- fleet_p50_latency_ms / fleet_p99_latency_ms: publish (State.stamp_ns) -> dashboard arrival, over all
  vehicles' States (same host, same clock; aim: p99 <= 10 ms).
- fleet_lost_per_s: sequence gaps per second summed over the fleet.
- router_cpu_percent / dashboard_cpu_percent / sims_cpu_percent: CPU time over wall time, 100 = one
  core (sims: all simulator processes together).
- fleet_vehicles / sim_processes: the set-up measured; load_average_1min: the machine's load when the
  measurement ended (the machines are shared: a high load inflates the latency tail first).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VEHICLES = 20
SIM_PROCESSES = 4
WINDOWS = 3
WINDOW_S = 4.0
STARTUP_S = 120.0
CLK_TCK = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    """utime + stime of a process, seconds."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# ----------------------------------------------------------------------------------------------------
# Child roles


def _sims_main(args: argparse.Namespace) -> int:
    from groundstation.infra.bus import BusConfig, open_session
    from groundstation.vehicle.sim_node import SimNode

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with open_session(BusConfig(mode="client", connect=(args.connect,))) as bus:
        nodes = [SimNode(bus, vid, seed=i).start() for i, vid in enumerate(args.vids.split(","))]
        print("sims ready", flush=True)
        try:
            while not stop.wait(0.5):
                pass
        finally:
            for n in nodes:
                n.stop()
    return 0


def _dashboard_main(args: argparse.Namespace) -> int:
    from groundstation.ground.ui.gateway import VehicleLink
    from groundstation.infra.bus import BusConfig, open_session

    vids = args.vids.split(",")
    other = [int(p) for p in args.pids.split(",") if p]
    out: dict[str, object] = {"windows": []}
    with open_session(BusConfig(mode="client", connect=(args.connect,))) as bus:
        link = VehicleLink(bus, "bench")  # the dashboard's bus side: presence, heartbeats, the fleet view
        fleet = link.fleet
        deadline = time.monotonic() + STARTUP_S
        while time.monotonic() < deadline:
            infos = {v.vid: v for v in fleet.snapshots()}
            if all(v in infos and infos[v].alive and infos[v].age_s < 0.2 for v in vids):
                break
            time.sleep(0.2)
        else:
            print(json.dumps({"error": f"not every vehicle arrived: {fleet.alive_vids()}"}), flush=True)
            return 1
        time.sleep(1.0)  # warm-up: the last vehicles' first seconds
        tracks = {v: fleet.track(v) for v in vids}
        for _ in range(args.windows):
            received0 = {v.vid: (v.received, v.dropped) for v in fleet.snapshots()}
            for tr in tracks.values():
                tr.reset_stats()
            cpu0 = {pid: _cpu_s(pid) for pid in other}
            own0, t0 = time.process_time(), time.monotonic()
            time.sleep(args.seconds)
            dt = time.monotonic() - t0
            own = time.process_time() - own0
            cpu = {str(pid): (_cpu_s(pid) - c) / dt * 100.0 for pid, c in cpu0.items()}
            infos = {v.vid: v for v in fleet.snapshots()}
            lat = sorted(x for v in vids for x in tracks[v].latencies_ms())
            out["windows"].append({  # type: ignore[union-attr]
                "seconds": dt, "rates": {v: infos[v].received / dt for v in vids},
                "lost": sum(infos[v].dropped for v in vids), "p50_ms": lat[len(lat) // 2],
                "p99_ms": lat[min(len(lat) - 1, int(0.99 * len(lat)))], "dashboard_cpu": own / dt * 100.0,
                "cpu": cpu, "received0": received0,
            })
        link.close()
    Path(args.out).write_text(json.dumps(out))
    print("done", flush=True)
    return 0


# ----------------------------------------------------------------------------------------------------
# The benchmark


def run() -> dict[str, float]:
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    ep = f"tcp/127.0.0.1:{_free_port()}"
    vids = [f"fleet{i:02d}" for i in range(1, VEHICLES + 1)]
    groups = [vids[i::SIM_PROCESSES] for i in range(SIM_PROCESSES)]
    procs: list[subprocess.Popen[str]] = []

    def spawn(argv: list[str]) -> subprocess.Popen[str]:
        p = subprocess.Popen([sys.executable, *argv], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                             stdin=subprocess.DEVNULL, text=True, env=env, cwd=str(ROOT))
        procs.append(p)
        return p

    def wait_line(p: subprocess.Popen[str], needle: str, timeout: float) -> None:
        box: list[str] = []
        t = threading.Thread(target=lambda: box.extend(iter(p.stdout.readline, "")), daemon=True)  # type: ignore[union-attr]
        t.start()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not any(needle in line for line in box):
            if p.poll() is not None:
                break
            time.sleep(0.05)
        if not any(needle in line for line in box):
            raise RuntimeError(f"child {p.args} did not say {needle!r}: {''.join(box)[-500:]}")

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "fleet.json"
        try:
            router = spawn(["-m", "groundstation.cli", "router", "--listen", ep])
            wait_line(router, "listening on", STARTUP_S)
            sims = [spawn(["-m", "benchmarks.bench_fleet", "sims", "--connect", ep, "--vids", ",".join(g)])
                    for g in groups]
            for p in sims:
                wait_line(p, "sims ready", STARTUP_S)
            pids = ",".join(str(p.pid) for p in [router, *sims])
            dash = spawn(["-m", "benchmarks.bench_fleet", "dashboard", "--connect", ep, "--vids", ",".join(vids),
                          "--pids", pids, "--out", str(out), "--windows", str(WINDOWS), "--seconds", str(WINDOW_S)])
            wait_line(dash, "done", STARTUP_S + WINDOWS * WINDOW_S + 30)
            data = json.loads(out.read_text())
        finally:
            for p in reversed(procs):
                if p.poll() is None:
                    p.terminate()
            for p in procs:
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(timeout=5)
    ws = data["windows"]
    med = statistics.median
    router_pid, sim_pids = str(router.pid), [str(p.pid) for p in sims]
    return {
        "fleet_min_rate_hz": med(min(w["rates"].values()) for w in ws),
        "fleet_median_rate_hz": med(med(w["rates"].values()) for w in ws),
        "fleet_p50_latency_ms": med(w["p50_ms"] for w in ws),
        "fleet_p99_latency_ms": med(w["p99_ms"] for w in ws),
        "fleet_lost_per_s": med(w["lost"] / w["seconds"] for w in ws),
        "router_cpu_percent": med(w["cpu"][router_pid] for w in ws),
        "dashboard_cpu_percent": med(w["dashboard_cpu"] for w in ws),
        "sims_cpu_percent": med(sum(w["cpu"][p] for p in sim_pids) for w in ws),
        "fleet_vehicles": float(VEHICLES),
        "sim_processes": float(SIM_PROCESSES),
        "load_average_1min": os.getloadavg()[0],
    }


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="bench_fleet")
    sub = ap.add_subparsers(dest="role", required=True)
    s = sub.add_parser("sims")
    s.add_argument("--connect", required=True)
    s.add_argument("--vids", required=True)
    d = sub.add_parser("dashboard")
    d.add_argument("--connect", required=True)
    d.add_argument("--vids", required=True)
    d.add_argument("--pids", default="")
    d.add_argument("--out", required=True)
    d.add_argument("--windows", type=int, default=WINDOWS)
    d.add_argument("--seconds", type=float, default=WINDOW_S)
    args = ap.parse_args(argv)
    return _sims_main(args) if args.role == "sims" else _dashboard_main(args)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
