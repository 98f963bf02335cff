"""sim/sysid.py: identification of k, a (Eq. 10-11) from u and roll rate on synthetic data of the linear
model with the IDG300's 2.44 deg/s quantisation and noise, open loop (Fig. 3) and closed loop."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import control as ct
import numpy as np
import pytest

from sim.control import ControlGains, Controller, Setpoint
from sim.params import PAPER_A, PAPER_K
from sim.sysid import (
    fit_percent,
    identify,
    linear_experiment,
    simulate_rate,
    sine_input,
    white_noise_input,
)

FS = 50.0
GYRO_RES = math.radians(2.44)


def rel_err(x: float, ref: float) -> float:
    return abs(x - ref) / ref


def test_simulate_rate_matches_python_control_zoh() -> None:
    u = white_noise_input(5.0, FS, 0.3, seed=3)
    ours = simulate_rate(PAPER_K, PAPER_A, u, FS, p0=0.2)
    sysd = ct.c2d(ct.ss([[-PAPER_A]], [[PAPER_K]], [[1.0]], [[0.0]]), 1.0 / FS, method="zoh")
    ref = ct.forced_response(sysd, T=np.arange(u.size) / FS, U=u, X0=[0.2]).outputs
    assert np.allclose(ours, ref, atol=1e-10)


def test_fit_percent_definition() -> None:
    y = np.sin(np.linspace(0, 10, 500))
    assert fit_percent(y, y) == pytest.approx(100.0)
    assert fit_percent(y, np.full_like(y, y.mean())) == pytest.approx(0.0, abs=1e-9)
    yc = y - y.mean()
    assert fit_percent(yc, 0.5 * yc) == pytest.approx(50.0)


def test_white_noise_input_statistics_and_hold() -> None:
    u = white_noise_input(400.0, 50.0, 0.3, seed=1)
    assert u.size == 20000 and np.max(np.abs(u)) == 0.5
    assert np.mean(np.abs(u) == 0.5) == pytest.approx(2 * (1 - 0.5 * (1 + math.erf(0.5 / 0.3 / math.sqrt(2)))),
                                                      abs=0.01)
    held = white_noise_input(10.0, 50.0, 0.3, seed=1, fs=200.0)
    assert held.size == 2000 and np.all(held.reshape(-1, 4) == held[::4, None])
    with pytest.raises(ValueError):
        white_noise_input(1.0, 50.0, fs=70.0)


@pytest.mark.parametrize("method", ["ls", "oe"])
def test_noiseless_recovery(method: str) -> None:
    k, a = 15.0, 2.7  # not the paper's values: nothing can be hard-wired
    u = white_noise_input(30.0, FS, 0.3, seed=2)
    p = simulate_rate(k, a, u, FS, p0=0.1)
    res = identify(u, p, FS, method=method)
    assert rel_err(res.k, k) < 0.01 and rel_err(res.a, a) < 0.01
    assert res.fit_percent > 99.0 and res.method == method and res.n_samples == u.size and res.fs == FS


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_quantised_noisy_open_loop_within_issue_bounds(seed: int) -> None:
    """60 s of u ~ N(0, 0.3) at 50 Hz, gyro quantised at 2.44 deg/s with noise and bias; validation on
    the 0.05 Hz sine of Fig. 3."""
    u = white_noise_input(60.0, FS, 0.3, seed=seed)
    p = linear_experiment(u, FS, seed=seed, bias=math.radians(0.8))
    uv = sine_input(40.0, FS, freq=0.05)
    pv = linear_experiment(uv, FS, seed=seed + 100, bias=math.radians(0.8))
    assert len(np.unique(np.round(p / GYRO_RES))) < len(p) / 10  # really quantised
    res = identify(u, p, FS, method="oe", validation=(uv, pv))
    assert rel_err(res.k, PAPER_K) < 0.03
    assert rel_err(res.a, PAPER_A) < 0.05
    assert res.fit_on == "validation" and res.fit_percent >= 90.0
    assert res.offset == pytest.approx(math.radians(0.8), abs=math.radians(0.5))


def test_output_error_beats_equation_error_on_quantised_fast_data() -> None:
    """At 200 Hz the quantisation noise on the regressor p[n] biases LS; OE is unbiased."""
    fs = 200.0
    errs_ls, errs_oe = [], []
    for seed in range(3):
        u = white_noise_input(60.0, 50.0, 0.3, seed=seed, fs=fs)
        p = linear_experiment(u, fs, seed=seed)
        errs_ls.append(rel_err(identify(u, p, fs, "ls").a, PAPER_A))
        errs_oe.append(rel_err(identify(u, p, fs, "oe").a, PAPER_A))
    assert max(errs_oe) < 0.02
    assert min(errs_ls) > 2.0 * max(errs_oe)


def closed_loop_record(seed: int, dist_std: float, sigma: float = 0.3, duration: float = 60.0,
                       gyro_noise: float = math.radians(0.14)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roll hold at 0.3 rad with white noise on u (the real controller), linear plant (exact ZOH),
    a coloured disturbance torque (1 Hz low-pass white noise, std dist_std in units of u), gyro
    quantised at 2.44 deg/s with noise and bias, roll estimate with noise. Returns (u, p_meas, u_exc)."""
    rng = np.random.default_rng(1000 + seed)
    dt = 1.0 / FS
    ctrl = Controller(ControlGains(), dt=dt, seed=seed)
    ctrl.set_setpoint(Setpoint(mode="roll_hold", roll_ref=0.3, excitation_on_hold=True, sysid_sigma=sigma), 0.0)
    n = int(duration * FS)
    alpha = math.exp(-PAPER_A * dt)
    ad = math.exp(-2 * math.pi * 1.0 * dt)
    phi = p = d = 0.0
    u_rec, p_rec, r_rec = np.zeros(n), np.zeros(n), np.zeros(n)
    gyro_white = gyro_noise * np.random.default_rng(2000 + seed).standard_normal(n)
    for i in range(n):
        p_meas = round((p + 0.01 + gyro_white[i]) / GYRO_RES) * GYRO_RES  # sim.sysid.measure_rate, sample-wise
        u = ctrl.update(i * dt, phi + rng.normal(0.0, 0.005), 0.0, 0.0, p_meas, 0.0)
        u_rec[i], p_rec[i], r_rec[i] = u, p_meas, ctrl.u_exc
        d = ad * d + math.sqrt(1 - ad * ad) * dist_std * rng.normal()
        acc = PAPER_K * (u + d)  # held over the sample: exact solution of p' = -a p + acc
        p_ss = acc / PAPER_A
        phi += p_ss * dt + (p - p_ss) * (1 - alpha) / PAPER_A
        p = p_ss + (p - p_ss) * alpha
    return u_rec, p_rec, r_rec


