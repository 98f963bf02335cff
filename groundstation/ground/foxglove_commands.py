"""What a Foxglove client may ask of the vehicles (`boxfish foxglove`): parameters and setpoints.

The SDK calls a `ServerListener` from its own threads. This one turns Foxglove's requests into the
ground-station client's calls (groundstation.ground.client.GroundClient), so a Foxglove client is one more
ground station: its setpoints carry this server's gs_id and seq, its parameter sets are answered with the
value the vehicle confirmed.

- **Parameters** are named ``<vid>/<NAME>`` (``boxfish1/ROLL_KP``), one set per vehicle on the bus. A set
  whose value is not a finite number (a string, a bool, an array) is refused here; one the vehicle refuses
  comes back unchanged (its current value) with an error status. Either way the vehicle keeps its value.
- **ClientPublish**: a client advertises ``boxfish/<vid>/cmd/setpoint`` (JSON: the contract's Setpoint;
  seq, gs_id and stamp_ns are this server's) or ``boxfish/<vid>/cmd/stop`` (any JSON object: STOP, mode
  idle), message encoding ``json``. A setpoint is decoded strictly and checked by
  `protocol.validate` before it is sent, like every command.
- **Bad input**: an advertised topic that is not one of those, malformed JSON, an unknown field, NaN or
  a value out of range, a wrong-typed parameter, a client over RATE_HZ messages a second (a burst of
  BURST allowed): refused, counted in `counts` (the server logs them), a warning status sent to the
  clients (the SDK's statuses go to every client; at most one per reason a second) and nothing reaches a
  vehicle. A message on a channel id the client never advertised, and text that is no JSON at all, are
  refused by the SDK itself, which sends that client an error status and logs an error; `SdkRefusals`
  counts those log records (``sdk_unknown_channel``, ``sdk_malformed``).
"""

from __future__ import annotations

import logging
import math
import re
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import foxglove
import msgspec
from foxglove.websocket import ChannelView, Client, ClientChannel

from groundstation.ground.client import GroundClient, ParamResult
from groundstation.infra import protocol
from groundstation.infra.protocol import ProtocolError

log = logging.getLogger(__name__)

RATE_HZ = 50.0  # client messages a second that a client may send on average ...
BURST = 50.0  # ... and at once
STATUS_EVERY_S = 1.0  # at most one status per reason this often
PARAM_LIST_TIMEOUT_S = 1.0
SDK_CLIENT_LOGGER = "foxglove.websocket.connected_client"  # where foxglove-sdk 0.30 logs a client's bad input
_TOPIC_RE = re.compile(rf"^{protocol.ROOT}/({protocol.ID_PATTERN})/cmd/(setpoint|stop)$")
_PARAM_RE = re.compile(rf"^({protocol.ID_PATTERN})/({protocol.PARAM_PATTERN})$")


@dataclass(frozen=True)
class _Route:
    """Where an advertised client channel's messages go."""

    vid: str
    kind: str  # "setpoint" | "stop"


class _Bucket:
    """A token bucket: `take()` is False while a client is over its rate."""

    def __init__(self, rate: float, burst: float) -> None:
        self.rate, self.burst = rate, burst
        self.tokens = burst
        self.t = time.monotonic()

    def take(self) -> bool:
        now = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (now - self.t) * self.rate)
        self.t = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True


