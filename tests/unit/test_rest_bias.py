"""The rest detector does not take a slow turn for a gyro bias (the scene: after an aborted auto-tune, a fish
turning ~4.8 deg/s along a wall, where an unguarded rest learner reads gyro_bias_z 0.0852 rad/s and freezes the
heading).

Why an unguarded learner does that: the paper's gyro (IDG300, sim.params.ImuParams) has a 0.0426 rad/s step,
so a fish turning steadily at 4.8 deg/s (0.084 rad/s) reads a constant 2 steps = 0.0852 rad/s; the gyro then
stays within the rest threshold of its own low-pass and below BIAS_LIMIT (5 deg/s), the accelerometer is
steady, and the rest learner moves the bias to the turn rate. The guard: once the bias is known (a still
start-up calibration), a low-passed gyro more than REST_BAND from it is not a rest, and a rest moves a known
bias at most REST_SLEW per second (sim/_fastestimator.py). Both twins of the filter (the kernel behind
ComplementaryFilter and the readable ReferenceFilter) are checked, and the whole vehicle on that wall slide.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim import _fastestimator as fe
from sim.control import Setpoint
from sim.estimator import ComplementaryFilter
from sim.frames import GRAVITY
from sim.imu import Imu
from sim.motion_library import SENSORS
from sim.params import ImuParams, free_swimming
from sim.reference_filter import ReferenceFilter
from sim.vehicle import Vehicle, VehicleConfig

FS = 200.0
TURN = math.radians(4.8)  # rad/s, the true heading rate of the wall slide


def _turning_record(seed: int, still_s: float = 2.0, turn_s: float = 60.0, rate: float = TURN,
                    bias_step: float = 0.0, params: ImuParams | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """An IMU (the paper's by default), level: still for `still_s` (the start-up calibration), then yawing at
    `rate` (its gyro bias stepped by `bias_step` on z at the same instant). Returns gyro, accel and the true
    z bias after the step."""
    imu = Imu(params or ImuParams(), seed=seed)
    f = (0.0, 0.0, -GRAVITY)  # level, z down: the accelerometer reads -g on z
    n_still, n_turn = int(still_s * FS), int(turn_s * FS)
    omega = np.zeros((n_still + n_turn, 3))
    omega[n_still:, 2] = rate + bias_step
    gyr, acc = imu.sample_many(omega, np.tile(f, (len(omega), 1)))
    return gyr, acc, imu.true_gyro_bias[2] + bias_step


@pytest.mark.parametrize("twin", [ComplementaryFilter, ReferenceFilter])
@pytest.mark.parametrize("sensor,seed", [("paper", 0), ("paper", 3), ("mems", 0)])
def test_a_steady_slow_turn_is_not_learned_as_bias(twin: type, sensor: str, seed: int) -> None:
    """The bias stays where the still calibration put it. (The paper's gyro reads 0 for any rate within half
    its 2.44 deg/s step, so its calibration sees a bias of 0 whatever the offset under the step: the
    reference is the calibrated bias; the fine MEMS gyro's calibration finds the true offset.)"""
    params = ImuParams() if sensor == "paper" else SENSORS["mems"]
    gyr, acc, true_bz = _turning_record(seed, params=params)
    cf = twin(FS)
    n_still = int(2.0 * FS)
    cf.run(gyr[:n_still], acc[:n_still])
    calibrated = cf.gyro_bias[2]
    if sensor == "mems":
        assert abs(calibrated - true_bz) < math.radians(0.05)
    cf.run(gyr[n_still:], acc[n_still:])
    assert abs(cf.gyro_bias[2] - calibrated) < math.radians(0.1), (cf.gyro_bias[2], calibrated, true_bz)
    assert abs(cf.rate[2] - TURN) < 0.5 * ImuParams().gyro_resolution  # the turn is seen, not cancelled


def test_the_reference_without_the_band_learns_the_turn_rate_as_bias(monkeypatch: pytest.MonkeyPatch) -> None:
    """The same record through the readable filter with the band and slew removed (an unguarded learner):
    the bias becomes the quantised turn rate, 0.0852 rad/s. The test above can fail."""
    gyr, acc, true_bz = _turning_record(0)
    monkeypatch.setattr(fe, "REST_BAND", math.inf)
    monkeypatch.setattr(fe, "REST_SLEW", math.inf)
    cf = ReferenceFilter(FS)
    cf.run(gyr, acc)
    assert cf.gyro_bias[2] == pytest.approx(2 * ImuParams().gyro_resolution, abs=1e-3)
    assert abs(cf.gyro_bias[2] - true_bz) > 0.07 and abs(cf.rate[2]) < 0.01  # the heading froze


@pytest.mark.parametrize("twin", [ComplementaryFilter, ReferenceFilter])
def test_a_small_bias_drift_at_rest_is_still_followed(twin: type) -> None:
    """A bias that moves by 0.5 deg/s (inside the band) while a fine MEMS gyro is still: the rest learner
    follows it, at its bounded rate (0.05 deg/s per s: 10 s for the step)."""
    gyr, acc, true_bz = _turning_record(1, turn_s=40.0, rate=0.0, bias_step=math.radians(0.5),
                                        params=SENSORS["mems"])
    cf = twin(FS)
    n_still = int(2.0 * FS)
    cf.run(gyr[:n_still], acc[:n_still])
    before = cf.gyro_bias[2]
    cf.run(gyr[n_still:], acc[n_still:])
    assert abs(before - true_bz) > math.radians(0.4)  # the step is there to learn
    assert abs(cf.gyro_bias[2] - true_bz) < math.radians(0.05), (cf.gyro_bias[2], true_bz)


def test_the_twins_agree_on_the_turn() -> None:
    gyr, acc, _ = _turning_record(2, turn_s=20.0)
    a, b = ComplementaryFilter(FS), ReferenceFilter(FS)
    qa, qb = a.run(gyr, acc), b.run(gyr, acc)
    assert np.max(np.abs(qa - qb)) < 1e-9
    assert np.allclose(a.gyro_bias, b.gyro_bias, atol=1e-12)


def test_a_fish_sliding_along_a_wall_keeps_its_bias() -> None:
    """The wall slide on the whole vehicle (compiled loop): the free-swimming fish idles into the far wall,
    then holds roll 0 there after an excitation that touched the wall; it slides along the wall turning up
    to ~10 deg/s. Measured without the band: the bias moves by 0.026 rad/s; with it, it stays put."""
    v = Vehicle(free_swimming(), VehicleConfig(seed=0))
    v.advance(1.2)
    b0 = v.snapshot().gyro_bias[2]
    v.set_setpoint(Setpoint(mode="idle"))
    v.advance(20.0)
    assert v.snapshot().in_contact
    v.set_setpoint(Setpoint(mode="roll_hold", excitation_on_hold=True, sysid_sigma=0.15))
    v.advance(0.3)
    v.set_setpoint(Setpoint(mode="roll_hold"))
    worst, turned = 0.0, 0.0
    for _ in range(400):
        v.advance(0.1)
        s = v.snapshot()
        worst = max(worst, abs(s.gyro_bias[2] - b0))
        turned = max(turned, abs(s.true_r))
    assert turned > math.radians(4.0)  # it did turn along the wall
    assert worst < 0.005, worst
