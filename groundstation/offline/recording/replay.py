"""`Replayer`: a recording's vehicle telemetry back on the bus, as a vehicle of source "replay".

Why it is a vehicle: the dashboard, the tuner and any other tool then work on recorded data exactly as on
a live one. Only vehicle telemetry is replayed: commands in a recording are never re-sent (they could
drive a real vehicle), nor is an earlier replay's own status. Every replayed message on a contract key is
decoded and validated again, like any bus payload, before it is sent (one that is not valid is skipped and
counted), so a recording never puts an invalid contract message on the bus. Telemetry on a key outside the
contract has no rules to check and is replayed as recorded.

Control: the dashboard sends `ReplayCommand` on boxfish/<vid>/cmd/replay (typed subscription: a command
that does not decode or validate is counted and dropped by the bus, never acted on) and follows the
`ReplayStatus` published on boxfish/<vid>/tel/replay at 5 Hz and on every change.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from pathlib import Path

import msgspec
import zenoh

from groundstation.infra import protocol
from groundstation.infra.bus import BusOrSession, Declared, TypedPublisher
from groundstation.infra.protocol import MAX_REPLAY_SPEED as MAX_SPEED
from groundstation.infra.protocol import ProtocolError, ReplayCommand, ReplayStatus, replay_cmd_key, replay_status_key
from groundstation.offline.recording.codec import is_derived, message_type
from groundstation.offline.recording.reader import (
    OnUnfinished,
    RecordedMessage,
    RecordingError,
    read_messages,
    recording_span,
)
from groundstation.offline.recording.session import as_bus

log = logging.getLogger(__name__)


def _replayable(topic: str) -> bool:
    """Vehicle telemetry only: commands in a recording are never re-sent (they could drive a real
    vehicle), nor is an earlier replay's own status, nor a channel the recorder derived."""
    if is_derived(topic):  # the recorder's Foxglove channels are not bus traffic
        return False
    parts = topic.split("/")
    return (len(parts) >= 4 and protocol.parse_vid(topic) is not None and parts[2] == "tel"
            and topic != replay_status_key(parts[1]))


def _contract_message(m: RecordedMessage) -> protocol.Message | None:
    """The recorded message as its contract type, or None on a key outside the contract. A sample the
    recorder kept verbatim on a contract key (not a canonical contract message) is decoded and validated
    strictly, as the bus does: ProtocolError if it is not a valid message."""
    msg = m.message()
    if msg is not None:
        return msg
    cls = message_type(m.topic)
    return None if cls is None else protocol.decode(m.payload(), cls)


def _retarget(m: RecordedMessage, vid_map: dict[str, str]) -> tuple[str, protocol.Message | bytes]:
    """(topic, message or raw payload) to publish: the topic under the replayed vehicle id, State
    marked source = "replay" and vid fields renamed (so re-encoded); ProtocolError for an invalid
    sample on a contract key (_contract_message)."""
    parts = m.topic.split("/")
    parts[1] = vid_map.get(parts[1], parts[1])
    topic = "/".join(parts)
    msg = _contract_message(m)
    if msg is None:
        return topic, m.payload()
    changes: dict[str, str] = {}
    if isinstance(msg, protocol.State):
        changes["source"] = "replay"
    if hasattr(msg, "vid") and msg.vid in vid_map:
        changes["vid"] = vid_map[msg.vid]
    return topic, msgspec.structs.replace(msg, **changes) if changes else msg


def _source_vids(counts: dict[str, int], only_vehicle: str | None) -> list[str]:
    """The recorded vehicles to replay (all, or `only_vehicle`); ValueError if there are none."""
    vids = sorted({v for t in counts if _replayable(t) and (v := protocol.parse_vid(t)) is not None})
    if only_vehicle is not None:
        if only_vehicle not in vids:
            raise ValueError(f"vehicle {only_vehicle!r} not in the recording (it has {vids})")
        vids = [only_vehicle]
    return vids


def _check_rename(vids: list[str], vehicle_id: str | None) -> None:
    if vehicle_id is None:
        return
    if len(vids) > 1:
        raise ValueError(f"--vehicle-id renames one vehicle; the recording has {vids}: pick one with --vehicle")
    if not protocol.is_valid_vid(vehicle_id):
        raise ValueError(f"invalid vehicle id {vehicle_id!r}")


def _check_speed(speed: float) -> float:
    speed = float(speed)
    if not (math.isfinite(speed) and 0.0 <= speed <= MAX_SPEED):
        raise ValueError(f"speed must be in [0, {MAX_SPEED}] (0 = as fast as possible), got {speed}")
    return speed


