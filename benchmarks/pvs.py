"""The yardstick of the speed benchmarks: Fossen's PythonVehicleSimulator (remus100, 20 ms Euler steps, its
own `simulate` loop), the tool a marine-robotics user would otherwise pick, run in the same benchmark run.

Where it comes from: never this repository (its code is not committed here). `BOXFISH_PVS_SRC` may name a
checkout of github.com/cybergalactic/PythonVehicleSimulator; else the local mirror the team's tooling fetched
(`MIRROR`, a bare git repository: its `src/` is exported with `git archive` into a temporary folder). It runs
in a child process with this venv's Python (its dependencies, numpy and matplotlib, are ours too) and that
folder on PYTHONPATH. When neither is there, the figure measured on this machine when the speed issue was
written (ANCHOR_SIM_S_PER_S, start-up included) stands in, and `source` says so.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

MIRROR = Path("/work/.mirror/cybergalactic+PythonVehicleSimulator/repo")
ANCHOR_SIM_S_PER_S = 40.4  # remus100, N = 10000 steps of 20 ms, on this machine (the speed issue)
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


def _source(tmp: Path) -> Path | None:
    env = os.environ.get("BOXFISH_PVS_SRC")
    if env and (Path(env) / "src" / "python_vehicle_simulator").is_dir():
        return Path(env) / "src"
    if not MIRROR.exists():
        return None
    archive = subprocess.run(["git", "-C", str(MIRROR), "archive", "HEAD", "src"], capture_output=True, check=False)
    if archive.returncode != 0:
        return None
    subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive.stdout, check=True)
    return tmp / "src"


def measure(repeats: int = 3) -> dict[str, float | str]:
    """Simulated seconds per wall second of remus100: its loop alone, and the whole process (start-up
    included, timed from outside); medians."""
    sim_s = N_STEPS * SAMPLE_TIME
    with tempfile.TemporaryDirectory(prefix="pvs-") as tmp:
        src = _source(Path(tmp))
        if src is None:
            return {"source": "anchor", "loop_sim_s_per_s": ANCHOR_SIM_S_PER_S,
                    "process_sim_s_per_s": ANCHOR_SIM_S_PER_S}
        env = {**os.environ, "PYTHONPATH": str(src), "MPLBACKEND": "Agg"}
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        loops, whole = [], []
        for _ in range(repeats + 1):  # the first run writes its bytecode, as a user's second run finds it
            import time

            t0 = time.perf_counter()
            out = subprocess.run([sys.executable, "-c", _CHILD, str(N_STEPS), str(SAMPLE_TIME)], env=env,
                                 capture_output=True, text=True, check=True, timeout=900)
            wall = time.perf_counter() - t0
            got = json.loads(out.stdout.strip().splitlines()[-1])
            loops.append(sim_s / got["loop_s"])
            whole.append(sim_s / wall)
        return {"source": "measured", "loop_sim_s_per_s": statistics.median(loops[1:]),
                "process_sim_s_per_s": statistics.median(whole[1:])}
