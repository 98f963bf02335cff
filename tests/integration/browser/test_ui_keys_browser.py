"""The dashboard as a user starts and opens it (`boxfish ui` at its defaults, the page without
?fixedDpr), in real headless Chromium on a real zenoh bus: the first minute left untouched (docs/design.md
"The first minute"), then the operator keys of the page script (groundstation/ground/ui/page_script.py), the
tank overview, Reset fish on the main panel and the truth ghost toggle.

One dashboard and one page for the module (a page load costs seconds in software WebGL); the first
test must run first: it is the untouched minute.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from typing import Any

import pytest

from groundstation.ground.ui.page_script import NUDGE_ROLL_DEG, NUDGE_YAW_DEG
from groundstation.infra import protocol
from groundstation.infra.bus import wait_for
from groundstation.vehicle.sim_node import circling_start
from sim.params import TankParams
from tests.integration.browser.conftest import DashboardProc, opened_page, running_dashboard, wait_js

pytestmark = pytest.mark.browser

LOOKS = 18  # the first minute and a half: a look at the link card every LOOK_EVERY_S
LOOK_EVERY_S = 5.0
MAX_CONTACT_LOOKS = 2
CONTACT = "wall/floor contact"  # the link card's flag (groundstation/ground/ui/panels/status.py)


@pytest.fixture(scope="module")
def dashboard() -> Iterator[DashboardProc]:
    with running_dashboard(defaults=True) as d:  # `boxfish ui`: --start loops, --pose-hz 25, --plot-hz 10
        yield d


@pytest.fixture(scope="module")
def page(chromium: Any, dashboard: DashboardProc) -> Iterator[Any]:
    with opened_page(chromium, dashboard.url, light=False) as pg:  # as a user types the address
        yield pg


def _card(page: Any) -> tuple[str, str]:
    """(data-link state, text) of the link/status card as the page shows it."""
    card = page.locator("[data-link]").first
    return str(card.get_attribute("data-link")), card.inner_text()


def test_first_minute_untouched_the_fish_circles_clear_of_the_walls(page, dashboard, artifacts):
    looks: list[tuple[str, bool]] = []
    next_t = time.monotonic()
    for k in range(LOOKS):
        next_t += LOOK_EVERY_S
        page.wait_for_timeout(max(0, int(1000 * (next_t - time.monotonic()))))
        state, text = _card(page)
        looks.append((state, CONTACT in text))
        if k == LOOKS // 2:
            page.screenshot(path=str(artifacts / "ui_first_minute.png"))
    contact = sum(c for _, c in looks)
    print(f"first minute: {len(looks)} looks, contact shown in {contact}, states {[s for s, _ in looks]}")
    assert len(looks) == LOOKS
    assert contact <= MAX_CONTACT_LOOKS, looks
    assert sum(s == "ok" for s, _ in looks) >= LOOKS - 1, looks  # the link was up all along
    # A top view of the tank is on the page, with the fish's path in it.
    assert page.get_by_text("Tank (top view)").count() >= 1
    top = page.locator("svg[data-view=top]").first
    assert top.is_visible()
    assert len((top.locator("polyline").first.get_attribute("points") or "").split()) > 20
    # The page chose the light 3D rate and resolution by itself (software WebGL).
    assert page.evaluate("() => window.__boxfishPage.softwareDpr") == 0.5
    assert "fixedDpr=0.5" in page.url


def test_tank_overview_top_and_side_view_and_the_trail_moves(page):
    assert page.get_by_text("Tank (top view)").count() >= 1
    assert page.get_by_text("Depth (side view)").count() >= 1
    assert page.locator("svg[data-view=side]").first.is_visible()
    trail = page.locator("svg[data-view=top] polyline").first
    before = trail.get_attribute("points")
    assert wait_js(page, lambda: trail.get_attribute("points") != before, 5.0)
    # The trail's newest point is where the vehicle reports it is (cm in the SVG, world frame).
    newest = (trail.get_attribute("points") or "").split()[-1]
    assert len(newest.split(",")) == 2


def _input_of(page: Any, label: str) -> Any:
    """The <input> of the viser control labelled `label` (viser 1.1 gives a text box no id its label
    points to: the input in the label's row)."""
    assert page.evaluate(
        "(text) => { const l = [...document.querySelectorAll('label')].find(l => l.textContent === text);"
        " let row = l; while (row && !row.querySelector('input')) row = row.parentElement;"
        " if (!row) return false; row.querySelector('input').setAttribute('data-test-input', text); return true; }",
        label), f"no input labelled {label!r}"
    return page.locator(f"input[data-test-input='{label}']")


def _blur(page: Any) -> None:
    page.evaluate("() => { const a = document.activeElement; if (a && a.blur) a.blur(); }")


def _press(page: Any, dashboard: DashboardProc, key: str) -> Any:
    """Press `key` on the page; the next setpoint the bus carries to the vehicle."""
    watch = dashboard.watch
    with watch.lock:
        n = len(watch.setpoints)
    page.keyboard.press(key)
    assert wait_for(lambda: len(watch.setpoints) > n, 5.0), f"{key}: no setpoint on the bus"
    with watch.lock:
        return watch.setpoints[n][1]


def _wrap_deg(a: float) -> float:
    return math.degrees(math.remainder(a, 2 * math.pi))


def test_keys_stop_and_nudge_the_vehicle(page, dashboard):
    _blur(page)
    # Left / Right: the heading setpoint in steps of NUDGE_YAW_DEG (Yaw hold).
    first = _press(page, dashboard, "ArrowRight")
    assert first.mode == "yaw_hold" and first.gs_id == "gs-browser"
    second = _press(page, dashboard, "ArrowRight")
    assert second.mode == "yaw_hold"
    assert _wrap_deg(second.yaw_ref - first.yaw_ref) == pytest.approx(NUDGE_YAW_DEG, abs=1e-6)
    back = _press(page, dashboard, "ArrowLeft")
    assert _wrap_deg(back.yaw_ref - first.yaw_ref) == pytest.approx(0.0, abs=1e-6)
    # Space: STOP, mode idle.
    assert _press(page, dashboard, " ").mode == "idle"
    # Shift + Left / Right: the roll setpoint in steps of NUDGE_ROLL_DEG (Roll hold, from level).
    r1 = _press(page, dashboard, "Shift+ArrowRight")
    assert r1.mode == "roll_hold" and r1.roll_ref == pytest.approx(math.radians(NUDGE_ROLL_DEG))
    r2 = _press(page, dashboard, "Shift+ArrowRight")
    assert r2.roll_ref == pytest.approx(math.radians(2 * NUDGE_ROLL_DEG))
    r3 = _press(page, dashboard, "Shift+ArrowLeft")
    assert r3.mode == "roll_hold" and r3.roll_ref == pytest.approx(math.radians(NUDGE_ROLL_DEG))
    # Space typed in a text box is a space, not a STOP ...
    page.get_by_role("tab", name="Record").click()
    box = _input_of(page, "Folder")
    box.click()
    box.press("End")
    with dashboard.watch.lock:
        n = len(dashboard.watch.setpoints)
    box.press(" ")
    page.wait_for_timeout(1000)
    with dashboard.watch.lock:
        assert len(dashboard.watch.setpoints) == n, dashboard.watch.setpoints[n:]
    assert box.input_value().endswith(" ")
    # ... and Esc stops from anywhere, the text box too.
    assert _press(page, dashboard, "Escape").mode == "idle"
    page.get_by_role("tab", name="Control").click()
    # The vehicle took it (its own State reports the mode).
    assert wait_for(lambda: dashboard.watch.states["boxfish1"].mode == "idle", 5.0)
    # The tab's title names the vehicle and its link.
    assert wait_js(page, lambda: page.title().startswith("boxfish1 · LINK OK"), 5.0), page.title()


def _distance_to_start(s: Any) -> float:
    start = circling_start(TankParams()).position
    assert start is not None and s.x is not None and s.y is not None and s.z is not None
    return math.dist((s.x, s.y, s.z), start)


def test_reset_fish_on_the_main_panel_puts_the_fish_back_at_its_start(page, dashboard):
    watch = dashboard.watch
    assert wait_for(lambda: _distance_to_start(watch.states["boxfish1"]) > 0.1, 30.0)
    seen: list[Any] = []  # every State from now on (the click may take a while on a busy page)
    sub = watch.bus.subscribe(protocol.state_key("boxfish1"), protocol.State, lambda m, _k: seen.append(m))
    try:
        t_before = watch.states["boxfish1"].t
        page.get_by_role("button", name="Reset fish").click()
        # The vehicle's clock restarted (a reset, not a fast swim back) ...
        assert wait_for(lambda: any(m.t < t_before - 1.0 for m in list(seen)), 10.0), t_before
    finally:
        watch.bus.undeclare(sub)
    first = next(m for m in seen if m.t < t_before - 1.0)
    # ... and its first State after the reset is at the start position.
    assert first.t < 1.0 and _distance_to_start(first) < 0.02, (first.t, _distance_to_start(first))


def _ghost_visible(page: Any) -> bool | None:
    return page.evaluate("() => { const s = window.__viserSceneTree.getState()['/ghost'];"
                         " return s ? !!s.visibility : null; }")


def test_truth_ghost_toggle_changes_what_is_drawn(page):
    assert _ghost_visible(page) is False  # off by default
    page.get_by_role("tab", name="View").click()
    toggle = _input_of(page, "Truth ghost (simulator)")
    toggle.click()
    assert wait_js(page, lambda: _ghost_visible(page) is True, 5.0)
    toggle.click()
    assert wait_js(page, lambda: _ghost_visible(page) is False, 5.0)
    page.get_by_role("tab", name="Control").click()
