"""Drive the dashboard's GUI handles from Python and check what reaches the bus (real zenoh on
loopback, real simulated vehicles, a second session observing the traffic as any peer would)."""

from __future__ import annotations

import math
import threading
import time
from dataclasses import replace

import pytest

from groundstation.ground.ui.dashboard import Dashboard, UiConfig, pose_of
from groundstation.ground.ui.panels.control import MODE_LABELS
from groundstation.ground.ui.panels.simtab import PRESET_LABELS
from groundstation.infra import protocol
from groundstation.infra.bus import BusConfig, open_session, wait_for
from groundstation.infra.protocol import Flags, ParamValue, SimCommand, State
from groundstation.vehicle.sim_node import SimNode
from sim.params import TankParams, free_swimming
from sim.vehicle import Vehicle, VehicleConfig
from tests.support.ports import free_port

GS = "gs-uitest"
OTHER_TANK = TankParams(length=3.0, width=1.5, depth=1.2)


class Observer:
    """A separate peer recording every command sent to any vehicle."""

    def __init__(self, endpoint: str) -> None:
        self.bus = open_session(BusConfig(connect=(endpoint,)))
        self.lock = threading.Lock()
        self.setpoints: list[tuple[str, protocol.Setpoint]] = []
        self.sim: list[tuple[str, SimCommand]] = []
        self.states: dict[str, State] = {}
        self.bus.subscribe("boxfish/*/cmd/setpoint", protocol.Setpoint, self._sp)
        self.bus.subscribe("boxfish/*/cmd/sim", SimCommand, self._sim)
        self.bus.subscribe(protocol.STATE_SELECTOR, State, self._state)

    def _sp(self, m: protocol.Setpoint, key: str) -> None:
        with self.lock:
            self.setpoints.append((key, m))

    def _sim(self, m: SimCommand, key: str) -> None:
        with self.lock:
            self.sim.append((key, m))

    def _state(self, m: State, key: str) -> None:
        with self.lock:
            self.states[m.vid] = m

    def last_setpoint(self, vid: str) -> protocol.Setpoint | None:
        with self.lock:
            got = [m for k, m in self.setpoints if k == protocol.setpoint_key(vid)]
        return got[-1] if got else None

    def count(self, vid: str) -> int:
        with self.lock:
            return sum(1 for k, _ in self.setpoints if k == protocol.setpoint_key(vid))

    def param(self, vid: str, name: str) -> float:
        (reply,) = self.bus.get(protocol.param_key(vid, name), timeout=2.0)
        return reply.decode(ParamValue).value


@pytest.fixture(scope="module")
def rig():
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    bus = open_session(BusConfig(listen=(endpoint,)))
    remote = open_session(BusConfig(connect=(endpoint,)))
    nodes: list[SimNode] = []
    dash = None
    obs = None
    try:
        nodes.append(SimNode(bus, "boxfish1", seed=1).start())  # the in-process simulator, as `boxfish ui`
        # a vehicle elsewhere on the network, in a tank of its own
        other = Vehicle(replace(free_swimming(), tank=OTHER_TANK), VehicleConfig(seed=2))
        nodes.append(SimNode(remote, "boxfish2", vehicle=other).start())
        obs = Observer(endpoint)
        dash = Dashboard(bus, GS, UiConfig(port=free_port())).start()
        assert wait_for(lambda: set(dash.fleet.alive_vids()) >= {"boxfish1", "boxfish2"}, 30.0), dash.fleet.vids()
        assert wait_for(lambda: dash.fleet.get("boxfish1").latest is not None, 30.0)
        yield dash, obs, endpoint
    finally:
        if dash is not None:
            dash.stop()
        for n in nodes:
            n.stop()
        if obs is not None:
            obs.bus.close()
        remote.close()
        bus.close()


def select(dash: Dashboard, vid: str) -> None:
    dash.link_panel.picker.value = vid  # as an operator picking from the Vehicle list
    assert dash.selection.vid == vid


def test_vehicles_discovered_and_listed(rig):
    dash, _obs, _ = rig
    assert {"boxfish1", "boxfish2"} <= set(dash.link_panel.picker.options)
    assert dash.selection.vid in ("boxfish1", "boxfish2")


