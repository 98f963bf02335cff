"""A real `boxfish sim` and `boxfish ui` on free loopback ports, with this process's own bus session logging
the setpoints that reach the bus: what the dashboard benchmarks (bench_ui, bench_gamepad) measure against."""

from __future__ import annotations

import re
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from tests.support.child import Child
from tests.support.ports import free_port

if TYPE_CHECKING:
    from groundstation.infra.bus import Bus

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--enable-unsafe-swiftshader"]
URL_RE = re.compile(r"boxfish dashboard: (http://127\.0\.0\.1:\d+)")


@dataclass
class Rig:
    """The running rig: the dashboard's URL and process, the bus session, the setpoints seen on it."""

    url: str
    ui: Child
    bus: Bus
    lock: threading.Lock = field(default_factory=threading.Lock)
    setpoints: list[tuple[float, float]] = field(default_factory=list)  # (wall time received, roll_ref)


@contextmanager
def sim_and_dashboard(vid: str = "boxfish1") -> Iterator[Rig]:
    """Start both, yield the rig, stop both (SIGINT, as a user's Ctrl-C) whatever happened."""
    from groundstation.infra import protocol
    from groundstation.infra.bus import BusConfig, open_session

    zenoh_ep = f"tcp/127.0.0.1:{free_port()}"
    sim = Child.boxfish("sim", "--listen", zenoh_ep)
    ui = None
    bus = None
    try:
        sim.wait_line("boxfish sim: vehicle", 120.0)
        ui = Child.boxfish("ui", "--connect", zenoh_ep, "--port", str(free_port()))
        url = ui.wait_match(URL_RE, 120.0).group(1)
        bus = open_session(BusConfig(connect=(zenoh_ep,)))
        rig = Rig(url=url, ui=ui, bus=bus)

        def on_sp(m: protocol.Setpoint, _k: str) -> None:
            with rig.lock:
                rig.setpoints.append((time.time(), m.roll_ref))

        bus.subscribe(protocol.setpoint_key(vid), protocol.Setpoint, on_sp)
        yield rig
    finally:
        if bus is not None:
            bus.close()
        if ui is not None:
            ui.stop(sig=signal.SIGINT, timeout=15.0, until_exit=True)
        sim.stop(sig=signal.SIGINT, timeout=15.0, until_exit=True)
