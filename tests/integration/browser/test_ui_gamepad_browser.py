"""A gamepad on the dashboard, in real headless Chromium against `boxfish ui` on a real zenoh bus: the
page's `navigator.getGamepads` is replaced by a scripted pad (the page script polls it as it polls a real
one), and the test watches the setpoints on ``boxfish/boxfish1/cmd/setpoint`` and the vehicle's State.

Mapping, deadman, disconnect and bad input: groundstation/ground/ui/gamepad_map.py; one page for the
module, the tests in order (each leaves the pad released).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING

import pytest

from groundstation.ground.ui import gamepad_map as gm
from groundstation.infra import protocol
from groundstation.infra.bus import wait_for
from tests.integration.browser.conftest import LIGHT, DashboardProc, dismiss_webgl_notice, wait_js

if TYPE_CHECKING:
    from playwright.sync_api import BrowserContext, Page

pytestmark = pytest.mark.browser

ROLL_LIMIT = math.pi / 3  # the simulator's ROLL_SAT default, at the panel's default 100 % sensitivity
QUIET_S = 1.5  # how long "nothing reaches the vehicle" is watched
# The scripted pads: window.__pads = [{index, id, mapping, axes, buttons: [0/1 ...]}], served as Gamepads.
FAKE_PADS = """
window.__pads = [];
Object.defineProperty(navigator, "getGamepads", {configurable: true, value: () => window.__pads.map((p) => ({
  index: p.index, id: p.id, mapping: p.mapping, connected: true, timestamp: performance.now(),
  axes: p.axes.slice(), buttons: p.buttons.map((b) => ({pressed: !!b, touched: !!b, value: b ? 1 : 0}))}))});
