"""Zenoh session with safe defaults and typed, guarded publish/subscribe/query/liveliness helpers.

Safe defaults (docs/design.md, "Safe defaults"): peer mode, explicit loopback endpoints (zenoh's own peer
default listens on every interface, ``tcp/[::]:0``), multicast scouting off, a 1 s lease so that a hung
peer is noticed within a second. Gossip scouting stays on: it only travels over links that were opened
explicitly and lets peers that connected to the same node find each other. Opening to a LAN is an
explicit ``--listen``/``--connect`` with a non-loopback address, never a default.

Every callback handed to zenoh is wrapped: a payload that does not decode or validate is counted and
dropped (`Bus.counts`), an exception in user code is logged (rate-limited) and counted, never lost; a
queryable whose handler raises answers ``reply_err`` with the reason (a zenoh queryable whose callback
raises answers nothing, and the querier waits for its timeout).
"""

from __future__ import annotations

import json
import logging
import secrets
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Generic, Protocol, TypeVar

import zenoh

from groundstation.infra import protocol
from groundstation.infra.protocol import M, Message, ProtocolError

log = logging.getLogger(__name__)


class Declared(Protocol):
    """What the bus hands out and undeclares: a zenoh subscriber, queryable, publisher or liveliness token,
    a `TypedPublisher`."""

    def undeclare(self) -> None: ...


MODES = ("peer", "client", "router")
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "[::1]")
DEFAULT_PORT = 7447  # the headless sim's / router's default listen port (zenoh's usual port)
DEFAULT_PEER_LISTEN = "tcp/127.0.0.1:0"  # an in-process peer: loopback, any free port
HEARTBEAT_HZ = 10.0
TX_QUEUE_BATCHES = 16  # zenoh's maximum


def loopback_endpoint(port: int = DEFAULT_PORT) -> str:
    return f"tcp/127.0.0.1:{int(port)}"


def endpoint_host(endpoint: str) -> str:
    """Host part of ``proto/host:port[#...]`` (IPv6 keeps its brackets)."""
    rest = endpoint.split("/", 1)[1] if "/" in endpoint else endpoint
    rest = rest.split("#", 1)[0].split("?", 1)[0]
    if rest.startswith("["):
        return rest[: rest.index("]") + 1] if "]" in rest else rest
    return rest.rsplit(":", 1)[0]


def is_loopback(endpoint: str) -> bool:
    host = endpoint_host(endpoint)
    return host in LOOPBACK_HOSTS or host.startswith("127.")


@dataclass(frozen=True)
class BusConfig:
    """How to join the zenoh network.

    listen None picks the loopback default of the mode (peer: ``tcp/127.0.0.1:0``, router:
    ``tcp/127.0.0.1:7447``, client: none); an explicit empty tuple listens nowhere.
    """

    mode: str = "peer"
    listen: tuple[str, ...] | None = None
    connect: tuple[str, ...] = ()
    scouting_multicast: bool = False
    gossip: bool = True
    lease_ms: int = 1000

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"bus mode {self.mode!r} not one of {MODES}")
        if not 100 <= self.lease_ms <= 600_000:
            raise ValueError("lease_ms must be in [100, 600000]")
        for ep in (*(self.listen or ()), *self.connect):
            if not isinstance(ep, str) or "/" not in ep or ":" not in ep:
                raise ValueError(f"endpoint {ep!r} is not of the form proto/host:port")

    def listen_endpoints(self) -> list[str]:
        if self.listen is not None:
            return list(self.listen)
        if self.mode == "router":
            return [loopback_endpoint(DEFAULT_PORT)]
        if self.mode == "peer":
            return [DEFAULT_PEER_LISTEN]
        return []

    def zenoh_config(self) -> zenoh.Config:
        c = zenoh.Config()
        c.insert_json5("mode", json.dumps(self.mode))
        c.insert_json5("listen/endpoints", json.dumps(self.listen_endpoints()))
        c.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        c.insert_json5("scouting/multicast/enabled", json.dumps(bool(self.scouting_multicast)))
        c.insert_json5("scouting/gossip/enabled", json.dumps(bool(self.gossip)))
        c.insert_json5("transport/link/tx/lease", json.dumps(int(self.lease_ms)))
        # Room for a burst of samples (a 50 Hz loop catching up after a stall on a loaded
        # machine): zenoh's default of 2 batches drops samples 1 ms after the queue fills.
        c.insert_json5("transport/link/tx/queue/size/data", json.dumps(TX_QUEUE_BATCHES))
        return c


