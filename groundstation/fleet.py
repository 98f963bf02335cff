"""A fleet on one zenoh network: unique vehicle ids, and a directory of the vehicles present.

Vehicle-id uniqueness. Two vehicles publishing as ``fish1`` would interleave their telemetry and both
obey fish1's commands, so a vehicle about to start calls `claim_vehicle_id` before it declares
``boxfish/<vid>/alive``. The claim:

1. asks liveliness for ``boxfish/<vid>/alive`` and ``boxfish/<vid>/owner/**``: anything there means
   the id is taken, and `VehicleIdTaken` says by whom ("first seen from sim on host bfx-sim1, pid 42,
   since 08:12:03");
2. declares its own owner token ``boxfish/<vid>/owner/<nonce>/<source>/<host>/<pid>/<unix_ms>`` (a
   liveliness token: it vanishes with the process, so a crashed vehicle frees its id);
3. waits `settle_s` and looks again. If other owner tokens appeared (two vehicles starting at once),
   the lowest nonce keeps the id and every other claimant withdraws with `VehicleIdTaken`.

Why step 3 settles the race: a claimant that did not see the other at step 1 declared its token less
than one propagation delay p after the other's. Both therefore see each other at step 3 as long as
settle_s > 2 p + (the time between steps 1 and 2), and both apply the same tie-break. What remains:
two parts of a network that are not connected while both vehicles start (two router meshes joined
later, a partition longer than settle_s) both grant the id. The claim keeps watching its id and
reports such a late conflict (`VehicleIdClaim.conflicts`, `on_conflict`, an error in the log), and
`FleetDirectory` flags the vehicle as duplicate; nothing stops a vehicle that is already flying.

Fleet directory. `FleetDirectory` follows the vehicles by their liveliness tokens (present or gone),
their state stream (rate, latency, sequence gaps, source, failsafe flags) and their owner tokens
(host, duplicates): what a dashboard's vehicle list shows.
"""

from __future__ import annotations

import enum
import logging
import math
import os
import re
import secrets
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from groundstation import protocol
from groundstation.protocol import Flags, State

log = logging.getLogger(__name__)

OWNER = "owner"
OWNER_SELECTOR = f"{protocol.ROOT}/*/{OWNER}/**"  # every owner token of every vehicle
DEFAULT_TIMEOUT_S = 0.5  # liveliness queries: a router answers from its table in about a millisecond
DEFAULT_SETTLE_S = 0.3  # >> 2 x propagation delay over a LAN and a router or two
REORDER_WINDOW = 8  # a state this far behind the last one is a duplicate; further back: a restart
_CHUNK_RE = re.compile(r"[^A-Za-z0-9._-]")


def _session(bus_or_session: Any) -> zenoh.Session:
    """Accept a `groundstation.bus.Bus` (its .session) or a plain zenoh.Session."""
    return getattr(bus_or_session, "session", bus_or_session)


def _chunk(text: str, default: str = "unknown") -> str:
    """A key-expression chunk: no '/', wildcards or '@' start; at most 48 characters."""
    s = _CHUNK_RE.sub("_", text)[:48].strip("_")
    return s or default


def owner_selector(vid: str) -> str:
    return f"{protocol.ROOT}/{protocol._vid(vid)}/{OWNER}/**"


@dataclass(frozen=True)
class OwnerRecord:
    """Who holds a vehicle id: what the owner token's key says."""

    vid: str
    nonce: str  # 16 hex digits; the lowest wins a simultaneous claim
    source: str  # "sim", "mavlink", ...
    host: str
    pid: int
    since_ms: int  # wall clock of the claim, ms since the Unix epoch

    @property
    def key(self) -> str:
        return (f"{protocol.ROOT}/{self.vid}/{OWNER}/{self.nonce}/{_chunk(self.source)}/{_chunk(self.host)}"
                f"/{self.pid}/{self.since_ms}")

    def describe(self) -> str:
        since = time.strftime("%H:%M:%S", time.localtime(self.since_ms / 1000.0))
        return f"{self.source} on host {self.host}, pid {self.pid}, since {since}"


