"""The dashboard's contact with the bus: telemetry in (through groundstation.ground.telemetry), commands,
parameters and vehicle descriptions out.

Why one module: the UI never knows what is behind the bus (in-process simulator, headless sim
server, MAVLink bridge, replay), so everything bus-shaped lives here and the panels only see
`Fleet`/`Selection` snapshots and a few typed calls. Commands always name a vehicle explicitly:
the caller passes the selected vehicle id, never "the" vehicle. Panels with a stream of their own
(the Record tab's replay status, the Auto-tune tab's tuner) get their subscriptions from here too.
"""

from __future__ import annotations

import itertools
import logging
import math
import socket
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

from groundstation.ground.telemetry import Fleet, FleetFeed
from groundstation.infra import protocol
from groundstation.infra.bus import Bus
from groundstation.infra.protocol import ParamValue, ProtocolError, SimCommand

log = logging.getLogger(__name__)

PARAM_TIMEOUT_S = 2.0
REPLAY_STATUS_STALE_S = 1.5  # no ReplayStatus for this long: the replayer is gone (it sends 5 Hz, paused too)
# A --connect endpoint with no open zenoh link this long after start is reported as answering nothing. zenoh
# opens a peer session even when its connect endpoints are unreachable (it keeps retrying in the background),
# and a reachable one links within a few hundred ms on loopback; 3 s also covers a loaded machine or a LAN.
CONNECT_GRACE_S = 3.0
LINKS_CACHE_S = 0.5  # how long one look at the session's links is reused (the status card asks every tick)


def _host_port(endpoint: str) -> tuple[str, int] | None:
    """``proto/host:port[#...]`` -> (host without IPv6 brackets, port); None if it has no port."""
    rest = endpoint.split("/", 1)[-1].split("#", 1)[0].split("?", 1)[0]
    host, _, port_text = rest.rpartition(":")
    try:
        return host.strip("[]"), int(port_text)
    except ValueError:
        return None


def endpoint_addresses(endpoint: str) -> frozenset[tuple[str, int]]:
    """The (address, port) pairs a --connect endpoint names: a host name resolves to all its addresses, so
    ``tcp/localhost:7447`` matches the link zenoh reports as ``tcp/127.0.0.1:7447`` (zenoh's ``Link.dst`` is
    always an address). Resolves once, when the dashboard starts: never in the UI loop."""
    hp = _host_port(endpoint)
    if hp is None:
        return frozenset()
    try:
        infos = socket.getaddrinfo(hp[0], hp[1], type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError):
        return frozenset({hp})
    return frozenset({(str(info[4][0]), hp[1]) for info in infos} | {hp})


def unanswered_endpoints(connect: Mapping[str, frozenset[tuple[str, int]]],
                         link_destinations: Sequence[str]) -> list[str]:
    """The endpoints of `connect` (endpoint -> its addresses) to which no open link goes
    (`link_destinations`: zenoh's ``Link.dst`` of every open link). Pure: unit-testable without a network."""
    open_to = {hp for hp in map(_host_port, link_destinations) if hp is not None}
    return [ep for ep, addresses in connect.items() if not addresses & open_to]


@dataclass(frozen=True)
class Desired:
    """The setpoint the operator asked for (angles in rad, as on the wire)."""

    mode: str = "idle"
    roll_ref: float = 0.0
    yaw_ref: float = 0.0
    sine_amp: float = math.pi / 2  # Eq. 12 (the paper's pi/2 at 0.2 Hz)
    sine_freq: float = 0.2
    excitation_sigma: float = 0.0
    sysid_sigma: float = 0.3  # Fig. 3: u ~ N(0, 0.3)

    def with_(self, **changes: object) -> Desired:
        return replace(self, **changes)  # type: ignore[arg-type]


@dataclass(frozen=True)
class ParamResult:
    name: str
    value: float | None  # the value the vehicle confirmed (None on error)
    error: str | None = None
    spec: ParamValue | None = None


