"""Gamepad change to the Setpoint on the bus, with the 3D view running, per stage.

Set-up as bench_ui: a headless `boxfish sim`, `boxfish ui --connect` at its defaults, one headless Chromium
page (software WebGL). The page's `navigator.getGamepads` serves a scripted pad whose state is a plan
over the wall clock: each change happens at its planned time whatever the page's main thread is doing
(as a real pad's does), so the figures include the page's polling and any frame it is busy rendering.
Two pages per run: `auto` opened as a user does (the page picks light 3D updates itself under software
WebGL) and `full` with `?fixedDpr=0.5` (the full 3D rate at half resolution). CHANGES roll-stick
changes with the deadman held, each to a new value; a change's latency is from its planned time to the
first Setpoint on ``cmd/setpoint`` with that change's roll (the benchmark's own zenoh peer, same clock).
Stages: change -> report (the page script sent the pad's report: its poll and main thread), report ->
bus (viser's websocket, the dashboard's worker, ControlPanel, zenoh). The page's main thread: the p90 gap
between two polls of the pads (the script polls every 10 ms; a longer gap is a frame or task in the way)
and the longest task the page reported.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import threading
import time
from typing import TYPE_CHECKING

from benchmarks.bench_ui import _median, _p90
from benchmarks.dashboard_rig import CHROMIUM, CHROMIUM_ARGS, sim_and_dashboard
from benchmarks.repeat import median_of_runs

if TYPE_CHECKING:
    from playwright.sync_api import BrowserContext

RUNS = 3
CHANGES = 20
GAP_MS = 400.0  # between planned changes: each is answered long before the next
ROLL_LIMIT_RAD = 1.0471975511965976  # the simulator's ROLL_SAT default (pi/3), 100 % sensitivity
PLAN_HOOK = """
window.__plan = []; window.__polls = []; window.__long = [];
try {
  new PerformanceObserver((l) => { for (const e of l.getEntries()) window.__long.push(e.duration); })
    .observe({type: "longtask", buffered: true});
} catch (e) {}
Object.defineProperty(navigator, "getGamepads", {configurable: true, value: () => {
  const now = Date.now(); let cur = null;
  if (window.__polls.length < 20000) window.__polls.push(now);
  for (const e of window.__plan) if (e[0] <= now) cur = e;
  if (cur === null) return [];
  return [{index: 0, id: "bench pad", mapping: "standard", connected: true, timestamp: now,
           axes: cur[1].slice(), buttons: cur[2].map((b) => ({pressed: !!b, touched: !!b, value: b}))}];
}});
"""


def _buttons(deadman: bool) -> list[int]:
    from groundstation.ground.ui import gamepad_map as gm

    return [1 if (k == gm.DEADMAN and deadman) else 0 for k in range(17)]


def _expected_roll(x: float) -> float:
    import math

    from groundstation.ground.ui import gamepad_map as gm

    deg = math.degrees(gm.shaped(x) * ROLL_LIMIT_RAD)
    return math.radians(round(deg / gm.ROLL_STEP_DEG) * gm.ROLL_STEP_DEG)


def _measure_page(ctx: BrowserContext, url: str, lock: threading.Lock, setpoints: list[tuple[float, float]]
                  ) -> dict[str, list[float]]:
    """One page: the plan of CHANGES stick changes, each change's milliseconds to the bus, by stage."""
    page = ctx.new_page()
    page.goto(url)
    page.locator("[data-link]").first.wait_for(timeout=120_000)
    time.sleep(5.0)  # first replay, shader compiles and the light switch done
    start = time.time() * 1000.0 + 1500.0
    xs = [(0.3 + 0.03 * k) * (1 if k % 2 == 0 else -1) for k in range(CHANGES)]
    plan = [[start - 1000.0, [0.0] * 4, _buttons(False)]]  # seen released first: the pad is armed
    plan += [[start + GAP_MS * k, [x, 0.0, 0.0, 0.0], _buttons(True)] for k, x in enumerate(xs)]
    page.evaluate(f"() => {{ window.__plan = {json.dumps(plan)}; window.__polls = []; window.__long = []; }}")
    time.sleep((start + GAP_MS * CHANGES - time.time() * 1000.0) / 1000.0 + 2.0)
    sent = page.evaluate("() => window.__boxfishPage.padSent")
    polls = page.evaluate("() => window.__polls")
    long_tasks = page.evaluate("() => window.__long")
    page.close()
    stages: dict[str, list[float]] = {"change_bus": [], "change_report": [], "report_bus": [],
                                      "poll_gap": [b - a for a, b in zip(polls, polls[1:], strict=False)],
                                      "long_task": long_tasks}
    with lock:
        got = list(setpoints)
    for k, x in enumerate(xs):
        at = start + GAP_MS * k
        want = _expected_roll(x)
        bus = next((1000.0 * t for t, r in got if abs(r - want) < 1e-6 and 1000.0 * t >= at), None)
        report = next((float(t) for _, t in sent if float(t) >= at), None)
        if bus is None:
            continue
        stages["change_bus"].append(bus - at)
        if report is not None and report <= bus:
            stages["change_report"].append(report - at)
            stages["report_bus"].append(bus - report)
    return stages


def run_once() -> dict[str, float]:
    """One run: fresh simulator, dashboard and browser; the `auto` page, then the `full` page."""
    from playwright.sync_api import sync_playwright

    with sim_and_dashboard() as rig:
        out: dict[str, float] = {}
        with sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
            ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, args=CHROMIUM_ARGS,
                                                       viewport={"width": 1280, "height": 800})
            ctx.add_init_script(PLAN_HOOK)
            for name, suffix in (("auto", ""), ("full", "?fixedDpr=0.5")):
                stages = _measure_page(ctx, rig.url + suffix, rig.lock, rig.setpoints)
                if not stages["change_bus"]:
                    raise RuntimeError(f"{name}: no gamepad setpoint reached the bus")
                out[f"{name}_change_to_bus_ms_p50"] = _median(stages["change_bus"])
                out[f"{name}_change_to_bus_ms_p90"] = _p90(stages["change_bus"])
                out[f"{name}_change_to_report_ms_p90"] = _p90(stages["change_report"] or [float("nan")])
                out[f"{name}_report_to_bus_ms_p90"] = _p90(stages["report_bus"] or [float("nan")])
                out[f"{name}_page_poll_gap_ms_p90"] = _p90(stages["poll_gap"] or [float("nan")])
                out[f"{name}_page_long_task_ms_max"] = max(stages["long_task"], default=0.0)
                out[f"{name}_samples"] = float(len(stages["change_bus"]))
            ctx.close()
        out["load_average_1min"] = os.getloadavg()[0]
        return out


def run(runs: int = RUNS) -> dict[str, float]:
    """`runs` independent runs; the medians of every figure (each run printed as it ends)."""
    return median_of_runs(run_once, runs)


if __name__ == "__main__":
    for name, value in run(int(sys.argv[1]) if len(sys.argv) > 1 else RUNS).items():
        print(f"{name:40s} {value:.3g}")
