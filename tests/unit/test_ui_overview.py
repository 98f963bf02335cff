"""Pure parts of the dashboard's first minute and rendering budget: the tank overview's SVG, the status
words (REPLAY PAUSED), the nudge labels the keys click, the circling start, the pose thresholds and the
low-polygon fish."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from groundstation.ground.telemetry import LinkState, TelemetrySnapshot
from groundstation.ground.ui import assets, lowpoly, page_script
from groundstation.ground.ui.geometry import quat_angle
from groundstation.ground.ui.panels.quick import nudge_of
from groundstation.ground.ui.panels.status import banner_html, banner_state, page_title, status_html
from groundstation.ground.ui.tankview import Fish, PositionSource, fish_of, position_source, render, side_view, top_view
from groundstation.infra.protocol import ReplayStatus, State
from groundstation.vehicle.sim_node import circling_start
from sim.frames import euler_to_quat
from sim.params import TankParams

TANK = TankParams()


def _snap(**kw) -> TelemetrySnapshot:
    base = dict(vid="replay1", source="replay", alive=True, link=LinkState.OK, lost=False, age_s=0.1, rate_hz=50.0,
                latency_ms=1.0, received=10, dropped=0, rejected_here=0, rejected_vehicle=0, failsafe=False,
                flags=0, mode="idle", last_cmd_from="", owners=(), duplicate=False, host="", state=None)
    base.update(kw)
    return TelemetrySnapshot(**base)


def _replay(playing: bool, finished: bool = False) -> ReplayStatus:
    return ReplayStatus(position_s=3.0, duration_s=10.0, playing=playing, speed=1.0, finished=finished,
                        file="run.mcap", messages_sent=5)


def test_top_and_side_view_place_the_fish_and_the_trail_in_world_cm():
    trail = [(0.5, 0.25, 0.5), (0.6, 0.3, 0.45), (0.7, 0.35, 0.4)]
    fish = Fish("boxfish1", 0.7, 0.35, 0.4, yaw=math.radians(90.0), yaw_ref=0.0)
    top = top_view(TANK, trail, fish)
    assert 'data-view="top"' in top and "50.0,25.0 60.0,30.0 70.0,35.0" in top  # x, y in cm
    assert 'translate(70.0 35.0) rotate(90.0)' in top  # heading +90 deg: pointing along +y (down)
    assert 'data-setpoint="heading"' in top
    side = side_view(TANK, trail, fish)
    assert 'data-view="side"' in side and "50.0,50.0 60.0,45.0 70.0,40.0" in side  # x, depth in cm
    # The view boxes are the tank's footprint and its long side, with a margin.
    assert re.search(r'viewBox="-4 -4 208 108"', top) and re.search(r'viewBox="-4 -4 208 108"', side)


def test_overview_without_a_position_and_with_other_vehicles():
    html = render(TANK, [], None)
    assert "Tank (top view)" in html and "Depth (side view)" in html
    assert "position: none (vehicle sends no position)" in html and 'data-position-source="none"' in html
    assert "<polyline" not in html
    # A trail left from before the position stopped is not drawn: no stale track, no fish.
    stale = render(TANK, [(0.5, 0.25, 0.5), (0.6, 0.3, 0.45)], None)
    assert "<polyline" not in stale and "translate(" not in stale and 'viewBox="-4 -4 208 108"' in stale
    other = Fish("boxfish2", 1.5, 0.5, 0.5, yaw=0.0)
    html2 = render(TANK, [], Fish("boxfish1", 1.0, 0.5, 0.5, yaw=0.0), [other])
    assert "boxfish2" in html2 and "other vehicles labelled" in html2
    assert 'data-setpoint="heading"' not in html2  # no heading setpoint to draw


def _state(**kw) -> State:
    return State(vid="boxfish1", source=kw.pop("source", "sim"), seq=1, t=1.0, stamp_ns=1, mode="loops", **kw)


def test_the_caption_says_where_the_position_comes_from():
    sim = _state(x=0.6, y=0.57, z=0.5, true_roll=0.1, true_pitch=0.0, true_yaw=1.0)
    assert position_source(sim) is PositionSource.TRUTH
    html = render(TANK, [], fish_of(sim))
    assert "position: simulator truth · x 0.60 m, y 0.57 m · depth 0.50 m" in html
    assert 'data-position-source="truth"' in html
    robot = _state(source="mavlink")  # an IMU-only robot (or `boxfish sitl --no-truth`): no position, no truth
    assert position_source(robot) is PositionSource.NONE and fish_of(robot) is None
    assert position_source(None) is PositionSource.NONE
    reported = _state(source="mavlink", x=1.0, y=0.5, z=0.4)  # a position without simulator truth
    assert position_source(reported) is PositionSource.VEHICLE
    assert "position: reported by the vehicle" in render(TANK, [], fish_of(reported))


def test_a_paused_replay_reads_replay_paused_not_link_lost():
    lost = _snap(lost=True, link=LinkState.STALE, age_s=3.0)
    assert banner_state(lost) == "lost"
    assert banner_state(lost, _replay(playing=True)) == "lost"  # playing but silent: lost after all
    assert banner_state(lost, _replay(playing=False)) == "replay_paused"
    assert banner_state(lost, _replay(playing=False, finished=True)) == "replay_finished"
    card = status_html(lost, _replay(playing=False))
    assert 'data-link="replay_paused"' in card and "REPLAY PAUSED" in card and "LINK LOST" not in card
    assert "REPLAY PAUSED" in banner_html("replay_paused", "replay1", 3.0)
    assert page_title(lost, _replay(playing=False)) == "replay1 · REPLAY PAUSED · Boxfish ground station"
    assert page_title(_snap(source="sim", vid="boxfish1")) == "boxfish1 · LINK OK · Boxfish ground station"
    assert assets.css("banner", "replay").startswith("#")


def test_the_nudge_buttons_are_the_keys_labels():
    for key, label in page_script.NUDGES.items():
        axis, step = nudge_of(label)
        assert axis == ("roll" if key.startswith("Shift+") else "yaw")
        want = page_script.NUDGE_ROLL_DEG if axis == "roll" else page_script.NUDGE_YAW_DEG
        assert step == (want if key.endswith("Right") else -want)
    assert nudge_of("STOP") is None
    js = page_script.script(("uuid-1", "Light (2 Hz)"))
    assert page_script.STOP_LABEL in js and '"uuid-1"' in js and "fixedDpr" in js


def test_circling_start_centres_the_loop_in_the_tank():
    st = circling_start(TANK)
    assert st.mode == "loops" and st.attitude == (1.0, 0.0, 0.0, 0.0)
    x, y, z = st.position
    radius = TANK.width / 2 - y
    assert radius == pytest.approx(0.08 / 0.3)
    assert z == pytest.approx(TANK.depth / 2) and x == pytest.approx(TANK.length / 2 - 0.1)
    # The circle (centre on the tank's centre line) clears every wall by more than 0.2 m.
    assert min(TANK.width / 2 - radius, TANK.length / 2 - radius) > 0.2


def test_pose_threshold_angle():
    a = euler_to_quat(0.1, 0.0, 0.0)
    b = euler_to_quat(0.1 + math.radians(0.5), 0.0, 0.0)
    assert quat_angle(a, b) == pytest.approx(math.radians(0.5), abs=1e-9)
    assert quat_angle(a, tuple(-q for q in a)) == pytest.approx(0.0, abs=1e-6)  # q and -q: the same attitude
    assert math.isnan(quat_angle(a, (math.nan,) * 4))


def test_the_light_fish_has_about_the_budgeted_triangles_and_keeps_its_size():
    full, light = assets.boxfish(), assets.boxfish_light()
    _, v_full, _, f_full = lowpoly.read_glb(full.body_glb)
    _, v_light, col, f_light = lowpoly.read_glb(light.body_glb)
    assert len(f_full) > 10_000
    assert 0.8 * assets.BODY_FACES <= len(f_light) <= 1.05 * assets.BODY_FACES  # decimate: within 5 %
    ext_full = v_full.max(axis=0) - v_full.min(axis=0)
    ext_light = v_light.max(axis=0) - v_light.min(axis=0)
    assert np.allclose(ext_light, ext_full, rtol=0.1)
    assert f_light.max() < len(v_light) and np.all((col >= 0) & (col <= 1))
    assert 0.8 * assets.GHOST_FACES <= len(light.ghost_faces) <= 1.05 * assets.GHOST_FACES
    material, *_ = lowpoly.read_glb(light.fin_port.glb)
    assert material.get("alphaMode", "OPAQUE") == "OPAQUE"
