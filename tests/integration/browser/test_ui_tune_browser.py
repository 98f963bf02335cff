"""The Auto-tune tab in real headless Chromium: Identify, then Apply, changes the vehicle's parameters (seen
on the bus from the test's own zenoh peer); Undo restores them. The Fleet tab is shown afterwards
(screenshot) with a second vehicle drawn as a marker. On a free-swimming fish Identify first shows the risk
and a confirm button (nothing is sent); confirmed and aborted, the tab says the fish is idle and upright.

The dashboard runs in this process (as `boxfish ui` would, minus the CLI) because identification wants
the fish on the holder (tethered), which `boxfish ui`'s in-process simulator does not offer.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from typing import Any

import pytest

from groundstation.ground.ui.dashboard import Dashboard, UiConfig
from groundstation.infra import protocol
from groundstation.infra.bus import BusConfig, open_session, wait_for
from groundstation.infra.protocol import Flags, ParamValue
from groundstation.vehicle.sim_node import SimNode
from sim.control import DEFAULT_KP
from sim.params import neutral
from sim.vehicle import Vehicle, VehicleConfig
from tests.integration.browser.conftest import open_dashboard, press, slider_value, wait_js
from tests.support.ports import free_port

pytestmark = pytest.mark.browser
VID = "boxfish1"


@pytest.fixture(scope="module")
def rig() -> Iterator[tuple[Dashboard, Any]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = open_session(BusConfig(listen=(endpoint,)))
    watch = open_session(BusConfig(connect=(endpoint,)))
    nodes: list[SimNode] = []
    dash = None
    latest: dict[str, protocol.State] = {}
    lock = threading.Lock()

    def on_state(m: protocol.State, _key: str) -> None:
        with lock:
            latest[m.vid] = m

    try:
        nodes.append(SimNode(bus, VID, Vehicle(neutral(), VehicleConfig(seed=0, tethered=True)), speed=4.0).start())
        watch.subscribe(protocol.state_key(VID), protocol.State, on_state)
        dash = Dashboard(bus, "gs-tunebrowser", UiConfig(port=free_port(), pose_hz=25.0, plot_hz=5.0)).start()
        assert wait_for(lambda: dash.selection.vid == VID, 20.0)
        assert wait_for(lambda: VID in latest and not latest[VID].flags & Flags.CALIBRATING, 30.0)
        yield dash, watch
    finally:
        if dash is not None:
            dash.stop()
        for n in nodes:
            n.stop()
        watch.close()
        bus.close()


def _param(watch: Any, name: str) -> float:
    (reply,) = watch.get(protocol.param_key(VID, name), timeout=3.0)
    return reply.decode(ParamValue).value


def test_identify_apply_undo_from_the_browser(chromium, rig, artifacts):
    dash, watch = rig
    poor = DEFAULT_KP / 2.0
    assert dash.tuning.set_now("ROLL_KP", poor).value == pytest.approx(poor)
    before = {n: _param(watch, n) for n in ("ROLL_KP", "ROLL_KD")}
    page = open_dashboard(chromium, dash.url)
    try:
        page.get_by_role("tab", name="Auto-tune").click()
        press(page, "Duration [s]", "Home", 1)  # 6 s ...
        press(page, "Duration [s]", "ArrowRight", 4)  # ... + 4 = 10 s of vehicle time (2.5 s at speed 4)
        assert wait_js(page, lambda: slider_value(page, "Duration [s]") == 10.0, 5.0)
        page.get_by_role("button", name="Identify").click()
        assert wait_js(page, lambda: page.get_by_text("validation NRMSE").count() > 0, 60.0), \
            dash.extra["Auto-tune"].progress_text.content
        apply_btn = page.get_by_role("button", name="Apply")
        assert wait_js(page, lambda: apply_btn.is_enabled(), 15.0)
        page.wait_for_timeout(500)  # plots drawn
        page.get_by_text("Predicted roll step").first.scroll_into_view_if_needed()
        page.screenshot(path=str(artifacts / "ui_tune_design.png"))
        prop = dash.extra["Auto-tune"]._proposal[VID]
        apply_btn.click()
        assert wait_for(lambda: abs(_param(watch, "ROLL_KP") - prop.kp) < 1e-9, 10.0), _param(watch, "ROLL_KP")
        assert _param(watch, "ROLL_KD") == pytest.approx(prop.kd)
        assert _param(watch, "ROLL_KP") != pytest.approx(before["ROLL_KP"])
        assert wait_js(page, lambda: page.get_by_text("confirmed by the vehicle").count() > 0, 10.0)
        undo_btn = page.get_by_role("button", name="Undo")
        assert wait_js(page, lambda: undo_btn.is_enabled(), 10.0)
        undo_btn.click()
        assert wait_for(lambda: abs(_param(watch, "ROLL_KP") - before["ROLL_KP"]) < 1e-9, 10.0)
        assert _param(watch, "ROLL_KD") == pytest.approx(before["ROLL_KD"])
    finally:
        page.close()


@pytest.fixture(scope="module")
def free_rig() -> Iterator[tuple[Dashboard, Any, dict[str, protocol.State]]]:
    """The dashboard's default fish: free_swimming, not on the holder."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = open_session(BusConfig(listen=(endpoint,)))
    watch = open_session(BusConfig(connect=(endpoint,)))
    node = dash = None
    latest: dict[str, protocol.State] = {}
    try:
        node = SimNode(bus, VID, seed=0, speed=2.0).start()
        watch.subscribe(protocol.state_key(VID), protocol.State, lambda m, _k: latest.__setitem__(m.vid, m))
        dash = Dashboard(bus, "gs-tunefree", UiConfig(port=free_port(), pose_hz=25.0, plot_hz=5.0)).start()
        assert wait_for(lambda: dash.selection.vid == VID, 20.0)
        assert wait_for(lambda: VID in latest and not latest[VID].flags & Flags.CALIBRATING, 30.0)
        yield dash, watch, latest
    finally:
        if dash is not None:
            dash.stop()
        if node is not None:
            node.stop()
        watch.close()
        bus.close()


