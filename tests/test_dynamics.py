"""The 6-DOF plant (Eq. 1-3): reference vs compiled core, the roll model of Eq. 5-6 and Eq. 11,
restoring (Eq. 4, Routh argument of §III), energy conservation, the banked turn (Fig. 12), tank."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sim import _fastcore as fc
from sim.dynamics import Plant, build_constants, pack_constants, reference_derivative
from sim.frames import euler_to_quat
from sim.openloop import OPEN_WATER, OPEN_WATER_START, identify_roll_plant, run_open_loop
from sim.params import PAPER_A, PAPER_K, TankParams, bottom_heavy, linear_roll, neutral


def _random_state(rng: np.random.Generator, pos: tuple[float, float, float] = (1.0, 0.5, 0.3)) -> np.ndarray:
    q = rng.normal(size=4)
    return np.concatenate([np.asarray(pos) + rng.normal(0, 0.02, 3), q / np.linalg.norm(q),
                           rng.normal(0, 0.1, 3), rng.normal(0, 1.0, 3)])


# --- reference vs compiled ---------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["flapping", "averaged"])
def test_compiled_derivative_matches_reference_at_random_states(mode):
    rng = np.random.default_rng(1)
    for preset in (neutral(), bottom_heavy()):
        c = build_constants(preset, mode)
        P = pack_constants(c)
        out = np.empty(fc.N_STATE)
        for i in range(200):
            # every 4th state sits in a wall, the floor or the surface to exercise the contact term
            pos = (0.03, 0.97, 0.58) if i % 4 == 0 else (1.0, 0.5, 0.3)
            x = _random_state(rng, pos)
            phase, u = rng.uniform(0, 2 * math.pi), rng.uniform(-0.5, 0.5)
            ext = rng.normal(0, 1e-3, 6)
            ref = reference_derivative(x, phase, u, c, ext)
            fc.derivative(x, phase, u, P, ext, out)
            np.testing.assert_allclose(out, ref, rtol=1e-11, atol=1e-13)


@pytest.mark.parametrize("mode", ["flapping", "averaged"])
def test_compiled_and_reference_trajectories_agree(mode):
    """vqf pattern: the readable model and the fast one give the same trajectory (1 s, contact, kick)."""
    plants = [Plant(bottom_heavy(), fin_mode=mode, backend=b, position=(1.94, 0.5, 0.3))
              for b in ("reference", "numba")]
    for pl in plants:
        pl.set_state(velocity_body=(0.08, 0.01, -0.01), omega_body=(0.5, -0.2, 0.3))
    for k in range(200):
        u = 0.4 * math.sin(0.07 * k)
        for pl in plants:
            pl.external_wrench[:] = (0.0, 0.0, 0.0, 2e-4, 0.0, 0.0) if 50 <= k < 60 else 0.0
            pl.step(u, 5)
    ref, fast = plants
    assert ref.t == pytest.approx(1.0) and fast.t == pytest.approx(1.0)
    assert fast.in_contact or ref.in_contact or ref.position[0] < 1.94  # it did move towards the wall
    np.testing.assert_allclose(fast.state, ref.state, rtol=0, atol=1e-9)
    assert fast.fin_phase == pytest.approx(ref.fin_phase, abs=1e-12)


def test_quaternion_kinematics_preserve_norm_and_plant_keeps_unit_quaternion():
    rng = np.random.default_rng(2)
    c = build_constants(neutral())
    for _ in range(50):
        x = _random_state(rng)
        dx = reference_derivative(x, 0.3, 0.1, c, np.zeros(6))
        assert abs(np.dot(x[3:7], dx[3:7])) < 1e-14  # q . q_dot = 0: 0.5 q (x) (0, omega) is tangent
    pl = Plant(neutral(), attitude_wxyz=euler_to_quat(0.3, -0.2, 1.0))
    pl.set_state(omega_body=(2.0, -1.5, 1.0))
    for _ in range(100):
        pl.step(0.3, 20)
        assert abs(np.linalg.norm(pl.quaternion) - 1.0) < 1e-12


# --- roll model ------------------------------------------------------------------------------------
def _roll_step(params, u, duration, fin_mode):
    cols = run_open_loop(params, u, duration, fin_mode=fin_mode, rate_hz=1000.0)
    return cols["t"], cols["p"], cols["roll"]


def test_linear_roll_model_is_exact_in_averaged_mode():
    """Eq. 5-6: no quadratic damping, averaged fins, neutral: p(t) = (k/a)(1 - e^{-at}) u within 1 %."""
    p = linear_roll(neutral())
    k, a = p.k_f / p.roll_inertia, -p.k_p / p.roll_inertia
    assert k == pytest.approx(PAPER_K) and a == pytest.approx(PAPER_A)
    t, rate, _ = _roll_step(p, 0.1, 3.0, "averaged")
    model = (k / a) * (1.0 - np.exp(-a * t)) * 0.1
    assert np.max(np.abs(rate - model)) < 0.01 * (k / a) * 0.1
    assert rate[-1] > 0.9 * (k / a) * 0.1  # it really got there (positive u -> positive roll rate)


def test_linear_roll_model_holds_finbeat_averaged_when_flapping():
    p = linear_roll(neutral())
    k, a = p.plant_k, p.plant_a
    t, rate, _ = _roll_step(p, 0.1, 3.0, "flapping")
    model = (k / a) * (1.0 - np.exp(-a * t)) * 0.1
    beat = 1.0 / p.fins.freq_hz
    errs, ripple = [], []
    for b in range(int(3.0 / beat)):
        sel = (t >= b * beat) & (t < (b + 1) * beat)
        errs.append(abs(rate[sel].mean() - model[sel].mean()))
        ripple.append(np.ptp(rate[sel] - model[sel]))
    assert max(errs) < 0.03 * (k / a) * 0.1
    assert max(ripple) > 0.02 * (k / a) * 0.1  # the flapping torque k_f u (1 + cos 2wt) is really there


def test_full_model_small_step_follows_eq11():
    """Calibrated full model (quadratic damping, flapping, couplings): roll within 5 % of G(s) over 3 s."""
    t, _, roll = _roll_step(neutral(), 0.02, 3.0, "flapping")
    pred = 0.02 * PAPER_K * (t / PAPER_A - (1.0 - np.exp(-PAPER_A * t)) / PAPER_A**2)
    assert np.max(np.abs(roll - pred)) < 0.05 * pred[-1]


def test_white_noise_identification_on_full_model_returns_eq11():
    """Fig. 3 experiment on fresh seeds (the calibration used 0..255): mean identified (a, k) ~ Eq. 11."""
    est = identify_roll_plant(neutral(), np.arange(5000, 5032))
    a, k = est.mean(axis=0)
    assert a == pytest.approx(PAPER_A, rel=0.03)
    assert k == pytest.approx(PAPER_K, rel=0.03)
    # and the all-linear split would not be calibrated: its quadratic-free k_p is larger than ours
    assert neutral().k_p > linear_roll(neutral()).k_p


# --- restoring ------------------------------------------------------------------------------------
def test_bottom_heavy_oscillates_at_natural_frequency_and_decays():
    from scipy.optimize import least_squares

    p = bottom_heavy()
    wn = math.sqrt(p.rho * p.volume * p.g * p.z_b / p.roll_inertia)
    pl = Plant(p, attitude_wxyz=euler_to_quat(math.radians(4.0), 0.0, 0.0))
    t, phi = [0.0], [pl.euler[0]]
    for _ in range(600):
        pl.step(0.0, 10)
        t.append(pl.t)
        phi.append(pl.euler[0])
    t, phi = np.array(t), np.array(phi)

    def resid(th):
        amp, sigma, wd, ph, off = th
        return amp * np.exp(-sigma * t) * np.cos(wd * t + ph) + off - phi

    fit = least_squares(resid, [phi[0], 1.0, 3.0, 0.0, 0.0]).x
    _, sigma, wd, _, off = fit
    assert math.hypot(wd, sigma) == pytest.approx(wn, rel=0.02)  # undamped natural frequency
    assert sigma > 0.5  # decays (roll damping a/2 ~ 0.9 1/s)
    assert abs(off) < math.radians(0.2)  # about phi = 0
    assert np.max(np.abs(phi[t > 4.0])) < 0.1 * abs(phi[0])
    crossings = np.sum(np.diff(np.sign(phi[t < 3.0])) != 0)
    assert crossings >= 3  # it oscillates, not a creep back


def test_centre_of_buoyancy_below_gravity_makes_upright_unstable():
    """Routh argument of §III: z_b < 0 -> phi = 0 unstable, the equilibrium moves to phi = pi."""
    p = replace(bottom_heavy(), z_b=-1.0e-3)
    pl = Plant(p, attitude_wxyz=euler_to_quat(math.radians(2.0), 0.0, 0.0))
    peak = 0.0
    for _ in range(80):
        pl.step(0.0, 100)
        peak = max(peak, abs(pl.euler[0]))
    assert peak > math.radians(170.0)
    assert abs(abs(pl.euler[0]) - math.pi) < math.radians(5.0)  # settled upside down
    # while the bottom-heavy fish from the same start stays upright
    pl = Plant(bottom_heavy(), attitude_wxyz=euler_to_quat(math.radians(2.0), 0.0, 0.0))
    pl.step(0.0, 8000)
    assert abs(pl.euler[0]) < math.radians(2.0)


# --- conservation -----------------------------------------------------------------------------------
def test_energy_conserved_without_damping_and_forcing():
    pl = Plant(bottom_heavy(), damping=False, fins=False, contact=False,
               attitude_wxyz=euler_to_quat(0.2, -0.3, 0.5))
    pl.set_state(velocity_body=(0.08, -0.03, 0.02), omega_body=(0.6, -0.4, 0.8))
    e0 = pl.energy()
    worst, kinetic_max = 0.0, 0.0
    mm = pl.constants.mass_matrix
    for _ in range(2000):
        pl.step(0.3, 5)  # u is ignored with the fins off
        worst = max(worst, abs(pl.energy() - e0))
        nu = pl.state[7:]
        kinetic_max = max(kinetic_max, 0.5 * nu @ mm @ nu)
        assert abs(np.linalg.norm(pl.quaternion) - 1.0) < 1e-12
    assert pl.t == pytest.approx(10.0)
    assert kinetic_max > 1e-2  # energy really moved: the net weight accelerates it downwards
    assert worst < 1e-6 * abs(e0)
    assert worst < 1e-6 * kinetic_max  # also against the energy that was exchanged
    # with damping on, the same run loses energy
    pl = Plant(bottom_heavy(), fins=False, contact=False, attitude_wxyz=euler_to_quat(0.2, -0.3, 0.5))
    pl.set_state(velocity_body=(0.08, -0.03, 0.02), omega_body=(0.6, -0.4, 0.8))
    e0 = pl.energy()
    pl.step(0.0, 2000)
    assert pl.energy() < e0 - 1e-4


# --- readouts ------------------------------------------------------------------------------------
def test_specific_force_reads_one_g_up_at_rest_and_follows_attitude():
    from sim.fins import mean_thrust

    pl = Plant(neutral(), fin_mode="averaged")  # averaged lift exactly balances the trim ballast
    p = pl.params
    surge = mean_thrust(0.0, p.fins, p.rho) / (p.mass + p.m11)  # at rest only the thrust accelerates it
    np.testing.assert_allclose(pl.specific_force_body, [surge, 0.0, -p.g], atol=1e-9)
    assert 0.01 < surge < 0.1
    pl.step(0.0, 500)  # swimming level at constant depth: still ~1 g up, slightly tilted by thrust
    assert np.linalg.norm(pl.specific_force_body) == pytest.approx(pl.params.g, rel=1e-2)
    # Heavy fish (fins off) released at rest, rolled 30 deg: it starts to sink, so the accelerometer
    # feels only buoyancy through the added mass: along world-up, (rho V + m22) / (m + m22) g.
    roll = math.radians(30.0)
    pl = Plant(neutral(), fins=False, damping=False, attitude_wxyz=euler_to_quat(roll, 0.0, 0.0))
    c = pl.constants
    rho_v = c.rho_v_g / c.g
    up_body = -np.array([0.0, math.sin(roll), math.cos(roll)])
    expected = (rho_v + pl.params.m22) / (c.mass + pl.params.m22) * c.g * up_body
    np.testing.assert_allclose(pl.specific_force_body, expected, rtol=1e-9)
    assert np.linalg.norm(expected) < (1.0 - 1e-3) * c.g  # less than 1 g: it is falling, slowly


def test_tank_contact_keeps_the_fish_inside():
    p = neutral()
    pl = Plant(p, position=(1.6, 0.5, 0.3))  # heading +x towards the far wall at x = 2 m
    assert not pl.in_contact
    touched = False
    for _ in range(3000):
        pl.step(0.0, 10)
        touched |= pl.in_contact
        pos = pl.position
        r = 0.5 * p.length
        assert r - 0.01 < pos[0] < p.tank.length - r + 0.01
    assert touched
    assert pl.position[0] > 1.9  # it swam up to the wall and stays pressed against it


def test_contact_engages_only_at_the_boundaries():
    pl = Plant(neutral(), position=(1.0, 0.5, 0.3))
    for _ in range(500):
        pl.step(0.0, 10)
        assert not pl.in_contact  # 5 s of swimming in mid-tank: never touches
    assert pl.position[0] > 1.2


def test_set_params_live_changes_keep_fin_phase_continuous():
    p = neutral()
    pl = Plant(p)
    pl.step(0.2, 100)
    before = pl.fin_phase
    pl.set_params(replace(p, fins=replace(p.fins, freq_hz=4.0, aoa=math.pi / 4)))
    assert pl.fin_phase == before
    pl.step(0.2, 1)
    assert pl.fin_phase == pytest.approx(before + 2 * math.pi * 4.0 * 1e-3)


# --- banked turn (Fig. 12) ------------------------------------------------------------------------
def _steady_turn(roll_deg: float) -> tuple[float, float, bool]:
    """Hold a roll angle with a PD on the true roll while swimming at nominal thrust, open water.

    Returns (mean roll, yaw rate from the unwrapped yaw over the last 10 s of 30 s, touched a wall).
    """
    params = replace(neutral(), tank=OPEN_WATER)
    pl = Plant(params, position=OPEN_WATER_START)
    ref = math.radians(roll_deg)
    t, yaw, roll = [], [], []
    touched = False
    for _ in range(1500):  # 50 Hz control
        phi = pl.euler[0]
        pl.step(2.0 * (ref - phi) - 0.3 * pl.omega_body[0], 20)
        touched |= pl.in_contact
        if pl.t > 20.0:
            t.append(pl.t)
            yaw.append(pl.euler[2])
            roll.append(pl.euler[0])
    rate = np.polyfit(t, np.unwrap(yaw), 1)[0]
    return float(np.mean(roll)), float(rate), touched


def test_banked_turn_yaw_rate_grows_linearly_with_roll():
    angles = [0.0, 15.0, 30.0, 45.0, 60.0]
    res = [_steady_turn(a) for a in angles]
    rolls = np.array([r[0] for r in res])
    rates = np.array([r[1] for r in res])
    assert not any(r[2] for r in res)
    assert abs(rates[0]) < 1e-3 * rates[2]  # no recoil: symmetric fins swim straight (§II)
    assert np.all(np.diff(rates) > 0) and rates[1] > 0  # yaw rate has the sign of the bank, grows
    fit = np.polyfit(rolls, rates, 1)
    r2 = 1.0 - np.sum((rates - np.polyval(fit, rolls)) ** 2) / np.sum((rates - rates.mean()) ** 2)
    assert r2 > 0.95
    # banking the other way turns the other way
    roll_m, rate_m, _ = _steady_turn(-30.0)
    assert rate_m == pytest.approx(-rates[2], rel=0.02) and roll_m < 0


def test_open_water_and_tank_are_distinct():
    assert OPEN_WATER.length > 100 * TankParams().length