def parse_owner_key(key: str) -> OwnerRecord | None:
    """The OwnerRecord of an owner token's key, or None for anything else."""
    parts = str(key).split("/")
    if (len(parts) != 8 or parts[0] != protocol.ROOT or parts[2] != OWNER
            or not protocol.is_valid_vid(parts[1]) or not re.fullmatch(r"[0-9a-f]{16}", parts[3])):
        return None
    try:
        pid, since = int(parts[6]), int(parts[7])
    except ValueError:
        return None
    return OwnerRecord(vid=parts[1], nonce=parts[3], source=parts[4], host=parts[5], pid=pid, since_ms=since)


class VehicleIdTaken(RuntimeError):
    """The vehicle id is already on the bus (or being claimed by another vehicle right now)."""

    def __init__(self, vid: str, holder: OwnerRecord | None, detail: str) -> None:
        self.vid = vid
        self.holder = holder
        super().__init__(f"vehicle id {vid!r} is already on the bus ({detail}); "
                         "choose another id with --vehicle-id or stop the other vehicle")


def _tokens(session: zenoh.Session, selector: str, timeout: float) -> list[str]:
    """Keys of the liveliness tokens under `selector`, each once (a session that holds a token can
    get it twice: its own and the router's copy)."""
    keys = set()
    for reply in session.liveliness().get(selector, timeout=timeout):
        ok = reply.ok
        if ok is not None:
            keys.add(str(ok.key_expr))
    return sorted(keys)


def _state_source(session: zenoh.Session, vid: str, wait_s: float) -> str | None:
    """The `State.source` of one state sample of `vid`, if one arrives within wait_s."""
    got: list[str] = []
    ready = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        try:
            got.append(protocol.decode(sample.payload.to_bytes(), State).source)
            ready.set()
        except protocol.ProtocolError:
            pass

    sub = session.declare_subscriber(protocol.state_key(vid), on_sample)
    try:
        ready.wait(wait_s)
    finally:
        sub.undeclare()
    return got[0] if got else None


def vehicle_holder(bus: Any, vid: str, *, timeout: float = DEFAULT_TIMEOUT_S) -> tuple[bool, OwnerRecord | None, str]:
    """(taken, holder, description) of `vid` on the bus right now."""
    session = _session(bus)
    owners = [r for r in map(parse_owner_key, _tokens(session, owner_selector(vid), timeout)) if r]
    alive = bool(_tokens(session, protocol.vehicle_alive_key(vid), timeout))
    if owners:
        first = min(owners, key=lambda r: (r.since_ms, r.nonce))
        return True, first, f"first seen from {first.describe()}"
    if alive:  # a vehicle that does not claim (an older build): its telemetry may say what it is
        source = _state_source(session, vid, timeout)
        return True, None, f"first seen from {source}, no owner record" if source else \
            "first seen from an unknown source: its liveliness token exists, no owner record"
    return False, None, ""


