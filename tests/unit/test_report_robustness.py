"""The robustness section of the paper report: the plant options of sim.experiments.scenarios (perturb), the linear
model's predictions (against sim.design and python-control), the sweeps it flies, and the report's job plan."""

from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest

from groundstation.offline import sweep
from groundstation.offline.report import plan, robustness
from groundstation.offline.report.trials import FREE_PRESET, HOLDER_PRESET, LOOPS_OPTS, SINE_OPTS, durations
from sim.control import DEFAULT_DELAY_S, DEFAULT_KD, DEFAULT_KP
from sim.design import closed_loop_tf, design_pd, loop_margins
from sim.experiments.scenarios import PLANT_OPTIONS, SCENARIO_OPTIONS, perturb
from sim.params import PAPER_A, PAPER_K, neutral


@pytest.mark.parametrize(("opts", "k", "a"), [({"kf_scale": 1.3}, 1.3, 1.0), ({"inertia_scale": 1.3}, 1 / 1.3, 1 / 1.3),
                                              ({"kp_scale": 0.7}, 1.0, 0.7), ({"xcp_scale": 1.3}, 1.0, 1.0),
                                              ({"delay_scale": 0.7}, 1.0, 1.0)])
def test_each_plant_option_changes_its_own_parameter(opts: dict[str, float], k: float, a: float) -> None:
    p = neutral()
    q = perturb(p, opts)
    assert q.plant_k / p.plant_k == pytest.approx(k, rel=1e-12)
    assert q.plant_a / p.plant_a == pytest.approx(a, rel=1e-12)
    assert q.ballast_mass * q.g == pytest.approx(q.mean_fin_lift, rel=1e-12)  # re-trimmed neutral


def test_the_delay_knob_changes_the_beat_and_keeps_every_finbeat_mean_force() -> None:
    p = neutral()
    q = perturb(p, {"delay_scale": 1.3})
    assert q.fins.freq_hz == pytest.approx(p.fins.freq_hz / 1.3)
    assert 1.0 / (4.0 * q.fins.freq_hz) == pytest.approx(1.3 * DEFAULT_DELAY_S)  # the latch's mean delay
    assert q.k_f == pytest.approx(p.k_f, rel=1e-12) and q.mean_fin_lift == pytest.approx(p.mean_fin_lift, rel=1e-12)
    assert q.ballast_mass == pytest.approx(p.ballast_mass, rel=1e-12)


def test_zb_and_x_cp_and_the_refusals() -> None:
    p = neutral()
    assert perturb(p, {"zb": -3e-4}).z_b == -3e-4
    q = perturb(p, {"xcp_scale": 0.7})
    assert q.fins.x_cp == pytest.approx(0.7 * p.fins.x_cp) and q.ballast_x == pytest.approx(q.fins.x_cp)
    assert perturb(p, {}) is p
    for bad in ({"kf_scale": 0.0}, {"inertia_scale": -1.0}, {"zb": math.nan}):
        with pytest.raises(ValueError):
            perturb(p, bad)
    assert set(PLANT_OPTIONS) <= set(SCENARIO_OPTIONS) and "start_yaw" in SCENARIO_OPTIONS


def test_phase_margin_is_sim_designs_without_restoring_and_exact_with_it() -> None:
    assert robustness.phase_margin(PAPER_K, PAPER_A, 0.0, DEFAULT_KP, DEFAULT_KD, DEFAULT_DELAY_S) == pytest.approx(
        loop_margins(PAPER_K, PAPER_A, DEFAULT_KP, DEFAULT_KD, DEFAULT_DELAY_S)[0], abs=1e-9)
    assert robustness.phase_margin(PAPER_K, PAPER_A, 1e-12, DEFAULT_KP, DEFAULT_KD, DEFAULT_DELAY_S) == pytest.approx(
        45.0, abs=1e-3)
    for wn2 in (-3.8, 3.8):  # top-heavy / bottom-heavy: brute force on a dense grid
        w = np.logspace(-2, 2, 400001)
        s = 1j * w
        loop = (DEFAULT_KP + DEFAULT_KD * s) * PAPER_K * np.exp(-s * DEFAULT_DELAY_S) / (s * s + PAPER_A * s + wn2)
        i = int(np.nonzero(np.abs(loop) >= 1.0)[0][-1])
        wc = w[i]
        pm = 180.0 + math.degrees(math.atan2(DEFAULT_KD * wc, DEFAULT_KP) - math.atan2(PAPER_A * wc, wn2 - wc**2)
                                  - wc * DEFAULT_DELAY_S)
        assert robustness.phase_margin(PAPER_K, PAPER_A, wn2, DEFAULT_KP, DEFAULT_KD, DEFAULT_DELAY_S) == pytest.approx(
            pm, abs=0.01)


