"""MCAP recording, replay and CSV export of bus traffic (`boxfish record | replay | export`).

Storage choice: each sample is stored as JSON (message_encoding "json") with a JSON Schema (schema
encoding "jsonschema"), one MCAP channel per key expression, because that is what Foxglove and
PlotJuggler read; they do not read msgpack. Messages of the wire contract (groundstation/protocol.py)
are stored as JSON *objects* with named fields even though State and Imu travel as msgpack arrays, so
the viewers show field names. The round trip stays exact: msgspec writes floats in shortest
round-trip form, and the recorder checks, sample by sample, that JSON -> msgpack gives back the very
bytes it received. A payload that fails that check (unknown type, invalid, not msgpack) is stored
verbatim with message_encoding "msgpack" or "application/octet-stream": nothing is silently altered.

Timestamps: log_time = receive time (wall clock, ns); publish_time = the message's stamp_ns when it has
one, else the receive time. MCAP's sequence field carries the message's seq when it has one.

The zenoh callback only appends (time, key, payload) to a bounded deque; a writer thread converts and
writes, so a slow disk never stalls the bus. Overflow is counted as drops, never silent.
Only published samples are recorded: queries (parameter get/set) and liveliness are not pub/sub.
"""

from __future__ import annotations

import argparse
import csv
import logging
import math
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import msgspec
import zenoh
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from groundstation import protocol
from groundstation.bus import Bus, BusConfig, add_bus_arguments, config_from_args, open_session

# Replay control messages live in the wire contract; re-exported here for the callers of this module.
from groundstation.protocol import MAX_REPLAY_SPEED as MAX_SPEED
from groundstation.protocol import (
    REPLAY_ACTIONS,
    ReplayCommand,
    ReplayStatus,
    decode_replay_command,
    replay_cmd_key,
    replay_status_key,
)

__all__ = ["MAX_SPEED", "REPLAY_ACTIONS", "ReplayCommand", "ReplayStatus", "decode_replay_command",
           "replay_cmd_key", "replay_status_key"]

log = logging.getLogger(__name__)

DEFAULT_SELECTOR = "boxfish/**"
_JSON = "json"
_MSGPACK = "msgpack"
_OCTETS = "application/octet-stream"


# -- message types per key and their JSON form --------------------------------------------------------
_TAIL_TYPES: dict[str, type] = {
    "tel/state": protocol.State, "tel/imu": protocol.Imu, "cmd/setpoint": protocol.Setpoint,
    "cmd/sim": protocol.SimCommand, "tel/replay": ReplayStatus, "cmd/replay": ReplayCommand,
}


def message_type(topic: str) -> type | None:
    """The message struct carried on a key expression, or None when the key is not in the contract."""
    parts = topic.split("/")
    if len(parts) < 3 or parts[0] != protocol.ROOT:
        return None
    if parts[1] == protocol.GS:
        return protocol.GsHeartbeat if len(parts) == 4 and parts[3] == "hb" else None
    if len(parts) == 4 and parts[2] == "param":
        return protocol.ParamValue
    return _TAIL_TYPES.get("/".join(parts[2:]))


@cache
def _object_twin(cls: type) -> type:
    """The same struct encoded as a JSON object (State/Imu are array-like on the wire)."""
    if not cls.__struct_config__.array_like:
        return cls
    fields = [(f.name, f.type, f.default) if f.default is not msgspec.NODEFAULT else (f.name, f.type)
              for f in msgspec.structs.fields(cls)]
    return msgspec.defstruct(cls.__name__, fields, kw_only=True, forbid_unknown_fields=True)


def _inline_refs(node: Any, defs: dict[str, Any]) -> Any:
    """Inline "$ref"s: some viewers do not resolve them."""
    if isinstance(node, dict):
        ref = node.get("$ref")
        if isinstance(ref, str) and ref.startswith("#/$defs/"):
            return _inline_refs(defs[ref.rsplit("/", 1)[1]], defs)
        return {k: _inline_refs(v, defs) for k, v in node.items() if k != "$defs"}
    if isinstance(node, list):
        return [_inline_refs(v, defs) for v in node]
    return node


