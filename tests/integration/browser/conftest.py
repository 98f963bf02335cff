"""Browser-test harness: Debian Chromium driven by Playwright, and a real `boxfish ui` child process.

Chromium runs headless with software WebGL (SwiftShader) and a fresh user-data dir per module
(docs/design.md launch arguments); Playwright's own browser download is never used. The dashboard runs
as the user would start it (the CLI, in-process simulator) with its zenoh peer listening on a known
loopback port, so the test can watch the bus from its own session.
"""

from __future__ import annotations

import contextlib
import re
import signal
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from groundstation.infra import protocol
from groundstation.infra.bus import Bus, BusConfig, open_session, wait_for
from tests.support.child import Child
from tests.support.ports import free_port

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--enable-unsafe-swiftshader",
]
VIEWPORT = {"width": 1280, "height": 800}
URL_RE = re.compile(r"boxfish dashboard: (http://127\.0\.0\.1:\d+)")


def pytest_collection_modifyitems(config: Any, items: list[Any]) -> None:
    if Path(CHROMIUM).exists():
        return
    skip = pytest.mark.skip(reason=f"{CHROMIUM} not installed (Debian package 'chromium'; `make browser`)")
    for item in items:
        if "browser" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="module")
def chromium() -> Iterator[Any]:
    """A persistent Chromium context with a fresh profile; pages come from `new_page()`."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p, tempfile.TemporaryDirectory(prefix="boxfish-chromium-") as profile:
        ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, args=CHROMIUM_ARGS,
                                                   viewport=VIEWPORT)
        try:
            yield ctx
        finally:
            ctx.close()


@dataclass
class BusWatch:
    """The test's own zenoh peer: records setpoints and the latest State per vehicle."""

    bus: Bus
    lock: threading.Lock = field(default_factory=threading.Lock)
    setpoints: list[tuple[float, protocol.Setpoint]] = field(default_factory=list)
    states: dict[str, protocol.State] = field(default_factory=dict)

    def start(self) -> BusWatch:
        self.bus.subscribe("boxfish/*/cmd/setpoint", protocol.Setpoint, self._sp)
        self.bus.subscribe(protocol.STATE_SELECTOR, protocol.State, self._st)
        return self

    def _sp(self, m: protocol.Setpoint, _key: str) -> None:
        with self.lock:
            self.setpoints.append((time.monotonic(), m))

    def _st(self, m: protocol.State, _key: str) -> None:
        with self.lock:
            self.states[m.vid] = m

    def last_setpoint(self) -> protocol.Setpoint | None:
        with self.lock:
            return self.setpoints[-1][1] if self.setpoints else None


@dataclass
class DashboardProc:
    child: Child
    url: str
    zenoh: str
    watch: BusWatch

    def stop(self) -> None:
        self.watch.bus.close()
        self.child.stop(sig=signal.SIGINT, timeout=15.0, until_exit=True)


def start_dashboard(extra: list[str] | None = None, defaults: bool = False) -> DashboardProc:
    """`boxfish ui` with the in-process simulator. The browser tests check behaviour, not rates: the
    3D pose goes at 25 Hz and the charts at 5 Hz so that software WebGL keeps up (bench_ui measures
    the default rates); `defaults`: the dashboard's own rates, as a user starts it."""
    zport = free_port()
    endpoint = f"tcp/127.0.0.1:{zport}"
    rates = [] if defaults else ["--pose-hz", "25", "--plot-hz", "5"]
    child = Child.boxfish("ui", "--port", str(free_port()), "--listen", endpoint, "--gs-id", "gs-browser",
                          *rates, *(extra or []), name="dashboard")
    try:
        url = child.wait_match(URL_RE, 90.0).group(1)
        watch = BusWatch(open_session(BusConfig(connect=(endpoint,)))).start()
    except BaseException:
        child.stop(kill=True)
        raise
    if not wait_for(lambda: "boxfish1" in watch.states, 30.0):
        watch.bus.close()
        child.stop(kill=True)
        raise AssertionError("no telemetry from the dashboard's simulator:\n" + child.output())
    return DashboardProc(child, url, endpoint, watch)


@contextlib.contextmanager
def running_dashboard(extra: list[str] | None = None, defaults: bool = False) -> Iterator[DashboardProc]:
    """`start_dashboard` for the length of a `with` block."""
    d = start_dashboard(extra, defaults)
    try:
        yield d
    finally:
        d.stop()


