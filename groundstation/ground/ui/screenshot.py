"""Render the README screenshot: `python -m groundstation.ground.ui.screenshot docs/dashboard.png`.

Why a module: the picture in the README should be reproducible from the code it shows. It starts the
dashboard with the in-process simulator as `boxfish ui` does (circling the tank centre, docs/design.md
"The first minute"), lets it fly for --settle seconds (a loop and a half: the tank overview shows the
circle, the follow camera looks across the tank, the charts show the banked turn), and photographs the
page in headless Chromium (Debian /usr/bin/chromium; no browser download), 1280 x 800, optimised PNG.
The page is opened with ?fixedDpr=1 (full resolution: a picture, not an operator's page; see "Rendering
budget"). --ghost shows the truth ghost too.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--enable-unsafe-swiftshader"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, nargs="?", default=Path("docs/dashboard.png"))
    ap.add_argument("--settle", type=float, default=33.0, help="seconds of flight before the picture")
    ap.add_argument("--ghost", action="store_true", help="show the truth ghost (View tab)")
    args = ap.parse_args(argv)

    from PIL import Image
    from playwright.sync_api import sync_playwright

    from groundstation.ground.ui.dashboard import Dashboard, UiConfig
    from groundstation.infra.bus import BusConfig, open_session, wait_for
    from groundstation.vehicle.sim_node import SimNode, circling_start
    from sim.params import TankParams

    bus = open_session(BusConfig())
    node = SimNode(bus, "boxfish1", start=circling_start(TankParams())).start()
    dash = Dashboard(bus, "gs-screenshot", UiConfig(port=0)).start()
    try:
        assert wait_for(lambda: dash.selection.vid == "boxfish1", 30.0)
        with sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
            ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, args=CHROMIUM_ARGS,
                                                       viewport={"width": 1280, "height": 800})
            page = ctx.new_page()
            page.goto(dash.url + "?fixedDpr=1")
            page.locator("[data-link]").first.wait_for(timeout=120_000)
            notice = page.locator(".mantine-Notification-root", has_text="Software WebGL")
            try:
                notice.first.wait_for(timeout=5000)
                notice.first.locator("button").click()
            except Exception:
                pass
            dash.view.ghost.value = args.ghost
            time.sleep(max(0.0, args.settle - node.vehicle.t))
            png = args.out.with_suffix(".raw.png")
            args.out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(png))
            ctx.close()
        img = Image.open(png).convert("RGB")
        img.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(args.out, optimize=True)
        png.unlink()
        print(f"wrote {args.out} ({args.out.stat().st_size // 1024} KiB)")
    finally:
        dash.stop()
        node.stop()
        bus.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