@cache
def json_schema(cls: type) -> bytes:
    """JSON Schema (object form) of a message type."""
    schema = msgspec.json.schema(_object_twin(cls))
    schema = _inline_refs(schema, schema.get("$defs", {}))
    schema.setdefault("title", cls.__name__)
    if cls.__doc__:
        schema["description"] = cls.__doc__.strip().splitlines()[0]
    return msgspec.json.encode(schema)


def _infer_schema(value: Any) -> dict[str, Any]:
    """A JSON Schema describing one decoded sample (keys outside the contract)."""
    if isinstance(value, bool):
        return {"type": "boolean"}
    if isinstance(value, int | float):
        return {"type": "number"}
    if isinstance(value, str):
        return {"type": "string"}
    if value is None:
        return {"type": "null"}
    if isinstance(value, list | tuple):
        return {"type": "array", "items": _infer_schema(value[0]) if value else {}}
    if isinstance(value, dict):
        return {"type": "object", "properties": {str(k): _infer_schema(v) for k, v in value.items()}}
    return {}


@dataclass
class _Stored:
    encoding: str  # _JSON | _MSGPACK | _OCTETS
    data: bytes
    obj: Any  # the sample as builtins (a dict for contract messages), None if opaque
    cls: type | None  # contract type when JSON-encoded from one


def _to_json_obj(msg: Any, cls: type) -> Any:
    twin = _object_twin(cls)
    if twin is cls:
        return msg
    return twin(**{f: getattr(msg, f) for f in cls.__struct_fields__})


def encode_for_storage(topic: str, payload: bytes) -> _Stored:
    """Bus payload -> what is stored: JSON when that reproduces the payload exactly, else the payload."""
    cls = message_type(topic)
    if cls is not None:
        try:
            msg = msgspec.msgpack.decode(payload, type=cls, strict=True)
            js = msgspec.json.encode(_to_json_obj(msg, cls))
            if stored_to_payload(_JSON, js, cls) == payload:
                return _Stored(_JSON, js, msgspec.json.decode(js), cls)
        except (msgspec.DecodeError, msgspec.EncodeError, msgspec.ValidationError, TypeError, ValueError):
            pass
    try:
        obj = msgspec.msgpack.decode(payload)
    except (msgspec.DecodeError, ValueError, TypeError, RecursionError):
        return _Stored(_OCTETS, payload, None, None)
    try:
        js = msgspec.json.encode(obj)
        if msgspec.msgpack.encode(msgspec.json.decode(js)) == payload:
            return _Stored(_JSON, js, obj, None)
    except (msgspec.EncodeError, msgspec.DecodeError, TypeError, ValueError, OverflowError):
        pass
    return _Stored(_MSGPACK, payload, obj, None)


def stored_to_message(data: bytes, cls: type) -> Any:
    """A stored JSON object back as the contract message."""
    twin = _object_twin(cls)
    obj = msgspec.json.decode(data, type=twin, strict=True)
    if twin is cls:
        return obj
    return cls(**{f: getattr(obj, f) for f in cls.__struct_fields__})


def stored_to_payload(encoding: str, data: bytes, cls: type | None = None) -> bytes:
    """The exact bus payload back from a stored message."""
    if encoding == _JSON:
        if cls is not None:
            return msgspec.msgpack.encode(stored_to_message(data, cls))
        return msgspec.msgpack.encode(msgspec.json.decode(data))
    return bytes(data)


def stored_to_obj(encoding: str, data: bytes) -> Any:
    if encoding == _JSON:
        return msgspec.json.decode(data)
    if encoding == _MSGPACK:
        return msgspec.msgpack.decode(data)
    return None


def _stamp_and_seq(obj: Any, fallback_ns: int, counter: int) -> tuple[int, int]:
    stamp, seq = fallback_ns, counter
    if isinstance(obj, dict):
        s = obj.get("stamp_ns")
        if isinstance(s, int) and not isinstance(s, bool) and 0 < s < 2**64:
            stamp = s
        q = obj.get("seq")
        if isinstance(q, int) and not isinstance(q, bool) and 0 <= q < 2**32:
            seq = q
    return stamp, seq


