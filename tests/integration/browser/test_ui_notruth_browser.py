"""The dashboard on a vehicle that sends no truth, as a lab meets its robot: `boxfish sitl --no-truth` (MAVLink
over UDP) behind `boxfish bridge`, and `boxfish ui --connect` to the bridge, each its own process, the page
in real headless Chromium. Every chart must draw the vehicle's estimate with at least three y ticks (an
all-NaN truth series can make uPlot's range NaN: no curve, no tick), the top tick labels inside the
canvas, the tank views must say that there is no position, and a setpoint is drawn only while the mode
uses it (Idle draws none)."""

from __future__ import annotations

import io
import re
import signal
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from groundstation.ground.ui import assets
from groundstation.ground.ui.page_script import STOP_LABEL
from groundstation.infra.bus import BusConfig, open_session, wait_for
from tests.integration.browser.conftest import URL_RE, BusWatch, open_dashboard, uplot_lengths, wait_js
from tests.support.child import Child
from tests.support.ports import free_port, free_udp_port

pytestmark = pytest.mark.browser

VID = "boxfish1"
TITLES = ("Roll & pitch [deg]", "Yaw [deg, unwrapped] and yaw rate [deg/s]", "Control u [-] and fin amplitudes [deg]")
ESTIMATES = {TITLES[0]: ("roll", "pitch"), TITLES[1]: ("yaw", "yaw rate"), TITLES[2]: ("u (roll command)",)}
TRUTHS = {TITLES[0]: ("roll truth", "pitch truth"), TITLES[1]: ("yaw truth", "yaw rate truth"), TITLES[2]: ()}

# Per chart, as the browser holds it: per series the count of finite values and whether uPlot built a path
# for it; per scale its range; per y axis its tick values and where the top tick's label sits.
CHARTS_JS = """() => Object.values((window.__viserTestpoints || {}).uplots || {}).map(({chart: c}) => {
  const dpr = c.pxRatio || window.devicePixelRatio || 1;
  const series = c.series.slice(1).map((s, i) => ({label: s.label,
    finite: Array.from(c.data[i + 1] || []).filter((v) => v !== null && Number.isFinite(v)).length,
    nulls: Array.from(c.data[i + 1] || []).filter((v) => v === null).length,
    drawn: !!(s._paths && s._paths.stroke)}));
  const axes = c.axes.filter((a) => a.scale !== "x").map((a) => {
    const top = a._splits && a._splits.length ? Math.max(...a._splits) : null;
    return {scale: a.scale, ticks: (a._values || []).filter((v) => v !== null && v !== ""),
            top_label_px: top === null ? null : c.valToPos(top, a.scale) + c.bbox.top / dpr};
  });
  const scales = {};
  for (const [k, s] of Object.entries(c.scales)) scales[k] = [s.min, s.max];
  const r = c.over.getBoundingClientRect();
  return {title: c.root.querySelector(".u-title")?.textContent, series, axes, scales,
          box: {x: r.x, y: r.y, width: r.width, height: r.height}};
})"""


@dataclass
class Robot:
    sitl: Child
    bridge: Child
    ui: Child
    url: str
    watch: BusWatch

    def output(self) -> str:
        return "\n".join(f"--- {c.name}:\n{c.output()}" for c in (self.sitl, self.bridge, self.ui))


