"""`Recorder`: every bus sample under a selector into an MCAP file (`boxfish record`, the Record button).

Two parts, so that writing a recording needs no bus: `RecordingFile` stores samples (codec, channels,
schemas, the MCAP summary on close) and `Recorder` feeds it from the bus. The zenoh callback only appends
(time, key, payload) to a bounded deque; a writer thread converts and writes, so a slow disk never
stalls the bus. Overflow is counted as drops, never silent. Only published samples are recorded:
queries (parameter get/set) and liveliness are not pub/sub. A recorder that is killed leaves an
unfinished file (no summary) that `read_messages(..., partial=True)` still reads as far as it goes.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from groundstation import protocol
from groundstation.recording.codec import SCHEMA_ENCODING, Stored, encode_for_storage, schema_for, stamp_and_seq
from groundstation.recording.session import as_bus

log = logging.getLogger(__name__)

DEFAULT_SELECTOR = "boxfish/**"
COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
CHUNK_BYTES = 1024 * 1024  # the mcap Writer's default: the file grows (and survives a kill) a chunk at a time


@dataclass
class RecorderStats:
    received: int = 0
    written: int = 0
    dropped: int = 0  # queue overflow: the writer could not keep up
    errors: int = 0  # samples that could not be written
    channels: int = 0
    by_topic: dict[str, int] = field(default_factory=dict)


class RecordingFile:
    """An MCAP file being written: each sample stored by the codec, its channel (one per key expression
    and encoding) and schema registered on first use. No bus, no thread: `Recorder` feeds it from its
    writer thread, tests and tools can write a recording directly."""

    def __init__(self, path: str | Path, *, selector: str = DEFAULT_SELECTOR, compression: str = "zstd",
                 chunk_size: int = CHUNK_BYTES, started_ns: int | None = None) -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {sorted(COMPRESSIONS)}")
        self.path = Path(path)
        self.selector = selector
        self.started_ns = time.time_ns() if started_ns is None else started_ns
        self._channels: dict[tuple[str, str], int] = {}
        self._schemas: dict[str, int] = {}
        self._counters: dict[str, int] = {}
        self._closed = False
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=COMPRESSIONS[compression])
        self._writer.start(profile="", library="boxfish-groundstation record")
        self._writer.add_metadata("boxfish", {
            "selector": selector, "started_ns": str(self.started_ns),
            "schema_version": str(protocol.SCHEMA_VERSION),
            "payloads": "json objects of the msgpack bus messages (exact round trip); else raw msgpack"})

    @property
    def channels(self) -> int:
        return len(self._channels)

    def _schema_id(self, topic: str, st: Stored) -> int:
        """The id of the sample's schema, registered on first use; 0 (none) for verbatim payloads."""
        named = schema_for(topic, st)
        if named is None:
            return 0
        name, data = named
        schema_id = self._schemas.get(name, 0)
        if not schema_id:
            schema_id = self._writer.register_schema(name, SCHEMA_ENCODING, data)
            self._schemas[name] = schema_id
        return schema_id

    def _channel_for(self, topic: str, st: Stored) -> int:
        key = (topic, st.encoding)
        cid = self._channels.get(key)
        if cid is None:
            cid = self._writer.register_channel(topic, st.encoding, self._schema_id(topic, st),
                                                {"selector": self.selector})
            self._channels[key] = cid
        return cid

    def write(self, log_time_ns: int, topic: str, payload: bytes) -> None:
        """Store one bus sample received at `log_time_ns` (wall clock) on `topic`."""
        st = encode_for_storage(topic, payload)
        cid = self._channel_for(topic, st)
        n = self._counters.get(topic, 0)
        self._counters[topic] = n + 1
        stamp, seq = stamp_and_seq(st.obj, log_time_ns, n)
        self._writer.add_message(cid, log_time=log_time_ns, data=st.data, publish_time=stamp, sequence=seq)

    def close(self) -> None:
        """Write the summary and the footer (the file is then finished) and close it; idempotent."""
        if self._closed:
            return
        self._closed = True
        self._writer.finish()
        self._file.close()

    def __enter__(self) -> RecordingFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Recorder:
    """Record every sample matching `selector` into an MCAP file until close().

    Usable in-process (the dashboard's Record button) and by `boxfish record`; close() is idempotent
    and thread-safe; also a context manager. `stats` is live.
    """

    def __init__(self, bus_or_session: Any, path: str | Path, selector: str = DEFAULT_SELECTOR, *,
                 max_queue: int = 200_000, compression: str = "zstd") -> None:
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
        self._out = RecordingFile(self.path, selector=selector, compression=compression, started_ns=self.started_ns)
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

    def _write_one(self, t: int, topic: str, payload: bytes) -> None:
        self._out.write(t, topic, payload)
        self.stats.channels = self._out.channels
        self.stats.written += 1
        self.stats.by_topic[topic] = self.stats.by_topic.get(topic, 0) + 1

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
        self._out.close()
        log.info("recorded %d samples on %d channels to %s (%d dropped)", self.stats.written,
                 self.stats.channels, self.path, self.stats.dropped)
        return self.stats

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
