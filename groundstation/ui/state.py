"""What the dashboard knows, fed only from the bus: per-vehicle telemetry, link statistics, selection.

Why a separate module: the bus callback must stay tiny (store the latest State, append one row to a
ring buffer, update counters) while the UI thread reads consistent snapshots at its own rates; and
every panel follows one `Selection`, so commands and parameters only ever go to the chosen vehicle.
Thread-safety: bus callbacks run on zenoh threads, viser callbacks on a thread pool, the UI loop on
its own thread; every mutable structure here has a lock and hands out copies.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from groundstation.protocol import Flags, State

# Ring-buffer columns (radians / rad/s / unitless as on the wire; NaN where a value is absent).
CHANNELS: tuple[str, ...] = (
    "t", "roll", "pitch", "yaw", "true_roll", "true_pitch", "true_yaw", "roll_ref", "yaw_ref",
    "u", "amp_l", "amp_r", "r", "true_r",
)
COL = {name: i for i, name in enumerate(CHANNELS)}
LINK_LOST_AFTER_S = 1.0  # no State for this long (or liveliness gone) -> LINK LOST (issue: <= 1.5 s)
LATENCY_WINDOW = 100
RESTART_SEQ_JUMP = 50  # a State this far behind the last one means the vehicle restarted


def _f(x: float | None) -> float:
    return math.nan if x is None else float(x)


def state_row(s: State) -> tuple[float, ...]:
    return (s.t, s.roll, s.pitch, s.yaw, _f(s.true_roll), _f(s.true_pitch), _f(s.true_yaw), s.roll_ref,
            s.yaw_ref, s.u, s.amp_l, s.amp_r, s.r, _f(s.true_r))


class Ring:
    """Fixed-capacity ring of float rows; `window` returns the last `span` seconds in time order."""

    def __init__(self, capacity: int, width: int) -> None:
        self._data = np.full((capacity, width), np.nan)
        self._n = 0  # rows ever written
        self._lock = threading.Lock()

    def push(self, row: tuple[float, ...]) -> None:
        with self._lock:
            self._data[self._n % len(self._data)] = row
            self._n += 1

    def clear(self) -> None:
        with self._lock:
            self._n = 0

    def __len__(self) -> int:
        return min(self._n, len(self._data))

    def latest(self, count: int | None = None) -> npt.NDArray[np.float64]:
        with self._lock:
            cap = len(self._data)
            n = min(self._n, cap) if count is None else min(self._n, cap, count)
            end = self._n % cap
            idx = (np.arange(end - n, end)) % cap
            return self._data[idx].copy()

    def window(self, span: float, t_col: int = 0) -> npt.NDArray[np.float64]:
        rows = self.latest()
        if len(rows) == 0:
            return rows
        t = rows[:, t_col]
        # Vehicle time can jump back (sim reset): keep only the segment after the last jump.
        back = np.nonzero(np.diff(t) < 0)[0]
        if back.size:
            rows, t = rows[back[-1] + 1:], t[back[-1] + 1:]
        return rows[t >= t[-1] - span]


@dataclass(frozen=True)
class LinkSnapshot:
    vid: str
    source: str
    alive: bool
    lost: bool  # LINK LOST: liveliness gone or no State within LINK_LOST_AFTER_S
    age_s: float  # since the last State (inf if none)
    rate_hz: float
    latency_ms: float  # median publish->receive over the last LATENCY_WINDOW States (NaN if none)
    received: int
    dropped: int  # sequence gaps seen here
    rejected_here: int  # payloads on this vehicle's state key that failed decoding here
    rejected_vehicle: int  # inbound payloads the vehicle itself rejected (State.rejected)
    failsafe: bool
    flags: int
    mode: str


class VehicleTrack:
    """Telemetry of one vehicle: latest State, 10 s+ ring buffer, link counters."""

    def __init__(self, vid: str, capacity: int = 1024) -> None:
        self.vid = vid
        self.ring = Ring(capacity, len(CHANNELS))
        self._lock = threading.Lock()
        self.latest: State | None = None
        self.alive = False
        self.received = 0
        self.dropped = 0
        self.rejected_here = 0
        self._last_seq: int | None = None
        self._last_rx = -math.inf  # monotonic
        self._arrivals: deque[float] = deque(maxlen=64)
        self._latency: deque[float] = deque(maxlen=LATENCY_WINDOW)

    def on_state(self, s: State, now_mono: float | None = None, now_ns: int | None = None) -> None:
        """Bus callback work: O(1), no allocation beyond one ring row."""
        now_mono = time.monotonic() if now_mono is None else now_mono
        now_ns = time.time_ns() if now_ns is None else now_ns
        replay = s.source == "replay"  # a replay's seeks and loops jump in seq on purpose
        with self._lock:
            if self._last_seq is not None and not replay:
                if s.seq > self._last_seq:
                    self.dropped += s.seq - self._last_seq - 1
                elif self._last_seq - s.seq < RESTART_SEQ_JUMP:  # duplicate or reordered: ignore
                    return
                # else: a big step back is a restarted vehicle: accept and count from here
            self._last_seq = s.seq
            self.latest = s
            self.received += 1
            self._last_rx = now_mono
            self._arrivals.append(now_mono)
            if s.stamp_ns > 0 and not replay:  # a replay carries the recorded stamps
                self._latency.append((now_ns - s.stamp_ns) * 1e-6)
        self.ring.push(state_row(s))

    def on_reject(self) -> None:
        with self._lock:
            self.rejected_here += 1

    def set_alive(self, alive: bool) -> None:
        with self._lock:
            self.alive = alive

    def reset_history(self) -> None:
        self.ring.clear()

    def snapshot(self, now_mono: float | None = None) -> LinkSnapshot:
        now = time.monotonic() if now_mono is None else now_mono
        with self._lock:
            s = self.latest
            age = now - self._last_rx
            arr = [a for a in self._arrivals if now - a <= 2.0]
            rate = (len(arr) - 1) / (arr[-1] - arr[0]) if len(arr) >= 3 and arr[-1] > arr[0] else 0.0
            if age > 1.0:
                rate = 0.0
            lat = float(np.median(self._latency)) if self._latency else math.nan
            flags = s.flags if s is not None else 0
            return LinkSnapshot(
                vid=self.vid, source=s.source if s is not None else "?", alive=self.alive,
                lost=(not self.alive) or age > LINK_LOST_AFTER_S, age_s=age, rate_hz=rate, latency_ms=lat,
                received=self.received, dropped=self.dropped, rejected_here=self.rejected_here,
                rejected_vehicle=s.rejected if s is not None else 0,
                failsafe=bool(flags & Flags.FAILSAFE), flags=flags, mode=s.mode if s is not None else "?",
            )


class Fleet:
    """All vehicles seen on the bus (liveliness or telemetry), created on first sight."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._tracks: dict[str, VehicleTrack] = {}
        self._listeners: list[Callable[[], None]] = []

    def track(self, vid: str) -> VehicleTrack:
        with self._lock:
            t = self._tracks.get(vid)
            created = t is None
            if t is None:
                t = self._tracks[vid] = VehicleTrack(vid)
            listeners = list(self._listeners) if created else []
        for fn in listeners:
            fn()
        return t

    def get(self, vid: str | None) -> VehicleTrack | None:
        if vid is None:
            return None
        with self._lock:
            return self._tracks.get(vid)

    def vids(self) -> list[str]:
        with self._lock:
            return sorted(self._tracks)

    def alive_vids(self) -> list[str]:
        with self._lock:
            return sorted(v for v, t in self._tracks.items() if t.alive)

    def on_change(self, fn: Callable[[], None]) -> None:
        with self._lock:
            self._listeners.append(fn)


class Selection:
    """The one vehicle every panel follows; listeners run on the thread that changed it."""

    def __init__(self, vid: str | None = None) -> None:
        self._vid = vid
        self._lock = threading.Lock()
        self._listeners: list[Callable[[str | None], None]] = []

    @property
    def vid(self) -> str | None:
        with self._lock:
            return self._vid

    def set(self, vid: str | None) -> bool:
        with self._lock:
            if vid == self._vid:
                return False
            self._vid = vid
            listeners = list(self._listeners)
        for fn in listeners:
            fn(vid)
        return True

    def on_change(self, fn: Callable[[str | None], None]) -> None:
        with self._lock:
            self._listeners.append(fn)
