"""The gamepad's rules (groundstation/ground/ui/gamepad_map.py), one report at a time: deadman, STOP,
the roll and heading mapping, disconnect and bad input."""

from __future__ import annotations

import json
import math

import pytest

from groundstation.ground.ui import gamepad_map as gm

LIMIT = math.pi / 3


def report(*pads: dict[str, object], t: float = 0.0) -> gm.Report:
    r = gm.parse(json.dumps({"tok": "t", "seq": 1, "t": t, "pads": list(pads)}))
    assert isinstance(r, gm.Report)
    return r


def pad(axes: tuple[float | None, ...] = (0, 0, 0, 0), held: tuple[int, ...] = (), i: int = 0,
        mapping: str = "standard", name: str = "pad") -> dict[str, object]:
    buttons = "".join("1" if k in held else "0" for k in range(17))
    return {"i": i, "id": name, "m": mapping, "a": list(axes), "b": buttons}


def step(m: gm.PadMapper, r: gm.Report, heading: float | None = 0.0, yaw_base: float | None = None) -> gm.Outcome:
    return m.step(r, 1.0, LIMIT, heading, yaw_base)


def test_sticks_send_nothing_without_the_deadman_and_follow_it_with_it():
    m = gm.PadMapper()
    assert step(m, report(pad())).command is None
    out = step(m, report(pad((1.0, 0, 0, 0))))
    assert out.command is None and out.state == "released"
    out = step(m, report(pad((1.0, 0, 0, 0), held=(gm.DEADMAN,))))
    assert out.state == "commanding" and out.command == gm.Command("roll", pytest.approx(LIMIT, abs=1e-3))
    half = step(m, report(pad((-(gm.DEADZONE + 1.0) / 2, 0, 0, 0), held=(gm.DEADMAN,)))).command
    assert half is not None and half.kind == "roll" and half.value == pytest.approx(-LIMIT / 2, abs=1e-3)
    assert step(m, report(pad((0.05, 0, 0, 0), held=(gm.DEADMAN,)))).command == gm.Command("roll", 0.0)


def test_a_pad_that_arrives_with_the_deadman_held_commands_only_after_a_release():
    m = gm.PadMapper()
    assert step(m, report(pad((1.0, 0, 0, 0), held=(gm.DEADMAN,)))).command is None
    step(m, report(pad()))
    assert step(m, report(pad((1.0, 0, 0, 0), held=(gm.DEADMAN,)))).command is not None


def test_stop_always_and_the_heading_moves_at_its_rate():
    m = gm.PadMapper()
    assert step(m, report(pad(held=(gm.STOP,)))).command == gm.Command("stop")
    step(m, report(pad()))
    step(m, report(pad(held=(gm.DEADMAN,)), t=0.0))
    out = step(m, report(pad((0, 0, 1.0, 0), held=(gm.DEADMAN,)), t=0.0), heading=0.5)
    assert out.command == gm.Command("yaw", pytest.approx(0.5, abs=1e-3))
    out = step(m, report(pad((0, 0, 1.0, 0), held=(gm.DEADMAN,)), t=50.0), heading=0.5, yaw_base=0.5)
    assert out.command is not None
    assert out.command.value == pytest.approx(0.5 + math.radians(gm.YAW_RATE_DEG_S) * 0.05, abs=2e-3)
    assert step(m, report(pad((0, 0, 1.0, 0), held=(gm.DEADMAN, gm.STOP)), t=90.0)).command == gm.Command("stop")


def test_disconnect_with_the_deadman_held_holds_and_says_so():
    m = gm.PadMapper()
    step(m, report(pad()))
    step(m, report(pad((0.5, 0, 0, 0), held=(gm.DEADMAN,))))
    out = step(m, report())
    assert out.command is None and out.state == "disconnected" and out.notes


@pytest.mark.parametrize("bad", [pad((None, 0, 0, 0), held=(gm.DEADMAN,)), pad((0.5, 0), held=(gm.DEADMAN,)),
                                 pad((0.5, 0, 0, 0), held=(gm.DEADMAN,), mapping=""),
                                 pad((3.0, 0, 0, 0), held=(gm.DEADMAN,))])
def test_bad_pads_command_nothing_with_a_note(bad):
    m = gm.PadMapper()
    bad_first = dict(bad, b="0" * 17)
    step(m, report(bad_first))
    out = step(m, report(bad))
    assert out.command is None and out.state == "ignored" and out.notes


def test_a_second_pad_is_ignored():
    m = gm.PadMapper()
    step(m, report(pad(), pad(i=1, name="second")))
    out = step(m, report(pad(), pad((1.0, 0, 0, 0), held=(gm.DEADMAN,), i=1, name="second")))
    assert out.command is None and any("second pad" in n for n in out.notes)


def test_malformed_reports_are_notes():
    assert isinstance(gm.parse("{"), str)
    assert isinstance(gm.parse(json.dumps({"tok": "t", "seq": 1, "t": 0, "pads": [{"i": 0}]})), str)
