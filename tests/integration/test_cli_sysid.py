"""`boxfish sysid --json` through a child process on the flapping-fin vehicle."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from sim.params import PAPER_A, PAPER_K


def test_boxfish_sysid_json_on_the_flapping_vehicle_returns_eq11(subprocess_env):
    res = subprocess.run([sys.executable, "-m", "groundstation.cli", "sysid", "--json"], env=subprocess_env,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["source"] == "vehicle_sim" and out["method"] == "oe"
    assert out["duration_s"] >= 45.0  # 60 s of white noise (45 s when a quarter is held out)
    assert out["k"] == pytest.approx(PAPER_K, rel=0.03), out
    assert out["a"] == pytest.approx(PAPER_A, rel=0.05), out
    assert out["fit_on"] != "estimation"  # scored on data the fit did not see
    assert out["fit_percent"] >= 90.0, out
