"""sim/control.py on the linear roll plant G(s) = k/(s(s+a)) of Eq. 10-11 with |u| <= 0.5 saturation and a
50 Hz zero-order hold (the full vehicle is re-checked by the lead's scenario tests)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import truncnorm

from sim.control import (
    DEFAULT_DELAY_S,
    DEFAULT_KD,
    DEFAULT_KP,
    MODES,
    ControlGains,
    Controller,
    Setpoint,
    sine_reference,
)
from sim.design import design_pd, integral_gain, step_metrics
from sim.params import PAPER_A, PAPER_K

DT = 0.02  # 50 Hz control


def run_plant(ctrl: Controller, duration: float, phi0: float = 0.0, wn2: float = 0.0, dist: float = 0.0,
              c_yaw: float = 0.0, t0: float = 0.0, substeps: int = 10, p0: float = 0.0
              ) -> dict[str, np.ndarray]:
    """Closed loop: controller at 50 Hz (u held), plant phi'' = -a phi' + k (u + dist) - wn2 sin(phi)
    (Eq. 4 with the restoring term of the bottom-heavy preset), toy yaw psi' = c_yaw sin(phi), RK4."""
    x = (phi0, p0, 0.0)

    def f(phi: float, p: float, u: float) -> tuple[float, float, float]:
        return p, -PAPER_A * p + PAPER_K * (u + dist) - wn2 * math.sin(phi), c_yaw * math.sin(phi)

    n = int(round(duration / DT))
    h = DT / substeps
    rec = {key: np.zeros(n) for key in ("t", "phi", "p", "psi", "u", "ref", "u_pd", "u_ff", "u_i", "u_exc")}
    rec["sat"] = np.zeros(n, dtype=bool)
    for i in range(n):
        t = t0 + i * DT
        phi, p, psi = x
        yaw = math.remainder(psi, 2.0 * math.pi)
        r_body = c_yaw * math.sin(phi) * math.cos(phi)  # r = psi' cos(phi) in a level banked turn
        u = ctrl.update(t, phi, 0.0, yaw, p, r_body)
        for key, value in (("t", t), ("phi", phi), ("p", p), ("psi", psi), ("u", u), ("ref", ctrl.roll_ref_eff),
                           ("u_pd", ctrl.u_pd), ("u_ff", ctrl.u_ff), ("u_i", ctrl.u_i), ("u_exc", ctrl.u_exc)):
            rec[key][i] = value
        rec["sat"][i] = ctrl.saturated
        for _ in range(substeps):  # classical RK4 on plain floats (phi and p drive f; psi only integrates)
            phi, p, psi = x
            a1, b1, c1 = f(phi, p, u)
            a2, b2, c2 = f(phi + 0.5 * h * a1, p + 0.5 * h * b1, u)
            a3, b3, c3 = f(phi + 0.5 * h * a2, p + 0.5 * h * b2, u)
            a4, b4, c4 = f(phi + h * a3, p + h * b3, u)
            x = (phi + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4), p + h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4),
                 psi + h / 6.0 * (c1 + 2 * c2 + 2 * c3 + c4))
    rec["x_final"] = np.array(x)
    return rec


def make(mode: str = "roll_hold", gains: ControlGains | None = None, seed: int | None = 0, **sp: float) -> Controller:
    ctrl = Controller(gains or ControlGains(), dt=DT, seed=seed)
    ctrl.set_setpoint(Setpoint(mode=mode, **sp), 0.0)
    return ctrl


def test_default_gains_are_the_bode_design() -> None:
    d = design_pd(delay=DEFAULT_DELAY_S)
    assert DEFAULT_KP == pytest.approx(d.kp, rel=1e-9)
    assert DEFAULT_KD == pytest.approx(d.kd, rel=1e-9)
    assert ControlGains().u_max == 0.5
    assert ControlGains().roll_sat == pytest.approx(math.pi / 3)


@pytest.mark.parametrize("ref", [0.0, math.pi / 4, math.pi / 2])
def test_roll_step_reached_and_held(ref: float) -> None:
    phi0 = math.radians(30.0) if ref == 0.0 else 0.0  # the phi_ref = 0 case: stabilise a tilted fish
    rec = run_plant(make(roll_ref=ref), 10.0, phi0=phi0)
    assert np.all(np.abs(rec["u"]) <= 0.5 + 1e-12)
    held = rec["t"] >= 6.0
    assert np.max(np.abs(np.degrees(rec["phi"][held] - ref))) <= 3.0
    if ref == math.pi / 2:
        assert rec["sat"][:5].all(), "a pi/2 step must saturate |u| <= 0.5 at first"
        overshoot, settling, _ = step_metrics(rec["t"], rec["phi"], final=ref)
        assert overshoot <= 30.0
        assert settling <= 4.0