def new_gs_id(prefix: str = "gs") -> str:
    """A fresh ground-station id such as ``gs-3fa2c1`` (valid `protocol.ID_PATTERN`)."""
    return f"{prefix}-{secrets.token_hex(3)}"


class RateLimitedLog:
    """Log a recurring problem at most once per `interval_s` per topic, with a count of the suppressed."""

    def __init__(self, logger: logging.Logger, interval_s: float = 2.0) -> None:
        self._logger = logger
        self._interval = interval_s
        self._last: dict[str, float] = {}
        self._suppressed: Counter[str] = Counter()
        self._lock = threading.Lock()

    def log(self, level: int, topic: str, msg: str, *, exc_info: bool = False) -> None:
        now = time.monotonic()
        with self._lock:
            last = self._last.get(topic)
            if last is not None and now - last < self._interval:
                self._suppressed[topic] += 1
                return
            self._last[topic] = now
            n = self._suppressed.pop(topic, 0)
        suffix = f" ({n} similar suppressed)" if n else ""
        self._logger.log(level, "%s%s", msg, suffix, exc_info=exc_info)


@dataclass
class Reply:
    """One answer to `Bus.get`: a payload on a key, or an error reason."""

    key: str
    payload: bytes | None = None
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None

    def decode(self, cls: type[M]) -> M:
        """The payload as a message; ProtocolError for an error reply or a bad payload."""
        if self.error is not None:
            raise ProtocolError(f"error reply from {self.key}: {self.error}")
        return protocol.decode(self.payload or b"", cls)


@dataclass
class Request:
    """A query handed to a `Bus.queryable` handler: reply with messages, or raise to answer an error."""

    key: str  # the query's key expression (may contain wildcards)
    payload: bytes | None  # None for a plain get
    parameters: str
    _query: zenoh.Query = field(repr=False)
    replies: int = 0

    def reply(self, key: str, msg: Message) -> None:
        self._query.reply(key, protocol.encode(msg))
        self.replies += 1

    def reply_err(self, reason: str) -> None:
        self._query.reply_err(reason.encode("utf-8"))
        self.replies += 1


class TypedPublisher(Generic[M]):
    """A declared zenoh publisher that only sends valid protocol messages."""

    def __init__(self, bus: Bus, key: str, pub: zenoh.Publisher) -> None:
        self.key = key
        self._bus = bus
        self._pub = pub

    def put(self, msg: Message) -> int:
        """Encode (validated), send; returns the payload size in bytes."""
        data = protocol.encode(msg)
        self._pub.put(data)
        return len(data)

    def put_raw(self, payload: bytes) -> None:
        """Send bytes as they are (tools and fuzz tests; normal code uses `put`)."""
        self._pub.put(payload)

    def undeclare(self) -> None:
        self._bus._forget(self._pub)
        self._pub.undeclare()