def as_bus(bus_or_session: Any) -> Bus:
    """A Bus around a raw zenoh.Session (not owned: never closed here), or the Bus itself."""
    if isinstance(bus_or_session, Bus):
        return bus_or_session
    if isinstance(bus_or_session, zenoh.Session):
        return Bus(bus_or_session, BusConfig())
    raise TypeError(f"need a groundstation.bus.Bus or a zenoh.Session, got {type(bus_or_session).__name__}")


# -- recorder --------------------------------------------------------------------------------------
@dataclass
class RecorderStats:
    received: int = 0
    written: int = 0
    dropped: int = 0  # queue overflow: the writer could not keep up
    errors: int = 0  # samples that could not be written
    channels: int = 0
    by_topic: dict[str, int] = field(default_factory=dict)


class Recorder:
    """Record every sample matching `selector` into an MCAP file until close().

    Usable in-process (the dashboard's Record button) and by `boxfish record`; close() is idempotent
    and thread-safe; also a context manager. `stats` is live.
    """

    def __init__(self, bus_or_session: Any, path: str | Path, selector: str = DEFAULT_SELECTOR, *,
                 max_queue: int = 200_000, compression: str = "zstd") -> None:
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if compression not in comp:
            raise ValueError(f"compression must be one of {sorted(comp)}")
        self.path = Path(path)
        self.selector = selector
        self.started_ns = time.time_ns()
        self._bus = as_bus(bus_or_session)
        self._max_queue = int(max_queue)
        self._queue: deque[tuple[int, str, bytes]] = deque()
        self._wake = threading.Event()
        self._stopping = threading.Event()
        self._lock = threading.Lock()
        self._count_lock = threading.Lock()
        self._closed = False
        self.stats = RecorderStats()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._file, compression=comp[compression])
        self._writer.start(profile="", library="boxfish-groundstation record")
        self._writer.add_metadata("boxfish", {
            "selector": selector, "started_ns": str(self.started_ns),
            "schema_version": str(protocol.SCHEMA_VERSION),
            "payloads": "json objects of the msgpack bus messages (exact round trip); else raw msgpack"})
        self._channels: dict[tuple[str, str], int] = {}
        self._schemas: dict[str, int] = {}
        self._counters: dict[str, int] = {}
        self._thread = threading.Thread(target=self._write_loop, name="mcap-writer", daemon=True)
        self._thread.start()
        self._sub = self._bus.subscribe_raw(selector, self._on_sample)

    # zenoh callback thread: stamp, copy, go
    def _on_sample(self, key: str, payload: bytes) -> None:
        t = time.time_ns()
        with self._count_lock:  # zenoh may call back from several threads (several links)
            if len(self._queue) >= self._max_queue:
                self.stats.dropped += 1
                return
            self.stats.received += 1
            self._queue.append((t, key, payload))
        self._wake.set()

    def _channel_for(self, topic: str, st: _Stored) -> int:
        key = (topic, st.encoding)
        cid = self._channels.get(key)
        if cid is not None:
            return cid
        schema_id = 0
        if st.encoding == _JSON:
            name = f"boxfish.{st.cls.__name__}" if st.cls is not None else topic.replace("/", ".")
            schema_id = self._schemas.get(name, 0)
            if not schema_id:
                data = (json_schema(st.cls) if st.cls is not None
                        else msgspec.json.encode({"title": name, **_infer_schema(st.obj)}))
                schema_id = self._writer.register_schema(name, "jsonschema", data)
                self._schemas[name] = schema_id
        cid = self._writer.register_channel(topic, st.encoding, schema_id, {"selector": self.selector})
        self._channels[key] = cid
        self.stats.channels = len(self._channels)
        return cid

    def _write_one(self, t: int, topic: str, payload: bytes) -> None:
        st = encode_for_storage(topic, payload)
        cid = self._channel_for(topic, st)
        n = self._counters.get(topic, 0)
        self._counters[topic] = n + 1
        stamp, seq = _stamp_and_seq(st.obj, t, n)
        self._writer.add_message(cid, log_time=t, data=st.data, publish_time=stamp, sequence=seq)
        self.stats.written += 1
        self.stats.by_topic[topic] = n + 1

    def _drain(self) -> None:
        q = self._queue
        while q:
            t, topic, payload = q.popleft()
            try:
                self._write_one(t, topic, payload)
            except Exception:
                self.stats.errors += 1
                log.exception("recorder: could not write a sample on %s", topic)

    def _write_loop(self) -> None:
        while True:
            self._wake.wait(0.1)
            self._wake.clear()
            self._drain()
            if self._stopping.is_set() and not self._queue:
                return

    @property
    def backlog(self) -> int:
        """Samples received but not yet written."""
        return len(self._queue)

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> RecorderStats:
        """Stop receiving, write everything queued, finish the MCAP summary and close the file."""
        with self._lock:
            if self._closed:
                return self.stats
            self._closed = True
        self._bus.undeclare(self._sub)
        self._stopping.set()
        self._wake.set()
        self._thread.join()
        self._drain()  # a callback that was already running when the subscriber went away
        self._writer.finish()
        self._file.close()
        log.info("recorded %d samples on %d channels to %s (%d dropped)", self.stats.written,
                 self.stats.channels, self.path, self.stats.dropped)
        return self.stats

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# -- reading ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RecordedMessage:
    topic: str
    encoding: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes

    @property
    def cls(self) -> type | None:
        return message_type(self.topic) if self.encoding == _JSON else None

    def payload(self) -> bytes:
        """The bus payload exactly as it was received."""
        return stored_to_payload(self.encoding, self.data, self.cls)

    def obj(self) -> Any:
        """The sample as builtins (field-named dict for contract messages); None if opaque."""
        return stored_to_obj(self.encoding, self.data)

    def message(self) -> Any:
        """The contract message (State, Imu, ...) or None."""
        cls = self.cls
        return None if cls is None else stored_to_message(self.data, cls)


