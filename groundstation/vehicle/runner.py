"""The real-time runner of a simulated vehicle, one loop for `boxfish sim` (SimNode) and `boxfish sitl` (Sitl).

Both serve the same `sim.Vehicle` in scaled real time and obey the same simulator commands; they differ
only in what one loop turn does (publish a State on the bus, or schedule MAVLink telemetry) and in how
they wait between turns (sleep, or serve the MAVLink link). The runner owns what they share:

- the loop thread: a turn every `turn_s` of wall time on absolute deadlines, so the rate does not drift;
  a loop later than `max_lag_s` skips ahead (counted in `overruns`), below that it catches up;
- the scaled clock: each turn owes `speed * turn_s` of simulated time, in whole IMU ticks, the fraction
  carried to the next turn; nothing is owed while paused;
- the simulator commands: pause, resume and speed act on the clock, the others on the vehicle;
- the clean stop: `stop()` ends the loop within one turn and joins the thread.
"""

from __future__ import annotations

import copy
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from groundstation.infra import protocol
from groundstation.infra.bus import RateLimitedLog

if TYPE_CHECKING:
    from sim.vehicle import Vehicle

log = logging.getLogger(__name__)

MIN_SPEED, MAX_SPEED = 0.1, 10.0  # the contract's range of SimCommand "speed"
TICK_ROUNDING = 1e-9  # a credit this close below a whole tick is that tick (turn_s * imu_hz is inexact)
JOIN_TIMEOUT_S = 5.0


class RealTimeRunner:
    """Runs `turn()` in scaled real time on a thread of its own (module docstring).

    `turn()` applies what arrived, advances the vehicle by `owed_ticks()` IMU ticks (0 while paused: a
    pause applied in this turn already holds it) and sends what it owes;
    `idle(timeout)` waits until the next turn (default: sleep, waking at once on stop). A `turn` that
    raises is logged (rate-limited) and counted in `errors`, and the loop carries on. `lock`, if the
    vehicle is shared with other threads, is held while the warm-up copies it.
    """

    def __init__(self, vehicle: Vehicle, turn: Callable[[], None], *, turn_s: float, speed: float = 1.0,
                 max_lag_s: float = 1.0, idle: Callable[[float], None] | None = None, warm_up: bool = False,
                 lock: threading.Lock | None = None, name: str = "vehicle") -> None:
        if not MIN_SPEED <= speed <= MAX_SPEED:
            raise ValueError(f"speed must be in [{MIN_SPEED:g}, {MAX_SPEED:g}]")
        self.vehicle = vehicle
        self.turn_s = float(turn_s)
        self.max_lag_s = float(max_lag_s)
        self.speed = float(speed)
        self.paused = False
        self.overruns = 0
        self.errors = 0
        self._turn = turn
        self._idle = idle or self._sleep
        self._warm = warm_up
        self._lock = lock
        self._rlog = RateLimitedLog(log)
        self._name = name
        self._imu_hz = float(vehicle.config.imu_hz)
        self._credit = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- the simulator commands (on the loop thread) ----------------------------------------------------
    def sim_command(self, cmd: protocol.SimCommand) -> None:
        """Pause, resume and speed set the clock; every other action is the vehicle's (ValueError or
        KeyError when it refuses, nothing changed)."""
        if cmd.action == "pause":
            self.paused = True
        elif cmd.action == "resume":
            self.paused = False
        elif cmd.action == "speed":
            if not MIN_SPEED <= cmd.value <= MAX_SPEED:
                raise ValueError(f"speed {cmd.value:g} outside [{MIN_SPEED:g}, {MAX_SPEED:g}]")
            self.speed = float(cmd.value)
        else:
            self.vehicle.apply_sim_action(cmd.action, cmd.value, cmd.preset)

    def owed_ticks(self) -> int:
        """The whole IMU ticks this turn owes the scaled clock (the fraction is carried over); once a turn."""
        if self.paused:
            return 0
        self._credit += self.speed * self._imu_hz * self.turn_s
        n = int(self._credit + TICK_ROUNDING)
        self._credit -= n
        return n

    # -- lifetime ---------------------------------------------------------------------------------------
    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        if self._thread is not None:
            raise RuntimeError(f"{self._name}: the runner is already started")
        self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """End the loop and wait for its thread (from the loop thread itself: end it only)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=JOIN_TIMEOUT_S)

    # -- the loop thread --------------------------------------------------------------------------------
    def _sleep(self, timeout: float) -> None:
        self._stop.wait(timeout)

    def _warm_up(self) -> None:
        """Advance a throw-away copy once, so that compiling (or loading) the compiled plant kernels
        happens before the first deadline rather than as a stall in the middle of the telemetry."""
        try:
            if self._lock is not None:
                with self._lock:
                    scratch = copy.deepcopy(self.vehicle)
            else:
                scratch = copy.deepcopy(self.vehicle)
            scratch.advance(1.0 / self._imu_hz)
        except Exception:
            log.debug("warm-up skipped", exc_info=True)

    def _run(self) -> None:
        if self._warm:
            self._warm_up()
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                self._turn()
            except Exception:
                self.errors += 1
                self._rlog.log(logging.ERROR, "turn", f"{self._name}: loop turn failed", exc_info=True)
            next_t += self.turn_s
            delay = next_t - time.monotonic()
            if delay < -self.max_lag_s:
                self.overruns += 1
                next_t = time.monotonic()
            elif delay > 0:
                self._idle(delay)


def wait_until_stopped(stop: threading.Event, duration: float | None = None) -> None:
    """Block the caller (a command's main thread) until `stop` is set or `duration` seconds have passed
    (None: until stopped), waking twice a second so that a signal handler always gets to run."""
    end = math.inf if duration is None else time.monotonic() + duration
    while not stop.is_set():
        left = min(0.5, end - time.monotonic())
        if left <= 0:
            return
        stop.wait(left)
