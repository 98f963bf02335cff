"""The attitude estimator (issue 3) on IMU-model data of the paper's roll experiments.

Truth trajectories are built here from Euler angles; the ideal gyro is the mean body rate over each
sample period (what the estimator's zero-order-hold integration assumes) and the ideal accelerometer
is the specific force R^T (a - g) at an IMU 1 cm forward and 2 cm below the roll axis of the holder,
plus 3 Hz finbeat surge/heave. Both go through sim.imu.Imu with the paper's sensors (ImuParams).
Roll and pitch of Z-Y-X Euler angles do not depend on yaw, so they are compared directly even though
yaw (gyro only) drifts.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sim.estimator import (
    AccelOnly,
    ComplementaryFilter,
    GyroOnly,
    accel_only,
    estimate,
    gyro_only,
    tilt_quaternion,
)
from sim.frames import GRAVITY, euler_to_quat, quats_to_euler
from sim.imu import Imu
from sim.params import ImuParams

FS = 200.0
Fn = Callable[[np.ndarray], np.ndarray]


def _zero(t: np.ndarray) -> np.ndarray:
    return np.zeros_like(t)


def truth(t: np.ndarray, roll: Fn, pitch: Fn = _zero, yaw: Fn = _zero, r_imu=(0.01, 0.0, 0.02),
          acc_world: Callable[[np.ndarray], np.ndarray] | None = None):
    """(q_true (N, 4) wxyz, ideal body rate (N, 3), ideal specific force (N, 3)) on the grid t."""
    dt = t[1] - t[0]
    tt = np.concatenate([[t[0] - dt], t, [t[-1] + dt]])
    rot = Rotation.from_euler("ZYX", np.column_stack([yaw(tt), pitch(tt), roll(tt)]))
    omega = (rot[:-2].inv() * rot[1:-1]).as_rotvec() / dt  # mean rate over the preceding period
    pos = rot.apply(np.asarray(r_imu, dtype=float))
    acc = (pos[2:] - 2.0 * pos[1:-1] + pos[:-2]) / dt**2
    if acc_world is not None:
        acc = acc + acc_world(t)
    acc[:, 2] -= GRAVITY  # specific force = a - g, world z down
    force = rot[1:-1].inv().apply(acc)
    q = rot[1:-1].as_quat()
    return q[:, [3, 0, 1, 2]], omega, force


def smooth_step(t: np.ndarray, t0: float, amp: float, wn: float = 4.0) -> np.ndarray:
    """Critically damped step response (rise ~1 s), as the tethered roll of Fig. 11."""
    s = np.clip(t - t0, 0.0, None) * wn
    return amp * (1.0 - (1.0 + s) * np.exp(-s))


def finbeat(t: np.ndarray) -> np.ndarray:
    """World-frame acceleration from the 3 Hz finbeat (surge and heave), off during calibration."""
    a = np.zeros((len(t), 3))
    on = t > 1.0
    a[:, 0] = 0.1 * np.sin(2 * np.pi * 3.0 * t + 1.0) * on
    a[:, 2] = 0.3 * np.sin(2 * np.pi * 3.0 * t) * on
    return a


def roll_steps(duration: float = 14.0):
    """Fig. 11: roll steps 0 -> pi/4 -> pi/2 -> 0 after 1 s of calibration at rest; yaw drifts with roll
    (Fig. 12), small pitch wobble and a 6 Hz finbeat roll ripple."""
    t = np.arange(0.0, duration, 1.0 / FS)

    def roll(t):
        return (smooth_step(t, 2.0, math.pi / 4) + smooth_step(t, 6.0, math.pi / 4)
                - smooth_step(t, 10.0, math.pi / 2) + 0.002 * np.sin(2 * np.pi * 6.0 * t) * (t > 1.0))

    def pitch(t):
        return math.radians(2.0) * np.sin(2 * np.pi * 0.5 * (t - 1.0)) * (t > 1.0)

    def yaw(t):
        return 0.3 * np.cumsum(roll(t)) * (t[1] - t[0])

    return (t, *truth(t, roll, pitch, yaw, acc_world=finbeat))


def roll_sine(duration: float = 21.0):
    """Eq. 12 / Fig. 14: phi_ref = pi/2 sin(2 pi 0.2 t) after 1 s at rest, with the banked-turn yaw."""
    t = np.arange(0.0, duration, 1.0 / FS)

    def roll(t):
        return (math.pi / 2) * np.sin(2 * np.pi * 0.2 * np.clip(t - 1.0, 0.0, None))

    def pitch(t):
        return math.radians(3.0) * np.sin(2 * np.pi * 0.35 * (t - 1.0)) * (t > 1.0)

    def yaw(t):
        return 0.5 * np.cumsum(roll(t)) * (t[1] - t[0])

    return (t, *truth(t, roll, pitch, yaw, acc_world=finbeat))


def roll_pitch_error_deg(q_est: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    d = np.degrees(quats_to_euler(q_est)[:, :2] - quats_to_euler(q_true)[:, :2])
    return (d + 180.0) % 360.0 - 180.0


def tilt_error_deg(q_est: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """Angle between the estimated and the true gravity direction in body axes (defined at any pose)."""
    down = np.array([0.0, 0.0, 1.0])
    a = Rotation.from_quat(q_est[:, [1, 2, 3, 0]]).inv().apply(down)
    b = Rotation.from_quat(q_true[:, [1, 2, 3, 0]]).inv().apply(down)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.sum(a * b, axis=1)))


def rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(x**2, axis=0))


def lag_s(est: np.ndarray, ref: np.ndarray, max_lag: int = 400) -> float:
    """Delay of est behind ref (s) maximising their cross-correlation."""
    best, arg = -np.inf, 0
    for k in range(0, max_lag):
        c = np.dot(est[k:], ref[: len(ref) - k])
        if c > best:
            best, arg = c, k
    return arg / FS


# -- accuracy on the roll experiments -----------------------------------------------------------------

@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("experiment", [roll_steps, roll_sine])
def test_roll_pitch_rms_below_one_degree_with_the_papers_sensors(experiment, seed):
    t, q, omega, force = experiment()
    gyr, acc = Imu(ImuParams(), seed=seed).sample_many(omega, force)
    err = roll_pitch_error_deg(estimate(gyr, acc, FS), q)
    assert np.all(np.isfinite(err))
    assert np.all(rms(err) <= 1.0), rms(err)


@pytest.mark.parametrize("seed", range(6))
def test_error_floor_is_the_accelerometer_offset(seed):
    """Gravity is the only tilt reference, so an accelerometer offset b tilts the estimate by ~b/g
    (unobservable). With the offset removed every sensor draw meets the 1 deg bound on both experiments;
    with it, the error stays within the offset's own tilt plus 0.6 deg."""
    t, q, omega, force = roll_sine()
    no_offset = replace(ImuParams(), acc_bias_sigma=0.0)
    gyr, acc = Imu(no_offset, seed=seed).sample_many(omega, force)
    assert np.all(rms(roll_pitch_error_deg(estimate(gyr, acc, FS), q)) <= 1.0)
    imu = Imu(ImuParams(), seed=seed)
    gyr, acc = imu.sample_many(omega, force)
    offset_tilt = math.degrees(math.hypot(*imu.true_accel_bias[:2]) / GRAVITY)
    assert np.all(rms(roll_pitch_error_deg(estimate(gyr, acc, FS), q)) <= offset_tilt + 0.6)