class FoxgloveCommands:
    """The server listener of `boxfish foxglove`: parameters and client publish through `client`.

    `server` is set once the SDK server runs (statuses go through it); `on_subscribe` is told of each
    subscription (the live feed re-sends what it derives once)."""

    def __init__(self, client: GroundClient, on_subscribe: Callable[[str], None] | None = None) -> None:
        self.client = client
        self.server: foxglove.WebSocketServer | None = None
        self._on_subscribe = on_subscribe
        self._lock = threading.Lock()
        self._routes: dict[tuple[int, int], _Route] = {}  # (client id, client channel id) -> route
        self._buckets: dict[int, _Bucket] = {}
        self._said: dict[str, float] = {}
        self.counts: Counter[str] = Counter()  # refused inputs by reason, and "sent" / "param_set"

    # -- refusals ---------------------------------------------------------------------------------------------
    def refuse(self, reason: str, detail: str) -> None:
        """Count a refused input and tell the clients why (throttled per reason)."""
        with self._lock:
            self.counts[reason] += 1
            now = time.monotonic()
            say = now - self._said.get(reason, -math.inf) >= STATUS_EVERY_S
            if say:
                self._said[reason] = now
        if say:
            log.warning("foxglove: refused (%s): %s", reason, detail)
            if self.server is not None:
                self.server.publish_status(f"refused ({reason}): {detail}", foxglove.StatusLevel.Warning,
                                           id=f"boxfish-{reason}")

    def count(self, reason: str) -> None:
        with self._lock:
            self.counts[reason] += 1

    def refused(self) -> int:
        with self._lock:
            return sum(n for k, n in self.counts.items() if k not in ("sent", "param_set"))

    # -- subscriptions ----------------------------------------------------------------------------------------
    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        if self._on_subscribe is not None:
            self._on_subscribe(channel.topic)

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        return None

    # -- client publish ---------------------------------------------------------------------------------------
    def on_client_advertise(self, client: Client, channel: ClientChannel) -> None:
        m = _TOPIC_RE.match(channel.topic)
        if m is None:
            self.refuse("unknown_topic", f"topic {channel.topic!r}: publish to boxfish/<vid>/cmd/setpoint or "
                        "boxfish/<vid>/cmd/stop")
            return
        if channel.encoding != "json":
            self.refuse("encoding", f"topic {channel.topic!r}: encoding {channel.encoding!r}, expected json")
            return
        with self._lock:
            self._routes[(client.id, channel.id)] = _Route(m.group(1), m.group(2))

    def on_client_unadvertise(self, client: Client, client_channel_id: int) -> None:
        with self._lock:
            self._routes.pop((client.id, client_channel_id), None)

    def on_message_data(self, client: Client, client_channel_id: int, data: bytes) -> None:
        with self._lock:
            route = self._routes.get((client.id, client_channel_id))
            bucket = self._buckets.setdefault(client.id, _Bucket(RATE_HZ, BURST))
            allowed = bucket.take()
        if not allowed:
            self.refuse("flood", f"client {client.id} sends more than {RATE_HZ:g} messages a second")
            return
        if route is None:
            self.refuse("unknown_channel", f"client {client.id} channel {client_channel_id} is not a "
                        "setpoint or stop channel")
            return
        if len(data) > protocol.MAX_PAYLOAD:
            self.refuse("too_large", f"{len(data)} bytes, at most {protocol.MAX_PAYLOAD}")
            return
        try:
            if route.kind == "stop":
                if not isinstance(msgspec.json.decode(data), dict):
                    raise msgspec.DecodeError("a STOP is a JSON object")
                self.client.stop(route.vid)
            else:
                sp = msgspec.json.decode(data, type=protocol.Setpoint, strict=True)
                protocol.validate(sp)
                self.client.send_setpoint(route.vid, sp)
        except (msgspec.DecodeError, msgspec.ValidationError) as e:
            self.refuse("malformed", f"{route.vid} {route.kind}: {e}")
            return
        except ProtocolError as e:
            self.refuse("invalid", f"{route.vid} {route.kind}: {e}")
            return
        with self._lock:
            self.counts["sent"] += 1

    # -- parameters -------------------------------------------------------------------------------------------
    def on_get_parameters(self, client: Client, param_names: list[str],
                          request_id: str | None = None) -> list[foxglove.Parameter]:
        wanted = set(param_names)
        vids = {m.group(1) for m in map(_PARAM_RE.match, wanted) if m} if wanted else set(self.client.vehicles())
        out = []
        for vid in sorted(vids):
            try:
                params = self.client.list_params(vid, timeout=PARAM_LIST_TIMEOUT_S)
            except Exception as e:  # a bus that cannot ask: nothing of that vehicle
                log.debug("foxglove: no parameters of %s (%s)", vid, e)
                continue
            for name, pv in sorted(params.items()):
                full = f"{vid}/{name}"
                if not wanted or full in wanted:
                    out.append(_param(full, pv.value))
        return out

    def on_set_parameters(self, client: Client, parameters: list[foxglove.Parameter],
                          request_id: str | None = None) -> list[foxglove.Parameter]:
        out = []
        for p in parameters:
            answer = self._set_one(p)
            if answer is not None:
                out.append(answer)
        return out

    def _set_one(self, p: foxglove.Parameter) -> foxglove.Parameter | None:
        """The answer to one set: the value the vehicle confirmed, or (refused) its value now."""
        m = _PARAM_RE.match(p.name)
        if m is None:
            self.refuse("bad_param", f"parameter {p.name!r}: names are <vid>/<NAME>, e.g. boxfish1/ROLL_KP")
            return None
        vid, name = m.group(1), m.group(2)
        value = p.get_value()
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            self.refuse("bad_param", f"parameter {p.name}: {value!r} is not a finite number")
            return self._current(vid, name, p.name)
        result = self.client.set_param(vid, name, float(value))
        if result.error is not None or result.value is None:
            self.refuse("param_refused", f"parameter {p.name} = {value!r}: {result.error}")
            return self._current(vid, name, p.name)
        with self._lock:
            self.counts["param_set"] += 1
        return _param(p.name, result.value)

    def _current(self, vid: str, name: str, full: str) -> foxglove.Parameter | None:
        now: ParamResult = self.client.get_param(vid, name)
        return None if now.value is None else _param(full, now.value)

    # -- the rest of the SDK's listener: nothing to do -----------------------------------------------------
    def on_parameters_subscribe(self, param_names: list[str]) -> None:
        return None

    def on_parameters_unsubscribe(self, param_names: list[str]) -> None:
        return None

    def on_connection_graph_subscribe(self) -> None:
        return None

    def on_connection_graph_unsubscribe(self) -> None:
        return None

    def on_playback_control_request(self, request: object) -> None:
        return None


class SdkRefusals(logging.Handler):
    """Counts, in `commands.counts`, the inputs the SDK refuses before any listener callback: it logs
    each on SDK_CLIENT_LOGGER ("Received message for unknown channel: N", "Invalid message from ...")."""

    def __init__(self, commands: FoxgloveCommands) -> None:
        super().__init__(logging.WARNING)
        self._commands = commands

    def emit(self, record: logging.LogRecord) -> None:
        text = record.getMessage()
        reason = ("sdk_unknown_channel" if text.startswith("Received message for unknown channel")
                  else "sdk_malformed" if text.startswith("Invalid message") else None)
        if reason is not None:
            self._commands.count(reason)

    def install(self) -> SdkRefusals:
        logging.getLogger(SDK_CLIENT_LOGGER).addHandler(self)
        return self

    def remove(self) -> None:
        logging.getLogger(SDK_CLIENT_LOGGER).removeHandler(self)


def _param(name: str, value: float) -> foxglove.Parameter:
    return foxglove.Parameter(name, value=float(value), type=foxglove.ParameterType.Float64)