def read_messages(path: str | Path, start_ns: int | None = None,
                  topics: Callable[[str], bool] | None = None) -> Iterator[RecordedMessage]:
    """Messages of a recording in log-time order, from start_ns (inclusive) and for some topics."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, channel, msg in reader.iter_messages(starting_at=start_ns, log_time_order=True):
            if topics is not None and not topics(channel.topic):
                continue
            yield RecordedMessage(channel.topic, channel.message_encoding, msg.log_time, msg.publish_time,
                                  msg.sequence, bytes(msg.data))


def recording_span(path: str | Path) -> tuple[int, int, dict[str, int]]:
    """(first log_time, last log_time, message count per topic) from the file's summary."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    counts: dict[str, int] = {}
    if summary is None or summary.statistics is None:  # no summary (unfinished file): scan it
        first, last = None, 0
        for m in read_messages(path):
            first = m.log_time if first is None else first
            last = m.log_time
            counts[m.topic] = counts.get(m.topic, 0) + 1
        return first or 0, last, counts
    st = summary.statistics
    for cid, n in st.channel_message_counts.items():
        topic = summary.channels[cid].topic
        counts[topic] = counts.get(topic, 0) + n
    return st.message_start_time, st.message_end_time, counts


# -- export ----------------------------------------------------------------------------------------
def _flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    elif isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _flatten(f"{prefix}.{i}" if prefix else str(i), v, out)
    else:
        out[prefix or "value"] = value


_AXES = ("x", "y", "z")


def _rows(m: RecordedMessage) -> list[dict[str, Any]]:
    """CSV rows of one message: Imu batches give one row per raw sample, everything else one row."""
    if m.encoding == _OCTETS:
        return [{"payload_hex": m.data.hex()}]
    obj = m.obj()
    if m.cls is protocol.Imu and isinstance(obj, dict):
        base = {k: v for k, v in obj.items() if k not in ("gyro", "accel", "gyro_bias")}
        bias = obj.get("gyro_bias")
        rows = []
        for i, (g, a) in enumerate(zip(obj["gyro"], obj["accel"], strict=True)):
            row = {**base, "i": i, "t": obj["t0"] + i * obj["dt"]}
            row.update({f"gyro_{ax}": g[j] for j, ax in enumerate(_AXES)})
            row.update({f"accel_{ax}": a[j] for j, ax in enumerate(_AXES)})
            row.update({f"gyro_bias_{ax}": (None if bias is None else bias[j]) for j, ax in enumerate(_AXES)})
            rows.append(row)
        return rows
    row: dict[str, Any] = {}
    _flatten("", obj, row)
    return [row]


