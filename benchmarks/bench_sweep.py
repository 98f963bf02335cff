"""`boxfish sweep` on Dask: scaling from one local worker to two, and a 1000-run sweep's memory.

- sweep_2_vs_1_workers: runs per second of the same sweep (roll-step 8 s, 256 Monte Carlo seeds) on a
  LocalCluster of 1 and of 2 worker processes, the workers' kernels loaded first (DaskRunner.warm), timed
  from the submission to the last row (groundstation.offline.sweep.DaskRunner.run); target: >= 1.7x. Both clusters
  are up at once and measured in turn: one round each that is not counted (the first sweep on a fresh
  cluster also pays Dask's own first-task costs: the scheduler learns the task durations, the workers
  deserialise the function), then three rounds: the median of the rounds' ratios.
  `sweep_2_vs_1_first_round` is the uncounted round's ratio, for the record.
  `load_average_1min` is the machine's load when it ran: the two workers need two idle cores, and
  `two_processes_vs_one` is what the machine gave at the time to two plain processes running the same
  batched runs side by side against one (the ceiling of any scaling; Dask's own efficiency is the ratio).
- sweep_1000_runs: the real command, `boxfish sweep roll-step --duration 2 --mc 1000 --workers 2`, in a child
  process: wall time (cluster start-up included) and the peak of the summed RSS of it and its workers.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

from groundstation.offline import sweep

ROOT = Path(__file__).resolve().parent.parent


def _timed(runner: sweep.DaskRunner, spec: sweep.SweepSpec, tasks: list[sweep.RunTask]) -> float:
    t0 = time.perf_counter()
    rows = runner.run(spec, tasks)
    return len(rows) / (time.perf_counter() - t0)


def _scaling(rounds: int = 3) -> tuple[float, float, float, float]:
    """(runs/s on 1 worker, on 2, median ratio of the counted rounds, ratio of the uncounted first round):
    both clusters up, measured in turn."""
    spec = sweep.make_spec("roll-step", duration=8.0, mc=256)
    tasks = sweep.plan(spec)
    with sweep.DaskRunner(None, 1) as one, sweep.DaskRunner(None, 2) as two:
        one.warm()
        two.warm()
        first = _timed(two, spec, tasks) / _timed(one, spec, tasks)
        ones, twos = [], []
        for _ in range(rounds):
            ones.append(_timed(one, spec, tasks))
            twos.append(_timed(two, spec, tasks))
    return (statistics.median(ones), statistics.median(twos),
            statistics.median(b / a for a, b in zip(ones, twos, strict=True)), first)


_PLAIN = r"""
import time
from sim.batch import run_plans
from sim.experiments.scenarios import PLANS
run_plans([PLANS["roll-step"](1.2, {}, {})])
t0 = time.perf_counter()
run_plans([PLANS["roll-step"](8.0, {"seed": i}, {}) for i in range(64)])
print(time.perf_counter() - t0)
"""


def _plain(n: int) -> float:
    """Runs per second of n plain processes side by side, each 64 runs of roll-step 8 s in one batch."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    procs = [subprocess.Popen([sys.executable, "-c", _PLAIN], env=env, stdout=subprocess.PIPE, text=True)
             for _ in range(n)]
    times = [float(p.communicate()[0].split()[-1]) for p in procs]
    return 64 * n / max(times)


def _tree_rss(proc: psutil.Process) -> float:
    total = 0
    for p in [proc, *proc.children(recursive=True)]:
        try:
            total += p.memory_info().rss
        except psutil.Error:
            pass
    return total / 2**20


def _thousand_runs() -> tuple[float, float]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sweep.csv"
        t0 = time.perf_counter()
        child = subprocess.Popen([sys.executable, "-m", "groundstation.cli", "sweep", "roll-step", "--duration", "2",
                                  "--mc", "1000", "--workers", "2", "--out", str(out)], env=env,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        proc, peak = psutil.Process(child.pid), 0.0
        while child.poll() is None:
            peak = max(peak, _tree_rss(proc))
            time.sleep(0.1)
        wall = time.perf_counter() - t0
        assert child.returncode == 0 and len(out.read_text().splitlines()) == 1001
    return wall, peak


def run() -> dict[str, float]:
    one, two, ratio, first = _scaling()
    load = os.getloadavg()[0]
    plain = statistics.median(_plain(2) / _plain(1) for _ in range(3))
    wall, peak = _thousand_runs()
    return {
        "load_average_1min": load,
        "sweep_1_worker_runs_per_s": one,
        "sweep_2_workers_runs_per_s": two,
        "sweep_2_vs_1_workers": ratio,
        "sweep_2_vs_1_first_round": first,
        "two_processes_vs_one": plain,
        "sweep_1000_runs_wall_s": wall,
        "sweep_1000_runs_peak_rss_mb": peak,
    }