def test_roll_slider_reaches_the_selected_vehicle_and_it_rolls(rig):
    dash, obs, _ = rig
    select(dash, "boxfish1")
    n2 = obs.count("boxfish2")
    dash.control.roll.value = 30.0
    assert wait_for(lambda: (sp := obs.last_setpoint("boxfish1")) is not None
                    and sp.roll_ref == pytest.approx(math.radians(30.0)), 5.0)
    sp = obs.last_setpoint("boxfish1")
    assert sp.mode == "roll_hold" and sp.gs_id == GS
    assert dash.control.mode.value == MODE_LABELS["roll_hold"]  # the slider selected Roll hold
    assert obs.count("boxfish2") == n2  # nothing to the other vehicle
    # The vehicle acts on it: its telemetry reports the reference and the (estimated) roll follows.
    assert wait_for(lambda: (s := dash.fleet.get("boxfish1").latest).mode == "roll_hold"
                    and abs(s.roll_ref - math.radians(30.0)) < 1e-6, 5.0)
    assert wait_for(lambda: dash.fleet.get("boxfish1").latest.roll > math.radians(20.0), 20.0)
    # ... and so does the 3D fish (the pose the scene draws carries the estimated attitude, at the vehicle's
    # place; the nodes themselves live in each browser's scene: tests/integration/browser/).
    assert wait_for(lambda: abs(_roll_of(dash.scene.pose.est_quat)) > math.radians(20.0), 5.0)
    first = dash.fleet.get("boxfish1").latest
    p0 = (first.x, first.y, first.z)

    def drawn_where_it_is() -> bool:
        s = dash.fleet.get("boxfish1").latest
        here = (s.x, s.y, s.z)
        return math.dist(here, p0) > 0.05 and math.dist(tuple(dash.scene.pose.position), here) < 0.03

    assert wait_for(drawn_where_it_is, 20.0), (tuple(dash.scene.pose.position), p0)


def _roll_of(q) -> float:
    from sim.frames import quat_to_euler

    return quat_to_euler(*map(float, q))[0]


def test_commands_follow_the_selection(rig):
    dash, obs, _ = rig
    select(dash, "boxfish2")
    n1 = obs.count("boxfish1")
    dash.control.yaw.value = 45.0
    assert wait_for(lambda: (sp := obs.last_setpoint("boxfish2")) is not None and sp.mode == "yaw_hold"
                    and sp.yaw_ref == pytest.approx(math.radians(45.0)), 5.0)
    assert obs.count("boxfish1") == n1
    dash.quick.stop.value = True  # STOP button (main panel)
    assert wait_for(lambda: obs.last_setpoint("boxfish2").mode == "idle", 5.0)
    select(dash, "boxfish1")


def test_the_scene_draws_the_selected_vehicles_own_tank(rig):
    dash, _obs, _ = rig
    select(dash, "boxfish2")
    assert wait_for(lambda: dash.scene.tank == OTHER_TANK, 10.0), dash.scene.tank
    info = dash.vehicle_info
    assert info is not None and info.source == "sim" and info.preset == "free_swimming"
    assert info.tank == (3.0, 1.5, 1.2) and info.imu_hz == 200.0 and info.firmware.startswith("boxfish-sim")
    select(dash, "boxfish1")
    assert wait_for(lambda: dash.scene.tank == TankParams(), 10.0), dash.scene.tank