def _csv_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)  # the shortest text that reads back as the same double
    if v is None:
        return ""
    return str(v)


def stream_filename(topic: str) -> str:
    """boxfish/boxfish1/tel/state -> boxfish1_tel_state.csv"""
    parts = topic.strip("/").split("/")
    if parts and parts[0] == protocol.ROOT and len(parts) > 1:
        parts = parts[1:]
    return "_".join(p.replace("*", "any") for p in parts) + ".csv"


def export_csv(path: str | Path, out_dir: str | Path) -> dict[str, Path]:
    """One CSV per stream (key expression). Columns: log_time_ns, publish_time_ns, then the message's
    fields (nested ones dotted: a.0); Imu batches are exploded to one row per raw sample (columns i,
    t = t0 + i dt, gyro_x.., accel_x..). Floats are written in round-trip form (repr)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    columns: dict[str, dict[str, None]] = {}
    for m in read_messages(path):  # pass 1: union of the columns of each stream, first-seen order
        cols = columns.setdefault(m.topic, {})
        for row in _rows(m):
            for k in row:
                cols.setdefault(k, None)
    files: dict[str, Path] = {}
    handles: dict[str, Any] = {}
    writers: dict[str, Any] = {}
    try:
        for topic, cols in columns.items():
            p = out / stream_filename(topic)
            handles[topic] = open(p, "w", newline="")  # noqa: SIM115 - closed below
            writers[topic] = csv.writer(handles[topic])
            writers[topic].writerow(["log_time_ns", "publish_time_ns", *cols])
            files[topic] = p
        for m in read_messages(path):
            w, cols = writers[m.topic], columns[m.topic]
            for row in _rows(m):
                w.writerow([m.log_time, m.publish_time, *(_csv_value(row.get(c)) for c in cols)])
    finally:
        for h in handles.values():
            h.close()
    return files


# -- replay ----------------------------------------------------------------------------------------
def _replayable(topic: str) -> bool:
    """Vehicle telemetry only: commands in a recording are never re-sent (they could drive a real
    vehicle), nor is an earlier replay's own status."""
    parts = topic.split("/")
    return (len(parts) >= 4 and protocol.parse_vid(topic) is not None and parts[2] == "tel"
            and topic != replay_status_key(parts[1]))


def _retarget(m: RecordedMessage, vid_map: dict[str, str]) -> tuple[str, Any, bytes | None]:
    """(topic, message or None, raw payload or None) to publish: the topic under the replayed vehicle
    id, State marked source = "replay" and vid fields renamed (so re-encoded)."""
    parts = m.topic.split("/")
    parts[1] = vid_map.get(parts[1], parts[1])
    topic = "/".join(parts)
    msg = m.message()
    if msg is None:
        return topic, None, m.payload()
    changes: dict[str, Any] = {}
    if isinstance(msg, protocol.State):
        changes["source"] = "replay"
    if hasattr(msg, "vid") and msg.vid in vid_map:
        changes["vid"] = vid_map[msg.vid]
    return topic, msgspec.structs.replace(msg, **changes) if changes else msg, None


