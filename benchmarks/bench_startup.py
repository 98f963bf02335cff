"""`boxfish run` as a user runs it, start-up included, and where its start-up goes.

- boxfish_run_roll_step_200s_sim_s_per_s: `boxfish run roll-step --duration 200` (its CSV on stdout) in a
  child process, simulated seconds per wall second of the whole process (median of 3, after one run that
  writes the bytecode and numba cache a user's second run finds); against PythonVehicleSimulator's whole
  process (benchmarks/pvs.py, the same 200 s; target: >= 1.0x).
- time_to_first_step_s: wall time from the interpreter's start to the first Vehicle.advance of that command
  (median of 5; target: <= 1 s), and the CPU time of the process by then.
- compiled_ready_s: in the same child (`boxfish run roll-step --duration 1`), when sim._jit's loader had the
  compiled kernels installed, from the interpreter's start (median of 5): until then the vehicle flies its
  kernels as Python (sim._jit), which is how the first step can come before numba's floor; and
  python_phase_s, the seconds the kernels ran as Python in that child.
- numba_floor_s: a child that imports numpy and numba and calls one cached compiled function: the part of
  any start-up that is numba's own (its import and target initialisation, which imports scipy.linalg to
  probe BLAS); time_to_first_step_s minus it is the project's own start-up.
- numpy_import_s: `import numpy` alone in a child, the machine's load at the time (it is ~0.1 s on an idle
  machine of this kind): read the figures above against it.
"""

from __future__ import annotations

import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.bench_vehicle import pvs_figures

ROOT = Path(__file__).resolve().parent.parent
SIM_S = 200.0

_FLOOR = r"""
import sys, tempfile, time
from pathlib import Path
T0 = time.perf_counter()
import numpy as np
folder = Path(tempfile.gettempdir()) / "boxfish-numba-floor"
folder.mkdir(exist_ok=True)
(folder / "floorfn.py").write_text("from numba import njit\n@njit(cache=True)\ndef f(x):\n    return x[0] + 1.0\n")
sys.path.insert(0, str(folder))
import floorfn
floorfn.f(np.zeros(3))
print(f"FLOOR {time.perf_counter() - T0:.4f}")
"""

_FIRST_STEP = r"""
import sys, time
T0, C0 = time.perf_counter(), time.process_time()
import sim.vehicle as V
_advance = V.Vehicle.advance
def advance(self, s):
    if not getattr(V, "_seen", False):
        V._seen = True
        print(f"FIRST_STEP {time.perf_counter() - T0:.4f} {time.process_time() - C0:.4f}", file=sys.stderr)
    return _advance(self, s)
V.Vehicle.advance = advance
from groundstation.cli import main
code = main(sys.argv[1:])
from sim import _jit
_jit.load()  # the loader may still be at work when a short run ends: when did it finish
print(f"COMPILED_READY {_jit.ready_at() - T0:.4f} {_jit.python_phase_s():.4f}", file=sys.stderr)
sys.exit(code)
"""


def _env() -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # a user's Python writes and reuses bytecode
    return env


def _boxfish_run() -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "groundstation.cli", "run", "roll-step", "--duration", str(SIM_S)],
                   env=_env(), check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=900)
    return time.perf_counter() - t0


def _first_step(out: Path) -> tuple[float, float, float, float]:
    r = subprocess.run([sys.executable, "-c", _FIRST_STEP, "run", "roll-step", "--duration", "1", "--out", str(out)],
                       env=_env(), check=True, capture_output=True, text=True, timeout=300)
    m = re.search(r"FIRST_STEP (\S+) (\S+)", r.stderr)
    ready = re.search(r"COMPILED_READY (\S+) (\S+)", r.stderr)
    assert m and ready, r.stderr
    return float(m.group(1)), float(m.group(2)), float(ready.group(1)), float(ready.group(2))


def run() -> dict[str, float | str]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.json"
        _boxfish_run()  # bytecode and numba cache
        walls = [_boxfish_run() for _ in range(3)]
        firsts = [_first_step(out) for _ in range(5)]
    numpy_s = []
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import numpy"], env=_env(), check=True)
        numpy_s.append(time.perf_counter() - t0)
    floors = []
    for _ in range(4):
        r = subprocess.run([sys.executable, "-c", _FLOOR], env=_env(), check=True, capture_output=True, text=True)
        floors.append(float(r.stdout.split()[-1]))
    rate = SIM_S / statistics.median(walls)
    pvs = pvs_figures()
    return {
        "boxfish_run_roll_step_200s_sim_s_per_s": rate,
        "pvs_remus100_process_sim_s_per_s": float(pvs["process_sim_s_per_s"]),
        "pvs_source": str(pvs["source"]),
        "boxfish_run_vs_pvs": rate / float(pvs["process_sim_s_per_s"]),
        "time_to_first_step_s": statistics.median(f[0] for f in firsts),
        "time_to_first_step_cpu_s": statistics.median(f[1] for f in firsts),
        "compiled_ready_s": statistics.median(f[2] for f in firsts),
        "python_phase_s": statistics.median(f[3] for f in firsts),
        "numba_floor_s": statistics.median(floors[1:]),
        "numpy_import_s": statistics.median(numpy_s),
    }
