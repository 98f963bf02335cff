"""Depth in the steering plane (sim/depth.py): the pressure sensor, the banked-turn trim, the depth hold, and
that the paper's roll experiments fly the same with the depth features off."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.depth import COLLECTIVE_MAX, DepthKeeper, PressureSensor
from sim.experiments.scenarios import loops, roll_step
from sim.params import GRAVITY, RHO_WATER, PressureParams


def test_pressure_sensor_noise_resolution_and_a_constant_offset() -> None:
    p = PressureParams()
    s = PressureSensor(p, seed=3)
    reads = np.array([s.sample(0.4) for _ in range(20_000)])
    pa_per_m = RHO_WATER * GRAVITY
    steps = np.unique(np.round(reads * pa_per_m, 6))
    assert np.allclose(np.diff(steps), p.resolution_pa, atol=1e-6)  # quantised in 1 Pa steps
    assert reads.std() * pa_per_m == pytest.approx(math.hypot(p.noise_pa, p.resolution_pa / math.sqrt(12)), rel=0.1)
    assert (reads.mean() - 0.4) * pa_per_m == pytest.approx(s.offset_pa, abs=0.1)  # the offset is constant
    again = PressureSensor(p, seed=3)
    assert again.sample(0.4) == PressureSensor(p, seed=3).sample(0.4)  # seeded


def test_trim_balances_the_ballast_in_a_bank_and_the_thrust_term_damps_pitch_up() -> None:
    k = DepthKeeper(0.02)
    k.hold = False
    assert k.update("loops", 0.0, 0.0) == pytest.approx(1.0)
    assert k.update("loops", math.radians(60.0), 0.0) == pytest.approx(math.sqrt(2.0), rel=1e-9)  # 1/sqrt(cos 60)
    up = k.update("loops", math.radians(30.0), math.radians(10.0))
    level = k.update("loops", math.radians(30.0), 0.0)
    assert up < level  # nose up: the thrust lifts too, so the fins need less
    assert k.update("loops", math.radians(89.0), 0.0) <= COLLECTIVE_MAX
    for mode in ("idle", "roll_hold", "roll_sine", "sysid"):
        assert k.update(mode, math.radians(60.0), 0.0) == 1.0  # the paper's roll experiments: c = 1
    k.trim_bank = False
    assert k.update("loops", math.radians(60.0), 0.0) == 1.0


def test_depth_hold_lifts_a_fish_that_sank_and_its_integral_is_clamped() -> None:
    k = DepthKeeper(0.02)
    k.hold = True
    k.measure(0.30)
    assert k.update("loops", 0.0, 0.0) == pytest.approx(1.0)  # the mode starts: its depth is the reference
    for _ in range(25):
        k.measure(0.35)  # 5 cm too deep, no longer sinking
    deeper = k.update("loops", 0.0, 0.0)
    assert deeper == pytest.approx(math.sqrt(1.0 + k.kp * 0.05 + k.kd * k.rate + k.integral), rel=1e-9)
    assert deeper > 1.1
    for _ in range(100_000):
        k.update("loops", 0.0, 0.0)
    assert abs(k.integral) <= 0.5 + 1e-12


def test_loops_stay_in_their_plane_and_the_paper_vehicle_sinks() -> None:
    held = loops(60.0, {"preset": "free_swimming"}, {})
    z = held.array("z")
    assert z.max() - z.min() < 0.05 and not held.array("in_contact").any()
    paper = loops(60.0, {"preset": "free_swimming"}, {"DEPTH_HOLD": 0.0, "TRIM_BANK": 0.0})
    assert paper.array("z").max() - 0.30 > 0.3  # banked turns lose depth without the collective
    assert np.all(paper.array("collective") == 1.0)


def test_the_roll_experiments_fly_exactly_as_without_the_depth_features() -> None:
    a = roll_step(4.0, {"target": math.pi / 4}, {})
    b = roll_step(4.0, {"target": math.pi / 4}, {"DEPTH_HOLD": 0.0, "TRIM_BANK": 0.0})
    for col in ("true_roll", "u", "est_roll"):
        assert np.array_equal(a.array(col), b.array(col)), col