class Replayer:
    """Publish a recording's vehicle telemetry on the bus with its original timing.

    speed: 1 = real time, 2 = twice as fast, 0 = as fast as the bus takes it. The dashboard drives it
    with ReplayCommand on boxfish/<vid>/cmd/replay and follows ReplayStatus on boxfish/<vid>/tel/replay.
    Each replayed vehicle holds its liveliness token boxfish/<vid>/alive while the replay runs.
    """

    STATUS_PERIOD_S = 0.2

    def __init__(self, bus_or_session: Any, path: str | Path, *, speed: float = 1.0, start_s: float = 0.0,
                 vehicle_id: str | None = None, only_vehicle: str | None = None, loop: bool = False,
                 exit_at_end: bool = True, paused: bool = False) -> None:
        self.path = Path(path)
        self._bus = as_bus(bus_or_session)
        self._t0, self._t1, counts = recording_span(self.path)
        vids = sorted({v for t in counts if _replayable(t) and (v := protocol.parse_vid(t)) is not None})
        if only_vehicle is not None:
            if only_vehicle not in vids:
                raise ValueError(f"vehicle {only_vehicle!r} not in the recording (it has {vids})")
            vids = [only_vehicle]
        if not vids:
            raise ValueError(f"{self.path} holds no vehicle telemetry (boxfish/<vid>/tel/...)")
        if vehicle_id is not None:
            if len(vids) > 1:
                raise ValueError(f"--vehicle-id renames one vehicle; the recording has {vids}: "
                                 "pick one with --vehicle")
            if not protocol.is_valid_vid(vehicle_id):
                raise ValueError(f"invalid vehicle id {vehicle_id!r}")
        self.source_vids = vids
        self.vid_map = {v: (vehicle_id or v) for v in vids}
        self.duration_s = max(0.0, (self._t1 - self._t0) / 1e9)
        self._speed = self._check_speed(speed)
        self._position_ns = self._t0 + int(min(max(0.0, start_s), self.duration_s) * 1e9)
        self._loop = loop
        self._exit_at_end = exit_at_end
        self._playing = not paused
        self._finished = False
        self.sent = 0
        self.skipped = 0  # recorded messages that no longer validate (never sent)
        self._cmds: deque[ReplayCommand] = deque()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._done = threading.Event()
        self._pubs: dict[str, Any] = {}
        self._entities: list[Any] = []
        self._thread: threading.Thread | None = None

    @staticmethod
    def _check_speed(speed: float) -> float:
        speed = float(speed)
        if not (math.isfinite(speed) and 0.0 <= speed <= MAX_SPEED):
            raise ValueError(f"speed must be in [0, {MAX_SPEED}] (0 = as fast as possible), got {speed}")
        return speed

    # -- control (thread-safe; also reachable over the bus) -------------------------------------------
    def command(self, cmd: ReplayCommand) -> None:
        cmd = decode_replay_command(msgspec.msgpack.encode(cmd))  # one set of rules for both paths
        self._cmds.append(cmd)
        self._wake.set()

    def play(self) -> None:
        self.command(ReplayCommand(action="play"))

    def pause(self) -> None:
        self.command(ReplayCommand(action="pause"))

    def seek(self, position_s: float) -> None:
        self.command(ReplayCommand(action="seek", position_s=position_s))

    def set_speed(self, speed: float) -> None:
        self.command(ReplayCommand(action="speed", speed=speed))

    def _on_cmd(self, key: str, payload: bytes) -> None:
        try:
            cmd = decode_replay_command(payload)
        except ValueError as exc:  # counted and dropped, never acted on
            self._bus.count("rejected")
            log.warning("replay: dropped an invalid command on %s: %s", key, exc)
            return
        self._cmds.append(cmd)
        self._wake.set()

    def status(self) -> ReplayStatus:
        return ReplayStatus(position_s=max(0.0, (self._position_ns - self._t0) / 1e9),
                            duration_s=self.duration_s, playing=self._playing, speed=self._speed,
                            finished=self._finished, file=self.path.name, messages_sent=self.sent)

    @property
    def finished(self) -> bool:
        return self._finished

    # -- lifecycle ------------------------------------------------------------------------------------
    def start(self) -> Replayer:
        for src, vid in self.vid_map.items():
            self._entities.append(self._bus.declare_token(protocol.vehicle_alive_key(vid)))
            self._entities.append(self._bus.subscribe_raw(replay_cmd_key(vid), self._on_cmd))
            self._publisher(replay_status_key(vid))
            log.info("replaying %s from %s as vehicle %s", self.path, src, vid)
        self._thread = threading.Thread(target=self._run, name="mcap-replay", daemon=True)
        self._thread.start()
        return self

    def wait_for_subscribers(self, timeout: float) -> bool:
        """Wait (at most `timeout` s) until someone subscribes to a replayed vehicle's state stream, so
        that the start of the recording is not played to nobody. True if someone did."""
        probes = [self._bus.session.declare_publisher(protocol.state_key(v)) for v in self.vid_map.values()]
        try:
            deadline = time.monotonic() + timeout
            while not any(p.matching_status.matching for p in probes):
                if time.monotonic() >= deadline or self._stop.is_set():
                    return False
                time.sleep(0.02)
            return True
        finally:
            for p in probes:
                p.undeclare()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the replay ended (exit_at_end) or was closed; True if it did."""
        return self._done.wait(timeout)

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        for e in [*self._entities, *self._pubs.values()]:
            self._bus.undeclare(e)
        self._entities, self._pubs = [], {}
        self._done.set()

    def __enter__(self) -> Replayer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- playback thread ------------------------------------------------------------------------------
    def _publisher(self, topic: str) -> Any:
        pub = self._pubs.get(topic)
        if pub is None:  # every recorded sample must arrive: block rather than drop when the link is full
            pub = self._bus.publisher(topic, congestion_control=zenoh.CongestionControl.BLOCK)
            self._pubs[topic] = pub
        return pub

    def _publish_status(self) -> None:
        data = msgspec.msgpack.encode(self.status())
        for vid in self.vid_map.values():
            self._publisher(replay_status_key(vid)).put_raw(data)

    def _iterator(self) -> Iterator[RecordedMessage]:
        srcs = set(self.vid_map)
        return read_messages(self.path, start_ns=self._position_ns,
                             topics=lambda t: _replayable(t) and protocol.parse_vid(t) in srcs)

    def _apply(self, cmd: ReplayCommand) -> bool:
        """Apply one command; True when the message stream must restart from _position_ns."""
        if cmd.action == "toggle":
            return self._apply(ReplayCommand(action="pause" if self._playing else "play"))
        if cmd.action == "play":
            self._playing = True
            if self._finished:  # play after the end starts over
                self._position_ns, self._finished = self._t0, False
                return True
        elif cmd.action == "pause":
            self._playing = False
        elif cmd.action == "speed":
            self._speed = self._check_speed(cmd.speed)
        elif cmd.action == "seek":
            pos = min(max(0.0, cmd.position_s), self.duration_s)
            self._position_ns = self._t0 + int(pos * 1e9)
            self._finished = False
            return True
        return False

    def _run(self) -> None:
        try:
            self._play_loop()
        except Exception:
            log.exception("replay failed")
        finally:
            self._done.set()

    def _send(self, m: RecordedMessage) -> None:
        topic, msg, raw = _retarget(m, self.vid_map)
        pub = self._publisher(topic)
        if raw is not None:
            pub.put_raw(raw)
        else:
            try:
                pub.put(msg)  # validated again: a recording never puts an invalid message on the bus
            except protocol.ProtocolError as exc:
                self.skipped += 1
                log.warning("replay: skipped a recorded message on %s: %s", m.topic, exc)
                return
        self.sent += 1

    def _play_loop(self) -> None:
        it = self._iterator()
        pending: RecordedMessage | None = None
        anchor: tuple[float, int] | None = None  # (wall time, log time) that timing counts from
        last_status = -math.inf
        while not self._stop.is_set():
            restart = False
            while self._cmds:
                before = (self._playing, self._speed)
                restart |= self._apply(self._cmds.popleft())
                if restart or before != (self._playing, self._speed):
                    anchor, last_status = None, -math.inf
            if restart:
                it, pending = self._iterator(), None
            now = time.monotonic()
            if now - last_status >= self.STATUS_PERIOD_S:
                self._publish_status()
                last_status = now
            if not self._playing:
                if self._wake.wait(self.STATUS_PERIOD_S):
                    self._wake.clear()
                continue
            if pending is None:
                pending = next(it, None)
                if pending is None:  # the end
                    if self._loop:  # position first: the new iterator starts from it
                        self._position_ns, anchor = self._t0, None
                        it = self._iterator()
                        continue
                    self._finished, self._playing, self._position_ns = True, False, self._t1
                    self._publish_status()
                    last_status = time.monotonic()
                    if self._exit_at_end:
                        return
                    continue
            if self._speed > 0.0:
                if anchor is None:  # timing restarts from the last message sent (or the seek point)
                    anchor = (now, min(self._position_ns, pending.log_time))
                delay = anchor[0] + (pending.log_time - anchor[1]) / 1e9 / self._speed - now
                if delay > 0.0:
                    if self._wake.wait(min(delay, self.STATUS_PERIOD_S)):
                        self._wake.clear()
                    continue
            self._send(pending)
            self._position_ns = pending.log_time
            pending = None


# -- CLI -------------------------------------------------------------------------------------------
class _StopOnSignal:
    """SIGINT/SIGTERM set an event instead of raising, so files are finished cleanly."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self._old: dict[int, Any] = {}

    def __enter__(self) -> threading.Event:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, lambda *_: self.event.set())
        return self.event

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def _cmd_record(args: argparse.Namespace) -> int:
    with _StopOnSignal() as stop, open_session(config_from_args(args)) as bus:
        rec = Recorder(bus, args.out, args.selector)
        print(f"recording {args.selector} to {args.out} (Ctrl-C to stop)", flush=True)
        t_end = None if args.duration is None else time.monotonic() + args.duration
        try:
            while not stop.wait(0.1):
                if t_end is not None and time.monotonic() >= t_end:
                    break
                if args.max_messages and rec.stats.received + rec.stats.dropped >= args.max_messages:
                    break
        finally:
            stats = rec.close()
    print(f"recorded {stats.written} messages on {stats.channels} channels "
          f"({stats.dropped} dropped, {stats.errors} errors) to {args.out}", flush=True)
    return 0 if stats.dropped == 0 and stats.errors == 0 else 1


