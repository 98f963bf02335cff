"""`boxfish design` through a child process."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.support.margins import independent_margin
from tests.support.ports import ROOT


def test_cli_design_json_subprocess(subprocess_env: dict[str, str]) -> None:
    out = subprocess.run([sys.executable, "-m", "groundstation.cli", "design", "--pm", "45", "--json"],
                         capture_output=True,
                         text=True, env=subprocess_env, cwd=ROOT, timeout=60)
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    for key in ("kp", "kd", "phase_margin_deg", "gain_margin_db", "crossover_rad_s", "overshoot_percent",
                "settling_s", "rise_s", "k", "a", "delay_s"):
        assert key in data
    pm, wc = independent_margin(data["k"], data["a"], data["kp"], data["kd"])
    assert pm == pytest.approx(45.0, abs=0.5)
    assert data["phase_margin_deg"] == pytest.approx(45.0, abs=0.5)
    assert data["crossover_rad_s"] == pytest.approx(wc, rel=1e-6)
    assert data["gain_margin_db"] is None  # infinite -> null in strict JSON

    bad = subprocess.run([sys.executable, "-m", "groundstation.cli", "design", "--wc", "1.0", "--json"],
                         capture_output=True,
                         text=True, env=subprocess_env, cwd=ROOT, timeout=60)
    assert bad.returncode == 2 and "infeasible" in bad.stderr and bad.stdout == ""
