"""Tune and Fleet tabs driven through their GUI handles (as a browser click would), against real
simulated vehicles on real zenoh (loopback), with a separate peer observing the bus.

Tune: the vehicle sits on the holder (tethered), as the paper's identification did (see test_tune.py).
Fleet: two vehicles fish1/fish2 and a second, dashboard-less ground station sending a setpoint.
"""

from __future__ import annotations

import contextlib
import math
import threading
from collections.abc import Callable, Iterator

import pytest

from groundstation.ground.ui.dashboard import Dashboard, UiConfig
from groundstation.infra import protocol
from groundstation.infra.bus import Bus, BusConfig, open_session, wait_for
from groundstation.infra.protocol import Flags, ParamValue
from groundstation.vehicle.sim_node import SimNode
from sim.control import DEFAULT_KD, DEFAULT_KP
from sim.params import neutral
from sim.vehicle import Vehicle, VehicleConfig
from tests.support.ports import free_port

GS = "gs-tunefleet"
SPEED = 4.0


class Watch:
    """A separate peer: setpoints sent to any vehicle, the latest State per vehicle, parameter reads."""

    def __init__(self, endpoint: str) -> None:
        self.bus: Bus = open_session(BusConfig(connect=(endpoint,)))
        self.lock = threading.Lock()
        self.setpoints: list[tuple[str, protocol.Setpoint]] = []
        self.states: dict[str, protocol.State] = {}
        self.bus.subscribe("boxfish/*/cmd/setpoint", protocol.Setpoint, self._sp)
        self.bus.subscribe(protocol.STATE_SELECTOR, protocol.State, self._st)

    def _sp(self, m: protocol.Setpoint, key: str) -> None:
        with self.lock:
            self.setpoints.append((key, m))

    def _st(self, m: protocol.State, key: str) -> None:
        with self.lock:
            self.states[m.vid] = m

    def state(self, vid: str) -> protocol.State | None:
        with self.lock:
            return self.states.get(vid)

    def sent_to(self, vid: str, gs_id: str | None = None) -> list[protocol.Setpoint]:
        with self.lock:
            return [m for k, m in self.setpoints if k == protocol.setpoint_key(vid)
                    and (gs_id is None or m.gs_id == gs_id)]

    def param(self, vid: str, name: str) -> float:
        (reply,) = self.bus.get(protocol.param_key(vid, name), timeout=3.0)
        return reply.decode(ParamValue).value


# ----------------------------------------------------------------------------------------------------
# Tune