def test_sine_and_sysid_controls(rig):
    dash, obs, _ = rig
    select(dash, "boxfish1")
    dash.control.sine_freq.value = 0.5
    assert wait_for(lambda: obs.last_setpoint("boxfish1").sine_freq == pytest.approx(0.5), 5.0)
    assert obs.last_setpoint("boxfish1").mode == "roll_sine"
    dash.control.sysid_sigma.value = 0.2  # sent at once, in the mode it flies (roll_sine)
    assert wait_for(lambda: obs.last_setpoint("boxfish1").sysid_sigma == pytest.approx(0.2), 5.0)
    sent = obs.count("boxfish1")
    # boxfish1 swims free (it does not report the holder): the excitation waits for the operator's confirm
    dash.control.mode.value = MODE_LABELS["sysid"]
    assert wait_for(lambda: dash.control.free_btn.visible, 5.0)
    assert "not on the holder" in dash.control.free_note.content
    assert dash.control.mode.value == MODE_LABELS["roll_sine"]  # the list still says what the fish does
    time.sleep(0.5)
    assert obs.last_setpoint("boxfish1").mode == "roll_sine" and obs.count("boxfish1") == sent
    dash.control.confirm_free()  # the "Start excitation free-swimming" button
    assert wait_for(lambda: obs.last_setpoint("boxfish1").mode == "sysid", 5.0)
    assert obs.last_setpoint("boxfish1").sysid_sigma == pytest.approx(0.2)
    assert not dash.control.free_btn.visible
    dash.control.mode.value = MODE_LABELS["idle"]


def test_tuning_writes_the_parameter_and_shows_the_confirmed_value(rig):
    dash, obs, _ = rig
    select(dash, "boxfish1")
    tuning = dash.tuning
    assert wait_for(lambda: not tuning.sliders["ROLL_KD"].disabled, 10.0)
    assert tuning.sliders["ROLL_KD"].max == pytest.approx(2.0)  # range from the vehicle's ParamValue
    pm_before = tuning.prediction_figures["pm"]
    kd = round(float(tuning.sliders["ROLL_KD"].value) + 0.08, 3)
    tuning.sliders["ROLL_KD"].value = kd
    assert wait_for(lambda: tuning.confirmed("ROLL_KD") == pytest.approx(kd), 5.0)
    assert obs.param("boxfish1", "ROLL_KD") == pytest.approx(kd)  # really on the vehicle
    # more D: more phase margin (the prediction is recomputed off the UI thread: wait for it)
    assert wait_for(lambda: tuning.prediction_figures["pm"] > pm_before + 3.0, 5.0), tuning.prediction_figures
    assert f"{kd:.4g}" in tuning.table.content and "&#10003;" in tuning.table.content
    # Roll saturation is shown in degrees but written in radians.
    tuning.sliders["ROLL_SAT"].value = 45.0
    assert wait_for(lambda: tuning.confirmed("ROLL_SAT") == pytest.approx(math.radians(45.0)), 5.0)


def test_refused_parameter_is_reported_and_nothing_changes(rig):
    dash, obs, _ = rig
    select(dash, "boxfish1")
    before = obs.param("boxfish1", "ROLL_KP")
    result = dash.tuning.set_now("ROLL_KP", 99.0)
    assert result.value is None and "outside" in result.error
    assert obs.param("boxfish1", "ROLL_KP") == pytest.approx(before)
    assert "&#10007;" in dash.tuning.table.content


def test_sim_tab_sends_sim_commands_to_the_selected_vehicle(rig):
    dash, obs, _ = rig
    select(dash, "boxfish1")
    sim = dash.sim
    assert wait_for(lambda: not sim.kick.disabled, 5.0)  # the source is the simulator
    sim.kick_size.value = 90.0
    sim.kick.value = True
    sim.speed.value = 2.0
    sim.aoa.value = 75.0
    sim.preset.value = "Bottom-heavy (z_b = 1 mm)"

    def got(action: str) -> SimCommand | None:
        with obs.lock:
            c = [m for k, m in obs.sim if k == protocol.sim_cmd_key("boxfish1") and m.action == action]
        return c[-1] if c else None

    assert wait_for(lambda: all(got(a) for a in ("kick", "speed", "aoa", "preset")), 5.0)
    assert got("kick").value == pytest.approx(math.radians(90.0))
    assert got("speed").value == pytest.approx(2.0) and got("preset").preset == "bottom_heavy"
    assert "55" in sim.preset_note.content  # says how far a bottom-heavy fish can roll
    # The vehicle's FIN_AOA follows and the 3D fins are drawn with it.
    assert wait_for(lambda: obs.param("boxfish1", "FIN_AOA") == pytest.approx(math.radians(75.0)), 5.0)
    assert wait_for(lambda: dash.scene._aoa == pytest.approx(math.radians(75.0)), 5.0)
    sim.pause.value = True
    assert wait_for(lambda: dash.fleet.get("boxfish1").latest.flags & Flags.PAUSED, 5.0)
    assert wait_for(lambda: sim.resume.visible and not sim.pause.visible, 5.0)
    sim.resume.value = True
    sim.speed.value = 1.0
    sim.preset.value = PRESET_LABELS["neutral"]
    assert wait_for(lambda: not dash.fleet.get("boxfish1").latest.flags & Flags.PAUSED, 5.0)


