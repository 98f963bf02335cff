"""One helper for every child process the tests and benchmarks start (`boxfish ...`, scripts).

A thread drains the child's merged stdout/stderr into a bounded list of lines, so the child never blocks on
a full pipe and a failing test can show what the child said. Children run in their own session (a signal
to the test runner does not reach them) and are always ended: use the context manager.
"""

from __future__ import annotations

import collections
import os
import re
import signal as _signal
import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from tests.support.ports import PYTHON, ROOT

STARTUP_S = 60.0  # a child's imports + numba warm-up on a loaded 2-core machine


def child_env() -> dict[str, str]:
    """Environment of a child: unbuffered output, the project first on the import path."""
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def wait_until(pred: Callable[[], Any], timeout: float, interval: float = 0.02) -> Any:
    """Poll `pred` until it returns something truthy or `timeout` s pass; returns its last value."""
    end = time.monotonic() + timeout
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() >= end:
            return v
        time.sleep(interval)


class Child:
    """A child process whose output lines are collected by a thread."""

    def __init__(self, argv: Sequence[str], name: str | None = None) -> None:
        self.argv = list(argv)
        self.name = name or " ".join(self.argv[-3:])
        self.lines: collections.deque[str] = collections.deque(maxlen=4000)
        self._cond = threading.Condition()
        self.proc = subprocess.Popen(self.argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env=child_env(), cwd=str(ROOT), text=True,
                                     errors="replace", start_new_session=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    @classmethod
    def boxfish(cls, *args: str, name: str | None = None) -> Child:
        """`boxfish ARGS...` (the real entry point, `python -m groundstation.cli`)."""
        return cls([PYTHON, "-m", "groundstation.cli", *args], name or f"boxfish {' '.join(args[:1])}")

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()

    def wait_match(self, pattern: str | re.Pattern[str], timeout: float = STARTUP_S) -> re.Match[str]:
        """The first match of `pattern` in an output line; AssertionError (with the output) on timeout or
        exit."""
        rx = re.compile(pattern) if isinstance(pattern, str) else pattern
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for line in self.lines:
                    m = rx.search(line)
                    if m:
                        return m
                if self.proc.poll() is not None and not self._reader.is_alive():
                    break
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(min(left, 0.2))
        raise AssertionError(f"{self.name}: no line matching {rx.pattern!r} (rc={self.proc.poll()}):\n"
                             + self.output())

    def wait_line(self, needle: str, timeout: float = STARTUP_S) -> str:
        """The first output line containing `needle`; AssertionError (with the output) on timeout or exit."""
        return self.wait_match(re.escape(needle), timeout).string

    def output(self) -> str:
        with self._cond:
            return "\n".join(self.lines)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def signal(self, sig: int) -> None:
        self.proc.send_signal(sig)

    def stop(self, kill: bool = False, timeout: float = 10.0, sig: int = _signal.SIGTERM,
             until_exit: bool = False) -> int | None:
        """Send `sig` (SIGTERM) and wait for the exit, or (unless `until_exit`) for the child's own
        "... stopped" line (the interpreter teardown of numpy/scipy/numba takes seconds on a loaded machine
        and proves nothing), then SIGKILL the child's whole process group. `kill`: SIGKILL at once (a
        crash). Returns the exit code (None if it had to be killed)."""
        code: int | None = None
        if self.proc.poll() is None:
            if kill:
                self._kill_group()
            else:
                try:
                    os.kill(self.proc.pid, _signal.SIGCONT)  # a stopped child cannot act on a signal
                    self.proc.send_signal(sig)
                except ProcessLookupError:
                    pass
                wait_until(lambda: self.proc.poll() is not None
                           or (not until_exit and " stopped" in self.output()), timeout)
                try:
                    code = self.proc.wait(0.5)
                except subprocess.TimeoutExpired:
                    self._kill_group()
            self.proc.wait(5)
        else:
            code = self.proc.returncode
        self._reader.join(timeout=2)
        return code

    def _kill_group(self) -> None:
        try:
            os.killpg(self.proc.pid, _signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            self.proc.kill()

    def close(self, graceful: bool = False) -> None:
        """End the child: SIGKILL (tests need no orderly exit), or with `graceful` SIGTERM first."""
        if graceful:
            self.stop(timeout=5.0)
        else:
            self.stop(kill=True)

    def __enter__(self) -> Child:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Child({' '.join(self.argv)})"