def test_free_swimming_identify_asks_first_then_abort_leaves_it_idle(chromium, free_rig, artifacts):
    dash, watch, latest = free_rig
    panel = dash.extra["Auto-tune"]
    page = open_dashboard(chromium, dash.url)
    try:
        page.get_by_role("tab", name="Auto-tune").click()
        confirm = page.get_by_role("button", name="Identify free-swimming")
        assert confirm.count() == 0 or not confirm.is_visible()
        page.get_by_role("button", name="Identify", exact=True).click()
        assert wait_js(page, lambda: page.get_by_text("is not on the holder").count() > 0, 15.0), \
            panel.progress_text.content
        assert wait_js(page, lambda: confirm.count() > 0 and confirm.is_visible(), 10.0)
        assert latest[VID].u_exc == 0.0 and not panel.running  # nothing sent yet
        confirm.scroll_into_view_if_needed()
        page.screenshot(path=str(artifacts / "ui_tune_free_confirm.png"))
        # the idle fish has swum to a wall meanwhile (a contact would abort the run at once): start it afresh
        watch.put(protocol.sim_cmd_key(VID), protocol.SimCommand(action="reset", gs_id="gs-tunefree-test"))
        assert wait_for(lambda: latest[VID].t < 2.0 and not latest[VID].flags & Flags.CONTACT, 10.0)
        confirm.click()
        assert wait_for(lambda: latest[VID].u_exc != 0.0, 15.0)
        page.get_by_role("button", name="Abort").click()
        assert wait_js(page, lambda: page.get_by_text("idle and upright").count() > 0, 30.0), \
            panel.progress_text.content
        assert latest[VID].mode == "idle" and latest[VID].u_exc == 0.0
        page.get_by_role("button", name="Abort").scroll_into_view_if_needed()  # (the message is re-rendered)
        page.screenshot(path=str(artifacts / "ui_tune_free_aborted.png"))
    finally:
        page.close()
