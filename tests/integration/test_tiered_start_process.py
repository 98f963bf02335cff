"""The start-up Python phase (sim._jit) in fresh interpreters: importing the vehicle and the CLI does not import
numba, a vehicle's first ticks fly as Python when the process opted in (as `boxfish run` does), and a run that
starts as Python gives the same bytes as one compiled from its first tick (the loader made to finish first);
a service (`boxfish sitl`) does not fly the Python phase."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

_VEHICLE = r"""
import hashlib, json, sys
import groundstation.cli, sim.batch, sim.experiments.scenarios, sim.vehicle
numba_at_import = "numba" in sys.modules
from sim import _jit
if sys.argv[1] == "compiled":
    _jit.load()
elif sys.argv[1] == "tiered":
    _jit.allow_python_phase()  # as `boxfish run` does (a "service" does not)
from sim.vehicle import Vehicle
v = Vehicle()
v.advance(0.05)
first = {"ready": _jit.ready(), "python_ticks": v.compiled_loop.python_ticks}
_jit.load()
v.advance(2.0)
print(json.dumps({"numba_at_import": numba_at_import, "first": first, "python_ticks": v.compiled_loop.python_ticks,
                  "W": hashlib.sha256(v.compiled_loop.W.tobytes() + v.compiled_loop.LOG.tobytes()).hexdigest()}))
"""

_CLI = r"""
import atexit, sys
from sim import _jit
if sys.argv[1] == "compiled":
    _jit.load()
atexit.register(lambda: print(f"PYTHON_PHASE_S {_jit.python_phase_s()}", file=sys.stderr))
from groundstation.cli import main
sys.exit(main(sys.argv[2:]))
"""


def _child(script: str, *args: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    r = subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True, timeout=180, env=env)
    assert r.returncode == 0, r.stderr
    return r


def test_no_numba_at_import_first_ticks_as_python_same_state_as_compiled(subprocess_env) -> None:
    tiered = json.loads(_child(_VEHICLE, "tiered", env=subprocess_env).stdout)
    compiled = json.loads(_child(_VEHICLE, "compiled", env=subprocess_env).stdout)
    assert tiered["numba_at_import"] is False and compiled["numba_at_import"] is False
    assert tiered["first"] == {"ready": False, "python_ticks": 10}  # the loader takes > 0.05 s of anyone's time
    assert compiled["first"] == {"ready": True, "python_ticks": 0} and compiled["python_ticks"] == 0
    assert tiered["W"] == compiled["W"]
    service = json.loads(_child(_VEHICLE, "service", env=subprocess_env).stdout)
    assert service["first"] == {"ready": True, "python_ticks": 0} and service["W"] == compiled["W"]


def test_boxfish_run_starting_as_python_writes_the_bytes_of_a_compiled_run(tmp_path: Path, subprocess_env) -> None:
    outs = {}
    for mode in ("tiered", "compiled"):
        out = tmp_path / f"{mode}.json"
        r = _child(_CLI, mode, "run", "roll-step", "--duration", "3", "--out", str(out), env=subprocess_env)
        python_s = float(r.stderr.split("PYTHON_PHASE_S")[-1])
        assert (python_s > 0.0) == (mode == "tiered"), r.stderr
        outs[mode] = out.read_bytes()
    assert json.loads(outs["tiered"])["metrics"]
    assert outs["tiered"] == outs["compiled"]
