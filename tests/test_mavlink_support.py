"""Helpers for the MAVLink tests: child `boxfish` processes, a raw MAVLink client, waits (no tests here)."""

from __future__ import annotations

import bisect
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from conftest import ROOT

from groundstation.mavlink import dialect as d
from groundstation.mavlink.link import MavLink, Received

PYTHON = sys.executable


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


class Child:
    """A `boxfish ...` child process whose output goes to a log file (shown when a test fails)."""

    def __init__(self, *args: str) -> None:
        self.args = args
        self.log = Path(tempfile.mkstemp(prefix="boxfish-", suffix=".log")[1])
        self._fh = self.log.open("wb")
        self.proc = subprocess.Popen([PYTHON, "-m", "groundstation.cli", *args], cwd=ROOT, env=child_env(),
                                     stdout=self._fh, stderr=subprocess.STDOUT)

    def output(self) -> str:
        return self.log.read_text(errors="replace")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, kill: bool = False) -> None:
        """SIGTERM and wait for the child's own "... stopped" log line (its clean shutdown), then SIGKILL:
        the interpreter teardown of numpy/scipy/numba/matplotlib takes seconds on a loaded machine and
        proves nothing. `kill`: SIGKILL at once (a crash)."""
        if self.proc.poll() is None:
            if kill:
                self.proc.kill()
            else:
                self.proc.terminate()
                wait_until(lambda: self.proc.poll() is not None or " stopped" in self.output(), 10.0)
                try:
                    self.proc.wait(0.3)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
            self.proc.wait(5)
        self._fh.close()

    def __repr__(self) -> str:
        return f"Child({' '.join(self.args)})"


class Client:
    """A raw MAVLink 2 ground-station endpoint for tests, with a log of everything received."""

    def __init__(self, endpoint: str = "udpin:127.0.0.1:0", *, sysid: int = 255, compid: int = 190,
                 key: bytes | None = None) -> None:
        self.link = MavLink(endpoint, system_id=sysid, component_id=compid, key=key)
        self.mav = self.link.mav
        self.log: list[Received] = []

    @property
    def port(self) -> int:
        return self.link.transport.local_address[1]

    def pump(self, seconds: float) -> list[Received]:
        out: list[Received] = []
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                break
            got = self.link.poll(min(0.02, left))
            out += got
        self.log += out
        return out

    def wait(self, mtype: str, pred: Callable[[Any], bool] = lambda m: True, timeout: float = 5.0,
             after: float | None = None) -> Any | None:
        """The first `mtype` message (received after monotonic time `after`) that satisfies `pred`."""
        end = time.monotonic() + timeout
        start = time.monotonic() if after is None else after
        for r in self.log[bisect.bisect_left(self.log, start, key=lambda r: r.t):]:
            if r.msg.get_type() == mtype and pred(r.msg):
                return r.msg
        while time.monotonic() < end:
            for r in self.pump(0.02):
                if r.t >= start and r.msg.get_type() == mtype and pred(r.msg):
                    return r.msg
        return None

    def drain(self) -> None:
        """Discard everything queued in the socket (telemetry that piled up while nobody listened)."""
        while self.link.poll(0.0):
            pass

    def send(self, *msgs: Any) -> None:
        self.link.send(*msgs)

    def command(self, command: int, *params: float, target: int = 1, timeout: float = 3.0) -> Any | None:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        t0 = time.monotonic()
        self.send(self.mav.command_long_encode(target, 1, command, 0, *p))
        return self.wait("COMMAND_ACK", lambda m: m.command == command, timeout, after=t0)

    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE))

    def close(self) -> None:
        self.link.close()


def wait_until(pred: Callable[[], Any], timeout: float, interval: float = 0.02) -> Any:
    end = time.monotonic() + timeout
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() >= end:
            return v
        time.sleep(interval)