class Replayer:
    """Publish a recording's vehicle telemetry on the bus with its original timing.

    speed: 1 = real time, 2 = twice as fast, 0 = as fast as the bus takes it. The dashboard drives it
    with ReplayCommand on boxfish/<vid>/cmd/replay and follows ReplayStatus on boxfish/<vid>/tel/replay.
    Each replayed vehicle holds its liveliness token boxfish/<vid>/alive while the replay runs.
    An unfinished recording (the recorder was killed) is replayed as far as it goes; `on_unfinished`
    (default: a logged warning) hears once how far that is, when the recording is opened.
    """

    STATUS_PERIOD_S = 0.2

    def __init__(self, bus_or_session: BusOrSession, path: str | Path, *, speed: float = 1.0, start_s: float = 0.0,
                 vehicle_id: str | None = None, only_vehicle: str | None = None, loop: bool = False,
                 exit_at_end: bool = True, paused: bool = False, on_unfinished: OnUnfinished | None = None) -> None:
        self.path = Path(path)
        self._bus = as_bus(bus_or_session)
        self._t0, self._t1, counts = recording_span(self.path, on_unfinished)
        vids = _source_vids(counts, only_vehicle)
        if not vids:
            raise ValueError(f"{self.path} holds no vehicle telemetry (boxfish/<vid>/tel/...)")
        _check_rename(vids, vehicle_id)
        self.source_vids = vids
        self.vid_map = {v: (vehicle_id or v) for v in vids}
        self.duration_s = max(0.0, (self._t1 - self._t0) / 1e9)
        self._speed = _check_speed(speed)
        self._position_ns = self._t0 + int(min(max(0.0, start_s), self.duration_s) * 1e9)
        self._loop = loop
        self._exit_at_end = exit_at_end
        self._playing = not paused
        self._finished = False
        self.sent = 0
        self.skipped = 0  # recorded contract messages that do not validate (never sent)
        self.rejected = 0  # commands from the bus that did not decode or validate (dropped)
        self._cmds: deque[ReplayCommand] = deque()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._done = threading.Event()
        self._pubs: dict[str, TypedPublisher[protocol.Message]] = {}
        self._entities: list[Declared] = []
        self._thread: threading.Thread | None = None

    # -- control (thread-safe; also reachable over the bus) -------------------------------------------
    def command(self, cmd: ReplayCommand) -> None:
        protocol.validate(cmd)  # one set of rules for the bus and the local paths
        self._queue(cmd)

    def play(self) -> None:
        self.command(ReplayCommand(action="play"))

    def pause(self) -> None:
        self.command(ReplayCommand(action="pause"))

    def seek(self, position_s: float) -> None:
        self.command(ReplayCommand(action="seek", position_s=position_s))

    def _queue(self, cmd: ReplayCommand) -> None:
        self._cmds.append(cmd)
        self._wake.set()

    def _on_cmd(self, cmd: ReplayCommand, _key: str) -> None:  # decoded and validated by the bus
        self._queue(cmd)

    def _on_reject(self, key: str, exc: ProtocolError) -> None:  # the bus counted and logged it too
        self.rejected += 1
        log.debug("replay: dropped an invalid command on %s: %s", key, exc)

    def status(self) -> ReplayStatus:
        return ReplayStatus(position_s=max(0.0, (self._position_ns - self._t0) / 1e9),
                            duration_s=self.duration_s, playing=self._playing, speed=self._speed,
                            finished=self._finished, file=self.path.name[:protocol.MAX_TEXT], messages_sent=self.sent)

    @property
    def finished(self) -> bool:
        return self._finished

    # -- lifecycle ------------------------------------------------------------------------------------
    def start(self) -> Replayer:
        for src, vid in self.vid_map.items():
            self._entities.append(self._bus.declare_token(protocol.vehicle_alive_key(vid)))
            self._entities.append(self._bus.subscribe(replay_cmd_key(vid), ReplayCommand, self._on_cmd,
                                                      on_reject=self._on_reject))
            self._publisher(replay_status_key(vid))
            log.debug("replaying %s from %s as vehicle %s", self.path, src, vid)  # `boxfish replay` prints it
        self._thread = threading.Thread(target=self._run, name="mcap-replay", daemon=True)
        self._thread.start()
        return self

    def wait_for_subscribers(self, timeout: float, cancelled: Callable[[], bool] | None = None) -> bool:
        """Wait (at most `timeout` s) until someone subscribes to a replayed vehicle's state stream, so
        that the start of the recording is not played to nobody. True if someone did; False on timeout,
        on close, or as soon as `cancelled()` says so (the CLI's signal)."""
        probes = [self._bus.session.declare_publisher(protocol.state_key(v)) for v in self.vid_map.values()]
        try:
            deadline = time.monotonic() + timeout
            while not any(p.matching_status.matching for p in probes):  # type: ignore[attr-defined]
                if time.monotonic() >= deadline or self._stop.is_set() or (cancelled is not None and cancelled()):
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
    def _publisher(self, topic: str) -> TypedPublisher[protocol.Message]:
        pub = self._pubs.get(topic)
        if pub is None:  # every recorded sample must arrive: block rather than drop when the link is full
            pub = self._bus.publisher(topic, congestion_control=zenoh.CongestionControl.BLOCK)
            self._pubs[topic] = pub
        return pub

    def _publish_status(self) -> None:
        status = self.status()
        for vid in self.vid_map.values():
            self._publisher(replay_status_key(vid)).put(status)

    def _iterator(self) -> Iterator[RecordedMessage]:
        srcs = set(self.vid_map)
        return read_messages(self.path, start_ns=self._position_ns, partial=True,
                             topics=lambda t: _replayable(t) and protocol.parse_vid(t) in srcs,
                             on_unfinished=lambda _info: None)  # told once, by recording_span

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
            self._speed = _check_speed(cmd.speed)
        elif cmd.action == "seek":
            pos = min(max(0.0, cmd.position_s), self.duration_s)
            self._position_ns = self._t0 + int(pos * 1e9)
            self._finished = False
            return True
        return False

    def _take_commands(self) -> tuple[bool, bool]:
        """Apply the queued commands: (restart the message stream, restart the timing and the status)."""
        restart = changed = False
        while self._cmds:
            before = (self._playing, self._speed)
            restart |= self._apply(self._cmds.popleft())
            changed |= restart or before != (self._playing, self._speed)
        return restart, changed

    def _run(self) -> None:
        try:
            self._play_loop()
        except RecordingError as e:  # damage found in the middle of the file: one line, not a traceback
            log.error("replay stopped: %s", e)
        except Exception:
            log.exception("replay failed")
        finally:
            self._done.set()

    def _send(self, m: RecordedMessage) -> None:
        try:
            topic, msg = _retarget(m, self.vid_map)  # decoded and validated (contract keys)
            pub = self._publisher(topic)
            if isinstance(msg, bytes):
                pub.put_raw(msg)  # a key outside the contract: no rules to check
            else:
                pub.put(msg)  # validated again on encoding
        except ProtocolError as exc:
            self.skipped += 1
            log.warning("replay: skipped a recorded message on %s: %s", m.topic, exc)
            return
        self.sent += 1

    def _sleep(self, seconds: float) -> None:
        """Wait, woken early by a command."""
        if self._wake.wait(seconds):
            self._wake.clear()

    def _finish(self) -> None:
        self._finished, self._playing, self._position_ns = True, False, self._t1
        self._publish_status()

    def _play_loop(self) -> None:
        it = self._iterator()
        pending: RecordedMessage | None = None
        anchor: tuple[float, int] | None = None  # (wall time, log time) that timing counts from
        last_status = -math.inf
        while not self._stop.is_set():
            restart, changed = self._take_commands()
            if changed:
                anchor, last_status = None, -math.inf
            if restart:
                it, pending = self._iterator(), None
            now = time.monotonic()
            if now - last_status >= self.STATUS_PERIOD_S:
                self._publish_status()
                last_status = now
            if not self._playing:
                self._sleep(self.STATUS_PERIOD_S)
                continue
            if pending is None:
                pending = next(it, None)
                if pending is None:  # the end
                    if self._loop:  # position first: the new iterator starts from it
                        self._position_ns, anchor = self._t0, None
                        it = self._iterator()
                        continue
                    self._finish()
                    last_status = time.monotonic()
                    if self._exit_at_end:
                        return
                    continue
            if self._speed > 0.0:
                if anchor is None:  # timing restarts from the last message sent (or the seek point)
                    anchor = (now, min(self._position_ns, pending.log_time))
                delay = anchor[0] + (pending.log_time - anchor[1]) / 1e9 / self._speed - now
                if delay > 0.0:
                    self._sleep(min(delay, self.STATUS_PERIOD_S))
                    continue
            self._send(pending)
            self._position_ns = pending.log_time
            pending = None
