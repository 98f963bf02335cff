"""The yardstick of the speed benchmarks: Fossen's PythonVehicleSimulator (remus100, 20 ms Euler steps, its
own `simulate` loop), the tool a marine-robotics user would otherwise pick, run in the same benchmark run.

Where it comes from: never this repository (its code is not committed here), only `BOXFISH_PVS_SRC`, a
checkout of PVS_REPO (the folder holding `src/python_vehicle_simulator`, or that `src` folder itself). It
runs in a child process with this venv's Python (its dependencies, numpy and matplotlib, are ours too)
and that folder on PYTHONPATH. Without it the benchmark says how to get it (HOW_TO_GET) and reports the
figure recorded once on the 2-core reference machine (RECORDED_SIM_S_PER_S, start-up included) with
`source` "recorded, not measured ...", so a ratio against it is never mistaken for a measurement.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ENV = "BOXFISH_PVS_SRC"
PVS_REPO = "https://github.com/cybergalactic/PythonVehicleSimulator"
HOW_TO_GET = (f"git clone {PVS_REPO} /some/folder && export {ENV}=/some/folder (it runs with this venv's "
              "Python: numpy and matplotlib are already here)")
RECORDED_SIM_S_PER_S = 40.4  # remus100, N = 10000 steps of 20 ms, on the 2-core reference machine
RECORDED = f"recorded, not measured ({RECORDED_SIM_S_PER_S} sim s/s on the 2-core reference machine)"
N_STEPS = 10_000
SAMPLE_TIME = 0.02

_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import matplotlib
matplotlib.use("Agg")
from python_vehicle_simulator.lib import simulate
from python_vehicle_simulator.vehicles import remus100
veh = remus100("depthHeadingAutopilot", 30, 50, 1525, 0.5, 170)
t1 = time.perf_counter()
simulate(int(sys.argv[1]), float(sys.argv[2]), veh)
t2 = time.perf_counter()
print(json.dumps({"startup_s": t1 - t0, "loop_s": t2 - t1}))
"""


def source(env: str | None = None) -> tuple[Path | None, str]:
    """(the folder to put on PYTHONPATH, "") from BOXFISH_PVS_SRC, or (None, why it is not there)."""
    value = os.environ.get(ENV) if env is None else env
    if not value:
        return None, f"{ENV} is not set"
    root = Path(value).expanduser()
    for candidate in (root / "src", root):
        if (candidate / "python_vehicle_simulator").is_dir():  # a namespace package: no __init__.py
            return candidate, ""
    return None, f"{ENV}={value} holds no src/python_vehicle_simulator"


def _recorded(why: str) -> dict[str, float | str]:
    """The recorded figure, said to be one, and how to measure instead (on stderr: the figures go to
    stdout and bench.json)."""
    print(f"benchmarks: PythonVehicleSimulator not found ({why}): its figure is {RECORDED}. To measure it: "
          f"{HOW_TO_GET}", file=sys.stderr, flush=True)
    return {"source": f"{RECORDED}; {why}", "loop_sim_s_per_s": RECORDED_SIM_S_PER_S,
            "process_sim_s_per_s": RECORDED_SIM_S_PER_S}


def measure(repeats: int = 3) -> dict[str, float | str]:
    """Simulated seconds per wall second of remus100: its loop alone, and the whole process (start-up
    included, timed from outside); medians."""
    sim_s = N_STEPS * SAMPLE_TIME
    src, why = source()
    if src is None:
        return _recorded(why)
    env = {**os.environ, "PYTHONPATH": str(src), "MPLBACKEND": "Agg"}
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    loops, whole = [], []
    for _ in range(repeats + 1):  # the first run writes its bytecode, as a user's second run finds it
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", _CHILD, str(N_STEPS), str(SAMPLE_TIME)], env=env,
                             capture_output=True, text=True, check=True, timeout=900)
        wall = time.perf_counter() - t0
        got = json.loads(out.stdout.strip().splitlines()[-1])
        loops.append(sim_s / got["loop_s"])
        whole.append(sim_s / wall)
    return {"source": "measured", "loop_sim_s_per_s": statistics.median(loops[1:]),
            "process_sim_s_per_s": statistics.median(whole[1:])}