def test_ideal_sensors_give_the_truth():
    """No noise, negligible quantisation, IMU on the roll axis: the ECF and the gyro integration are
    exact, which checks the gyro convention and the exponential-map integration."""
    ideal = replace(ImuParams(), noise_scale=0.0, gyro_resolution=1e-12, acc_resolution=1e-12)
    t = np.arange(0.0, 8.0, 1.0 / FS)
    q, omega, force = truth(t, lambda t: smooth_step(t, 1.0, 1.2), lambda t: 0.3 * np.sin(t - 1) * (t > 1),
                            lambda t: 0.4 * (t - 1) * (t > 1), r_imu=(0.0, 0.0, 0.0))
    gyr, acc = Imu(ideal).sample_many(omega, force)
    assert np.max(tilt_error_deg(gyro_only(gyr, acc, FS), q)) < 1e-6
    assert np.max(tilt_error_deg(estimate(gyr, acc, FS), q)) < 1e-4
    yaw_err = quats_to_euler(gyro_only(gyr, acc, FS))[:, 2] - quats_to_euler(q)[:, 2]
    assert np.max(np.abs(yaw_err)) < 1e-6  # yaw is the integrated gyro


# -- start-up: calibration and the first half second -----------------------------------------------

def test_calibration_outputs_gravity_attitude_and_learns_the_bias():
    roll0, pitch0 = math.radians(20.0), math.radians(-10.0)
    t = np.arange(0.0, 1.5, 1.0 / FS)
    q, omega, force = truth(t, lambda t: roll0 + 0 * t, lambda t: pitch0 + 0 * t)
    imu = Imu(ImuParams(), seed=2)
    gyr, acc = imu.sample_many(omega, force)
    offset_tilt = math.degrees(np.linalg.norm(imu.true_accel_bias) / GRAVITY)
    cf = ComplementaryFilter(FS, calibration_s=1.0)
    flags = []
    for k in range(len(t)):
        cf.update(gyr[k], acc[k])
        flags.append(cf.calibrating)
        if 20 <= k < 200:  # gravity attitude, off by no more than the accelerometer offset's tilt
            r, p, y = cf.euler
            assert abs(math.degrees(r - roll0)) < offset_tilt + 0.5
            assert abs(math.degrees(p - pitch0)) < offset_tilt + 0.5
            assert abs(y) < 1e-12
        if k == 199:
            assert np.allclose(cf.gyro_bias, gyr[:200].mean(axis=0), rtol=0, atol=1e-12)
    assert flags[:199] == [True] * 199 and not any(flags[199:])
    # The averaged gyro is the bias to within the quantiser (2.44 deg/s LSB; the noise barely dithers it).
    assert np.all(np.abs(np.array(cf.gyro_bias) - imu.true_gyro_bias) <= 0.5 * ImuParams().gyro_resolution)
    cf.reset()
    assert cf.calibrating and cf.time == 0.0 and cf.gyro_bias == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("axis", [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (1.0, -1.0, 0.0)])