class VehicleIdClaim:
    """A held vehicle id: the owner token plus a watch for late conflicts. release() (or close the
    session) to free the id."""

    def __init__(self, session: zenoh.Session, record: OwnerRecord,
                 on_conflict: Callable[[OwnerRecord], None] | None) -> None:
        self.record = record
        self.conflicts: list[OwnerRecord] = []
        self._session = session
        self._on_conflict = on_conflict
        self._lock = threading.Lock()
        self._token: Any = session.liveliness().declare_token(record.key)
        self._watch: Any = None

    def _start_watch(self) -> None:
        # No history: rivals seen at the re-check lost the tie-break and are withdrawing; only an
        # owner token that appears from now on is a conflict.
        self._watch = self._session.liveliness().declare_subscriber(
            owner_selector(self.record.vid), self._on_owner, history=False)

    def _on_owner(self, sample: zenoh.Sample) -> None:
        rec = parse_owner_key(str(sample.key_expr))
        if rec is None or rec.nonce == self.record.nonce or sample.kind != zenoh.SampleKind.PUT:
            return
        with self._lock:
            if rec in self.conflicts:
                return
            self.conflicts.append(rec)
        log.error("vehicle id %r is now also held by %s (a network that was split has joined?); "
                  "two vehicles share this id", self.record.vid, rec.describe())
        if self._on_conflict is not None:
            try:
                self._on_conflict(rec)
            except Exception:
                log.exception("on_conflict callback failed")

    def release(self) -> None:
        for entity in (self._watch, self._token):
            if entity is not None:
                try:
                    entity.undeclare()
                except Exception:  # the session is already closed: the token went with it
                    pass
        self._watch = self._token = None

    def __enter__(self) -> VehicleIdClaim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def claim_vehicle_id(bus: Any, vid: str, *, source: str = "sim", timeout: float = DEFAULT_TIMEOUT_S,
                     settle_s: float = DEFAULT_SETTLE_S, host: str | None = None,
                     on_conflict: Callable[[OwnerRecord], None] | None = None) -> VehicleIdClaim:
    """Claim `vid` on the bus before declaring ``boxfish/<vid>/alive`` (see the module docstring).

    `bus` is a `groundstation.bus.Bus` or a zenoh.Session. Raises `VehicleIdTaken` (a RuntimeError with
    a message for the operator) if the id is held; returns the claim, to keep for the vehicle's lifetime.
    """
    session = _session(bus)
    taken, holder, detail = vehicle_holder(session, vid, timeout=timeout)
    if taken:
        raise VehicleIdTaken(vid, holder, detail)
    record = OwnerRecord(vid=vid, nonce=secrets.token_hex(8), source=_chunk(source),
                         host=_chunk(host or socket.gethostname()), pid=os.getpid(),
                         since_ms=int(time.time() * 1000))
    claim = VehicleIdClaim(session, record, on_conflict)
    try:
        time.sleep(settle_s)
        owners = [r for r in map(parse_owner_key, _tokens(session, owner_selector(vid), timeout)) if r]
        rivals = [r for r in owners if r.nonce != record.nonce]
        winner = min([record, *rivals], key=lambda r: r.nonce)
        if winner is not record:
            raise VehicleIdTaken(vid, winner, f"claimed at the same time by {winner.describe()}, which keeps it")
        claim._start_watch()
    except BaseException:
        claim.release()
        raise
    return claim


# ----------------------------------------------------------------------------------------------------
# Fleet directory


class LinkState(enum.StrEnum):
    """What the dashboard's vehicle list says about one vehicle's link."""

    OK = "ok"  # present, fresh telemetry, sees a ground station
    LINK_LOST = "link_lost"  # the vehicle reports that it sees no ground station
    FAILSAFE = "failsafe"  # the vehicle is in its link-loss failsafe
    STALE = "stale"  # present (liveliness) but no telemetry for `stale_after_s`
    GONE = "gone"  # its liveliness token vanished: left, crashed or unreachable


@dataclass(frozen=True)
class VehicleInfo:
    """One row of the vehicle list."""

    vid: str
    present: bool  # liveliness token boxfish/<vid>/alive exists
    source: str  # State.source ("sim", "mavlink", "replay"), "" before the first state
    host: str  # from the owner token, "" if the vehicle did not claim its id
    link: LinkState
    rate_hz: float  # states received per second over the rate window
    age_s: float  # since the last state (inf if none)
    received: int
    dropped: int  # sequence gaps seen here
    latency_ms: float  # median publish -> receive over the recent states (NaN if none)
    mode: str
    flags: int
    last_cmd_from: str
    duplicate: bool  # more than one owner token: two vehicles share this id
    owners: tuple[OwnerRecord, ...]
    state: State | None


