"""sim.batch: N vehicles in one compiled call give what N single runs give, to the bit."""

from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np
import pytest

from sim.batch import VehicleBatch, run_plans
from sim.control import Setpoint
from sim.experiments.scenarios import PLANS, run_plan
from sim.params import bottom_heavy, free_swimming, neutral
from sim.recorded import SNAPSHOT_COLUMNS
from sim.vehicle import Vehicle, VehicleConfig


def _fleet() -> list[Vehicle]:
    """Vehicles unlike each other: seeds, presets, holder or free, parameters."""
    out = []
    for i, (params, tethered) in enumerate([(neutral, True), (free_swimming, False), (bottom_heavy, True),
                                            (free_swimming, False), (neutral, True)]):
        v = Vehicle(params(), VehicleConfig(seed=100 + i, tethered=tethered))
        v.set_param("ROLL_KP", 0.4 + 0.1 * i)
        v.set_noise_scale(0.5 * i)
        out.append(v)
    return out


def test_a_batch_flies_each_vehicle_as_it_flies_alone() -> None:
    together, alone = _fleet(), _fleet()
    batch = VehicleBatch(together)
    setpoints = [Setpoint(mode="roll_hold", roll_ref=0.7), Setpoint(mode="loops"), Setpoint(mode="sysid"),
                 Setpoint(mode="yaw_hold", yaw_ref=-1.0), Setpoint(mode="roll_sine", sine_amp=0.5)]
    for step in range(150):
        if step == 50:
            for a, b, sp in zip(together, alone, setpoints, strict=True):
                a.set_setpoint(sp)
                b.set_setpoint(sp)
        if step == 100:
            together[1].kick(1.5)
            alone[1].kick(1.5)
            together[3].set_param("FIN_AOA", 1.1)
            alone[3].set_param("FIN_AOA", 1.1)
        batch.advance(0.02)
        for b in alone:
            b.advance(0.02)
    for a, b in zip(together, alone, strict=True):
        assert asdict(a.snapshot()) == asdict(b.snapshot())
    np.testing.assert_array_equal(batch.t, [v.t for v in alone])
    together[0].advance(0.5)  # a batched vehicle still flies on its own
    alone[0].advance(0.5)
    assert asdict(together[0].snapshot()) == asdict(alone[0].snapshot())


def _plans() -> list:
    return [PLANS["roll-step"](3.0, {"seed": 1, "target": 0.6}, {"ROLL_KP": 0.5}),
            PLANS["roll-step"](2.5, {"seed": 2}, {}),
            PLANS["yaw-steps"](4.0, {"seed": 3}, {"YAW_KP": 1.5}),
            PLANS["estimator-compare"](3.0, {"seed": 4}, {}),
            PLANS["loops"](3.5, {"seed": 5, "preset": "free_swimming"}, {}),
            PLANS["roll-step"](2.0, {"seed": 6, "estimator": "vqf"}, {})]  # the readable loop, on its own


def _same(a: object, b: object) -> bool:
    """Equal, NaN included (NaN == NaN here: both runs produced it)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


def test_plans_flown_together_give_the_metrics_and_columns_of_single_runs() -> None:
    together = run_plans(_plans())
    alone = [run_plan(p) for p in _plans()]
    assert [r.name for r in together] == [r.name for r in alone]
    for a, b in zip(together, alone, strict=True):
        assert list(a.columns) == list(b.columns)
        for name in b.columns:
            assert _same(a.columns[name], b.columns[name]), (a.name, name)
        assert _same(a.metrics, b.metrics), a.name
        assert _same(a.imu, b.imu)
    assert len(together[3].imu) == 600 and list(together[0].columns)[:len(SNAPSHOT_COLUMNS)] == list(SNAPSHOT_COLUMNS)
    assert math.isfinite(together[0].metrics["overshoot_percent"])


def test_a_batch_refuses_vehicles_it_cannot_fly() -> None:
    with pytest.raises(ValueError, match="compiled"):
        VehicleBatch([Vehicle(neutral(), VehicleConfig(backend="reference"))])
    with pytest.raises(ValueError, match="IMU rate"):
        VehicleBatch([Vehicle(neutral(), VehicleConfig(imu_hz=200)), Vehicle(neutral(), VehicleConfig(imu_hz=100))])
    with pytest.raises(ValueError, match="at least one"):
        VehicleBatch([])


def test_recorded_columns_are_made_when_read_and_stay_what_was_recorded() -> None:
    (res,) = run_plans([PLANS["roll-step"](1.5, {"seed": 3}, {})])
    (ref,) = [run_plan(PLANS["roll-step"](1.5, {"seed": 3}, {}))]
    roll = res.array("true_roll")
    assert not roll.flags.writeable  # a metric cannot change the record under the lists made later
    with pytest.raises(ValueError):
        roll[0] = 1.0
    assert roll.tobytes() == ref.array("true_roll").tobytes()
    assert res.columns["mode"] == ref.columns["mode"] and isinstance(res.columns["in_contact"][0], bool)
    res.columns["extra"] = [0.5] * len(ref.columns["t"])  # a metric may add a column: it comes last
    assert list(res.columns)[-1] == "extra" and "extra" in res.columns and len(res.columns) == len(ref.columns) + 1
    assert res.array("extra").tolist() == res.columns["extra"]
    with pytest.raises(KeyError):
        res.columns["no_such_column"]