"""


@pytest.fixture(scope="module")
def page(chromium: BrowserContext, dashboard: DashboardProc) -> Iterator[Page]:
    pg = chromium.new_page()
    pg.add_init_script(FAKE_PADS)
    pg.goto(dashboard.url + LIGHT)
    pg.locator("[data-link]").first.wait_for(timeout=60_000)
    dismiss_webgl_notice(pg)
    pg.get_by_role("tab", name="Gamepad").click()
    try:
        yield pg
    finally:
        pg.close()


def pad(axes: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0), held: tuple[int, ...] = (), index: int = 0,
        name: str = "Scripted pad (STANDARD GAMEPAD)", mapping: str = "standard") -> dict[str, object]:
    return {"index": index, "id": name, "mapping": mapping, "axes": list(axes),
            "buttons": [1 if k in held else 0 for k in range(17)]}


def set_pads(page: Page, *pads: dict[str, object], nan_axis: int | None = None) -> None:
    """Give the page these pads (`nan_axis`: that axis of the first pad reads NaN, as a broken pad's does)."""
    page.evaluate("([pads, nan]) => { if (nan !== null) pads[0].axes[nan] = NaN; window.__pads = pads; }",
                  [list(pads), nan_axis])


def pad_state(page: Page) -> str | None:
    el = page.locator("[data-pad-state]").first
    return el.get_attribute("data-pad-state") if el.count() else None


def notes(page: Page) -> str:
    return " | ".join(page.locator("[data-pad-note]").all_inner_texts())


def reports(page: Page) -> int:
    return int(page.evaluate("() => window.__boxfishPage.padSent.length ? "
                             "window.__boxfishPage.padSent[window.__boxfishPage.padSent.length - 1][0] : 0"))


def ours(d: DashboardProc, since: int) -> list[protocol.Setpoint]:
    """The setpoints the dashboard sent after the first `since` the bus carried."""
    with d.watch.lock:
        return [m for _, m in d.watch.setpoints[since:] if m.gs_id == "gs-browser"]


def count(d: DashboardProc) -> int:
    with d.watch.lock:
        return len(d.watch.setpoints)


def release(page: Page) -> None:
    set_pads(page, pad())
    assert wait_js(page, lambda: pad_state(page) == "released", 15.0), (pad_state(page), notes(page))


def wait_setpoint(d: DashboardProc, since: int, ok: Callable[[protocol.Setpoint], bool],
                  timeout: float = 10.0) -> protocol.Setpoint:
    assert wait_for(lambda: any(ok(m) for m in ours(d, since)), timeout), ours(d, since)
    return next(m for m in ours(d, since) if ok(m))


def state(d: DashboardProc) -> protocol.State:
    with d.watch.lock:
        return d.watch.states["boxfish1"]


def test_without_the_deadman_the_sticks_send_nothing(page, dashboard):
    release(page)
    assert "Scripted pad" in page.locator("[data-pad-name]").first.inner_text()
    n, sent, mode = count(dashboard), reports(page), state(dashboard).mode
    set_pads(page, pad((0.8, 0.0, -0.8, 0.0)))
    assert wait_js(page, lambda: reports(page) > sent, 10.0)  # the page did report the moved sticks
    time.sleep(QUIET_S)
    assert ours(dashboard, n) == []
    assert state(dashboard).mode == mode  # the vehicle goes on as it did
    release(page)


def test_with_the_deadman_the_roll_setpoint_follows_the_stick(page, dashboard):
    release(page)
    for x in (0.55, -1.0, 0.0):
        n = count(dashboard)
        set_pads(page, pad((x, 0.0, 0.0, 0.0), held=(gm.DEADMAN,)))
        want = gm.shaped(x) * ROLL_LIMIT
        sp = wait_setpoint(dashboard, n, lambda m, w=want: m.mode == "roll_hold" and abs(m.roll_ref - w) < 2e-3)
        assert sp.roll_ref == pytest.approx(want, abs=2e-3)
        assert wait_for(lambda w=want: state(dashboard).mode == "roll_hold"
                        and abs(state(dashboard).roll_ref - w) < 2e-3, 10.0), state(dashboard)
    assert pad_state(page) == "commanding"
    # The Control tab shows what the pad commands.
    assert "Roll hold" in page.locator("[data-gamepad]").first.inner_text()
    release(page)


def test_the_right_stick_moves_the_heading_setpoint(page, dashboard):
    release(page)
    n = count(dashboard)
    set_pads(page, pad((0.0, 0.0, 1.0, 0.0), held=(gm.DEADMAN,)))
    first = wait_setpoint(dashboard, n, lambda m: m.mode == "yaw_hold")
    assert wait_for(lambda: len([m for m in ours(dashboard, n) if m.mode == "yaw_hold"]) >= 5, 10.0)
    yaws = [m.yaw_ref for m in ours(dashboard, n) if m.mode == "yaw_hold"]
    steps = [math.remainder(b - a, 2 * math.pi) for a, b in zip(yaws, yaws[1:], strict=False)]
    assert all(s > 0 for s in steps), steps  # stick right: the heading setpoint turns to starboard
    assert math.remainder(yaws[-1] - first.yaw_ref, 2 * math.pi) > 0
    release(page)


def test_stop_button_idles_the_vehicle_without_the_deadman(page, dashboard):
    release(page)
    n = count(dashboard)
    set_pads(page, pad((0.6, 0.0, 0.0, 0.0), held=(gm.STOP,)))
    wait_setpoint(dashboard, n, lambda m: m.mode == "idle")
    assert wait_for(lambda: state(dashboard).mode == "idle", 10.0), state(dashboard)
    time.sleep(QUIET_S)
    assert [m.mode for m in ours(dashboard, n)] == ["idle"]  # one STOP, the stick sends nothing
    release(page)


def test_a_pad_that_disconnects_with_the_deadman_held_leaves_the_last_setpoint(page, dashboard, artifacts):
    release(page)
    n = count(dashboard)
    set_pads(page, pad((0.4, 0.0, 0.0, 0.0), held=(gm.DEADMAN,)))
    want = gm.shaped(0.4) * ROLL_LIMIT
    wait_setpoint(dashboard, n, lambda m: m.mode == "roll_hold" and abs(m.roll_ref - want) < 2e-3)
    m = count(dashboard)
    set_pads(page)  # unplugged
    assert wait_js(page, lambda: pad_state(page) == "disconnected", 15.0), (pad_state(page), notes(page))
    assert "last setpoint holds" in notes(page)
    page.locator("[data-gamepad]").first.screenshot(path=str(artifacts / "ui_gamepad_disconnected.png"))
    time.sleep(QUIET_S)
    assert ours(dashboard, m) == []
    s = state(dashboard)
    assert s.mode == "roll_hold" and s.roll_ref == pytest.approx(want, abs=2e-3)
    # Back with the deadman still held: it commands only after a release.
    set_pads(page, pad((-0.9, 0.0, 0.0, 0.0), held=(gm.DEADMAN,)))
    time.sleep(QUIET_S)
    assert ours(dashboard, m) == []
    release(page)


@pytest.mark.parametrize("case", ["nan", "two_axes", "second_pad", "no_standard_mapping"])
def test_bad_input_is_ignored_with_a_note(page, dashboard, case):
    release(page)
    good = pad((0.7, 0.0, 0.0, 0.0), held=(gm.DEADMAN,))
    pads, nan, note = {
        "nan": ([good], 0, "NaN"),
        "two_axes": ([pad((0.7, 0.0), held=(gm.DEADMAN,), name="Odd stick")], None, "2 axes"),
        "second_pad": ([pad(), pad((0.7, 0.0, 0.0, 0.0), held=(gm.DEADMAN,), index=1, name="Second")], None,
                       "second pad"),
        "no_standard_mapping": ([pad((0.7, 0.0, 0.0, 0.0), held=(gm.DEADMAN,), mapping="")], None,
                                "no standard mapping"),
    }[case]
    n = count(dashboard)
    set_pads(page, *pads, nan_axis=nan)
    assert wait_js(page, lambda: note in notes(page), 15.0), (pad_state(page), notes(page))
    time.sleep(QUIET_S)
    assert ours(dashboard, n) == []
    release(page)


def test_gamepad_tab_screenshot(page, dashboard, artifacts):
    release(page)
    set_pads(page, pad((0.35, -0.2, 0.0, 0.6), held=(gm.DEADMAN,)))
    assert wait_js(page, lambda: pad_state(page) == "commanding", 15.0)
    page.wait_for_timeout(500)
    page.screenshot(path=str(artifacts / "ui_gamepad.png"))
    release(page)