def test_the_prediction_is_sim_designs_linear_loop() -> None:
    des = design_pd(PAPER_K, PAPER_A, 45.0, delay=DEFAULT_DELAY_S)
    pr = robustness.predict(PAPER_K, PAPER_A, 0.0, 0.0, des.kp, des.kd, DEFAULT_DELAY_S, 20.0)
    assert pr.phase_margin_deg == pytest.approx(45.0, abs=1e-6)
    assert pr.overshoot_percent == pytest.approx(des.overshoot_percent, abs=0.2)
    assert pr.settling_s == pytest.approx(des.settling_s, abs=0.05)
    assert pr.final_error_deg < 0.01
    w = 2 * math.pi * 0.2
    pade = complex(ct.evalfr(closed_loop_tf(PAPER_K, PAPER_A, des.kp, des.kd, DEFAULT_DELAY_S), 1j * w))
    assert robustness.closed_loop_response(PAPER_K, PAPER_A, 0.0, des.kp, des.kd, DEFAULT_DELAY_S, w) == pytest.approx(
        pade, rel=1e-3)
    assert pr.sine_rms_error_deg == pytest.approx(abs(1 - pade) * 90.0 / math.sqrt(2.0), rel=1e-3)


def test_predictions_move_the_way_the_physics_says() -> None:
    def p(option: str, value: float) -> float:
        return robustness.predict_for(option, value, PAPER_K, PAPER_A, DEFAULT_KP, DEFAULT_KD, 7.0).phase_margin_deg

    assert p("delay_scale", 1.3) < p("", 1.0) < p("delay_scale", 0.7)  # more delay, less margin
    assert p("kp_scale", 0.7) < p("", 1.0) < p("kp_scale", 1.3)  # damping adds phase
    assert p("xcp_scale", 1.3) == p("", 1.0)  # not in the linear roll model
    top = robustness.predict_for("zb", -3e-4, PAPER_K, PAPER_A, DEFAULT_KP, DEFAULT_KD, 7.0)
    assert top.final_error_deg > 5.0  # a PD alone against a restoring (here: capsizing) torque


def test_the_sweeps_cover_every_option_at_both_factors_with_the_reports_presets() -> None:
    specs = robustness.specs(6.0, 12.0, {"ROLL_KP": DEFAULT_KP, "ROLL_KD": DEFAULT_KD}, 3)
    assert len(specs) == 2 * len(robustness.OPTIONS)
    for spec in specs:
        (name, values), = spec.grid
        assert name in PLANT_OPTIONS and len(values) == 2 and spec.mc == 3
        preset = spec.options["preset"]
        assert preset == (HOLDER_PRESET if spec.scenario == "roll-step" else FREE_PRESET)
        if name == "zb":
            nominal = 0.0 if preset == HOLDER_PRESET else 1e-4
            assert values == pytest.approx((nominal - 3e-4, nominal + 3e-4))
        else:
            assert values == robustness.FACTORS
        assert len(sweep.plan(spec)) == 6
    jobs = robustness.jobs(6.0, 12.0, {}, 3)
    assert sum(len(args[1]) for _, _, args in jobs) == 6 * len(specs)


def test_a_flown_sweep_row_feels_the_option() -> None:
    spec = robustness.specs(4.0, 12.0, {"ROLL_KP": DEFAULT_KP, "ROLL_KD": DEFAULT_KD}, 1)[0]  # k_f, roll step
    weak, strong = sweep.run_chunk(spec, sweep.plan(spec))
    assert weak["kf_scale"] == 0.7 and strong["kf_scale"] == 1.3 and not weak["error"]
    assert strong["rise_s"] < weak["rise_s"]  # more roll authority, faster rise


def test_the_plan_flies_each_experiment_over_every_seed_once_with_the_readmes_presets() -> None:
    d = durations(quick=True)
    gains = {"default": {"ROLL_KP": 0.6}, "paper": {"ROLL_KP": 0.8}}
    seeds = tuple(range(7))
    jobs = plan._jobs(plan.experiments(d, gains), seeds)
    names = [n for n, _, _ in jobs]
    assert len(names) == len(set(names))
    by_exp: dict[str, list[int]] = {}
    for name, _, args in jobs:
        by_exp.setdefault(name.split("#")[0], []).extend(args[-1])
    assert all(sorted(v) == list(seeds) for v in by_exp.values())
    assert {"step_paper_45", "step_default_45", "loops_depth_hold", "loops_imu_trim", "sine_ff"} <= set(by_exp)
    for name, _, args in jobs:  # the holder flies neutral, free swimming free_swimming (README)
        opts = next((a for a in args if isinstance(a, dict) and ("target" in a or "preset" in a)), {})
        if name.startswith(("step_", "held_", "aoa_step_")):
            assert "preset" not in opts or opts["preset"] == HOLDER_PRESET
    assert SINE_OPTS["preset"] == LOOPS_OPTS["preset"] == FREE_PRESET
    assert plan.n_seeds(quick=True) == 5 and plan.n_seeds(quick=False) == 20