@pytest.fixture(scope="module")
def robot() -> Iterator[Robot]:
    """sitl --no-truth -> MAVLink/UDP -> bridge (zenoh listener) <- ui --connect; the test's own bus peer."""
    mport, zport = free_udp_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{zport}"
    sitl = Child.boxfish("sitl", "--no-truth", "--mavlink", f"udpout:127.0.0.1:{mport}", name="sitl")
    bridge = Child.boxfish("bridge", "--mavlink", f"udpin:127.0.0.1:{mport}", "--listen", endpoint, name="bridge")
    ui = Child.boxfish("ui", "--connect", endpoint, "--port", str(free_port()), "--gs-id", "gs-browser",
                       "--pose-hz", "25", "--plot-hz", "5", name="dashboard")
    children = (ui, bridge, sitl)
    watch: BusWatch | None = None
    try:
        url = ui.wait_match(URL_RE, 90.0).group(1)
        watch = BusWatch(open_session(BusConfig(connect=(endpoint,)))).start()
        rig = Robot(sitl, bridge, ui, url, watch)
        assert wait_for(lambda: VID in watch.states, 60.0), "no State through the bridge:\n" + rig.output()
        yield rig
    finally:
        if watch is not None:
            watch.bus.close()
        ui.stop(sig=signal.SIGINT, timeout=15.0, until_exit=True)
        for c in (bridge, sitl):
            c.stop()
    for c in children:
        assert "Traceback" not in c.output(), c.output()


@pytest.fixture(scope="module")
def robot_page(chromium: Any, robot: Robot) -> Iterator[Any]:
    pg = open_dashboard(chromium, robot.url)
    try:
        yield pg
    finally:
        pg.close()


def charts(page: Any) -> dict[str, dict[str, Any]]:
    return {c["title"]: c for c in page.evaluate(CHARTS_JS)}


def _series(chart: dict[str, Any], label: str) -> dict[str, Any]:
    return next(s for s in chart["series"] if s["label"] == label)


def _pixels_near(png: bytes, box: dict[str, float], colour: str, tol: float = 40.0) -> int:
    """Pixels of the screenshot inside `box` within `tol` (RGB distance) of `colour` ('#rrggbb')."""
    from PIL import Image

    img = Image.open(io.BytesIO(png)).convert("RGB")
    x0, y0 = int(box["x"]), int(box["y"])
    crop = np.asarray(img.crop((x0, y0, x0 + int(box["width"]), y0 + int(box["height"]))), dtype=float)
    rgb = np.array([int(colour[i:i + 2], 16) for i in (1, 3, 5)], dtype=float)
    return int((np.linalg.norm(crop - rgb, axis=2) < tol).sum())


def test_the_vehicle_sends_no_truth_and_no_position(robot):
    """The premise: the bus carries the vehicle's estimate, no true attitude and no position."""
    s = robot.watch.states[VID]
    assert s.source == "mavlink" and all(v is None for v in (s.true_roll, s.true_pitch, s.true_yaw, s.true_r))
    assert s.x is None and s.y is None and s.z is None


def test_every_chart_draws_the_estimate_with_three_y_ticks(robot_page, artifacts):
    page = robot_page
    assert wait_js(page, lambda: len(uplot_lengths(page)) >= 3 and min(uplot_lengths(page)) > 20, 30.0)
    assert wait_js(page, lambda: (page.evaluate("() => (window.__boxfishGaps || {}).patched || 0") >= 3), 10.0)
    page.wait_for_timeout(1500)  # a few chart updates after the gap script took the charts over
    got = charts(page)
    png = page.screenshot(path=str(artifacts / "ui_notruth_dashboard.png"))
    assert set(TITLES) <= set(got), list(got)
    palette = assets.palette()["plot"]
    colour = {TITLES[0]: palette["roll"], TITLES[1]: palette["yaw"], TITLES[2]: palette["u"]}
    for title in TITLES:
        c = got[title]
        for label in ESTIMATES[title]:
            s = _series(c, label)
            assert s["finite"] > 20 and s["drawn"], (title, s)
        for label in TRUTHS[title]:  # no truth: nothing to draw, a gap (null) rather than a NaN
            s = _series(c, label)
            assert s["finite"] == 0 and s["nulls"] > 20, (title, s)
        for scale, (lo, hi) in c["scales"].items():
            assert lo is not None and hi is not None and np.isfinite([lo, hi]).all() and hi > lo, (title, scale, lo, hi)
        for axis in c["axes"]:
            assert len(axis["ticks"]) >= 3, (title, axis)
            # the top tick's label (about 12 px high, centred on its tick) lies inside the canvas
            assert axis["top_label_px"] >= 6.0, (title, axis)
        # the estimate's colour is on the chart's canvas: a drawn curve, not only data
        assert _pixels_near(png, c["box"], colour[title]) > 40, title


