"""Dashboard server CPU with one browser connected, and keydown-to-vehicle latency, split by stage.

Set-up as in the lab: a headless `boxfish sim` (own process, so the simulator's CPU is not counted),
a `boxfish ui --connect` dashboard at its defaults, one headless Chromium page (software WebGL, as on
any machine without a GPU). RUNS independent runs (fresh sim, dashboard and browser each); the figures
are the medians over the runs, and every run is printed too.

CPU: utime+stime of the dashboard process from /proc/<pid>/stat, median of five equal windows, as % of
one core, without and with the browser.

Latency of a key press on the roll slider, per stage (all stamps on the same wall clock):
  input     the browser received the key (the KeyboardEvent's timeStamp, before the page handled it)
  handler   the page's keydown listener ran (the page's main thread got to it)
  post      the page handed the GuiUpdateMessage to viser's websocket worker
  ws        the worker wrote it on the websocket
  bus       the resulting Setpoint arrived on ``cmd/setpoint`` (the benchmark's own zenoh peer)
  vehicle   the vehicle's State first reported the new roll reference
`slider_to_bus_*` is input -> bus (what the operator feels); `handler_to_bus_*` starts at the
server's listener instead (the server-side share alone); ws -> bus is network + server.

The page's rendering is reported too (3D frames per second and the main thread's long tasks), since
that is where the time goes when it is not throttled (docs/design.md "Rendering budget": a page rendering software WebGL
frames of ~1 s handled key presses seconds late). The dashboard throttles its 3D scene for that: it
re-sends nothing that did not visibly change (a still fish makes the browser render nothing), sends
the pose at 25 Hz and draws a scene of lines and ~2k triangles (so a frame takes tens of ms).
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import threading
import time
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from playwright.sync_api import Page, Worker

from benchmarks.dashboard_rig import CHROMIUM, CHROMIUM_ARGS, sim_and_dashboard
from benchmarks.repeat import median_of_runs

RUNS = 3
MEASURE_S = 10.0
PRESSES = 15

# Page-side stamps (installed before viser's code runs): the key's input time and handler time, and the
# hand-over of each GUI update to viser's websocket worker; the main thread's long tasks.
PAGE_HOOKS = """
window.__bench = {keys: [], posts: [], long: []};
window.addEventListener('keydown', e => window.__bench.keys.push([performance.timeOrigin + e.timeStamp, Date.now()]),
                        true);
const __post = Worker.prototype.postMessage;
Worker.prototype.postMessage = function (d, t) {
  if (d && d.type === 'send' && d.message && d.message.type === 'GuiUpdateMessage')
    window.__bench.posts.push(Date.now());
  return __post.call(this, d, t);
};
try {
  new PerformanceObserver(l => { for (const e of l.getEntries()) window.__bench.long.push(e.duration); })
    .observe({type: 'longtask', buffered: true});
} catch (e) {}
"""
# Worker-side stamp: viser's websocket worker writes GUI updates on the socket in its onmessage handler.
WORKER_HOOK = """() => { self.__sent = []; const handle = self.onmessage;
  self.onmessage = (e) => { handle(e);
    if (e.data && e.data.type === 'send' && e.data.message.type === 'GuiUpdateMessage') self.__sent.push(Date.now()); };
  return !!handle; }"""


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _cpu_percent(pid: int, seconds: float, parts: int = 5) -> float:
    """Median over `parts` equal windows of the process's CPU use, % of one core."""
    shares = []
    for _ in range(parts):
        c0, t0 = _cpu_s(pid), time.monotonic()
        time.sleep(seconds / parts)
        shares.append(100.0 * (_cpu_s(pid) - c0) / (time.monotonic() - t0))
    return statistics.median(shares)


def _p90(values: list[float]) -> float:
    return statistics.quantiles(values, n=10)[8] if len(values) >= 2 else values[0]


def _median(values: list[float]) -> float:
    return statistics.median(values) if values else float("nan")


def _grown(items: list[tuple[float, float]], n: int) -> bool:
    return len(items) > n


