"""The setpoint lives once in the contract: its defaults are the vehicle's, its ranges are what validate
enforces and what clamp_setpoint brings an operator's request into."""

from __future__ import annotations

import dataclasses
import math

import pytest

from groundstation.infra import protocol as P
from groundstation.infra.protocol import ProtocolError
from sim.control import Setpoint as VehicleSetpoint
from sim.flight import param_specs


def test_the_vehicles_setpoint_defaults_are_the_contracts() -> None:
    """sim may not import groundstation, so sim.control.Setpoint is the vehicle's own type: the fields it
    shares with the contract default alike, so a setpoint built from defaults means the same on both sides."""
    vehicle = VehicleSetpoint()
    wire = P.Setpoint()
    shared = [f.name for f in dataclasses.fields(VehicleSetpoint) if f.name in P.Setpoint.__struct_fields__]
    assert set(shared) >= {"mode", "roll_ref", "yaw_ref", "sine_amp", "sine_freq", "sysid_sigma"}
    for name in shared:
        assert getattr(vehicle, name) == getattr(wire, name), name


def test_the_operators_sysid_sigma_is_the_vehicles_default() -> None:
    spec = next(s for s in param_specs() if s.name == "SYSID_SIGMA")
    assert spec.default == P.PAPER_SYSID_SIGMA
    lo, hi = P.SETPOINT_RANGES["sysid_sigma"]
    assert (spec.minimum, spec.maximum) == (lo, hi)


@pytest.mark.parametrize("name", sorted(P.SETPOINT_RANGES))
def test_the_ranges_are_what_validate_enforces(name: str) -> None:
    lo, hi = P.SETPOINT_RANGES[name]
    P.validate(P.Setpoint(**{name: lo}))
    P.validate(P.Setpoint(**{name: hi}))
    for outside in (math.nextafter(lo, -math.inf), math.nextafter(hi, math.inf)):
        with pytest.raises(ProtocolError, match=name):
            P.validate(P.Setpoint(**{name: outside}))


def test_clamp_brings_every_ranged_field_to_its_nearest_bound() -> None:
    far = {name: hi + 10.0 for name, (lo, hi) in P.SETPOINT_RANGES.items()}
    high = P.clamp_setpoint(P.Setpoint(mode="roll_sine", seq=7, gs_id="gs-1", **far))
    assert {name: getattr(high, name) for name in far} == {n: hi for n, (lo, hi) in P.SETPOINT_RANGES.items()}
    assert (high.mode, high.seq, high.gs_id) == ("roll_sine", 7, "gs-1")
    low = P.clamp_setpoint(P.Setpoint(**{name: lo - 10.0 for name, (lo, hi) in P.SETPOINT_RANGES.items()}))
    assert {name: getattr(low, name) for name in far} == {n: lo for n, (lo, hi) in P.SETPOINT_RANGES.items()}
    P.validate(high)
    P.validate(low)


def test_clamp_leaves_a_valid_setpoint_and_an_unset_sigma_alone() -> None:
    sp = P.Setpoint(mode="roll_hold", roll_ref=0.3, yaw_ref=-1.0, sine_amp=0.5, sine_freq=0.7)
    assert P.clamp_setpoint(sp) == sp
    assert P.clamp_setpoint(sp).sysid_sigma is None
    assert P.clamp_setpoint(sp) is not sp  # a copy: the caller's setpoint is never changed
