"""Many vehicles per call (sim.batch) against the same runs one by one, on one core.

- batch_64_vs_single_runs: 64 roll-step runs of 8 s (Fig. 10-11 on the holder; each its own seed and
  ROLL_KP), flown one by one through the scenario runner (sim.experiments.scenarios.run_plan: what `boxfish run` and a
  sweep without batching do) and then side by side (sim.batch.run_plans): the same metrics; the throughput
  of each in vehicle-seconds simulated per wall second, and their ratio (target: >= 3x). Medians of 3.
- batch_loop_64_vs_single_loops: the bare loop, 64 Vehicles each `advance(0.02)` + `snapshot()` against one
  VehicleBatch `advance(0.02)` + `outputs()`.
- batch_64_peak_rss_mb: peak RSS of a child process that flies the 64 runs as one batch, and of the same
  child flying one short run (the difference is the batch's own memory).
Ratios are medians of pairs measured one after the other (single, batch, single, batch, ...), so that a
change of the shared machine's load hits both sides of a pair alike.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from sim.batch import VehicleBatch, run_plans
from sim.control import Setpoint
from sim.experiments.scenarios import PLANS, run_plan
from sim.params import neutral
from sim.vehicle import Vehicle, VehicleConfig

ROOT = Path(__file__).resolve().parent.parent
N, DURATION = 64, 8.0

_RSS = r"""
import sys
from pathlib import Path
from sim.experiments.scenarios import PLANS
from sim.batch import run_plans
if sys.argv[1] == "batch":
    run_plans([PLANS["roll-step"](8.0, {"seed": i}, {"ROLL_KP": 0.4 + 0.01 * i}) for i in range(64)])
else:
    run_plans([PLANS["roll-step"](1.2, {}, {})])  # the kernels loaded, one vehicle
# VmHWM: this process's peak RSS (getrusage's ru_maxrss would include the forking parent's)
hwm = next(ln for ln in Path("/proc/self/status").read_text().splitlines() if ln.startswith("VmHWM"))
print(int(hwm.split()[1]) / 1024.0)
"""


def _plans() -> list:
    return [PLANS["roll-step"](DURATION, {"seed": i}, {"ROLL_KP": 0.4 + 0.01 * i}) for i in range(N)]


def _runs_rate(together: bool) -> float:
    plans = _plans()
    t0 = time.perf_counter()
    if together:
        run_plans(plans)
    else:
        for p in plans:
            run_plan(p)
    return N * DURATION / (time.perf_counter() - t0)


def _loop_rate(together: bool, sim_s: float = 4.0) -> float:
    vehicles = [Vehicle(neutral(), VehicleConfig(seed=i, tethered=True)) for i in range(N)]
    batch = VehicleBatch(vehicles) if together else None
    for v in vehicles:
        v.set_setpoint(Setpoint(mode="roll_hold", roll_ref=0.5))
    steps = int(sim_s / 0.02)
    t0 = time.perf_counter()
    for _ in range(steps):
        if batch is not None:
            batch.advance(0.02)
            batch.outputs()
        else:
            for v in vehicles:
                v.advance(0.02)
                v.snapshot()
    return N * sim_s / (time.perf_counter() - t0)


def _peak_rss_mb(what: str) -> float:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", _RSS, what], env=env, check=True, capture_output=True, text=True,
                         timeout=600)
    return float(out.stdout.split()[-1])


def _pairs(measure: Callable[[bool], float], n: int = 5) -> tuple[float, float, float]:
    """(single, together, median of the pairs' ratios)."""
    singles, togethers = [], []
    for _ in range(n):
        singles.append(measure(False))
        togethers.append(measure(True))
    ratio = statistics.median(b / a for a, b in zip(singles, togethers, strict=True))
    return statistics.median(singles), statistics.median(togethers), ratio


def run() -> dict[str, float]:
    run_plans(_plans()[:2])  # kernels loaded
    single, batch, ratio = _pairs(_runs_rate)
    loop_single, loop_batch, loop_ratio = _pairs(_loop_rate)
    return {
        "single_runs_vehicle_s_per_s": single,
        "batch_64_vehicle_s_per_s": batch,
        "batch_64_vs_single_runs": ratio,
        "single_loops_vehicle_s_per_s": loop_single,
        "batch_loop_64_vehicle_s_per_s": loop_batch,
        "batch_loop_64_vs_single_loops": loop_ratio,
        "batch_64_peak_rss_mb": _peak_rss_mb("batch"),
        "one_run_peak_rss_mb": _peak_rss_mb("one"),
    }