class FakeVehicle:
    """A vehicle that publishes States we write by hand (hung, failsafe, garbage) on its own session."""

    def __init__(self, endpoint: str, vid: str) -> None:
        self.bus = open_session(BusConfig(connect=(endpoint,)))
        self.vid = vid
        self.token = self.bus.declare_token(protocol.vehicle_alive_key(vid))
        self.pub = self.bus.publisher(protocol.state_key(vid))
        self.seq = 0

    def send(self, flags: int = 0, **kw: object) -> None:
        self.pub.put(State(vid=self.vid, source="mavlink", seq=self.seq, t=self.seq * 0.02, stamp_ns=time.time_ns(),
                           mode="roll_hold", flags=flags, **kw))
        self.seq += 1

    def close(self) -> None:
        self.bus.close()


def test_link_lost_banner_within_1_5_s_and_failsafe_banner(rig):
    dash, _obs, endpoint = rig
    fake = FakeVehicle(endpoint, "hungfish")
    try:
        assert wait_for(lambda: "hungfish" in dash.fleet.alive_vids(), 10.0)
        select(dash, "hungfish")
        for _ in range(40):
            fake.send()
            time.sleep(0.02)
        assert wait_for(lambda: not dash.link_panel.banner_panel.visible, 3.0)
        assert "LINK OK" in dash.link_panel.status.content and "MAVLINK" in dash.link_panel.status.content
        assert wait_for(lambda: dash.sim.kick.disabled, 3.0)  # not a simulator: sim commands disabled
        t_silent = time.monotonic()  # the vehicle hangs: token still there, no telemetry
        assert wait_for(lambda: dash.link_panel.banner_panel.visible, 3.0)
        elapsed = time.monotonic() - t_silent
        assert "LINK LOST" in dash.link_panel.banner.content
        assert elapsed <= 1.5, f"LINK LOST banner after {elapsed:.2f} s"
        fake.send(flags=int(Flags.FAILSAFE))
        assert wait_for(lambda: "FAILSAFE" in dash.link_panel.banner.content, 3.0)
        for _ in range(3):
            fake.send()
        assert wait_for(lambda: not dash.link_panel.banner_panel.visible, 3.0)
        # Garbage on the state key is counted as rejected and never shown.
        fake.bus.put_raw(protocol.state_key("hungfish"), b"\x93not a state")
        assert wait_for(lambda: dash.fleet.get("hungfish").snapshot().rejected_here == 1, 3.0)
    finally:
        fake.close()
        select(dash, "boxfish1")


def test_pose_of_uses_estimate_and_truth():
    tank = TankParams()
    s = State(vid="b", source="mavlink", seq=0, t=0.0, stamp_ns=1, mode="idle", roll=0.3)
    pose = pose_of(s, tank)
    assert pose.true_quat is None and pose.position == (tank.length / 2, tank.width / 2, tank.depth / 2)
    assert _roll_of(pose.est_quat) == pytest.approx(0.3)
    s2 = State(vid="b", source="sim", seq=0, t=0.0, stamp_ns=1, mode="idle", roll=0.3, true_roll=0.25,
               true_pitch=0.0, true_yaw=0.0, x=1.0, y=0.4, z=0.2)
    pose2 = pose_of(s2, tank)
    assert pose2.position == (1.0, 0.4, 0.2) and _roll_of(pose2.true_quat) == pytest.approx(0.25)


def test_later_tabs_plug_in_and_share_the_selection(rig):
    dash, _obs, _ = rig
    seen = []
    handle = dash.add_tab("Extra", lambda ctx: (seen.append(ctx.selection), ctx.server.gui.add_markdown("extra"))[1])
    assert seen == [dash.selection] and handle.content == "extra"