@dataclass
class _Track:
    vid: str
    present: bool = False
    state: State | None = None
    last_rx: float = -math.inf
    last_seq: int | None = None
    received: int = 0
    dropped: int = 0
    arrivals: deque[float] = field(default_factory=lambda: deque(maxlen=512))
    latency: deque[float] = field(default_factory=lambda: deque(maxlen=2048))
    owners: dict[str, OwnerRecord] = field(default_factory=dict)


class FleetDirectory:
    """The vehicles on the bus, from liveliness, telemetry and owner tokens; thread-safe.

    Either attach it to a bus (`start`: it subscribes itself) or feed it from subscriptions you
    already have (`on_state`, `set_present`, `on_owner`). `on_change()` runs (on a zenoh thread)
    when a vehicle appears, disappears or changes owner: refresh a list there, do not block.
    """

    def __init__(self, bus: Any = None, *, rate_window_s: float = 2.0, stale_after_s: float = 0.5,
                 on_change: Callable[[], None] | None = None) -> None:
        self.bus = bus
        self.rate_window_s = rate_window_s
        self.stale_after_s = stale_after_s
        self._lock = threading.Lock()
        self._tracks: dict[str, _Track] = {}
        self._listeners: list[Callable[[], None]] = [on_change] if on_change else []
        self._entities: list[Any] = []
        self.rejected = 0
        self.version = 0  # +1 per membership/owner change

    # -- feeding ----------------------------------------------------------------------------------
    def _track(self, vid: str) -> tuple[_Track, bool]:
        t = self._tracks.get(vid)
        if t is None:
            t = self._tracks[vid] = _Track(vid)
            return t, True
        return t, False

    def _changed(self) -> None:
        for fn in list(self._listeners):
            try:
                fn()
            except Exception:
                log.exception("fleet on_change listener failed")

    def add_listener(self, fn: Callable[[], None]) -> None:
        with self._lock:
            self._listeners.append(fn)

    def on_state(self, s: State, now_mono: float | None = None, now_ns: int | None = None) -> None:
        """Account one decoded state (a step back in seq beyond REORDER_WINDOW is a restarted vehicle:
        counting goes on from its new seq)."""
        now_mono = time.monotonic() if now_mono is None else now_mono
        now_ns = time.time_ns() if now_ns is None else now_ns
        with self._lock:
            t, created = self._track(s.vid)
            if t.last_seq is not None:
                if s.seq > t.last_seq:
                    t.dropped += s.seq - t.last_seq - 1
                elif t.last_seq - s.seq <= REORDER_WINDOW:  # a duplicate (two paths) or reordered
                    return
            t.last_seq = s.seq
            t.state = s
            t.received += 1
            t.last_rx = now_mono
            t.arrivals.append(now_mono)
            if s.stamp_ns > 0:
                t.latency.append((now_ns - s.stamp_ns) * 1e-6)
            if created:
                self.version += 1
        if created:
            self._changed()

    def set_present(self, vid: str, present: bool) -> None:
        with self._lock:
            t, created = self._track(vid)
            changed = created or t.present != present
            t.present = present
            if changed:
                self.version += 1
        if changed:
            self._changed()

    def on_owner(self, key: str, present: bool) -> None:
        rec = parse_owner_key(key)
        if rec is None:
            return
        with self._lock:
            t, _ = self._track(rec.vid)
            if present:
                t.owners[rec.nonce] = rec
            else:
                t.owners.pop(rec.nonce, None)
            self.version += 1
        self._changed()

    # -- attached to a bus ------------------------------------------------------------------------
    def start(self) -> FleetDirectory:
        """Subscribe to every vehicle's state, alive and owner tokens on `self.bus` (a Bus)."""
        bus = self.bus
        if bus is None:
            raise RuntimeError("FleetDirectory.start needs a bus")

        def on_reject(key: str, err: Exception) -> None:
            with self._lock:
                self.rejected += 1

        def on_state(msg: State, key: str) -> None:
            if protocol.parse_vid(key) == msg.vid:  # a state must come on its own vehicle's key
                self.on_state(msg)
            else:
                on_reject(key, ValueError("vid does not match key"))

        def on_alive(key: str, alive: bool) -> None:
            vid = protocol.parse_vid(key)
            if vid is not None:
                self.set_present(vid, alive)

        self._entities.append(bus.subscribe(protocol.STATE_SELECTOR, State, on_state, on_reject=on_reject))
        self._entities.append(bus.watch_liveliness(protocol.VEHICLE_ALIVE_SELECTOR, on_alive))
        self._entities.append(bus.watch_liveliness(OWNER_SELECTOR, self.on_owner))
        return self

    def close(self) -> None:
        for e in reversed(self._entities):
            try:
                self.bus.undeclare(e)
            except Exception:
                log.debug("undeclare failed", exc_info=True)
        self._entities.clear()

    def __enter__(self) -> FleetDirectory:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- reading --------------------------------------------------------------------------------------
    def vids(self) -> list[str]:
        with self._lock:
            return sorted(self._tracks)

    def present_vids(self) -> list[str]:
        with self._lock:
            return sorted(v for v, t in self._tracks.items() if t.present)

    def forget(self, vid: str) -> None:
        """Drop a vehicle from the list (a gone vehicle stays listed until forgotten)."""
        with self._lock:
            removed = self._tracks.pop(vid, None) is not None
            if removed:
                self.version += 1
        if removed:
            self._changed()

    def _info(self, t: _Track, now: float) -> VehicleInfo:
        s = t.state
        age = now - t.last_rx
        window = min(self.rate_window_s, now - t.arrivals[0]) if t.arrivals else 0.0
        recent = sum(1 for a in t.arrivals if now - a <= self.rate_window_s)
        rate = recent / window if window > 0.2 else 0.0
        flags = s.flags if s is not None else 0
        if not t.present:
            link = LinkState.GONE
        elif s is None or age > self.stale_after_s:
            link = LinkState.STALE
        elif flags & Flags.FAILSAFE:
            link = LinkState.FAILSAFE
        elif flags & Flags.LINK_LOST:
            link = LinkState.LINK_LOST
        else:
            link = LinkState.OK
        owners = tuple(sorted(t.owners.values(), key=lambda r: (r.since_ms, r.nonce)))
        lat = sorted(t.latency)
        return VehicleInfo(
            vid=t.vid, present=t.present, source=s.source if s is not None else (owners[0].source if owners else ""),
            host=owners[0].host if owners else "", link=link, rate_hz=rate, age_s=age, received=t.received,
            dropped=t.dropped, latency_ms=lat[len(lat) // 2] if lat else math.nan,
            mode=s.mode if s is not None else "", flags=flags, last_cmd_from=s.last_cmd_from if s else "",
            duplicate=len(owners) > 1, owners=owners, state=s)

    def get(self, vid: str, now_mono: float | None = None) -> VehicleInfo | None:
        now = time.monotonic() if now_mono is None else now_mono
        with self._lock:
            t = self._tracks.get(vid)
            return None if t is None else self._info(t, now)

    def vehicles(self, now_mono: float | None = None) -> list[VehicleInfo]:
        """Every vehicle seen, sorted by id."""
        now = time.monotonic() if now_mono is None else now_mono
        with self._lock:
            return [self._info(self._tracks[v], now) for v in sorted(self._tracks)]

    def latencies_ms(self, vid: str) -> list[float]:
        """The recent publish -> receive latencies of `vid` (ms, same-clock hosts only)."""
        with self._lock:
            t = self._tracks.get(vid)
            return list(t.latency) if t is not None else []

    def reset_stats(self) -> None:
        """Start the rate/latency/loss counters afresh (e.g. at the start of a measurement)."""
        with self._lock:
            for t in self._tracks.values():
                t.arrivals.clear()
                t.latency.clear()
                t.received = 0
                t.dropped = 0