def test_derivative_on_measurement_has_no_kick() -> None:
    ctrl = make(roll_ref=0.0)
    for i in range(50):
        ctrl.update(i * DT, 0.0, 0.0, 0.0, 0.0, 0.0)
    ctrl.set_setpoint(Setpoint(mode="roll_hold", roll_ref=0.1), 1.0)
    ctrl.update(1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert ctrl.u_pd == pytest.approx(ctrl.gains.kp * 0.1, rel=1e-12)  # no Kd * d(error)/dt spike


def test_integral_removes_offset_of_constant_disturbance() -> None:
    dist = -0.2  # constant disturbance torque, in units of u
    pd = run_plant(make(roll_ref=0.3), 15.0, dist=dist)
    ki = integral_gain(DEFAULT_KP, design_pd().crossover_rad_s, ratio=0.2)
    pid = run_plant(make(roll_ref=0.3, gains=ControlGains(ki=ki)), 15.0, dist=dist)
    offset_pd = abs(pd["phi"][-1] - 0.3)
    assert offset_pd == pytest.approx(abs(dist) / DEFAULT_KP, rel=0.02)  # PD: steady error dist / Kp
    assert abs(pid["phi"][-50:] - 0.3).max() < 0.05 * offset_pd
    assert pid["u_i"][-1] == pytest.approx(-dist, rel=0.02)  # the integrator carries the disturbance


def test_anti_windup_clamps_integrator() -> None:
    """Bottom-heavy fish asked for 70 deg: |u| <= 0.5 holds at most ~54 deg, so the loop saturates for
    10 s; the clamped integrator must not wind up, so the later step back to 30 deg is clean."""
    wn2 = 3.6**2
    ki = integral_gain(DEFAULT_KP, 4.0, ratio=0.2)
    ctrl = make(roll_ref=math.radians(70), gains=ControlGains(ki=ki))
    rec = run_plant(ctrl, 10.0, wn2=wn2)
    assert rec["sat"][-100:].all()
    assert np.all(np.abs(rec["u_i"]) <= 0.5 + 1e-12)
    sat = rec["sat"][1:] & rec["sat"][:-1]
    assert np.all(np.diff(rec["u_i"])[sat] <= 1e-12)  # never integrates further into saturation
    assert rec["u_i"][-1] < 0.45  # (a plain integrator would sit at its 0.5 clamp)
    # A wound-up integrator would be ~ ki * 16 deg * 10 s ~ 1.8 (clipped 0.5) and keep u saturated.
    ctrl.set_setpoint(Setpoint(mode="roll_hold", roll_ref=math.radians(30)), 10.0)
    phi, p = rec["x_final"][:2]
    back = run_plant(ctrl, 8.0, phi0=phi, p0=p, wn2=wn2, t0=10.0)
    assert np.max(np.abs(np.degrees(back["phi"][back["t"] >= 14.0]) - 30.0)) <= 3.0
    assert not back["sat"][back["t"] >= 12.0].any()


@pytest.mark.parametrize("variant", ["integral", "feedforward"])
def test_bottom_heavy_reaches_pi_over_4(variant: str) -> None:
    wn2 = 3.6**2  # bottom-heavy preset: omega_n ~ 3.6 rad/s (docs/design.md), restoring -wn^2 sin(phi)
    pd_only = run_plant(make(roll_ref=math.pi / 4), 15.0, wn2=wn2)
    assert math.degrees(abs(pd_only["phi"][-1] - math.pi / 4)) > 10.0  # the PD alone cannot hold it
    if variant == "integral":
        gains = ControlGains(ki=integral_gain(DEFAULT_KP, 4.0, ratio=0.2))
    else:
        gains = ControlGains(ff=1.0, plant_wn2=wn2)
    rec = run_plant(make(roll_ref=math.pi / 4, gains=gains), 15.0, wn2=wn2)
    held = rec["t"] >= 10.0
    assert np.max(np.abs(np.degrees(rec["phi"][held] - math.pi / 4))) <= 3.0
    assert np.all(np.abs(rec["u"]) <= 0.5 + 1e-12)


def test_sine_tracking_feedforward_cuts_error() -> None:
    """Eq. 12, f = 0.2 Hz, amplitude pi/2: RMS tracking error for PD alone and PD + feedforward."""
    rms = {}
    for ff in (0.0, 1.0):
        rec = run_plant(make("roll_sine", gains=ControlGains(ff=ff)), 20.0)
        steady = rec["t"] >= 5.0  # after the first period
        rms[ff] = math.degrees(float(np.sqrt(np.mean((rec["phi"][steady] - rec["ref"][steady]) ** 2))))
        assert np.all(np.abs(rec["u"]) <= 0.5 + 1e-12)
    assert rms[1.0] <= 5.0
    assert rms[0.0] > 3.0 * rms[1.0]


def test_sine_reference_derivatives_and_phase_start() -> None:
    amp, f, t0 = 1.2, 0.3, 2.5
    for t in (2.5, 3.1, 4.7):
        h = 1e-5
        r, rd, rdd = sine_reference(t, amp, f, t0)
        rp, rdp, _ = sine_reference(t + h, amp, f, t0)
        rm, rdm, _ = sine_reference(t - h, amp, f, t0)
        assert rd == pytest.approx((rp - rm) / (2 * h), rel=1e-6, abs=1e-8)
        assert rdd == pytest.approx((rdp - rdm) / (2 * h), rel=1e-6, abs=1e-8)
    ctrl = make("idle")
    ctrl.set_setpoint(Setpoint(mode="roll_sine", sine_amp=amp, sine_freq=f), t0)
    ctrl.update(t0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert ctrl.roll_ref_eff == pytest.approx(0.0, abs=1e-12)  # the phase starts at the mode change
    ctrl.update(t0 + 1.0 / (4 * f), 0.0, 0.0, 0.0, 0.0, 0.0)
    assert ctrl.roll_ref_eff == pytest.approx(amp, rel=1e-9)


@pytest.mark.parametrize("c_yaw", [0.25, 1.0])
def test_yaw_steps_saturate_roll_then_settle(c_yaw: float) -> None:
    """Fig. 13: four yaw setpoints; bank saturated at pi/3 -> constant yaw rate, then the setpoint."""
    gains = ControlGains()
    for target in (math.radians(90), math.radians(-60), math.radians(150), math.radians(-135)):
        ctrl = make("yaw_hold", gains=gains, yaw_ref=target)
        duration = 10.0 + abs(target) / (c_yaw * math.sin(gains.roll_sat))
        rec = run_plant(ctrl, duration, c_yaw=c_yaw)
        assert np.max(np.abs(rec["ref"])) == pytest.approx(gains.roll_sat, abs=1e-12)
        assert math.copysign(1.0, rec["ref"][0]) == math.copysign(1.0, target)  # psi_ref > psi -> roll > 0
        sat = np.abs(np.abs(rec["ref"]) - gains.roll_sat) < 1e-12
        sat_t = rec["t"][sat]
        # Constant-yaw-rate phase: while the bank is saturated (after the roll has settled), yaw rate
        # stays near c sin(phi_sat).
        phase = sat & (rec["t"] > sat_t[0] + 2.5)
        if phase.sum() > 10:
            rate = np.gradient(rec["psi"], DT)[phase]
            assert np.allclose(rate, math.copysign(c_yaw * math.sin(gains.roll_sat), target), rtol=0.1)
        final = math.degrees(abs(math.remainder(rec["psi"][-1] - target, 2 * math.pi)))
        assert final <= 5.0


def test_loops_turn_steadily_and_governor_prevents_reversal() -> None:
    gains = ControlGains(loop_rate=0.3)
    rec = run_plant(make("loops", gains=gains), 40.0, c_yaw=1.0)
    turned = rec["psi"][-1] - rec["psi"][500]  # after 10 s
    assert turned == pytest.approx(0.3 * (rec["t"][-1] - rec["t"][500]), rel=0.05)
    assert np.max(np.abs(rec["ref"])) <= gains.roll_sat + 1e-12
    # A fish too slow for the ramp (max c sin(pi/3) = 0.17 < 0.3 rad/s): banks fully, never reverses.
    slow = run_plant(make("loops", gains=gains), 40.0, c_yaw=0.2)
    rate = np.gradient(slow["psi"], DT)[slow["t"] > 3.0]
    assert rate.min() > 0.0
    # The ramp leads by 0.3 - 0.17 rad/s until the governor limit roll_sat / yaw_kp (~8 s), then holds.
    assert np.all(slow["ref"][slow["t"] > 15.0] == pytest.approx(gains.roll_sat))


def test_sysid_mode_statistics() -> None:
    sigma = 0.3
    ctrl = make("sysid")
    u = np.array([ctrl.update(i * DT, 0.0, 0.0, 0.0, 0.0, 0.0) for i in range(20000)])
    expected_std = truncnorm.std(-0.5 / sigma, 0.5 / sigma, scale=sigma)  # clipping != truncation, see below
    clipped_frac = np.mean(np.abs(u) == 0.5)
    assert clipped_frac == pytest.approx(2 * (1 - 0.5 * (1 + math.erf(0.5 / sigma / math.sqrt(2)))), abs=0.01)
    inner = u[np.abs(u) < 0.5]
    assert inner.std() == pytest.approx(expected_std, rel=0.03)
    assert abs(u.mean()) < 0.01
    assert np.max(np.abs(u)) == 0.5
    assert len(np.unique(u[:200])) > 150  # a new value every control period
    lag1 = np.corrcoef(u[:-1], u[1:])[0, 1]
    assert abs(lag1) < 0.03  # white


def test_sysid_zero_order_hold() -> None:
    ctrl = make("sysid")
    u = np.array([ctrl.update(i * DT / 2, 0.0, 0.0, 0.0, 0.0, 0.0) for i in range(400)])  # called at 100 Hz
    assert np.all(u[0::2] == u[1::2])  # held over the 50 Hz control period
    assert np.mean(u[2::2] != u[1:-1:2]) > 0.95
    held = make("sysid", gains=ControlGains(sysid_hold=1.0 / 6.0))
    v = np.array([held.update(i * DT, 0.0, 0.0, 0.0, 0.0, 0.0) for i in range(3000)])
    changes = np.count_nonzero(np.diff(v))
    assert changes / (3000 * DT) == pytest.approx(6.0, rel=0.02)  # half a 3 Hz finbeat per sample


def test_excitation_on_hold_is_added_and_exposed() -> None:
    ctrl = make(roll_ref=0.2, excitation_on_hold=True, sysid_sigma=0.1)
    rec = run_plant(ctrl, 20.0)
    assert rec["u_exc"].std() == pytest.approx(0.1, rel=0.1)
    total = rec["u_pd"] + rec["u_exc"]
    assert np.allclose(rec["u"], np.clip(total, -0.5, 0.5))
    assert abs(np.mean(rec["phi"][rec["t"] > 5.0]) - 0.2) < math.radians(3.0)  # still holds the roll


def test_nan_estimates_never_produce_nan() -> None:
    ctrl = make(roll_ref=0.4)
    u_ok = ctrl.update(0.0, 0.1, 0.0, 0.0, 0.0, 0.0)
    u_nan = ctrl.update(DT, float("nan"), 0.0, 0.0, float("nan"), 0.0)
    assert math.isfinite(u_nan) and ctrl.input_fault
    assert u_nan == pytest.approx(u_ok, abs=0.02)  # the last finite estimate is held
    t = DT
    for _ in range(20):  # 0.4 s of NaN > fault_timeout
        t += DT
        u = ctrl.update(t, float("nan"), float("nan"), float("inf"), float("nan"), float("nan"))
    assert u == 0.0 and ctrl.input_fault
    u_back = ctrl.update(t + DT, 0.1, 0.0, 0.0, 0.0, 0.0)
    assert u_back != 0.0 and not ctrl.input_fault
    assert math.isfinite(ctrl.update(float("nan"), 0.1, 0.0, 0.0, 0.0, 0.0))
    ctrl.gains.kp = float("nan")
    assert ctrl.update(t + 3 * DT, 0.1, 0.0, 0.0, 0.0, 0.0) == 0.0


def test_setpoint_validation_and_mode_changes() -> None:
    ctrl = make(roll_ref=0.3, gains=ControlGains(ki=1.0))
    with pytest.raises(ValueError):
        ctrl.set_setpoint(Setpoint(mode="barrel_roll"), 0.0)
    with pytest.raises(ValueError):
        ctrl.set_setpoint(Setpoint(mode="roll_hold", roll_ref=float("nan")), 0.0)
    assert ctrl.setpoint.mode == "roll_hold"  # the old setpoint stays
    for i in range(100):
        ctrl.update(i * DT, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert ctrl._s.integ > 0.0
    ctrl.set_setpoint(Setpoint(mode="roll_hold", roll_ref=0.35), 2.0)
    assert ctrl._s.integ > 0.0  # same mode, new reference: integrator kept
    ctrl.set_setpoint(Setpoint(mode="yaw_hold"), 2.0)
    assert ctrl._s.integ == 0.0  # new mode: integrator reset
    ctrl.set_setpoint(Setpoint(mode="idle"), 2.0)
    assert ctrl.update(2.0, 1.0, 0.0, 0.0, 1.0, 0.0) == 0.0
    assert set(MODES) == {"idle", "roll_hold", "roll_sine", "yaw_hold", "loops", "sysid"}


def test_sign_conventions() -> None:
    ctrl = make(roll_ref=0.2)
    assert ctrl.update(0.0, 0.0, 0.0, 0.0, 0.0, 0.0) > 0.0  # roll_ref > roll -> positive torque
    yaw = make("yaw_hold", yaw_ref=0.5)
    yaw.update(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert yaw.roll_ref_eff > 0.0  # psi_ref > psi -> starboard-down bank -> starboard turn
    assert yaw.update(0.02, 0.0, 0.0, 0.0, 0.0, 0.0) > 0.0