@contextlib.contextmanager
def opened_page(ctx: Any, url: str, light: bool = True) -> Iterator[Any]:
    """`open_dashboard` for the length of a `with` block."""
    pg = open_dashboard(ctx, url, light=light)
    try:
        yield pg
    finally:
        pg.close()


@pytest.fixture(scope="module")
def dashboard() -> Iterator[DashboardProc]:
    with running_dashboard() as d:
        yield d


@pytest.fixture(scope="module")
def page(chromium: Any, dashboard: DashboardProc) -> Iterator[Any]:
    """One dashboard page shared by the module's tests (a page load costs seconds in software WebGL)."""
    with opened_page(chromium, dashboard.url) as pg:
        yield pg


# ---- page helpers ------------------------------------------------------------------------------


# Render the 3D view at half resolution (software WebGL on a shared 2-core box). With the parameter the
# dashboard's page script leaves the page at full 3D rate; without it, as a user opens the page, the
# script picks the light 3D rate and the same resolution itself (groundstation/ground/ui/page_script.py).
LIGHT = "?fixedDpr=0.5"


def open_dashboard(ctx: Any, url: str, light: bool = True, dismiss: bool = True) -> Any:
    """A page showing the dashboard with live telemetry; the headless software-WebGL notice dismissed
    (it would cover part of the screenshots)."""
    page = ctx.new_page()
    page.goto(url + (LIGHT if light else ""))
    page.locator("[data-link]").first.wait_for(timeout=60_000)  # the link card of a live vehicle
    if dismiss:
        dismiss_webgl_notice(page)
    return page


def dismiss_webgl_notice(page: Any) -> None:
    notice = page.locator(".mantine-Notification-root", has_text="Software WebGL")
    try:
        notice.first.wait_for(timeout=3000)
    except Exception:
        return
    notice.first.locator("button").click()
    page.mouse.move(VIEWPORT["width"] / 2, VIEWPORT["height"] - 20)  # off the notifications: a hovered one
    # (the dashboard's "3D updates: light" slides into the same place) would never auto-close


def slider(page: Any, label: str) -> Any:
    """The Mantine slider thumb of the viser slider labelled `label` (docs/design.md: label for=ID)."""
    ident = page.locator("label", has_text=label).first.get_attribute("for")
    return page.locator(f"[id='{ident}'] [role=slider]")


def slider_value(page: Any, label: str) -> float:
    return float(slider(page, label).get_attribute("aria-valuenow"))


def press(page: Any, label: str, key: str, times: int) -> None:
    thumb = slider(page, label)
    thumb.focus()
    for _ in range(times):
        page.keyboard.press(key)


def canvas_stats(png: bytes, box: dict[str, float]) -> tuple[float, int]:
    """(pixel std, number of distinct colours) of the canvas region of a screenshot."""
    import io

    from PIL import Image

    img = Image.open(io.BytesIO(png)).convert("RGB")
    x0, y0 = int(box["x"]), int(box["y"])
    crop = np.asarray(img.crop((x0, y0, x0 + int(box["width"]), y0 + int(box["height"]))), dtype=float)
    colours = len(np.unique(crop.reshape(-1, 3).astype(np.uint8), axis=0))
    return float(crop.std()), colours


def scene_node(page: Any, name: str) -> dict[str, Any] | None:
    """A scene node as the browser holds it: present in the scene tree, pose from viser's pose buffer
    (the pose the three.js object is drawn with; viser keeps it outside React for speed)."""
    return page.evaluate(
        "(n) => { const s = window.__viserSceneTree && window.__viserSceneTree.getState()[n];"
        " if (!s) return null; const m = window.__viserMutable;"
        " const p = m && m.nodePoseData ? m.nodePoseData[n] : null;"
        " return {wxyz: p ? p.wxyz : s.wxyz, position: p ? p.position : s.position}; }", name)


def uplot_lengths(page: Any) -> list[int]:
    return page.evaluate(
        "() => Object.values((window.__viserTestpoints || {}).uplots || {})"
        ".map(tp => tp.chart.data && tp.chart.data[0] ? tp.chart.data[0].length : 0)")


def wait_js(page: Any, fn: Any, timeout: float = 20.0, interval: float = 0.1) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if fn():
            return True
        page.wait_for_timeout(int(interval * 1000))
    return False
