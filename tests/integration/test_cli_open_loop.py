"""`boxfish run open-loop|aoa-sweep` through the real entry point in a subprocess."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from sim.experiments.openloop import OPEN_LOOP_COLUMNS, run_open_loop
from sim.params import bottom_heavy

EXPECTED_COLUMNS = "t,u,u_applied,roll,pitch,yaw,p,q,r,x,y,z,u_body,beta_l,beta_r".split(",")


def _boxfish(args, env, timeout=120):
    return subprocess.run([sys.executable, "-m", "groundstation.cli", *args], env=env,
                          capture_output=True, text=True, timeout=timeout)


def _read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


def test_open_loop_csv_matches_the_in_process_run(tmp_path, subprocess_env):
    out = tmp_path / "run.csv"
    res = _boxfish(["run", "open-loop", "--u", "0.15", "--duration", "2", "--out", str(out),
                    "--preset", "bottom_heavy", "--fin-mode", "flapping"], subprocess_env)
    assert res.returncode == 0, res.stderr
    header, data = _read_csv(out)
    assert header == EXPECTED_COLUMNS == list(OPEN_LOOP_COLUMNS)
    assert data.shape == (201, len(EXPECTED_COLUMNS))  # 100 Hz, t = 0 included
    col = {n: data[:, i] for i, n in enumerate(header)}
    assert np.all(np.diff(col["t"]) > 0) and col["t"][-1] == pytest.approx(2.0)
    assert np.all(col["u"] == 0.15)
    assert np.all(col["u_applied"][1:] == 0.15)  # latched at the first stroke reversal (t = 0)
    assert col["p"][50] > 0 and col["roll"][-1] > 0  # u > 0 rolls starboard down
    assert col["x"][-1] > col["x"][0]  # and swims forward
    amp = math.pi / 4
    assert np.max(col["beta_l"]) == pytest.approx(amp * 0.65, rel=0.02)  # Eq. 8 amplitude split
    assert np.max(col["beta_r"]) == pytest.approx(amp * 0.35, rel=0.02)
    ref = run_open_loop(bottom_heavy(), 0.15, 2.0, fin_mode="flapping")
    for i, n in enumerate(header):
        np.testing.assert_allclose(data[:, i], ref[n], rtol=1e-12, atol=1e-15)


def test_open_loop_json_by_extension(tmp_path, subprocess_env):
    out = tmp_path / "run.json"
    res = _boxfish(["run", "open-loop", "--u", "-0.1", "--duration", "1", "--out", str(out),
                    "--fin-mode", "averaged"], subprocess_env)
    assert res.returncode == 0, res.stderr
    doc = json.loads(out.read_text())
    assert list(doc["columns"]) == EXPECTED_COLUMNS
    assert doc["units"]["roll"] == "rad" and doc["fin_mode"] == "averaged"
    p = np.array(doc["columns"]["p"])
    assert len(p) == 101 and p[-1] < 0  # u < 0 rolls the other way


def test_aoa_sweep_writes_fig1_table(tmp_path, subprocess_env):
    out = tmp_path / "aoa.csv"
    res = _boxfish(["run", "aoa-sweep", "--points", "5", "--fin-mode", "averaged", "--out", str(out)],
                   subprocess_env)
    assert res.returncode == 0, res.stderr
    header, data = _read_csv(out)
    assert header == ["aoa_rad", "aoa_deg", "forward_speed_m_s", "roll_authority"]
    assert data.shape == (5, 4)
    np.testing.assert_allclose(data[:, 0], np.linspace(0, math.pi / 2, 5))
    np.testing.assert_allclose(data[:, 1], np.degrees(data[:, 0]))
    assert np.all(np.diff(data[:, 2]) < 0) and np.all(np.diff(data[:, 3]) > 0)


def test_bad_arguments_fail_cleanly(tmp_path, subprocess_env):
    out = tmp_path / "x.csv"
    res = _boxfish(["run", "open-loop", "--u", "0.9", "--out", str(out)], subprocess_env)
    assert res.returncode != 0 and "[-0.5, 0.5]" in res.stderr and not out.exists()
    res = _boxfish(["run", "no-such-scenario"], subprocess_env)
    assert res.returncode != 0 and "invalid choice" in res.stderr