@pytest.mark.parametrize(("biased", "dist_std", "gyro_noise_deg"), [
    ("oe", 0.02, 0.14),  # coloured disturbance torque: the controller correlates u with it
    ("ls", 0.0, 1.5),  # white gyro noise (on top of quantisation): noisy regressor p[n]
])
def test_closed_loop_iv_is_consistent_where_plain_methods_are_biased(biased: str, dist_std: float,
                                                                      gyro_noise_deg: float) -> None:
    errs: dict[str, list[tuple[float, float]]] = {"iv": [], biased: []}
    for seed in range(4):
        u, p, r = closed_loop_record(seed, dist_std=dist_std, duration=90.0,
                                     gyro_noise=math.radians(gyro_noise_deg))
        for method in errs:
            try:
                res = identify(u, p, FS, method=method, excitation=r)
                errs[method].append((rel_err(res.k, PAPER_K), rel_err(res.a, PAPER_A)))
            except ValueError:  # an unstable identified pole is as wrong as it gets
                errs[method].append((math.inf, math.inf))
    for ek, ea in errs["iv"]:
        assert ek < 0.05 and ea < 0.10  # the accuracy auto-tune needs
    mean_a = {m: float(np.mean([e[1] for e in v])) for m, v in errs.items()}
    assert mean_a[biased] > 0.10
    assert mean_a[biased] > 2.0 * mean_a["iv"]
    assert identify(u, p, FS, method="closed_loop", excitation=r).k == identify(u, p, FS, "iv", excitation=r).k


