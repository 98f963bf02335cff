"""The page's controls in real headless Chromium against a real `boxfish ui` (in-process simulator) on a real
zenoh bus: every vehicle parameter reachable from the Gains tab with its unit and range and a set confirmed
by the vehicle, the active camera and 3D-rate buttons marked per browser (also when the page switches
itself to Light), the truth ghost's label at half resolution, and the Analysis tab's seed count.

One dashboard for the module; the page is opened at ?fixedDpr=0.5 (half resolution, full 3D rate: the page
script leaves such a page alone), a second one as a user types the address (the script goes Light).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import pytest

from groundstation.ground.ui.panels.gains import GROUPS, KNOBS, control_label, range_text, shown_unit
from groundstation.ground.ui.panels.view import RATE_FULL, RATE_LIGHT
from groundstation.ground.ui.scene import CAMERA_PRESETS
from groundstation.infra import protocol
from groundstation.infra.bus import wait_for
from groundstation.infra.protocol import ParamValue
from tests.integration.browser.conftest import DashboardProc, opened_page, slider, wait_js

pytestmark = pytest.mark.browser
VID = "boxfish1"


@pytest.fixture(scope="module")
def page(chromium: Any, dashboard: DashboardProc) -> Iterator[Any]:
    with opened_page(chromium, dashboard.url) as pg:  # ?fixedDpr=0.5
        yield pg


def vehicle_params(dashboard: DashboardProc) -> dict[str, ParamValue]:
    """What the vehicle lists on the bus (its own param/* queryable), read from the test's own session."""
    out = {}
    for reply in dashboard.watch.bus.get(protocol.param_list_selector(VID), timeout=3.0):
        pv = reply.decode(ParamValue)
        out[pv.name] = pv
    return out


def vehicle_param(dashboard: DashboardProc, name: str) -> float:
    (reply,) = dashboard.watch.bus.get(protocol.param_key(VID, name), timeout=3.0)
    return float(reply.decode(ParamValue).value)


def open_tab(page: Any, name: str) -> None:
    page.get_by_role("tab", name=name).click(no_wait_after=True)  # (a busy software-WebGL page: no waiting on
    page.wait_for_timeout(300)  # navigations that never come)


def expand(page: Any, title: str) -> None:
    """Open a viser folder by its header (a no-op if its content is already visible)."""
    header = page.get_by_text(title, exact=True).first
    header.wait_for(timeout=10_000)
    if not page.evaluate(
            "(t) => { const h = [...document.querySelectorAll('div')].find(d => d.firstChild"
            " && d.firstChild.nodeType === 3 && d.firstChild.textContent === t);"
            " const c = h && h.nextElementSibling; return !!c && c.getBoundingClientRect().height > 10; }", title):
        header.click()
        page.wait_for_timeout(400)


def row(page: Any, name: str) -> dict[str, str] | None:
    """The Gains table's row of one parameter: its cells' text by column."""
    return page.evaluate(
        "(n) => { const r = document.querySelector(`tr[data-param='${n}']`); if (!r) return null;"
        " const c = [...r.querySelectorAll('td')].map(td => td.textContent.trim());"
        " return {name: c[0], asked: c[1], vehicle: c[2], unit: c[3], range: c[4], status: c[5]}; }", name)


def button_mark(page: Any, label: str) -> dict[str, Any] | None:
    """How a button labelled `label` is drawn: whether it carries an icon (the check) and its fill colour."""
    return page.evaluate(
        "(t) => { const b = [...document.querySelectorAll('button')].find(b => b.textContent.trim() === t);"
        " if (!b) return null; return {icon: !!b.querySelector('svg'),"
        " bg: getComputedStyle(b).backgroundColor}; }", label)


def marked(page: Any, labels: tuple[str, ...]) -> list[str]:
    """The buttons of `labels` drawn as active (with the check mark)."""
    out = []
    for label in labels:
        m = button_mark(page, label)
        if m is not None and m["icon"]:
            out.append(label)
    return out


def test_every_vehicle_parameter_is_in_the_gains_tab_with_unit_and_range(page, dashboard, artifacts):
    specs = vehicle_params(dashboard)
    assert len(specs) == 18, sorted(specs)
    assert {k.name for k in KNOBS} == set(specs)  # every one has its place in a group
    open_tab(page, "Gains")
    assert wait_js(page, lambda: page.get_by_text(f"{len(specs)} parameters read from {VID}").count() > 0, 20.0)
    for group in GROUPS:
        expand(page, group.title)
    for knob in KNOBS:
        spec = specs[knob.name]
        unit, to_shown, _ = shown_unit(spec.unit)
        # The table: the vehicle's value, unit and range in the units the page shows.
        r = row(page, knob.name)
        assert r is not None, knob.name
        assert r["unit"] == unit and r["range"] == range_text(spec), (knob.name, r)
        assert float(r["vehicle"]) == pytest.approx(to_shown(spec.value), rel=1e-3, abs=1e-9), (knob.name, r)
        # The control: labelled with the unit, and for a slider the vehicle's range as its ends.
        label = control_label(knob.label, spec.unit)
        assert page.locator("label", has_text=label).first.is_visible(), label
        if not knob.switch:
            thumb = slider(page, label)
            lo, hi = (float(thumb.get_attribute(a)) for a in ("aria-valuemin", "aria-valuemax"))
            assert (lo, hi) == (pytest.approx(to_shown(spec.minimum)), pytest.approx(to_shown(spec.maximum))), label
    page.wait_for_timeout(500)
    page.screenshot(path=str(artifacts / "ui_gains_tab.png"), full_page=True)
    page.locator("table[data-params]").first.screenshot(path=str(artifacts / "ui_gains_table.png"))


def test_a_parameter_set_from_the_gains_tab_is_confirmed_by_the_vehicle(page, dashboard):
    open_tab(page, "Gains")
    expand(page, "Depth")
    before = vehicle_param(dashboard, "DEPTH_KP")
    label = control_label("Depth Kp", "1/m")
    thumb = slider(page, label)
    step = float(thumb.get_attribute("aria-valuemax")) / 500  # the tab's slider step for 0-100
    thumb.focus()
    for _ in range(5):
        page.keyboard.press("ArrowRight")
    want = before + 5 * step
    assert wait_for(lambda: vehicle_param(dashboard, "DEPTH_KP") == pytest.approx(want), 10.0), \
        vehicle_param(dashboard, "DEPTH_KP")
    # The page shows the vehicle's confirmation: its value, bold, with the tick.
    assert wait_js(page, lambda: (r := row(page, "DEPTH_KP")) is not None and r["status"] == "\u2713"
                   and float(r["vehicle"]) == pytest.approx(want), 10.0), row(page, "DEPTH_KP")
    # An on/off parameter: the box writes 0 / 1 and the vehicle confirms each.
    box = page.locator("label", has_text="Depth hold").first
    assert vehicle_param(dashboard, "DEPTH_HOLD") == 1.0
    box.click()
    assert wait_for(lambda: vehicle_param(dashboard, "DEPTH_HOLD") == 0.0, 10.0)
    assert wait_js(page, lambda: (r := row(page, "DEPTH_HOLD")) is not None and r["vehicle"] == "0"
                   and r["status"] == "\u2713", 10.0), row(page, "DEPTH_HOLD")
    box.click()
    assert wait_for(lambda: vehicle_param(dashboard, "DEPTH_HOLD") == 1.0, 10.0)
    # An angle is shown in degrees and written in radians.
    expand(page, "Fins")
    aoa = slider(page, control_label("Angle of attack", "rad"))
    shown = float(aoa.get_attribute("aria-valuenow"))
    assert shown == pytest.approx(math.degrees(vehicle_param(dashboard, "FIN_AOA")), abs=0.2)


def test_active_camera_and_rate_buttons_are_marked_and_follow_clicks(page, artifacts):
    open_tab(page, "View")
    # This page was opened at ?fixedDpr=0.5: the page script left it at the full rate.
    assert wait_js(page, lambda: marked(page, CAMERA_PRESETS) == ["Follow fish"], 10.0), marked(page, CAMERA_PRESETS)
    assert wait_js(page, lambda: marked(page, (RATE_FULL, RATE_LIGHT)) == [RATE_FULL], 10.0)
    off, on = button_mark(page, "Tank overview"), button_mark(page, "Follow fish")
    assert off is not None and on is not None and off["bg"] != on["bg"]  # filled in another colour too
    page.get_by_role("button", name="Behind (roll)").click()
    assert wait_js(page, lambda: marked(page, CAMERA_PRESETS) == ["Behind (roll)"], 10.0), marked(page, CAMERA_PRESETS)
    page.get_by_role("button", name=RATE_LIGHT).click()
    assert wait_js(page, lambda: marked(page, (RATE_FULL, RATE_LIGHT)) == [RATE_LIGHT], 10.0)
    page.wait_for_timeout(500)
    page.screenshot(path=str(artifacts / "ui_view_tab.png"))
    page.get_by_role("button", name=RATE_FULL).click()
    assert wait_js(page, lambda: marked(page, (RATE_FULL, RATE_LIGHT)) == [RATE_FULL], 10.0)
    page.get_by_role("button", name="Follow fish").click()
    assert wait_js(page, lambda: marked(page, CAMERA_PRESETS) == ["Follow fish"], 10.0)


def test_a_page_that_goes_light_by_itself_shows_light_marked_and_the_other_page_keeps_its_own(
        page, chromium, dashboard):
    with opened_page(chromium, dashboard.url, light=False) as other:  # as a user types the address
        assert wait_js(other, lambda: other.evaluate("() => window.__boxfishPage.softwareDpr") == 0.5, 30.0)
        open_tab(other, "View")
        assert wait_js(other, lambda: marked(other, (RATE_FULL, RATE_LIGHT)) == [RATE_LIGHT], 10.0), \
            marked(other, (RATE_FULL, RATE_LIGHT))
        open_tab(page, "View")
        assert marked(page, (RATE_FULL, RATE_LIGHT)) == [RATE_FULL]  # per browser


def test_truth_ghost_label_at_half_resolution(page, artifacts):
    open_tab(page, "View")
    toggle = page.locator("label", has_text="Truth ghost (simulator)").first
    toggle.click()
    assert wait_js(page, lambda: page.evaluate(
        "() => { const s = window.__viserSceneTree.getState()['/ghost']; return !!s && !!s.visibility; }"), 10.0)
    page.get_by_role("button", name="Side (pitch)").click()
    page.wait_for_timeout(2500)
    assert "fixedDpr=0.5" in page.url
    page.screenshot(path=str(artifacts / "ui_ghost_dpr05.png"))
    page.get_by_role("button", name="Tank overview").click()  # the label from afar
    page.wait_for_timeout(2500)
    page.screenshot(path=str(artifacts / "ui_ghost_overview_dpr05.png"))
    # The tank's own label, at its top corner (the world origin): the camera moved there in the page.
    page.evaluate("() => window.__viserMutable.cameraControl.setLookAt(0.45, 0.55, -0.3, 0.1, 0.1, 0.0, false)")
    page.wait_for_timeout(2000)
    page.screenshot(path=str(artifacts / "ui_tank_label_dpr05.png"))
    toggle.click()
    page.get_by_role("button", name="Follow fish").click()


def test_analysis_shows_the_seed_count_the_run_will_use(page, artifacts):
    open_tab(page, "Analysis")

    def seeds_shown() -> tuple[str, str]:
        note = page.locator("[data-seeds-note]").first
        box = page.locator("label", has_text="Seeds (Monte Carlo)").first.get_attribute("for")
        value = page.locator(f"[id='{box}']").input_value() if box else ""
        return value, note.inner_text()

    assert wait_js(page, lambda: seeds_shown() == ("5", "5 seeds: the default of the quick run"), 10.0), seeds_shown()
    page.locator("label", has_text="Quick (shorter runs)").first.click()
    assert wait_js(page, lambda: seeds_shown() == ("20", "20 seeds: the default of the full run"), 10.0), \
        seeds_shown()
    page.locator("label", has_text="Quick (shorter runs)").first.click()
    assert wait_js(page, lambda: seeds_shown()[0] == "5", 10.0), seeds_shown()
    page.screenshot(path=str(artifacts / "ui_analysis_seeds.png"))
    open_tab(page, "Control")
