"""The dashboard in real headless Chromium: renders, commands the vehicle, stays in sync, survives a
reload, and refuses a websocket from a foreign origin."""

from __future__ import annotations

import http.server
import math
import socket
import threading

import pytest
import viser

from groundstation.infra.bus import wait_for
from sim.frames import quat_to_euler
from tests.integration.browser.conftest import (
    canvas_stats,
    open_dashboard,
    press,
    scene_node,
    slider_value,
    uplot_lengths,
    wait_js,
)
from tests.support.ports import free_port

pytestmark = pytest.mark.browser


def test_page_loads_and_the_3d_canvas_renders(page, artifacts):
    assert wait_js(page, lambda: scene_node(page, "/fish/body") is not None, 30.0)
    assert wait_js(page, lambda: len(uplot_lengths(page)) >= 3 and min(uplot_lengths(page)) > 20, 30.0)
    page.wait_for_timeout(1500)  # let the fish model and a few frames render
    png = page.screenshot(path=str(artifacts / "ui_dashboard_load.png"))
    canvas = page.locator("canvas").first
    box = canvas.bounding_box()
    assert box is not None and box["width"] > 300 and box["height"] > 300
    std, colours = canvas_stats(png, box)
    assert std > 8.0 and colours > 200, f"3D canvas looks blank (std {std:.1f}, {colours} colours)"
    assert page.get_by_text("Boxfish ground station").count() >= 1
    assert page.locator(".tabler-icon-share").count() == 0  # no share button


def test_roll_slider_changes_the_vehicle_setpoint_and_the_fish_rolls(page, dashboard, artifacts):
    watch = dashboard.watch
    press(page, "Roll setpoint [deg]", "ArrowRight", 3)  # keyboard steps of 1 deg ...
    press(page, "Roll setpoint [deg]", "End", 1)  # ... then to the end: the paper's pi/2 step (Fig. 11)
    target = math.radians(90.0)
    assert wait_for(lambda: (sp := watch.last_setpoint()) is not None
                    and sp.roll_ref == pytest.approx(target), 10.0), watch.last_setpoint()
    assert watch.last_setpoint().mode == "roll_hold" and watch.last_setpoint().gs_id == "gs-browser"
    # The vehicle reports the new reference and rolls; the fish in the browser's scene rolls too.
    assert wait_for(lambda: abs(watch.states["boxfish1"].roll_ref - target) < 1e-6, 10.0)
    assert wait_for(lambda: watch.states["boxfish1"].roll > target - math.radians(15), 20.0)

    def fish_roll() -> float:
        node = scene_node(page, "/fish")
        return quat_to_euler(*node["wxyz"])[0] if node and node.get("wxyz") else 0.0

    assert wait_js(page, lambda: fish_roll() > target - math.radians(15), 20.0), fish_roll()
    page.wait_for_timeout(800)
    page.screenshot(path=str(artifacts / "ui_dashboard_rolled.png"))


def test_two_pages_stay_in_sync_and_a_reload_restores_the_state(page, chromium, dashboard):
    a = page
    b = open_dashboard(chromium, dashboard.url, dismiss=False)
    try:
        yaw0 = slider_value(a, "Yaw setpoint [deg]")
        press(a, "Yaw setpoint [deg]", "ArrowLeft", 4)
        want = yaw0 - 4
        assert wait_js(b, lambda: slider_value(b, "Yaw setpoint [deg]") == pytest.approx(want), 10.0)
        assert wait_for(lambda: dashboard.watch.last_setpoint().yaw_ref == pytest.approx(math.radians(want)), 10.0)
        # The mode the slider selected shows on the other page as well.
        assert wait_js(b, lambda: b.get_by_text("Yaw hold (banked turn)").count() > 0, 10.0)
        # ... and the other way round.
        press(b, "Yaw setpoint [deg]", "ArrowRight", 2)
        want += 2
        assert wait_js(a, lambda: slider_value(a, "Yaw setpoint [deg]") == pytest.approx(want), 10.0)
        # Reload: the server-side state comes back, not the page defaults.
        a.reload()
        a.locator("[data-link]").first.wait_for(timeout=60_000)
        assert slider_value(a, "Yaw setpoint [deg]") == pytest.approx(want)
        assert a.get_by_text("Yaw hold (banked turn)").count() > 0
    finally:
        b.close()


class _Page(http.server.BaseHTTPRequestHandler):
    """A page on another origin that tries to open the dashboard's websocket."""

    target = ""

    def do_GET(self) -> None:  # noqa: N802 (http.server API)
        body = f"""<html><body><pre id=r>pending</pre><script>
            const ws = new WebSocket("{self.target}", ["viser-v{viser.__version__}"]);
            ws.onopen = () => document.getElementById('r').textContent = 'open';
            ws.onerror = () => document.getElementById('r').textContent = 'refused';
            </script></body></html>""".encode()
        self.send_response(200)
        self.send_header("Content-Type", "text/html")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args: object) -> None:
        pass


def test_a_websocket_from_a_foreign_origin_is_refused(chromium, dashboard):
    ws_url = dashboard.url.replace("http://", "ws://")
    _Page.target = ws_url
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", free_port()), _Page)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    page = chromium.new_page()
    try:
        page.goto(f"http://127.0.0.1:{srv.server_address[1]}/")
        assert wait_js(page, lambda: page.inner_text("#r") != "pending", 15.0)
        assert page.inner_text("#r") == "refused"
    finally:
        page.close()
        srv.shutdown()
        srv.server_close()
    # The same handshake from a raw client: a foreign Origin gets 403, the page's own gets 101.
    port = int(dashboard.url.rsplit(":", 1)[1])
    for origin, status in (("http://evil.example", b"403"), (dashboard.url, b"101")):
        req = (f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
               f"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
               f"Sec-WebSocket-Protocol: viser-v{viser.__version__}\r\nOrigin: {origin}\r\n\r\n")
        with socket.create_connection(("127.0.0.1", port), timeout=5) as c:
            c.sendall(req.encode())
            assert status in c.recv(4096).split(b"\r\n", 1)[0]
