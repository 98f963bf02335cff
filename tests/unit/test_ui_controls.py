"""The page controls' decisions without a browser: where each vehicle parameter goes in the Gains tab and how
its unit and range are shown, whether the truth ghost can show anything for a State, and the Analysis
tab's seed note."""

from __future__ import annotations

import math

import pytest

from groundstation.ground.ui.dashboard import pose_of
from groundstation.ground.ui.fishview import has_truth
from groundstation.ground.ui.panels.analysis import AnalysisPanel
from groundstation.ground.ui.panels.gains import GROUPS, KNOBS, OTHER, control_label, grouped, range_text, shown_unit
from groundstation.ground.ui.panels.view import NO_TRUTH, ghost_note
from groundstation.infra.protocol import ParamValue, State
from sim.flight import PARAM_NAMES, param_specs
from sim.params import TankParams


def _state(**truth: float | None) -> State:
    return State(vid="b1", source="mavlink", seq=1, t=1.0, stamp_ns=1, mode="idle", roll=0.1, pitch=0.0, yaw=0.5,
                 **truth)  # type: ignore[arg-type]


def test_every_onboard_parameter_has_exactly_one_place_in_the_gains_tab():
    names = [k.name for k in KNOBS]
    assert len(names) == len(set(names)) == 18
    assert set(names) == set(PARAM_NAMES)
    assert [title for title, _ in grouped(list(PARAM_NAMES))] == [g.title for g in GROUPS]  # no "Other"


def test_a_parameter_the_dashboard_does_not_know_goes_to_other_and_missing_ones_leave_their_group_out():
    groups = dict(grouped(["ROLL_KP", "BATT_LOW", "DEPTH_KP", "ARM_DELAY"]))
    assert groups == {"Roll loop": ["ROLL_KP"], "Depth": ["DEPTH_KP"], OTHER: ["ARM_DELAY", "BATT_LOW"]}


def test_angles_are_shown_in_degrees_with_the_vehicles_range():
    specs = {s.name: s for s in param_specs()}

    def pv(name: str) -> ParamValue:
        s = specs[name]
        return ParamValue(name=name, value=s.default, unit=s.unit, minimum=s.minimum, maximum=s.maximum,
                          default=s.default, description=s.description)

    unit, to_shown, to_wire = shown_unit("rad")
    assert unit == "deg" and to_shown(math.pi / 2) == pytest.approx(90.0)
    assert to_wire(90.0) == pytest.approx(math.pi / 2)
    assert shown_unit("rad/s")[0] == "deg/s"
    assert shown_unit("1/rad")[0] == "1/rad" and shown_unit("1/rad")[1](0.66) == 0.66  # gains stay per rad
    assert range_text(pv("ROLL_SAT")) == "0 to 90"
    assert range_text(pv("LOOP_RATE")) == "-57.3 to 57.3"
    assert range_text(pv("FAILSAFE_S")) == "0.2 to 30"
    assert control_label("Bank limit", "rad") == "Bank limit [deg]"
    assert control_label("Depth Kd", "s/m") == "Depth Kd [s/m]"
    assert control_label("Feedforward", "-") == "Feedforward"  # dimensionless: no brackets


def test_the_ghost_decides_from_the_state_whether_there_is_truth_to_draw():
    tank = TankParams()
    sim = _state(true_roll=0.1, true_pitch=0.0, true_yaw=0.5)
    robot = _state()  # a real robot, `boxfish sitl --no-truth` behind the bridge: no true_*
    replayed = _state(true_roll=math.nan, true_pitch=math.nan, true_yaw=math.nan)  # truth columns left empty
    assert has_truth(pose_of(sim, tank))
    assert not has_truth(pose_of(robot, tank))
    assert not has_truth(pose_of(replayed, tank))
    assert ghost_note(False) == NO_TRUTH and "sends no simulator truth" in NO_TRUTH
    assert ghost_note(True) is None
    assert ghost_note(None) is None  # no State yet: nothing to explain


def test_the_seed_note_names_the_default_of_the_run_and_when_there_is_no_interval():
    assert "5 seeds: the default of the quick run" in AnalysisPanel._seeds_note(True)
    assert "20 seeds: the default of the full run" in AnalysisPanel._seeds_note(False)
    assert "7 seeds (the quick run's default is 5)" in AnalysisPanel._seeds_note(True, 7)
    assert "without a 95 % interval" in AnalysisPanel._seeds_note(True, 2)
    assert "interval" not in AnalysisPanel._seeds_note(True, 3)