class Presence:
    """A ground station's liveliness token plus its heartbeat thread (`Bus.announce_ground_station`)."""

    def __init__(self, bus: Bus, gs_id: str, hz: float) -> None:
        self.gs_id = gs_id
        self._bus = bus
        self._token = bus.declare_token(protocol.gs_alive_key(gs_id))
        self._pub = bus.publisher(protocol.gs_hb_key(gs_id))
        self._stop = threading.Event()
        self._period = 1.0 / hz
        self._thread = threading.Thread(target=self._run, name=f"hb-{gs_id}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        seq = 0
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                self._pub.put(protocol.GsHeartbeat(gs_id=self.gs_id, seq=seq, stamp_ns=time.time_ns()))
            except Exception:  # a closing session; keep the thread's exit clean
                if self._stop.is_set() or self._bus.closed:
                    return
                self._bus._error("heartbeat", "heartbeat put failed", exc_info=True)
            seq += 1
            next_t += self._period
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def close(self) -> None:
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._bus._forget(self)
        for undeclare in (self._pub.undeclare, self._token.undeclare):
            try:
                undeclare()
            except Exception:  # already gone with the session
                pass


Entity = Declared | Presence  # what `Bus.undeclare` takes
E = TypeVar("E", bound=Entity)


class Bus:
    """A zenoh session plus counters; open with `open_session`."""

    def __init__(self, session: zenoh.Session, config: BusConfig) -> None:
        self.session = session
        self.config = config
        self._counts: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._entities: list[Entity] = []
        self._closed = False
        self.rlog = RateLimitedLog(log)

    # -- bookkeeping ------------------------------------------------------------------------------
    @property
    def zid(self) -> str:
        return str(self.session.zid())

    @property
    def closed(self) -> bool:
        return self._closed

    def count(self, name: str, n: int = 1) -> None:
        with self._lock:
            self._counts[name] += n

    def counts(self) -> dict[str, int]:
        """Snapshot of the counters: rejected (bad payloads), callback_errors, query_errors, ..."""
        with self._lock:
            return dict(self._counts)

    def _error(self, topic: str, msg: str, *, exc_info: bool = False) -> None:
        self.rlog.log(logging.ERROR, topic, msg, exc_info=exc_info)

    def _keep(self, entity: E) -> E:
        with self._lock:
            self._entities.append(entity)
        return entity

    def _forget(self, entity: Entity) -> None:
        with self._lock:
            if entity in self._entities:
                self._entities.remove(entity)

    # -- publish ------------------------------------------------------------------------------------
    def publisher(self, key: str, *, express: bool = False, priority: zenoh.Priority | None = None,
                  congestion_control: zenoh.CongestionControl | None = None) -> TypedPublisher[Message]:
        """A publisher on `key`.

        Batching stays on (express=False): measured here, express samples are dropped when a loop
        publishes a burst (a 50 Hz loop catching up after a stall), batched ones are not, and the
        latency at 50 Hz is the same. zenoh's default congestion control drops samples when the link
        stays full (right for telemetry); pass CongestionControl.BLOCK where every sample must arrive.
        """
        pub = self.session.declare_publisher(key, express=express, priority=priority,
                                             congestion_control=congestion_control)
        return TypedPublisher(self, key, self._keep(pub))

    def put(self, key: str, msg: Message) -> None:
        self.session.put(key, protocol.encode(msg), express=True)

    def put_raw(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload, express=True)

    # -- subscribe ------------------------------------------------------------------------------------
    def subscribe(self, key: str, cls: type[M], callback: Callable[[M, str], None], *,
                  on_reject: Callable[[str, ProtocolError], None] | None = None) -> zenoh.Subscriber[None]:
        """Decode every sample on `key` as `cls` and call ``callback(msg, sample_key)``.

        A sample that fails decoding or validation is counted (``rejected``, ``rejected:<cls>``), logged
        at a limited rate, passed to `on_reject` if given, and never reaches `callback`.
        """

        def on_sample(sample: zenoh.Sample) -> None:
            k = str(sample.key_expr)
            try:
                msg = protocol.decode(sample.payload.to_bytes(), cls)
            except ProtocolError as e:
                self.count("rejected")
                self.count(f"rejected:{cls.__name__}")
                self.rlog.log(logging.WARNING, f"reject:{key}", f"rejected payload on {k}: {e}")
                if on_reject is not None:
                    self._call("on_reject", on_reject, k, e)
                return
            self._call(key, callback, msg, k)

        return self._keep(self.session.declare_subscriber(key, on_sample))

    def subscribe_raw(self, key: str, callback: Callable[[str, bytes], None]) -> zenoh.Subscriber[None]:
        """``callback(key, payload)`` for every sample (recorders); exceptions are logged and counted."""

        def on_sample(sample: zenoh.Sample) -> None:
            self._call(key, callback, str(sample.key_expr), sample.payload.to_bytes())

        return self._keep(self.session.declare_subscriber(key, on_sample))

    def _call(self, topic: str, fn: Callable[..., object], *args: object) -> None:
        try:
            fn(*args)
        except Exception:
            self.count("callback_errors")
            self._error(f"cb:{topic}", f"callback for {topic} raised", exc_info=True)

    # -- query ------------------------------------------------------------------------------------------
    def queryable(self, key: str, handler: Callable[[Request], None], *,
                  complete: bool = False) -> zenoh.Queryable[None]:
        """Serve queries on `key`. A handler that raises answers ``reply_err`` with the reason:
        ProtocolError/KeyError/ValueError give their message, anything else "internal error: ..."."""

        def on_query(query: zenoh.Query) -> None:
            payload = query.payload
            req = Request(key=str(query.key_expr), payload=None if payload is None else payload.to_bytes(),
                          parameters=str(query.parameters), _query=query)
            try:
                handler(req)
            except (ProtocolError, KeyError, ValueError) as e:
                self.count("query_errors")
                reason = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
                self.rlog.log(logging.WARNING, f"q:{key}", f"query {req.key} refused: {reason}")
                self._safe_reply_err(req, str(reason))
            except Exception as e:
                self.count("query_errors")
                self.count("callback_errors")
                self._error(f"q:{key}", f"queryable {key} raised", exc_info=True)
                self._safe_reply_err(req, f"internal error: {type(e).__name__}: {e}")
            finally:
                try:
                    query.drop()  # finalise now: the querier's get ends without waiting for its timeout
                except Exception:
                    pass

        return self._keep(self.session.declare_queryable(key, on_query, complete=complete))

    def _safe_reply_err(self, req: Request, reason: str) -> None:
        try:
            req.reply_err(reason)
        except Exception:
            self._error("reply_err", "reply_err failed", exc_info=True)

    def get(self, selector: str, *, payload: bytes | Message | None = None, timeout: float = 2.0,
            target: zenoh.QueryTarget | None = None) -> list[Reply]:
        """Query `selector` and collect every reply (blocks until all arrived or `timeout` s)."""
        if payload is not None and not isinstance(payload, (bytes, bytearray)):
            payload = protocol.encode(payload)
        out: list[Reply] = []
        try:
            replies = self.session.get(selector, payload=None if payload is None else bytes(payload),
                                       timeout=timeout, target=target)
        except zenoh.ZError as e:
            raise ProtocolError(f"cannot query {selector!r}: {e}") from None
        for r in replies:
            ok = r.ok
            if ok is not None:
                out.append(Reply(key=str(ok.key_expr), payload=ok.payload.to_bytes()))
            else:
                err = r.err
                out.append(Reply(key=selector,
                                 error=protocol.error_text(err.payload.to_bytes()) if err else "unknown error"))
        return out

    # -- liveliness ---------------------------------------------------------------------------------------
    def declare_token(self, key: str) -> zenoh.LivelinessToken:
        return self._keep(self.session.liveliness().declare_token(key))

    def alive(self, selector: str, timeout: float = 1.0) -> list[str]:
        """Keys of the liveliness tokens present now under `selector`."""
        keys = []
        for r in self.session.liveliness().get(selector, timeout=timeout):
            if r.ok is not None:
                keys.append(str(r.ok.key_expr))
        return sorted(keys)

    def watch_liveliness(self, selector: str, on_change: Callable[[str, bool], None], *,
                         history: bool = True) -> zenoh.Subscriber[None]:
        """``on_change(key, alive)`` when a token under `selector` appears (True) or vanishes (False);
        with history, tokens already present are reported at once."""

        def on_sample(sample: zenoh.Sample) -> None:
            self._call(f"live:{selector}", on_change, str(sample.key_expr),
                       sample.kind == zenoh.SampleKind.PUT)

        return self._keep(self.session.liveliness().declare_subscriber(selector, on_sample, history=history))

    def announce_ground_station(self, gs_id: str, *, hz: float = HEARTBEAT_HZ) -> Presence:
        """Declare ``boxfish/gs/<gs_id>/alive`` and publish `GsHeartbeat` at `hz`: what vehicles watch
        for their link-loss failsafe. Close it (or the bus) to leave."""
        return self._keep(Presence(self, gs_id, hz))

    # -- lifetime -------------------------------------------------------------------------------------------
    def undeclare(self, entity: Entity) -> None:
        """Undeclare one subscriber/queryable/token/publisher/presence this bus handed out."""
        self._forget(entity)
        try:
            if isinstance(entity, (Presence, TypedPublisher)):
                entity.close() if isinstance(entity, Presence) else entity.undeclare()
            else:
                entity.undeclare()
        except Exception:
            log.debug("undeclare failed (session closing?)", exc_info=True)

    def close(self) -> None:
        if self._closed:
            return
        with self._lock:
            entities, self._entities = list(reversed(self._entities)), []
        for e in entities:
            if isinstance(e, Presence):
                e.close()
        self._closed = True
        try:
            self.session.close()
        except Exception:
            log.debug("session close failed", exc_info=True)

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


BusOrSession = Bus | zenoh.Session  # what the recorder, the replayer and the id claim accept


def open_session(config: BusConfig | None = None) -> Bus:
    """Open a zenoh session (safe defaults: `BusConfig`) and wrap it."""
    cfg = config or BusConfig()
    for ep in cfg.listen_endpoints():
        if not is_loopback(ep):
            log.warning("zenoh listens on %s: reachable from the network (explicitly requested)", ep)
    session = zenoh.open(cfg.zenoh_config())
    return Bus(session, cfg)


def wait_for(predicate: Callable[[], bool], timeout: float, interval: float = 0.02) -> bool:
    """Poll `predicate` until true or `timeout` s; a bounded wait for connection set-up."""
    deadline = time.monotonic() + timeout
    while True:
        if predicate():
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(interval)


__all__: Sequence[str] = (
    "BusConfig", "Bus", "Reply", "Request", "TypedPublisher", "Presence", "RateLimitedLog", "open_session",
    "new_gs_id", "loopback_endpoint", "is_loopback", "wait_for",
    "DEFAULT_PORT",
)