def _press_keys(page: Page, worker: Worker | None, lock: threading.Lock, setpoints: list[tuple[float, float]],
                refs: list[tuple[float, float]]) -> dict[str, list[float]]:
    """PRESSES arrow keys on the focused roll slider, alternating: each stage's milliseconds from the key's
    input to the setpoint on the bus and the vehicle's State (the worker's stamps when it was hooked)."""
    from groundstation.infra.bus import wait_for

    ident = page.locator("label", has_text="Roll setpoint [deg]").first.get_attribute("for")
    thumb = page.locator(f"[id='{ident}'] [role=slider]")
    thumb.focus()
    stages: dict[str, list[float]] = {k: [] for k in ("input_bus", "handler_bus", "input_handler",
                                                      "handler_post", "post_ws", "ws_bus", "vehicle")}
    for i in range(PRESSES):
        key = "ArrowRight" if i % 2 == 0 else "ArrowLeft"
        with lock:
            n_sp, n_ref = len(setpoints), len(refs)
        page.keyboard.press(key)
        if not wait_for(partial(_grown, setpoints, n_sp), 10.0):
            continue
        wait_for(partial(_grown, refs, n_ref), 5.0)
        k_input, k_handler = page.evaluate("() => window.__bench.keys[window.__bench.keys.length - 1]")
        t_post = page.evaluate("() => window.__bench.posts[window.__bench.posts.length - 1]")
        t_ws = worker.evaluate("() => self.__sent[self.__sent.length - 1]") if worker is not None else None
        with lock:
            t_bus = 1000.0 * setpoints[n_sp][0]
            t_vehicle = 1000.0 * refs[n_ref][0] if len(refs) > n_ref else None
        stages["input_bus"].append(t_bus - k_input)
        stages["handler_bus"].append(t_bus - k_handler)
        stages["input_handler"].append(k_handler - k_input)
        stages["handler_post"].append(t_post - k_handler)
        if t_ws is not None:
            stages["post_ws"].append(t_ws - t_post)
            stages["ws_bus"].append(t_bus - t_ws)
        if t_vehicle is not None:
            stages["vehicle"].append(t_vehicle - k_input)
        time.sleep(0.3)
    return stages


def run_once() -> dict[str, float]:
    """One run: fresh simulator, dashboard and browser."""
    from playwright.sync_api import sync_playwright

    from groundstation.infra import protocol
    from groundstation.infra.bus import wait_for

    with sim_and_dashboard() as rig:
        lock, setpoints, ui = rig.lock, rig.setpoints, rig.ui
        refs: list[tuple[float, float]] = []  # (wall time, State.roll_ref) on changes

        def on_state(m: protocol.State, _k: str) -> None:
            with lock:
                if not refs or refs[-1][1] != m.roll_ref:
                    refs.append((time.time(), m.roll_ref))

        rig.bus.subscribe(protocol.state_key("boxfish1"), protocol.State, on_state)
        if not wait_for(lambda: bool(refs), 30.0):
            raise RuntimeError("no telemetry from the simulator")
        time.sleep(2.0)
        idle = _cpu_percent(ui.proc.pid, MEASURE_S / 2)

        with sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
            ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, args=CHROMIUM_ARGS,
                                                       viewport={"width": 1280, "height": 800})
            ctx.add_init_script(PAGE_HOOKS)
            page = ctx.new_page()
            workers: list[Worker] = []
            page.on("worker", workers.append)
            page.goto(rig.url)
            page.locator("[data-link]").first.wait_for(timeout=120_000)
            time.sleep(3.0)  # first replay and shader compiles done
            hooked = bool(workers) and bool(workers[0].evaluate(WORKER_HOOK))
            page.evaluate("() => { window.__bench.long = []; }")
            frames0 = page.evaluate("() => window.__viserTestpoints.rendererInfo.render.frame")
            t0 = time.monotonic()
            busy = _cpu_percent(ui.proc.pid, MEASURE_S)
            fps = (page.evaluate("() => window.__viserTestpoints.rendererInfo.render.frame") - frames0) / (
                time.monotonic() - t0)
            long_tasks = page.evaluate("() => window.__bench.long")

            stages = _press_keys(page, workers[0] if hooked else None, lock, setpoints, refs)
            ctx.close()
        if not stages["input_bus"]:
            raise RuntimeError("no setpoint reached the bus")
        return {
            "ui_server_cpu_percent": busy,
            "ui_server_cpu_percent_no_browser": idle,
            "slider_to_bus_ms_p50": _median(stages["input_bus"]),
            "slider_to_bus_ms_p90": _p90(stages["input_bus"]),
            "slider_to_vehicle_ms_p50": _median(stages["vehicle"]),
            "handler_to_bus_ms_p50": _median(stages["handler_bus"]),
            "handler_to_bus_ms_p90": _p90(stages["handler_bus"]),
            "stage_input_to_handler_ms_p90": _p90(stages["input_handler"]),
            "stage_handler_to_post_ms_p90": _p90(stages["handler_post"]),
            "stage_post_to_ws_ms_p90": _p90(stages["post_ws"]) if stages["post_ws"] else float("nan"),
            "stage_ws_to_bus_ms_p90": _p90(stages["ws_bus"]) if stages["ws_bus"] else float("nan"),
            "page_3d_frames_per_s": fps,
            "page_long_tasks_per_s": len(long_tasks) / MEASURE_S,
            "page_long_task_ms_max": max(long_tasks) if long_tasks else 0.0,
            "slider_samples": float(len(stages["input_bus"])),
        }


def run(runs: int = RUNS) -> dict[str, float]:
    """`runs` independent runs; the medians of every figure (each run printed as it ends)."""
    return median_of_runs(run_once, runs)


if __name__ == "__main__":
    for name, value in run(int(sys.argv[1]) if len(sys.argv) > 1 else RUNS).items():
        print(f"{name:40s} {value:.3g}")