@contextlib.contextmanager
def dashboard_on(vid: str, make_node: Callable[[Bus], SimNode]) -> Iterator[tuple[Dashboard, Watch, SimNode]]:
    """A dashboard and a watching peer on one simulated vehicle, its start-up calibration over."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = open_session(BusConfig(listen=(endpoint,)))
    node = dash = watch = None
    try:
        node = make_node(bus).start()
        watch = Watch(endpoint)
        dash = Dashboard(bus, GS, UiConfig(port=free_port())).start()
        assert wait_for(lambda: dash.selection.vid == vid, 20.0)
        assert wait_for(lambda: (s := watch.state(vid)) is not None and not s.flags & Flags.CALIBRATING, 30.0)
        yield dash, watch, node
    finally:
        if dash is not None:
            dash.stop()
        if node is not None:
            node.stop()
        if watch is not None:
            watch.bus.close()
        bus.close()


@pytest.fixture(scope="module")
def tune_rig() -> Iterator[tuple[Dashboard, Watch, SimNode]]:
    with dashboard_on("tunefish", lambda bus: SimNode(
            bus, "tunefish", Vehicle(neutral(), VehicleConfig(seed=0, tethered=True)), speed=SPEED)) as rig:
        yield rig


def test_tune_identify_apply_undo(tune_rig):
    dash, watch, _node = tune_rig
    panel = dash.extra["Auto-tune"]
    poor = DEFAULT_KP / 2.0
    assert dash.tuning.set_now("ROLL_KP", poor).value == pytest.approx(poor)
    before = {"ROLL_KP": watch.param("tunefish", "ROLL_KP"), "ROLL_KD": watch.param("tunefish", "ROLL_KD")}
    assert before["ROLL_KP"] == pytest.approx(poor) and before["ROLL_KD"] == pytest.approx(DEFAULT_KD)

    panel.duration.value = 14.0
    panel.identify_btn.value = True  # a click
    assert wait_for(lambda: panel.running, 5.0)
    # the excitation goes out from the dashboard's ground-station id
    assert wait_for(lambda: any(sp.excitation_sigma > 0 for sp in watch.sent_to("tunefish", GS)), 10.0)
    assert wait_for(lambda: not panel.running, 60.0)
    assert panel.last_error == ""
    ident = panel._ident["tunefish"]
    assert 15.0 < ident.k < 28.0 and 1.0 < ident.a < 3.0, ident.to_dict(samples=False)
    assert "fit" in panel.result.content and f"{ident.k:.3f}" in panel.result.content
    assert wait_for(lambda: "tunefish" in panel._proposal and not panel.apply_btn.disabled, 10.0)
    prop = panel._proposal["tunefish"]
    assert prop.current_kp == pytest.approx(poor)
    assert abs(prop.phase_margin_deg - 45.0) < 1.0
    assert f"{prop.kp:.4f}" in panel.proposal_html.content

    panel.apply_btn.value = True
    # the panel sets ROLL_KP, then ROLL_KD, each confirmed: wait for both, not for the first
    assert wait_for(lambda: abs(watch.param("tunefish", "ROLL_KP") - prop.kp) < 1e-9
                    and abs(watch.param("tunefish", "ROLL_KD") - prop.kd) < 1e-9, 10.0)
    assert wait_for(lambda: "confirmed" in panel.applied_html.content and not panel.undo_btn.disabled, 5.0)
    assert panel.last_confirmed == {"ROLL_KP": pytest.approx(prop.kp), "ROLL_KD": pytest.approx(prop.kd)}

    panel.undo_btn.value = True
    assert wait_for(lambda: abs(watch.param("tunefish", "ROLL_KP") - before["ROLL_KP"]) < 1e-9
                    and abs(watch.param("tunefish", "ROLL_KD") - before["ROLL_KD"]) < 1e-9, 10.0)
    assert wait_for(lambda: panel.history_html.content.count("<tr>") == 2, 5.0)  # apply, undo rows


def test_tune_abort_leaves_the_vehicle_idle_and_restores_gains(tune_rig):
    """The operator's roll hold before the run is not restored after an abort: the vehicle is left idle,
    and the tab says it is upright again (the same Tuner.safe_stop as `boxfish tune`)."""
    dash, watch, _node = tune_rig
    panel = dash.extra["Auto-tune"]
    dash.control.roll.value = 10.0  # the operator's roll hold at 10 deg
    assert wait_for(lambda: (s := watch.state("tunefish")).mode == "roll_hold"
                    and abs(s.roll_ref - math.radians(10.0)) < 1e-6, 10.0)
    gains = {n: watch.param("tunefish", n) for n in ("ROLL_KP", "ROLL_KD")}
    panel.duration.value = 60.0
    panel.identify_btn.value = True
    assert wait_for(lambda: (s := watch.state("tunefish")).u_exc != 0.0 and abs(s.roll_ref) < 1e-6, 15.0)
    panel.abort_btn.value = True
    assert wait_for(lambda: not panel.running, 10.0)
    assert "aborted by the operator" in panel.last_error
    assert "aborted by the operator" in panel.progress_text.content
    assert "idle and upright" in panel.last_error, panel.last_error
    s = watch.state("tunefish")
    assert s is not None and s.mode == "idle" and s.u_exc == 0.0 and s.u == 0.0, s
    assert {n: watch.param("tunefish", n) for n in gains} == gains


@pytest.fixture(scope="module")
def free_rig() -> Iterator[tuple[Dashboard, Watch]]:
    """The dashboard's default fish: free_swimming, not on the holder (its info says tethered: no)."""
    with dashboard_on("freefish", lambda bus: SimNode(bus, "freefish", seed=0, speed=2.0)) as (dash, watch, _node):
        yield dash, watch


def test_tune_on_a_free_swimming_fish_asks_first_and_an_abort_leaves_it_idle(free_rig):
    dash, watch = free_rig
    panel = dash.extra["Auto-tune"]
    panel.duration.value = 60.0
    panel.identify_btn.value = True
    assert wait_for(lambda: panel.needs_confirm == "freefish", 10.0)
    assert panel.confirm_btn.visible and not panel.running
    assert "not on the holder" in panel.confirm_html.content and "tumble" in panel.confirm_html.content
    assert not any(sp.excitation_sigma > 0 for sp in watch.sent_to("freefish", GS))  # nothing was sent

    panel.confirm_btn.value = True  # the operator confirms the free-swimming run
    assert wait_for(lambda: any(sp.excitation_sigma > 0 for sp in watch.sent_to("freefish", GS)), 10.0)
    assert not panel.confirm_btn.visible and panel.needs_confirm is None
    assert wait_for(lambda: (st := watch.state("freefish")) is not None and st.u_exc != 0.0, 10.0)
    panel.abort_btn.value = True
    assert wait_for(lambda: not panel.running, 20.0)
    assert "aborted by the operator" in panel.last_error and "idle and upright" in panel.last_error, \
        panel.last_error
    s = watch.state("freefish")
    assert s is not None and s.mode == "idle" and s.u_exc == 0.0
    sent = watch.sent_to("freefish", GS)
    assert sent[-1].mode == "idle" and sent[-1].excitation_sigma == 0.0


