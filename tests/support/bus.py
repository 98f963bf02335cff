"""Test helpers for the bus: a sim server and a ground station as child processes, and a State recorder."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

from groundstation.infra import protocol
from groundstation.infra.bus import Bus, BusConfig, open_session, wait_for
from tests.support.child import Child, wait_until
from tests.support.ports import PYTHON

PROCS = Path(__file__).resolve().parent / "procs"


def start_sim(port: int, *extra: str, vid: str = protocol.DEFAULT_VID) -> Child:
    """`boxfish sim --listen tcp/127.0.0.1:<port>` as a child; returns once it says it listens."""
    argv = [PYTHON, "-m", "groundstation.cli", "sim", "--listen", f"tcp/127.0.0.1:{port}",
            "--vehicle-id", vid, *extra]
    child = Child(argv, f"sim:{port}")
    try:
        child.wait_line("listening on")
    except BaseException:
        child.close()
        raise
    return child


def start_gs(port: int, gs_id: str, *extra: str) -> Child:
    """tests/procs/gs_proc.py: a ground station that connects, announces itself and prints 'ready'."""
    argv = [PYTHON, str(PROCS / "gs_proc.py"), "--connect", f"tcp/127.0.0.1:{port}", "--gs-id", gs_id, *extra]
    child = Child(argv, f"gs:{gs_id}")
    try:
        child.wait_line("ready")
    except BaseException:
        child.close()
        raise
    return child


def client(port: int) -> Bus:
    """A peer session in this process that connects to the child listening on `port`, listens nowhere."""
    return open_session(BusConfig(listen=(), connect=(f"tcp/127.0.0.1:{port}",)))


class StateLog:
    """Every `State` of one vehicle, with its local arrival time (monotonic)."""

    def __init__(self, bus: Bus, vid: str = protocol.DEFAULT_VID) -> None:
        self.items: list[tuple[float, protocol.State]] = []
        self._lock = threading.Lock()
        self.sub = bus.subscribe(protocol.state_key(vid), protocol.State, self._on)

    def _on(self, msg: protocol.State, key: str) -> None:
        with self._lock:
            self.items.append((time.monotonic(), msg))

    def snapshot(self) -> list[tuple[float, protocol.State]]:
        with self._lock:
            return list(self.items)

    def latest(self) -> protocol.State | None:
        with self._lock:
            return self.items[-1][1] if self.items else None

    def wait(self, pred: Callable[[protocol.State], bool], timeout: float) -> tuple[float, protocol.State] | None:
        """The first (arrival time, State) from now on that satisfies `pred`, or None after `timeout`."""
        with self._lock:
            start = len(self.items)
        found: list[tuple[float, protocol.State]] = []

        def check() -> bool:
            with self._lock:
                for item in self.items[start:]:
                    if pred(item[1]):
                        found.append(item)
                        return True
            return False

        wait_for(check, timeout, interval=0.01)
        return found[0] if found else None


def has(flag: protocol.Flags) -> Callable[[protocol.State], bool]:
    return lambda s: bool(s.flags & flag)


class Watch:
    """The test's view of the bus: every State and vehicle-liveliness change, time-stamped."""

    def __init__(self, bus: Bus, vid: str = protocol.DEFAULT_VID) -> None:
        self.bus = bus
        self.states: list[tuple[float, protocol.State]] = []
        self.alive: list[tuple[float, bool]] = []
        self._lock = threading.Lock()
        bus.subscribe(protocol.state_key(vid), protocol.State, self._on_state)
        bus.watch_liveliness(protocol.vehicle_alive_key(vid), self._on_alive)

    def _on_state(self, m: protocol.State, key: str) -> None:
        with self._lock:
            self.states.append((time.monotonic(), m))

    def _on_alive(self, key: str, alive: bool) -> None:
        with self._lock:
            self.alive.append((time.monotonic(), alive))

    def last(self) -> protocol.State | None:
        with self._lock:
            return self.states[-1][1] if self.states else None

    def since(self, t: float) -> list[protocol.State]:
        with self._lock:
            return [m for ts, m in self.states if ts >= t]

    def is_alive(self) -> bool:
        with self._lock:
            return bool(self.alive) and self.alive[-1][1]

    def wait_state(self, pred, timeout: float, after: float | None = None) -> protocol.State | None:
        start = time.monotonic() if after is None else after

        def check() -> protocol.State | None:
            return next((m for m in self.since(start) if pred(m)), None)

        return wait_until(check, timeout)
