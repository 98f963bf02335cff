"""Test helpers for the bus: child processes (sim server, ground station) and a State recorder.

Every child is started with a pipe that a thread drains (so it never blocks on a full pipe) and is
killed in `close()`; use the context managers so that a failing test still cleans up.
"""

from __future__ import annotations

import collections
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from groundstation import protocol
from groundstation.bus import Bus, BusConfig, open_session, wait_for

ROOT = Path(__file__).resolve().parent.parent
PROCS = Path(__file__).resolve().parent / "procs"
PYTHON = sys.executable
STARTUP_S = 60.0  # a child's imports + numba warm-up on a loaded 2-core machine


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


class Child:
    """A child process whose merged stdout/stderr lines are collected by a thread."""

    def __init__(self, argv: Sequence[str], name: str) -> None:
        self.name = name
        self.lines: collections.deque[str] = collections.deque(maxlen=2000)
        self._cond = threading.Condition()
        self.proc = subprocess.Popen(list(argv), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env=child_env(), cwd=str(ROOT), text=True,
                                     start_new_session=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()

    def wait_line(self, needle: str, timeout: float = STARTUP_S) -> str:
        """The first output line containing `needle`; AssertionError (with the output) on timeout/exit."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for line in self.lines:
                    if needle in line:
                        return line
                if self.proc.poll() is not None and not self._reader.is_alive():
                    break
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(min(left, 0.2))
        raise AssertionError(f"{self.name}: no line with {needle!r} (rc={self.proc.poll()}):\n" + self.output())

    def output(self) -> str:
        return "\n".join(self.lines)

    def signal(self, sig: int) -> None:
        self.proc.send_signal(sig)

    def close(self, graceful: bool = False) -> None:
        """Kill the child (SIGKILL: tests need no orderly exit); graceful: SIGTERM first, 5 s grace."""
        if self.proc.poll() is None:
            try:
                if graceful:
                    os.kill(self.proc.pid, signal.SIGCONT)  # a stopped child cannot act on SIGTERM
                    self.proc.terminate()
                    self.proc.wait(timeout=5)
            except (subprocess.TimeoutExpired, ProcessLookupError):
                pass
            if self.proc.poll() is None:
                self.proc.kill()
            self.proc.wait(timeout=5)
        self._reader.join(timeout=2)

    def __enter__(self) -> Child:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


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
