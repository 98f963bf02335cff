"""The MAVLink parameter protocol, ground side: a vehicle's parameters as the bus endpoint serves them.

`RemoteParams` is the bridge's `endpoint.ParamBackend`: a get is PARAM_REQUEST_READ, a set PARAM_SET,
each retried until the vehicle's PARAM_VALUE echo (a set is confirmed only when the echo carries the value
asked for: MAVLink's float32 round trip aside), a list PARAM_REQUEST_LIST until every index arrived.
Calls block (they run on zenoh query threads); the link thread feeds `on_param_value`. Units and ranges
come from the firmware's table (sim.flight.param_specs: the wire names are shared); a parameter the table
does not know is served without them.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from groundstation.vehicle.mavlink import dialect as d
from groundstation.vehicle.mavlink import vocab as v
from sim.flight import ParamSpec, param_specs

PARAM_RETRY_S = 0.3
PARAM_TRIES = 4
LIST_TIMEOUT_S = 2.0


def same_float32(a: float, b: float) -> bool:
    """Equal after a round trip through MAVLink's float32."""
    return abs(a - b) <= 1e-6 * max(1.0, abs(b))


@dataclass
class _Wait:
    name: str
    want: float | None  # for a set: the value asked for
    event: threading.Event = field(default_factory=threading.Event)
    value: float | None = None


class RemoteParams:
    """A MAVLink vehicle's parameters (see the module docstring)."""

    def __init__(self, vid: str, send: Callable[[d.MAVLink_message], None], mav: d.MAVLink,
                 target: Callable[[], tuple[int, int]],
                 link_up: Callable[[], bool]) -> None:
        self.vid = vid
        self._send = send
        self._mav = mav
        self._target = target
        self._link_up = link_up
        self._lock = threading.Lock()
        self._specs = {s.name: s for s in param_specs()}
        self.values_seen: dict[str, tuple[float, int, int]] = {}  # name -> (value, index, count)
        self._count = 0
        self._waits: list[_Wait] = []
        self._listeners: list[Callable[[str, float], None]] = []

    def add_listener(self, fn: Callable[[str, float], None]) -> None:
        """`fn(name, value)` for every PARAM_VALUE (the ground-placed flight computer mirrors them)."""
        self._listeners.append(fn)

    # -- the link thread ----------------------------------------------------------------------------------
    def on_param_value(self, m: d.MAVLink_param_value_message) -> None:
        name = v.param_name(m.param_id)
        value = float(m.param_value)
        with self._lock:
            self.values_seen[name] = (value, int(m.param_index), int(m.param_count))
            self._count = int(m.param_count)
            for w in self._waits:
                if w.name == name:
                    w.value = value
                    if w.want is None or same_float32(value, w.want):
                        w.event.set()
        if math.isfinite(value):
            for fn in self._listeners:
                fn(name, value)

    def link_lost(self) -> None:
        """Wake every waiting query (they fail with the link-lost reason)."""
        with self._lock:
            for w in self._waits:
                w.event.set()

    def request_list(self) -> None:
        self._send(self._mav.param_request_list_encode(*self._target()))

    def value(self, name: str, default: float) -> float:
        """The last value the vehicle reported for `name` (or `default`)."""
        with self._lock:
            entry = self.values_seen.get(name)
        return entry[0] if entry is not None and math.isfinite(entry[0]) else default

    # -- endpoint.ParamBackend (zenoh query threads; blocking) ------------------------------------------------
    def spec(self, name: str) -> ParamSpec | None:
        return self._specs.get(name)

    def _require_link(self) -> None:
        if not self._link_up():
            raise ValueError(f"vehicle {self.vid}: MAVLink link lost")

    def _await(self, name: str, want: float | None, request: d.MAVLink_message) -> _Wait:
        w = _Wait(name, want)
        with self._lock:
            self._waits.append(w)
        try:
            for _ in range(PARAM_TRIES):
                self._send(request)
                if w.event.wait(PARAM_RETRY_S) or not self._link_up():
                    break
        finally:
            with self._lock:
                self._waits.remove(w)
        return w

    def get(self, name: str) -> float:
        self._require_link()
        req = self._mav.param_request_read_encode(*self._target(), v.param_id(name), -1)
        w = self._await(name, None, req)
        if w.value is None:
            raise KeyError(f"vehicle {self.vid} did not answer for parameter {name!r}")
        return w.value

    def set(self, name: str, value: float) -> float:
        self._require_link()
        spec = self._specs.get(name)
        if spec is not None and not (spec.minimum <= value <= spec.maximum):
            raise ValueError(f"{name}: {value} outside [{spec.minimum}, {spec.maximum}] {spec.unit}")
        req = self._mav.param_set_encode(*self._target(), v.param_id(name), value, v.PARAM_TYPE)
        w = self._await(name, value, req)
        if w.value is None:
            raise ValueError(f"vehicle {self.vid} did not answer the set of {name}")
        if not same_float32(w.value, value):
            raise ValueError(f"vehicle {self.vid} refused {name} = {value:g}; it stays {w.value:g}")
        return w.value

    def values(self) -> Sequence[tuple[str, float]]:
        self._require_link()
        deadline = time.monotonic() + LIST_TIMEOUT_S
        asked = False
        while time.monotonic() < deadline:
            with self._lock:
                count = self._count
                have = sorted(self.values_seen.items(), key=lambda kv: kv[1][1])
            if count and len(have) >= count:
                return [(n, e[0]) for n, e in have]
            if not asked:
                asked = True
                self.request_list()
            time.sleep(0.02)
        raise ValueError(f"vehicle {self.vid}: parameter list incomplete")
