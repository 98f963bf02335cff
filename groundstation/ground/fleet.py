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
   the lowest nonce keeps the id and every other claimant withdraws with `VehicleIdTaken`; a token
   more than ESTABLISHED_S older than ours was a holder that step 1 did not hear (a late reply on a busy
   network): it keeps the id. Step 1 also waits for the --connect link and asks twice before it
   believes "nobody".

Why step 3 settles the race: a claimant that did not see the other at step 1 declared its token less
than one propagation delay p after the other's. Both therefore see each other at step 3 as long as
settle_s > 2 p + (the time between steps 1 and 2), and both apply the same tie-break. What remains:
two parts of a network that are not connected while both vehicles start (two router meshes joined
later, a partition longer than settle_s) both grant the id. The claim keeps watching its id and
reports such a late conflict (`VehicleIdClaim.conflicts`, `on_conflict`, an error in the log), and
every ground station's fleet view (groundstation.ground.telemetry, from the owner tokens) flags the vehicle as
a duplicate; nothing stops a vehicle that is already flying. The owner token's key layout is part of
the wire contract (protocol.OwnerRecord).
"""

from __future__ import annotations

import logging
import os
import secrets
import socket
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import zenoh

from groundstation.infra import protocol
from groundstation.infra.protocol import OwnerRecord, State, key_chunk, owner_selector, parse_owner_key

if TYPE_CHECKING:
    from groundstation.infra.bus import BusOrSession

log = logging.getLogger(__name__)

DEFAULT_TIMEOUT_S = 0.5  # liveliness queries: a router answers from its table in about a millisecond
DEFAULT_SETTLE_S = 0.3  # >> 2 x propagation delay over a LAN and a router or two
CONNECT_WAIT_S = 5.0  # a session told to --connect: how long the claim waits for that link to be up
ESTABLISHED_S = 2.0  # an owner token this much older than ours was there before we asked: it holds the id


def _session(bus_or_session: BusOrSession) -> zenoh.Session:
    """Accept a `groundstation.infra.bus.Bus` (its .session) or a plain zenoh.Session."""
    return bus_or_session if isinstance(bus_or_session, zenoh.Session) else bus_or_session.session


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


def _wait_for_network(bus: BusOrSession, wait_s: float = CONNECT_WAIT_S) -> bool:
    """With --connect endpoints, wait until the session has a router or peer to ask: zenoh.open can return
    before the link is up, and a liveliness query sent on no link answers "nobody" at once (a duplicate id
    would then go unseen). True if connected, or if there is nothing to wait for (no --connect)."""
    if isinstance(bus, zenoh.Session) or not bus.config.connect:  # a plain session: no config to read
        return True
    info = _session(bus).info
    deadline = time.monotonic() + wait_s
    while not (list(info.routers_zid()) or list(info.peers_zid())):
        if time.monotonic() >= deadline:
            log.warning("no router or peer reached within %.0f s: the vehicle-id check sees only this host's "
                        "session", wait_s)
            return False
        time.sleep(0.02)
    return True


def vehicle_holder(bus: BusOrSession, vid: str, *,
                   timeout: float = DEFAULT_TIMEOUT_S) -> tuple[bool, OwnerRecord | None, str]:
    """(taken, holder, description) of `vid` on the bus right now."""
    session = _session(bus)
    owners = [r for r in map(parse_owner_key, _tokens(session, owner_selector(vid), timeout)) if r]
    alive = bool(_tokens(session, protocol.vehicle_alive_key(vid), timeout))
    if not owners and not alive:  # "nobody" is the answer a lost or late reply gives too: ask once more
        owners = [r for r in map(parse_owner_key, _tokens(session, owner_selector(vid), timeout)) if r]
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
        self._token: zenoh.LivelinessToken | None = session.liveliness().declare_token(record.key)
        self._watch: zenoh.Subscriber[None] | None = None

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


def claim_vehicle_id(bus: BusOrSession, vid: str, *, source: str = "sim", timeout: float = DEFAULT_TIMEOUT_S,
                     settle_s: float = DEFAULT_SETTLE_S, host: str | None = None,
                     on_conflict: Callable[[OwnerRecord], None] | None = None) -> VehicleIdClaim:
    """Claim `vid` on the bus before declaring ``boxfish/<vid>/alive`` (see the module docstring).

    `bus` is a `groundstation.infra.bus.Bus` or a zenoh.Session. Raises `VehicleIdTaken` (a RuntimeError with
    a message for the operator) if the id is held; returns the claim, to keep for the vehicle's lifetime.
    """
    _wait_for_network(bus)
    session = _session(bus)
    taken, holder, detail = vehicle_holder(session, vid, timeout=timeout)
    if taken:
        raise VehicleIdTaken(vid, holder, detail)
    record = OwnerRecord(vid=vid, nonce=secrets.token_hex(8), source=key_chunk(source),
                         host=key_chunk(host or socket.gethostname()), pid=os.getpid(),
                         since_ms=int(time.time() * 1000))
    claim = VehicleIdClaim(session, record, on_conflict)
    try:
        time.sleep(settle_s)
        owners = [r for r in map(parse_owner_key, _tokens(session, owner_selector(vid), timeout)) if r]
        rivals = [r for r in owners if r.nonce != record.nonce]
        established = [r for r in rivals if r.since_ms < record.since_ms - 1000 * ESTABLISHED_S]
        if established:  # step 1 missed a holder (a reply lost or late on a busy network): it keeps its id
            first = min(established, key=lambda r: (r.since_ms, r.nonce))
            raise VehicleIdTaken(vid, first, f"first seen from {first.describe()}")
        winner = min([record, *rivals], key=lambda r: r.nonce)
        if winner is not record:
            raise VehicleIdTaken(vid, winner, f"claimed at the same time by {winner.describe()}, which keeps it")
        claim._start_watch()
    except BaseException:
        claim.release()
        raise
    return claim