def test_thirty_degree_initial_error_converges_within_half_a_second(axis):
    """The paper's 'rapid convergence in the first half second', here without calibration: the filter
    starts 30 deg off (about a horizontal axis; heading is unobservable) while the body holds a pose."""
    t = np.arange(0.0, 3.0, 1.0 / FS)
    q, omega, force = truth(t, lambda t: 0.3 + 0 * t, lambda t: -0.2 + 0 * t, r_imu=(0.0, 0.0, 0.0))
    gyr, acc = Imu(ImuParams(), seed=4).sample_many(omega, force)
    a = np.asarray(axis) / np.linalg.norm(axis)
    wrong = (Rotation.from_quat(q[0, [1, 2, 3, 0]]) * Rotation.from_rotvec(math.radians(30.0) * a)).as_quat()
    q0 = wrong[[3, 0, 1, 2]]
    err = tilt_error_deg(estimate(gyr, acc, FS, calibration_s=0.0, initial_quaternion=q0), q)
    assert err[0] > 25.0
    assert np.all(err[int(0.5 * FS):] < 2.0), err[int(0.5 * FS)]
    # Without the start-up gain boost the nominal kp would not make it in time (the boost matters).
    slow = tilt_error_deg(estimate(gyr, acc, FS, calibration_s=0.0, initial_quaternion=q0, kp_boost=0.0), q)
    assert slow[int(0.5 * FS)] > 2.0


def test_converges_from_thirty_degrees_while_rolling():
    t, q, omega, force = roll_sine(6.0)
    gyr, acc = Imu(ImuParams(), seed=1).sample_many(omega, force)
    k0 = int(1.0 * FS)  # start the filter after the rest period, mid-motion from there on
    wrong = (Rotation.from_quat(q[k0, [1, 2, 3, 0]]) * Rotation.from_rotvec([0.0, math.radians(30), 0.0]))
    q0 = wrong.as_quat()[[3, 0, 1, 2]]
    cf = ComplementaryFilter(FS, calibration_s=0.0, initial_quaternion=q0)
    out = []
    for k in range(k0, len(t)):
        cf.update(gyr[k], acc[k])
        out.append(cf.quaternion)
    err = tilt_error_deg(np.array(out), q[k0:])
    assert err[0] > 25.0 and np.all(err[int(0.5 * FS):] < 2.0)
    assert cf.converged


# -- the Fig. 7 baselines ------------------------------------------------------------------------------

