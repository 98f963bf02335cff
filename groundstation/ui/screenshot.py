"""Render the README screenshot: `python -m groundstation.ui.screenshot docs/dashboard.png`.

Why a module: the picture in the README should be reproducible from the code it shows. It starts the
dashboard with the in-process simulator, flies two roll-hold steps (+30 deg, then -30 deg, like the
tethered experiments of Fig. 11) so the charts have content, and photographs the page in headless
Chromium (Debian /usr/bin/chromium; no browser download), 1280 x 800, optimised PNG.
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
    ap.add_argument("--step", type=float, default=30.0, help="roll step size, deg")
    ap.add_argument("--hold", type=float, default=3.5, help="seconds per step")
    args = ap.parse_args(argv)

    from PIL import Image
    from playwright.sync_api import sync_playwright

    from groundstation.bus import BusConfig, open_session, wait_for
    from groundstation.sim_node import SimNode
    from groundstation.ui.dashboard import Dashboard, UiConfig

    bus = open_session(BusConfig())
    node = SimNode(bus, "boxfish1").start()
    dash = Dashboard(bus, "gs-screenshot", UiConfig(port=0)).start()
    try:
        assert wait_for(lambda: dash.selection.vid == "boxfish1", 30.0)
        with sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
            ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, args=CHROMIUM_ARGS,
                                                       viewport={"width": 1280, "height": 800})
            page = ctx.new_page()
            page.goto(dash.url)
            page.locator("[data-link]").first.wait_for(timeout=120_000)
            notice = page.locator(".mantine-Notification-root", has_text="Software WebGL")
            if notice.count():
                notice.first.locator("button").click()
            dash.sim.reset.value = True  # a fresh fish in mid-water, start-up calibration, then the steps
            time.sleep(2.5)
            dash.control.roll.value = args.step
            time.sleep(args.hold)
            dash.control.roll.value = -args.step
            time.sleep(args.hold)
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