def test_closed_loop_iv_sensor_noise_only() -> None:
    u, p, r = closed_loop_record(7, dist_std=0.0, sigma=0.2)
    res = identify(u, p, FS, method="iv", excitation=r)
    assert rel_err(res.k, PAPER_K) < 0.05 and rel_err(res.a, PAPER_A) < 0.10


def test_bad_inputs_raise() -> None:
    u = white_noise_input(10.0, FS)
    p = simulate_rate(PAPER_K, PAPER_A, u, FS)
    with pytest.raises(ValueError, match="same length"):
        identify(u, p[:-1], FS)
    with pytest.raises(ValueError, match="constant"):
        identify(np.zeros_like(u), p, FS)
    with pytest.raises(ValueError, match="excitation"):
        identify(u, p, FS, method="iv")
    with pytest.raises(ValueError, match="unknown method"):
        identify(u, p, FS, method="magic")
    bad = p.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        identify(u, bad, FS)


# --- CLI --------------------------------------------------------------------------------------------


def _cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, dict]:
    """The real entry point in process: parsing, the handler and the one error path."""
    from groundstation.cli import main

    rc = main(argv)
    out = capsys.readouterr()
    return rc, (json.loads(out.out) if rc == 0 else {"stderr": out.err})


REQUIRED_KEYS = ("k", "a", "fit_percent", "method", "n_samples", "duration_s", "paper_k", "paper_a",
                 "k_error_percent", "a_error_percent")


def test_cli_sysid_from_csv_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    k, a = 18.0, 2.2
    u = white_noise_input(40.0, FS, 0.3, seed=5)
    p = linear_experiment(u, FS, k=k, a=a, seed=5)
    t = np.arange(u.size) / FS
    csv_path = tmp_path / "run.csv"
    with csv_path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "mode", "u", "p", "roll"])
        for row in zip(t, u, p, strict=True):
            w.writerow([f"{row[0]:.6f}", 5, f"{row[1]:.9g}", f"{row[2]:.9g}", 0.0])
    rc, data = _cli(["sysid", "--from", str(csv_path), "--json"], capsys)
    assert rc == 0
    for key in REQUIRED_KEYS:
        assert key in data
    assert rel_err(data["k"], k) < 0.03 and rel_err(data["a"], a) < 0.05
    assert data["n_samples"] == u.size and data["duration_s"] == pytest.approx(40.0)
    assert data["k_error_percent"] == pytest.approx(100 * (data["k"] - PAPER_K) / PAPER_K)

    uv = sine_input(40.0, FS)
    json_path = tmp_path / "val.json"
    json_path.write_text(json.dumps({"fs": FS, "u": uv.tolist(), "p": linear_experiment(uv, FS, k=k, a=a).tolist()}))
    rc, data = _cli(["sysid", "--from", str(csv_path), "--validate", str(json_path), "--method", "ls", "--json"],
                    capsys)
    assert rc == 0 and data["method"] == "ls" and data["fit_percent"] > 90.0

    rc, err = _cli(["sysid", "--from", str(tmp_path / "missing.csv"), "--json"], capsys)
    assert rc == 2 and err["stderr"].startswith("boxfish sysid: error: record ") and "does not exist" in err["stderr"]
    assert len(err["stderr"].strip().splitlines()) == 1


def test_cli_sysid_linear_plant(capsys: pytest.CaptureFixture[str]) -> None:
    rc, data = _cli(["sysid", "--plant", "linear", "--json", "--seed", "3"], capsys)
    assert rc == 0 and data["source"] == "linear_model"
    assert abs(data["k_error_percent"]) < 3.0 and abs(data["a_error_percent"]) < 5.0
    assert data["fit_percent"] >= 90.0 and data["fit_on"] == "sine_0.05Hz"