@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gyro_only_drifts_while_the_filter_does_not(seed):
    t, q, omega, force = roll_sine(61.0)
    gyr, acc = Imu(ImuParams(), seed=seed).sample_many(omega, force)
    e_cf = tilt_error_deg(estimate(gyr, acc, FS), q)
    e_go = tilt_error_deg(gyro_only(gyr, acc, FS), q)
    early, late = (t > 1.0) & (t < 6.0), t > 51.0
    assert e_go[late].mean() > 3.0 * e_go[early].mean()  # the offset grows over time
    assert e_go[late].mean() > 5.0
    assert e_go[late].mean() > 4.0 * e_cf[late].mean()
    assert e_cf[late].max() < 2.0


def test_accel_only_lags_and_the_filter_does_not():
    t, q, omega, force = roll_sine()
    gyr, acc = Imu(ImuParams(), seed=0).sample_many(omega, force)
    roll_true = quats_to_euler(q)[:, 0]
    moving = t > 3.0
    roll_cf = quats_to_euler(estimate(gyr, acc, FS))[:, 0]
    roll_acc = quats_to_euler(accel_only(gyr, acc, FS))[:, 0]
    lag_acc = lag_s(roll_acc[moving], roll_true[moving])
    lag_cf = lag_s(roll_cf[moving], roll_true[moving])
    # A first-order lag 1/kp at 0.2 Hz: delay atan(w / kp) / w ~ 0.55 s for kp = 1.5.
    assert 0.3 < lag_acc < 0.8
    assert lag_cf <= 0.02
    assert np.ptp(roll_acc[moving]) < 0.9 * np.ptp(roll_true[moving])  # low-pass: amplitude lost too
    assert rms(roll_acc[moving] - roll_true[moving]) > 10.0 * rms(roll_cf[moving] - roll_true[moving])


def test_baselines_share_the_streaming_interface():
    t, q, omega, force = roll_steps(4.0)
    gyr, acc = Imu(ImuParams(), seed=3).sample_many(omega, force)
    for cls in (ComplementaryFilter, GyroOnly, AccelOnly):
        est = cls(FS)
        for k in range(len(t)):
            est.update(tuple(gyr[k]), list(acc[k]))
        assert not est.calibrating and abs(est.time - len(t) / FS) < 1e-9
        assert abs(math.sqrt(sum(c * c for c in est.quaternion)) - 1.0) < 1e-12
        assert len(est.euler) == 3 and len(est.rate) == 3 and len(est.gyro_bias) == 3
    assert AccelOnly(FS).rate == (0.0, 0.0, 0.0)


def test_filter_without_gains_is_the_gyro_only_baseline():
    t, q, omega, force = roll_sine(8.0)
    gyr, acc = Imu(ImuParams(), seed=5).sample_many(omega, force)
    a = estimate(gyr, acc, FS, kp=0.0, ki=0.0, kp_boost=0.0)
    b = gyro_only(gyr, acc, FS)
    assert np.allclose(a, b, rtol=0, atol=1e-12)


# -- robustness ----------------------------------------------------------------------------------------

def test_roll_through_180_degrees_and_pitch_near_90_degrees():
    t = np.arange(0.0, 16.0, 1.0 / FS)

    def roll(t):  # two full turns at 90 deg/s, then back
        r = np.clip(t - 1.0, 0.0, 8.0) * (math.pi / 2)
        return r - np.clip(t - 9.0, 0.0, 2.0) * (math.pi / 2)

    def pitch(t):  # nose up to 88 deg and down to -88 deg between 11 and 16 s
        return math.radians(88.0) * np.sin(2 * np.pi * 0.2 * np.clip(t - 11.0, 0.0, None))

    q, omega, force = truth(t, roll, pitch, acc_world=finbeat)
    gyr, acc = Imu(ImuParams(), seed=0).sample_many(omega, force)
    q_est = estimate(gyr, acc, FS)
    assert np.all(np.isfinite(q_est))
    assert np.allclose(np.linalg.norm(q_est, axis=1), 1.0, atol=1e-12)
    err = tilt_error_deg(q_est, q)
    assert np.all(err[t > 1.0] < 3.0), err.max()
    rp = quats_to_euler(q_est)
    assert np.all(np.isfinite(rp)) and np.max(rp[:, 1]) > math.radians(85.0)


