"""`boxfish paper`: runs the paper's experiments and writes every figure and the summary.

The CLI runs once per session (--quick, in a subprocess, timed); the full-length run's wall time is a
benchmark figure (benchmarks/bench_record.py), not asserted here.
"""

from __future__ import annotations

import json
import math
import struct
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from groundstation.report.experiments import cold_start_convergence
from groundstation.report.results import STEP_TARGETS_DEG, SUMMARY_KEYS
from groundstation.report.summary import yaw_rate_fit
from sim.params import PAPER_A, PAPER_K
from tests.support.child import child_env
from tests.support.ports import PYTHON, ROOT


@pytest.fixture(scope="session")
def report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any], str]:
    out = tmp_path_factory.mktemp("paper")
    t0 = time.perf_counter()
    proc = subprocess.run([PYTHON, "-m", "groundstation.cli", "paper", "--out", str(out), "--quick"],
                          env=child_env(), cwd=str(ROOT), capture_output=True, text=True, timeout=600)
    wall = time.perf_counter() - t0
    print(f"\nboxfish paper --quick: {wall:.1f} s wall")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out, json.loads((out / "summary.json").read_text()), proc.stdout + proc.stderr


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path.name} is not a PNG"
    return struct.unpack(">II", head[16:24])


def test_every_paper_figure_is_written(report) -> None:
    out, summary, _ = report
    numbers = sorted(v["paper_figure"] for v in summary["figures"].values())
    assert numbers == [1, 2, 3, 4, 7, 10, 11, 12, 13, 14, 15]
    for key, fig in summary["figures"].items():
        path = out / fig["file"]
        assert path.is_file() and path.stat().st_size > 10_000, key
        assert fig["file"].startswith(f"fig{fig['paper_figure']:02d}_")
        w, h = _png_size(path)
        assert w >= 600 and h >= 400, (key, w, h)
        assert Path(fig["path"]) == path


def test_summary_holds_every_figure_named_in_the_issue(report) -> None:
    out, s, _ = report
    for key in SUMMARY_KEYS:
        assert key in s, key
    assert (s["paper_k"], s["paper_a"]) == (PAPER_K, PAPER_A)
    assert s["paper_phase_margin_deg"] == 45.0 and s["paper_estimator_convergence_s"] == 0.5
    for target in STEP_TARGETS_DEG:
        m = s["roll_step"][f"phi_ref_{target}deg"]
        assert {"overshoot_percent", "settling_s", "final_error_deg"} <= set(m)
        assert m["final_error_deg"] is not None and m["final_error_deg"] >= 0.0
    numbers = ("identified_k", "identified_a", "fit_percent", "designed_phase_margin_deg",
               "estimator_convergence_s", "sine_rms_error_deg_pd", "sine_rms_error_deg_pd_ff",
               "yaw_rate_per_roll_slope", "loops_completed")
    for key in numbers:
        assert isinstance(s[key], float) and math.isfinite(s[key]), key
    assert s["fit_percent"] <= 100.0
    md = (out / "summary.md").read_text()
    assert "| quantity | paper | ours | note |" in md
    assert len(s["table"]) >= 12 and all(len(row) == 4 for row in s["table"])
    for row in s["table"]:
        assert "| " + " | ".join(c.replace("|", "\\|") for c in row) + " |" in md


def test_the_pipeline_reproduces_what_the_paper_claims(report) -> None:
    """Loose physical checks: the design meets its 45 deg on the identified plant, the filter converges
    within the paper's half second, feedforward helps the sine, banking turns the fish, it loops."""
    _, s, _ = report
    assert abs(s["designed_phase_margin_deg"] - 45.0) < 0.5
    assert s["estimator_convergence_s"] < 0.5
    assert s["sine_rms_error_deg_pd_ff"] < s["sine_rms_error_deg_pd"]
    assert s["yaw_rate_per_roll_slope"] > 0.0
    assert s["loops_completed"] >= 1.0


def test_cold_start_convergence_is_measured_on_the_filter() -> None:
    c = cold_start_convergence(hold_s=1.5)
    t, err = c.t, c.cold_error_deg
    assert err[0] > 20.0  # started level, the fish is held at 30 deg of roll
    tc = c.cold_convergence_s
    assert 0.0 < tc < 1.5 and np.all(err[t >= tc] < c.tol_deg) and err[t < tc][-1] >= c.tol_deg


def test_yaw_rate_slope_is_the_fit_of_held_roll_runs() -> None:
    t = np.linspace(0.0, 15.0, 751)
    held = []
    for roll_deg, rate in ((10.0, 1.7), (20.0, 3.3), (30.0, 5.2)):
        held.append({"t": t, "true_roll": np.full_like(t, math.radians(roll_deg)),
                     "true_yaw": np.radians(((rate * t + 180.0) % 360.0) - 180.0)})  # wrapped
    fit = yaw_rate_fit(held)
    assert fit.yaw_rate_deg_s == pytest.approx([1.7, 3.3, 5.2], rel=1e-9)
    r, w = np.array([10.0, 20.0, 30.0]), np.array([1.7, 3.3, 5.2])
    assert fit.slope == pytest.approx(float(r @ w / (r @ r)), rel=1e-9)
