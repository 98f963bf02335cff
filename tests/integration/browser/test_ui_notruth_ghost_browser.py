"""The truth ghost on a vehicle that sends no truth, in real headless Chromium: `boxfish sitl --no-truth` (the
simulated fish behaving as the robot: no SIM_STATE on its MAVLink link) behind the real `boxfish bridge`,
and `boxfish ui --connect` to the bridge. The View tab's ghost toggle is disabled and says why."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from groundstation.ground.ui.panels.view import GHOST_LABEL
from groundstation.infra import protocol
from groundstation.infra.bus import BusConfig, open_session, wait_for
from tests.integration.browser.conftest import URL_RE, opened_page, wait_js
from tests.support.child import Child
from tests.support.ports import free_port, free_udp_port

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def robot_path() -> Iterator[str]:
    """sitl --no-truth -> bridge (zenoh listener) <- ui --connect; yields the dashboard's address once the
    test's own bus session sees the bridged vehicle's State without truth."""
    mport, zport = free_udp_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{zport}"
    children = [Child.boxfish("bridge", "--mavlink", f"udpin:127.0.0.1:{mport}", "--listen", endpoint,
                              name="bridge"),
                Child.boxfish("sitl", "--mavlink", f"udpout:127.0.0.1:{mport}", "--no-truth", name="sitl")]
    bus = open_session(BusConfig(connect=(endpoint,)))
    states: list[protocol.State] = []
    try:
        bus.subscribe(protocol.STATE_SELECTOR, protocol.State, lambda m, _k: states.append(m))
        assert wait_for(lambda: len(states) > 10, 60.0), "no State from the bridge:\n" + children[0].output()
        assert all(s.true_roll is None for s in states[-10:]), states[-1]  # the premise: no truth on the bus
        ui = Child.boxfish("ui", "--port", str(free_port()), "--connect", endpoint, "--gs-id", "gs-notruth",
                           "--pose-hz", "25", "--plot-hz", "5", name="dashboard")
        children.append(ui)
        yield ui.wait_match(URL_RE, 90.0).group(1)
    finally:
        bus.close()
        for c in reversed(children):
            c.stop(kill=False)


def test_the_ghost_toggle_says_why_it_is_off_without_truth(chromium: Any, robot_path: str, artifacts) -> None:
    with opened_page(chromium, robot_path) as page:
        page.get_by_role("tab", name="View").click(no_wait_after=True)
        note = page.locator("[data-ghost-note]").first
        note.wait_for(timeout=20_000)
        assert "no truth: this vehicle sends no simulator truth" in note.inner_text().lower()
        box = page.locator(f"[id='{page.locator('label', has_text=GHOST_LABEL).first.get_attribute('for')}']")
        assert wait_js(page, lambda: box.is_disabled(), 10.0)
        # Nothing ghostly is drawn either.
        assert page.evaluate("() => { const s = window.__viserSceneTree.getState()['/ghost'];"
                             " return !s || !s.visibility; }")
        note.scroll_into_view_if_needed()
        page.wait_for_timeout(800)
        page.screenshot(path=str(artifacts / "ui_ghost_no_truth.png"))
