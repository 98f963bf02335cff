"""Dashboard server CPU with one browser connected, and slider-to-vehicle latency.

Set-up as in the lab: a headless `boxfish sim` (own process, so the simulator's CPU is not counted),
a `boxfish ui --connect` dashboard at its defaults (pose 50 Hz, 3 uPlot charts at 20 Hz), one
headless Chromium page. CPU: utime+stime of the dashboard process from /proc/<pid>/stat, median of five
2 s windows (MEASURE_S in all), as % of one core. Latency: the page records the wall-clock time of each keydown on the
roll slider; the benchmark's own zenoh peer records when the resulting Setpoint arrives on
``cmd/setpoint`` (the vehicle's input) and when the vehicle's State first reports the new roll
reference (the vehicle applied it). Same machine, same clock.
"""

from __future__ import annotations

import os
import re
import signal
import statistics
import tempfile
import threading
import time
from pathlib import Path

from tests.support.child import Child
from tests.support.ports import free_port

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--enable-unsafe-swiftshader"]
MEASURE_S = 10.0
PRESSES = 15
URL_RE = re.compile(r"boxfish dashboard: (http://127\.0\.0\.1:\d+)")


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


def run() -> dict[str, float]:
    from playwright.sync_api import sync_playwright

    from groundstation import protocol
    from groundstation.bus import BusConfig, open_session, wait_for

    zenoh_ep = f"tcp/127.0.0.1:{free_port()}"
    sim = Child.boxfish("sim", "--listen", zenoh_ep)
    ui = None
    bus = None
    try:
        sim.wait_line("boxfish sim: vehicle", 120.0)
        ui = Child.boxfish("ui", "--connect", zenoh_ep, "--port", str(free_port()))
        url = ui.wait_match(URL_RE, 120.0).group(1)
        bus = open_session(BusConfig(connect=(zenoh_ep,)))
        lock = threading.Lock()
        setpoints: list[tuple[float, float]] = []  # (wall time received, roll_ref)
        refs: list[tuple[float, float]] = []  # (wall time, State.roll_ref) on changes

        def on_sp(m: protocol.Setpoint, _k: str) -> None:
            with lock:
                setpoints.append((time.time(), m.roll_ref))

        def on_state(m: protocol.State, _k: str) -> None:
            with lock:
                if not refs or refs[-1][1] != m.roll_ref:
                    refs.append((time.time(), m.roll_ref))

        bus.subscribe(protocol.setpoint_key("boxfish1"), protocol.Setpoint, on_sp)
        bus.subscribe(protocol.state_key("boxfish1"), protocol.State, on_state)
        if not wait_for(lambda: bool(refs), 30.0):
            raise RuntimeError("no telemetry from the simulator")
        time.sleep(2.0)
        idle = _cpu_percent(ui.proc.pid, MEASURE_S / 2)

        with sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
            ctx = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, args=CHROMIUM_ARGS,
                                                       viewport={"width": 1280, "height": 800})
            page = ctx.new_page()
            page.goto(url)
            page.locator("[data-link]").first.wait_for(timeout=120_000)
            time.sleep(3.0)  # first replay and shader compiles done
            busy = _cpu_percent(ui.proc.pid, MEASURE_S)

            ident = page.locator("label", has_text="Roll setpoint [deg]").first.get_attribute("for")
            thumb = page.locator(f"[id='{ident}'] [role=slider]")
            page.evaluate("() => { window.__keys = []; document.addEventListener('keydown',"
                          " () => window.__keys.push(Date.now()), true); }")
            thumb.focus()
            to_bus: list[float] = []
            to_vehicle: list[float] = []
            for i in range(PRESSES):
                key = "ArrowRight" if i % 2 == 0 else "ArrowLeft"
                with lock:
                    n_sp, n_ref = len(setpoints), len(refs)
                page.keyboard.press(key)
                if not wait_for(lambda n=n_sp: len(setpoints) > n, 10.0):
                    continue
                wait_for(lambda n=n_ref: len(refs) > n, 5.0)
                t_key = page.evaluate("() => window.__keys[window.__keys.length - 1]") / 1000.0
                with lock:
                    to_bus.append(1000.0 * (setpoints[n_sp][0] - t_key))
                    if len(refs) > n_ref:
                        to_vehicle.append(1000.0 * (refs[n_ref][0] - t_key))
                time.sleep(0.3)
            ctx.close()
        if not to_bus:
            raise RuntimeError("no setpoint reached the bus")
        q = statistics.quantiles(to_bus, n=10) if len(to_bus) >= 2 else [to_bus[0]] * 9
        return {
            "ui_server_cpu_percent": busy,
            "ui_server_cpu_percent_no_browser": idle,
            "slider_to_vehicle_ms_p50": statistics.median(to_vehicle) if to_vehicle else float("nan"),
            "slider_to_bus_ms_p50": statistics.median(to_bus),
            "slider_to_bus_ms_p90": q[8],
            "slider_samples": float(len(to_bus)),
        }
    finally:
        if bus is not None:
            bus.close()
        if ui is not None:
            ui.stop(sig=signal.SIGINT, timeout=15.0, until_exit=True)
        sim.stop(sig=signal.SIGINT, timeout=15.0, until_exit=True)


if __name__ == "__main__":
    for k, v in run().items():
        print(f"{k:40s} {v:.3g}")
