"""sim/design.py: the Bode PD design on G(s) = k/(s(s+a)) (Eq. 11, Fig. 4), margins checked independently
by evaluating L(j w) with numpy, step metrics against the closed-form second-order formulas."""

from __future__ import annotations

import json
import math
from pathlib import Path

import control as ct
import numpy as np
import pytest

from sim.design import (
    DEFAULT_WC,
    bode_data,
    design_pd,
    feasible_crossover,
    loop_margins,
    step_response,
)
from sim.params import PAPER_A, PAPER_K
from tests.support.margins import independent_margin

ROOT = Path(__file__).resolve().parents[2]


def test_default_design_has_45_deg_margin_confirmed_independently() -> None:
    d = design_pd()
    assert d.kp > 0 and d.kd > 0
    pm, wc = independent_margin(PAPER_K, PAPER_A, d.kp, d.kd)
    assert pm == pytest.approx(45.0, abs=0.5)
    assert wc == pytest.approx(DEFAULT_WC, rel=1e-6)
    assert d.phase_margin_deg == pytest.approx(pm, abs=1e-6)
    assert d.crossover_rad_s == pytest.approx(wc, rel=1e-6)
    assert math.isinf(d.gain_margin_db)  # PD x Eq. 10 never reaches -180 deg
    # and python-control's own margin() agrees
    _gm, pm_ct, _wpc, wgc_ct = ct.margin(ct.tf([d.kd, d.kp], [1]) * ct.tf([PAPER_K], [1, PAPER_A, 0]))
    assert pm_ct == pytest.approx(45.0, abs=1e-6) and wgc_ct == pytest.approx(wc, rel=1e-6)


@pytest.mark.parametrize(("pm", "wc"), [(30.0, 5.0), (45.0, 2.5), (45.0, 8.0), (60.0, 6.0), (70.0, 10.0)])
def test_design_hits_requested_margin_and_crossover(pm: float, wc: float) -> None:
    d = design_pd(pm_deg=pm, wc=wc)
    pm_ind, wc_ind = independent_margin(PAPER_K, PAPER_A, d.kp, d.kd)
    assert pm_ind == pytest.approx(pm, abs=0.5)
    assert wc_ind == pytest.approx(wc, rel=1e-6)


def test_other_plant_and_delay_design() -> None:
    k, a, delay = 12.0, 3.0, 1.0 / 6.0  # half a 3 Hz finbeat
    d = design_pd(k=k, a=a, pm_deg=45.0, wc=4.0, delay=delay)
    pm_ind, wc_ind = independent_margin(k, a, d.kp, d.kd, delay)
    assert pm_ind == pytest.approx(45.0, abs=0.5)
    assert wc_ind == pytest.approx(4.0, rel=1e-6)
    assert d.delay_s == delay
    assert math.isfinite(d.gain_margin_db) and d.gain_margin_db > 0  # the delay creates a phase crossover
    pm_nd, _gm, _wc = loop_margins(k, a, d.kp, d.kd, 0.0)
    assert pm_nd == pytest.approx(45.0 + math.degrees(4.0 * delay), abs=1e-6)


def test_delay_step_response_matches_exact_delay_simulation() -> None:
    """The Pade step response with delay vs a direct simulation with a true transport delay."""
    delay = 0.1
    d = design_pd(delay=delay)
    h = 1e-4
    n = int(6.0 / h)
    lag = int(round(delay / h))
    phi, p = 0.0, 0.0
    u_hist = np.zeros(n + lag)
    y = np.zeros(n)
    for i in range(n):
        y[i] = phi
        u_hist[i + lag] = d.kp * (1.0 - phi) - d.kd * p  # u applied `delay` later
        acc = -PAPER_A * p + PAPER_K * u_hist[i]
        phi += h * p
        p += h * acc
    t = np.arange(n) * h
    pade = step_response(PAPER_K, PAPER_A, d.kp, d.kd, t, delay=delay)
    assert np.max(np.abs(pade - y)) < 0.02


def test_step_metrics_match_second_order_formulas() -> None:
    d = design_pd()
    # Derivative on measurement: k Kp / (s^2 + (a + k Kd) s + k Kp), a pure second-order system.
    wn = math.sqrt(PAPER_K * d.kp)
    zeta = (PAPER_A + PAPER_K * d.kd) / (2 * wn)
    assert 0 < zeta < 1
    overshoot = 100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))
    assert d.overshoot_percent == pytest.approx(overshoot, abs=0.1)
    info = ct.step_info(ct.tf([wn**2], [1, 2 * zeta * wn, wn**2]), SettlingTimeThreshold=0.02)
    assert d.settling_s == pytest.approx(info["SettlingTime"], abs=0.02)
    assert d.rise_s == pytest.approx(info["RiseTime"], abs=0.01)
    # the unity-feedback loop has the zero of C: more overshoot than the same loop with D on measurement
    assert d.overshoot_unity_percent > d.overshoot_percent
    t = np.linspace(0, 10, 2001)
    y = step_response(PAPER_K, PAPER_A, d.kp, d.kd, t)
    assert y[-1] == pytest.approx(1.0, abs=1e-3)


def test_infeasible_requests_raise() -> None:
    # arg G(j w) = -90 - atan(w / a): for pm = 45 a PD needs w >= a (no lag available)
    w_min, w_max = feasible_crossover(PAPER_K, PAPER_A, 45.0)
    assert w_min == pytest.approx(PAPER_A, rel=1e-9) and math.isinf(w_max)
    with pytest.raises(ValueError, match="wc must be >="):
        design_pd(wc=0.9 * PAPER_A)
    design_pd(wc=1.01 * PAPER_A)  # just feasible
    with pytest.raises(ValueError, match="90 deg of lead"):
        design_pd(wc=20.0, delay=0.2)  # the delay eats the phase the PD can give
    with pytest.raises(ValueError):
        design_pd(pm_deg=190.0)
    with pytest.raises(ValueError):
        design_pd(k=-1.0)
    with pytest.raises(ValueError):
        design_pd(wc=float("nan"))


def test_bode_data_shapes_and_crossover() -> None:
    d = design_pd()
    omega = np.logspace(-1, 2, 301)
    b = bode_data(PAPER_K, PAPER_A, d.kp, d.kd, omega)
    assert len(b["omega"]) == 301
    ol = np.asarray(b["open_loop_mag_db"])
    i = int(np.argmin(np.abs(omega - d.crossover_rad_s)))
    assert abs(ol[i]) < 0.3
    assert np.asarray(b["closed_loop_mag_db"])[0] == pytest.approx(0.0, abs=0.1)  # tracks slow references
    phase = np.asarray(b["open_loop_phase_deg"])
    assert np.interp(d.crossover_rad_s, omega, phase) == pytest.approx(-135.0, abs=0.5)
    assert np.all(np.asarray(b["plant_phase_deg"]) < -90.0)


def test_cli_design_options_via_register(capsys: pytest.CaptureFixture[str]) -> None:
    from groundstation.cli.parser import build_parser

    parser = build_parser()
    args = parser.parse_args(["design", "--k", "15", "--a", "2.5", "--pm", "55", "--wc", "5", "--delay", "0.05",
                              "--json"])
    assert args.handler(args) == 0
    data = json.loads(capsys.readouterr().out)
    pm, wc = independent_margin(15.0, 2.5, data["kp"], data["kd"], 0.05)
    assert pm == pytest.approx(55.0, abs=0.5) and wc == pytest.approx(5.0, rel=1e-6)
    assert data["delay_s"] == 0.05