def _cmd_replay(args: argparse.Namespace) -> int:
    with _StopOnSignal() as stop, open_session(config_from_args(args)) as bus:
        rep = Replayer(bus, args.file, speed=args.speed, start_s=args.start, vehicle_id=args.vehicle_id,
                       only_vehicle=args.vehicle, loop=args.loop, exit_at_end=args.exit_at_end,
                       paused=args.paused)
        if args.wait_subscribers > 0 and not rep.wait_for_subscribers(args.wait_subscribers):
            print(f"no subscriber after {args.wait_subscribers} s: replaying anyway", flush=True)
        rep.start()
        names = ", ".join(f"{s} as {d}" for s, d in rep.vid_map.items())
        print(f"replaying {args.file} ({rep.duration_s:.1f} s): {names}, speed {args.speed}", flush=True)
        try:
            while not stop.is_set() and not rep.wait(0.1):
                pass
        finally:
            rep.close()
    print(f"replay sent {rep.sent} messages ({rep.skipped} skipped)", flush=True)
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    for topic, p in export_csv(args.file, args.csv).items():
        print(f"{topic} -> {p}")
    return 0


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("record", help="record bus traffic to an MCAP file (Foxglove/PlotJuggler)")
    p.add_argument("--out", required=True, help="output .mcap file")
    p.add_argument("--selector", default=DEFAULT_SELECTOR, help="key expression to record")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--max-messages", type=int, default=0, help="stop after this many messages (0: no limit)")
    add_bus_arguments(p)
    p.set_defaults(func=_cmd_record)

    p = subparsers.add_parser("replay", help="publish a recording on the bus as a vehicle (REPLAY)")
    p.add_argument("file", help="recorded .mcap file")
    p.add_argument("--speed", type=float, default=1.0, help="time scale; 0 = as fast as possible")
    p.add_argument("--start", type=float, default=0.0, help="start this many seconds into the recording")
    p.add_argument("--vehicle", default=None, help="replay only this recorded vehicle id")
    p.add_argument("--vehicle-id", default=None, help="publish under this vehicle id instead")
    p.add_argument("--loop", action="store_true", help="start over at the end")
    p.add_argument("--exit-at-end", action="store_true", help="exit at the end (default: pause and serve)")
    p.add_argument("--paused", action="store_true", help="start paused (press play in the dashboard)")
    p.add_argument("--wait-subscribers", type=float, default=0.0, metavar="S",
                   help="before playing, wait up to S seconds for a subscriber to the state stream")
    add_bus_arguments(p)
    p.set_defaults(func=_cmd_replay)

    p = subparsers.add_parser("export", help="export a recording to one CSV per stream")
    p.add_argument("file", help="recorded .mcap file")
    p.add_argument("--csv", required=True, metavar="DIR", help="output directory")
    p.set_defaults(func=_cmd_export)