# ----------------------------------------------------------------------------------------------------
# Fleet


@pytest.fixture(scope="module")
def fleet_rig() -> Iterator[tuple[Dashboard, Watch, str]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = open_session(BusConfig(listen=(endpoint,)))
    remote = open_session(BusConfig(connect=(endpoint,)))
    nodes: list[SimNode] = []
    dash = watch = None
    try:
        nodes.append(SimNode(bus, "fish1", seed=1).start())
        nodes.append(SimNode(remote, "fish2", seed=2).start())  # a vehicle elsewhere on the network
        watch = Watch(endpoint)
        dash = Dashboard(bus, GS, UiConfig(port=free_port())).start()
        assert wait_for(lambda: set(dash.fleet.alive_vids()) >= {"fish1", "fish2"}, 30.0), dash.fleet.vids()
        assert wait_for(lambda: all(dash.fleet.get(v).latest is not None for v in ("fish1", "fish2")), 30.0)
        yield dash, watch, endpoint
    finally:
        if dash is not None:
            dash.stop()
        for n in nodes:
            n.stop()
        if watch is not None:
            watch.bus.close()
        remote.close()
        bus.close()


def _row(panel, vid: str) -> dict:
    (row,) = [r for r in panel.table_rows() if r["vid"] == vid]
    return row


def test_fleet_lists_selects_and_commands_follow(fleet_rig):
    dash, watch, _ = fleet_rig
    panel = dash.extra["Fleet"]
    assert {"fish1", "fish2"} <= set(panel.picker.options)
    assert wait_for(lambda: "fish1" in panel.table.content and "fish2" in panel.table.content, 5.0)
    for vid in ("fish1", "fish2"):
        row = _row(panel, vid)
        assert row["source"] == "sim" and row["link"] == "OK" and row["rate_hz"] > 5.0, row

    panel.picker.value = "fish2"  # the operator picks fish2 in the Fleet tab
    assert dash.selection.vid == "fish2"
    assert dash.link_panel.picker.value == "fish2"  # every panel follows
    assert _row(panel, "fish2")["selected"] and not _row(panel, "fish1")["selected"]
    n1 = len(watch.sent_to("fish1"))
    dash.control.roll.value = 20.0  # Control tab
    assert wait_for(lambda: any(sp.roll_ref == pytest.approx(math.radians(20.0))
                                for sp in watch.sent_to("fish2", GS)), 5.0)
    assert len(watch.sent_to("fish1")) == n1  # nothing went to fish1
    assert wait_for(lambda: _row(panel, "fish2")["last_cmd_from"] == GS, 5.0)
    assert wait_for(lambda: "<b>you</b>" in panel.table.content, 5.0)

    # fish1 is not selected: it is drawn as a marker at its reported position; fish2 (selected) is not.
    def marker_at_fish1() -> bool:
        m = panel.markers.get("fish1")
        s = dash.fleet.get("fish1").latest
        return m is not None and math.dist(tuple(m.position), (s.x, s.y, s.z)) < 0.05

    assert wait_for(marker_at_fish1, 5.0)
    assert "fish2" not in panel.markers
    panel.picker.value = "fish1"
    assert wait_for(lambda: "fish2" in panel.markers and "fish1" not in panel.markers, 5.0)
    panel.picker.value = "fish2"


def test_fleet_shows_another_ground_stations_setpoint(fleet_rig):
    dash, _watch, endpoint = fleet_rig
    panel = dash.extra["Fleet"]
    other = open_session(BusConfig(connect=(endpoint,)))
    try:
        other.announce_ground_station("gs-other")
        sp = protocol.Setpoint(gs_id="gs-other", mode="roll_hold", roll_ref=math.radians(5.0), seq=1)
        assert wait_for(lambda: (other.put(protocol.setpoint_key("fish1"), sp) or True)
                        and _row(panel, "fish1")["last_cmd_from"] == "gs-other", 10.0)
        assert wait_for(lambda: "gs-other" in panel.table.content, 5.0)
        assert _row(panel, "fish2")["last_cmd_from"] != "gs-other"
    finally:
        other.close()