LEGEND_JS = """() => [...document.querySelectorAll(".u-legend .u-series")].map((r) => ({
  label: (r.querySelector(".u-label") || {}).textContent, shown: r.offsetParent !== null,
  colour: r.querySelector(".u-marker") ? getComputedStyle(r.querySelector(".u-marker")).borderColor : null}))"""


def test_the_legends_tell_truth_from_estimate(robot_page):
    """Truth has its own (lighter) colour in the legend; the yaw chart's invisible min-span series has none."""
    rows = robot_page.evaluate(LEGEND_JS)
    marker = {r["label"]: r["colour"] for r in rows if r["shown"]}
    for est, truth in (("roll", "roll truth"), ("pitch", "pitch truth"), ("yaw", "yaw truth"),
                       ("yaw rate", "yaw rate truth")):
        assert marker[est] and marker[truth] and marker[est] != marker[truth], (est, marker)
    assert "min span" not in marker and any(r["label"] == "min span" for r in rows)


def test_the_tank_views_say_there_is_no_position(robot_page):
    page = robot_page
    overview = page.locator("[data-tank-overview]").first
    overview.wait_for(timeout=10_000)
    assert wait_js(page, lambda: "position: none (vehicle sends no position)" in overview.inner_text(), 10.0)
    assert overview.locator("[data-position-source]").get_attribute("data-position-source") == "none"
    # the tank is drawn, with no fish and no track in it
    for view in ("top", "side"):
        svg = overview.locator(f"svg[data-view={view}]")
        assert svg.locator("rect").count() >= 1
        assert svg.locator("polyline").count() == 0 and svg.locator("path").count() == 0


def test_a_setpoint_is_drawn_only_while_the_mode_uses_it(robot, robot_page, artifacts):
    """Roll hold draws its setpoint; after STOP (Idle) the vehicle still reports its last roll_ref, and the
    chart draws a gap, not that stale value."""
    page = robot_page

    def roll_ref() -> dict[str, Any]:
        return _series(charts(page)[TITLES[0]], "roll setpoint")

    def newest(n: int) -> list[Any]:
        return page.evaluate(
            "([title, n]) => { const tp = Object.values(window.__viserTestpoints.uplots).find("
            "(t) => t.chart.root.querySelector('.u-title')?.textContent === title);"
            " const i = tp.chart.series.findIndex((s) => s.label === 'roll setpoint');"
            " return Array.from(tp.chart.data[i]).slice(-n); }", [TITLES[0], n])

    page.get_by_role("button", name=re.compile(r"^roll \+5")).click()
    assert wait_for(lambda: robot.watch.states[VID].mode == "roll_hold", 10.0), robot.watch.states[VID]
    assert wait_js(page, lambda: all(v is not None and abs(v - 5.0) < 0.01 for v in newest(5)), 15.0), newest(5)
    assert roll_ref()["drawn"]
    page.get_by_role("button", name=STOP_LABEL).click()
    assert wait_for(lambda: robot.watch.states[VID].mode == "idle", 10.0), robot.watch.states[VID]
    assert abs(robot.watch.states[VID].roll_ref) > 0.05  # the vehicle's own report: the stale roll hold value
    assert wait_js(page, lambda: all(v is None for v in newest(5)), 15.0), newest(5)
    s = roll_ref()
    assert s["finite"] > 0 and s["nulls"] >= 5  # roll hold, then a gap for Idle
    page.screenshot(path=str(artifacts / "ui_notruth_idle_after_roll_hold.png"))