def test_accelerometer_is_gated_when_far_from_one_g():
    """A 0.4 s, 1.5 g sideways shove while level: gated, the estimate holds; ungated it is dragged."""
    t = np.arange(0.0, 4.0, 1.0 / FS)

    def shove(t):
        a = np.zeros((len(t), 3))
        a[:, 1] = 1.5 * GRAVITY * ((t > 2.0) & (t < 2.4))
        return a

    q, omega, force = truth(t, _zero, acc_world=shove, r_imu=(0.0, 0.0, 0.0))
    gyr, acc = Imu(ImuParams(), seed=0).sample_many(omega, force)
    gated = tilt_error_deg(estimate(gyr, acc, FS), q)
    ungated = tilt_error_deg(estimate(gyr, acc, FS, acc_gate=math.inf), q)
    assert gated.max() < 1.5
    assert ungated.max() > 5.0
    cf = ComplementaryFilter(FS, calibration_s=0.0)
    cf.update((0.0, 0.0, 0.0), (0.0, 0.0, -GRAVITY))
    assert cf.acc_weight == pytest.approx(1.0)
    cf.update((0.0, 0.0, 0.0), (0.0, 1.5 * GRAVITY, -GRAVITY))
    assert cf.acc_weight == 0.0
    cf.update((0.0, 0.0, 0.0), (0.0, 0.0, -1.1 * GRAVITY))
    assert 0.0 < cf.acc_weight < 1.0  # smooth down-weighting in between


# -- bias, gains, yaw ---------------------------------------------------------------------------------

@pytest.mark.parametrize("seed", [0, 4, 6])
def test_gyro_bias_learned_within_half_a_degree_per_second(seed):
    """Calibration leaves the bias only to the quantiser (up to 1.22 deg/s); the ki integrator then
    learns it while the fish rolls (each body axis in turn sees a horizontal component)."""
    t, q, omega, force = roll_sine(41.0)
    imu = Imu(ImuParams(), seed=seed)
    cf = ComplementaryFilter(FS)
    for k in range(len(t)):
        cf.update(*imu.sample(omega[k], force[k]))
    err = np.degrees(np.array(cf.gyro_bias) - imu.true_gyro_bias)
    assert np.all(np.abs(err) < 0.5), err


def test_gains_are_settable_live():
    t, q, omega, force = roll_sine(12.0)
    gyr, acc = Imu(ImuParams(), seed=1).sample_many(omega, force)
    cf = ComplementaryFilter(FS)
    for k in range(400):
        cf.update(gyr[k], acc[k])
    cf.ki = 0.0
    frozen = cf.gyro_bias
    for k in range(400, 1600):
        cf.update(gyr[k], acc[k])
    assert cf.gyro_bias == frozen
    cf.ki = 0.5
    for k in range(1600, len(t)):
        cf.update(gyr[k], acc[k])
    assert cf.gyro_bias != frozen


def test_yaw_follows_the_integrated_gyro():
    t, q, omega, force = roll_steps()
    imu = Imu(ImuParams(), seed=0)
    gyr, acc = imu.sample_many(omega, force)
    yaw_true = quats_to_euler(q)[:, 2]
    yaw_est = quats_to_euler(estimate(gyr, acc, FS))[:, 2]
    err = np.degrees((yaw_est - yaw_true + np.pi) % (2 * np.pi) - np.pi)
    assert np.ptp(np.degrees(yaw_true)) > 60.0  # the banked-turn yaw really moved
    assert np.max(np.abs(err)) < 8.0  # bounded by the residual bias over 14 s, never corrected


def test_tilt_quaternion_matches_the_euler_convention():
    for roll, pitch in ((0.3, -0.2), (2.5, 0.1), (-1.0, 1.4)):
        q = euler_to_quat(roll, pitch, 0.0)
        f = Rotation.from_quat([q[1], q[2], q[3], q[0]]).inv().apply([0.0, 0.0, -GRAVITY])
        assert np.allclose(tilt_quaternion(*f), q, atol=1e-12)


def test_estimate_checks_its_input_and_keeps_one_row_per_sample():
    with pytest.raises(ValueError):
        estimate(np.zeros((10, 3)), np.zeros((9, 3)), FS)
    with pytest.raises(ValueError):
        estimate(np.zeros((10, 2)), np.zeros((10, 2)), FS)
    out = estimate(np.zeros((5, 3)), np.tile((0.0, 0.0, -GRAVITY), (5, 1)), FS)
    assert out.shape == (5, 4) and np.allclose(out, [1.0, 0.0, 0.0, 0.0])