class VehicleLink:
    """Subscribes to every vehicle's state and liveliness; sends setpoints, sim commands, params."""

    def __init__(self, bus: Bus, gs_id: str, fleet: Fleet | None = None) -> None:
        self.bus = bus
        self.gs_id = gs_id
        self.fleet = fleet or Fleet()
        self._seq = itertools.count(1)
        self._lock = threading.Lock()
        self._publishers: dict[str, object] = {}
        self.sent_setpoints = 0
        self.last_setpoint: protocol.Setpoint | None = None
        self.feed = FleetFeed(bus, self.fleet)
        self.presence = bus.announce_ground_station(gs_id)
        self._replay: dict[str, tuple[float, protocol.ReplayStatus]] = {}  # vid -> (monotonic rx, latest)
        self._replay_sub = bus.subscribe_raw(f"{protocol.ROOT}/*/tel/replay", self._on_replay_status)
        self._started = time.monotonic()
        self._connect = {ep: endpoint_addresses(ep) for ep in bus.config.connect}
        self._unanswered: tuple[float, tuple[str, ...]] = (-math.inf, ())

    # -- the session's own links: is anything there at --connect? ------------------------------------
    def unanswered(self, grace_s: float = CONNECT_GRACE_S) -> tuple[str, ...]:
        """The --connect endpoints nothing answers at: no open zenoh link goes there `grace_s` after start.

        Why from the links: zenoh opens a peer session whatever its connect endpoints do and retries them
        in the background, so a wrong --connect would start a dashboard that silently waits. An endpoint
        that answers later (a bridge started after the dashboard) leaves this list by itself."""
        now = time.monotonic()
        if now - self._started < grace_s:
            return ()
        at, cached = self._unanswered
        if now - at < LINKS_CACHE_S:
            return cached
        try:
            dsts = [str(link.dst) for link in self.bus.session.info.links()]
        except Exception:  # a closing session: nothing new to report
            if not self.bus.closed:
                log.debug("session links unavailable", exc_info=True)
            return cached
        result = tuple(unanswered_endpoints(self._connect, dsts))
        self._unanswered = (now, result)
        return result

    # -- inbound: the replayer's status (a replayed vehicle only) ------------------------------------
    def _on_replay_status(self, key: str, payload: bytes) -> None:  # zenoh thread: decode, store
        vid = protocol.parse_vid(key)
        if vid is None:
            return
        try:
            st = protocol.decode(payload, protocol.ReplayStatus)
        except ProtocolError:
            self.bus.count("rejected:ReplayStatus")
            return
        with self._lock:
            self._replay[vid] = (time.monotonic(), st)

    def replay_status(self, vid: str | None, max_age_s: float = REPLAY_STATUS_STALE_S) -> protocol.ReplayStatus | None:
        """The latest ReplayStatus of `vid` if it is recent (a replayer is behind it), else None. The
        status card shows REPLAY PAUSED from it instead of LINK LOST; the Record tab drives the replay."""
        if vid is None:
            return None
        with self._lock:
            got = self._replay.get(vid)
        if got is None or time.monotonic() - got[0] > max_age_s:
            return None
        return got[1]

    # -- outbound -----------------------------------------------------------------------------------
    def _publisher(self, key: str) -> object:
        with self._lock:
            pub = self._publishers.get(key)
            if pub is None:
                pub = self._publishers[key] = self.bus.publisher(key)
            return pub

    def send_setpoint(self, vid: str, d: Desired) -> protocol.Setpoint:
        """Publish the full desired setpoint to `vid` (persistent: ttl 0; the vehicle's link-loss
        failsafe watches this ground station's liveliness and heartbeat instead)."""
        sp = protocol.Setpoint(
            seq=next(self._seq), gs_id=self.gs_id, mode=d.mode,
            roll_ref=max(-math.pi / 2, min(math.pi / 2, d.roll_ref)),
            yaw_ref=max(-2 * math.pi, min(2 * math.pi, d.yaw_ref)),
            sine_amp=max(0.0, min(math.pi / 2, d.sine_amp)), sine_freq=max(0.0, min(2.0, d.sine_freq)),
            excitation_sigma=max(0.0, min(0.5, d.excitation_sigma)),
            sysid_sigma=max(0.0, min(0.5, d.sysid_sigma)), stamp_ns=time.time_ns())
        self._publisher(protocol.setpoint_key(vid)).put(sp)  # type: ignore[attr-defined]
        with self._lock:
            self.sent_setpoints += 1
            self.last_setpoint = sp
        return sp

    def sim_command(self, vid: str, action: str, value: float = 0.0, preset: str = "") -> SimCommand:
        cmd = SimCommand(action=action, value=float(value), preset=preset, gs_id=self.gs_id, seq=next(self._seq))
        self._publisher(protocol.sim_cmd_key(vid)).put(cmd)  # type: ignore[attr-defined]
        return cmd

    def list_params(self, vid: str, timeout: float = PARAM_TIMEOUT_S) -> dict[str, ParamValue]:
        out: dict[str, ParamValue] = {}
        for reply in self.bus.get(protocol.param_list_selector(vid), timeout=timeout):
            if not reply.ok:
                continue
            try:
                pv = reply.decode(ParamValue)
            except ProtocolError:
                self.bus.count("rejected:ParamValue")
                continue
            out[pv.name] = pv
        return out

    def vehicle_info(self, vid: str, timeout: float = PARAM_TIMEOUT_S) -> protocol.VehicleInfo | None:
        """What the vehicle says it is (its ``info`` queryable), None if it does not answer (an older
        vehicle, or gone); a bad reply is counted and ignored."""
        try:
            replies = self.bus.get(protocol.info_key(vid), timeout=timeout)
        except Exception:  # zenoh errors (closing session): no info, never raise into the GUI
            return None
        for reply in replies:
            if reply.ok:
                try:
                    return reply.decode(protocol.VehicleInfo)
                except ProtocolError:
                    self.bus.count("rejected:VehicleInfo")
        return None

    def get_param(self, vid: str, name: str, timeout: float = PARAM_TIMEOUT_S) -> ParamResult:
        return self._param_query(vid, name, None, timeout)

    def set_param(self, vid: str, name: str, value: float, timeout: float = PARAM_TIMEOUT_S) -> ParamResult:
        if not math.isfinite(value):
            return ParamResult(name, None, "not a finite number")
        return self._param_query(vid, name, protocol.ParamSet(value=float(value), gs_id=self.gs_id), timeout)

    def _param_query(self, vid: str, name: str, payload: protocol.ParamSet | None, timeout: float) -> ParamResult:
        try:
            replies = self.bus.get(protocol.param_key(vid, name), payload=payload, timeout=timeout)
        except ProtocolError as e:
            return ParamResult(name, None, str(e))
        except Exception as e:  # zenoh errors (closing session): report, never raise into the GUI
            return ParamResult(name, None, f"{type(e).__name__}: {e}")
        if not replies:
            return ParamResult(name, None, "no reply (vehicle gone?)")
        reply = replies[0]
        if not reply.ok:
            return ParamResult(name, None, reply.error)
        try:
            pv = reply.decode(ParamValue)
        except ProtocolError as e:
            return ParamResult(name, None, str(e))
        return ParamResult(name, pv.value, None, pv)

    def close(self) -> None:
        self.feed.close()
        self.bus.undeclare(self._replay_sub)
        try:
            self.presence.close()
        except Exception:
            log.debug("presence close failed", exc_info=True)
