"""Record tab: record the bus to MCAP from the dashboard, and drive a replayed vehicle.

Why here: an operator who sees something interesting wants one button, not a second terminal running
`boxfish record`. Recording uses groundstation.offline.recording.Recorder on the dashboard's own bus (everything
under boxfish/**, so the file holds every vehicle, like the CLI). Files go to `recordings/` under the
current directory unless the folder field says otherwise.

Replay: when the selected vehicle's State.source is "replay" (a `boxfish replay` somewhere on the bus),
the REPLAY section sends ReplayCommand on protocol.replay_cmd_key(vid) (play/pause, speed, seek) and
follows the ReplayStatus that the replayer publishes on protocol.replay_status_key(vid) at 5 Hz (the
dashboard's VehicleLink subscribes to it, ui/gateway.py: the status card shows REPLAY PAUSED from it). The wire
contract (groundstation.infra.protocol) validates both like every message: a command is checked before it is
sent (never send what the replayer would drop), a status that does not validate is counted and dropped.
"""

from __future__ import annotations

import html
import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

from groundstation.ground.ui import assets
from groundstation.ground.ui.context import UiContext
from groundstation.infra import protocol
from groundstation.infra.bus import TypedPublisher
from groundstation.infra.protocol import MAX_REPLAY_SPEED, ReplayCommand, ReplayStatus
from groundstation.offline.recording import Recorder
from groundstation.offline.recording.writer import CHUNK_BYTES


class _Valued(Protocol):
    """A GUI input whose value is set from the loop (a viser slider)."""

    value: float


log = logging.getLogger(__name__)

DEFAULT_FOLDER = "recordings"
REFRESH_S = 0.5
SPEED_MAX = 8.0  # the slider's range; the wire allows up to MAX_REPLAY_SPEED


def recording_name(now: float | None = None) -> str:
    """boxfish-YYYYmmdd-HHMMSS.mcap (local time), sortable and unique at one per second."""
    return time.strftime("boxfish-%Y%m%d-%H%M%S.mcap", time.localtime(now))


def human_size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024  # type: ignore[assignment]
    return f"{n} B"


def _fmt_time(s: float) -> str:
    return f"{int(s // 60)}:{s % 60:04.1f}"


def _small(text: str) -> str:
    return f'<div style="font-size:0.8em;opacity:0.85;line-height:1.5">{text}</div>'


class RecordPanel:
    """Record/Stop with live counters, and REPLAY controls for a replayed selected vehicle."""

    def __init__(self, ctx: UiContext, folder: str | Path = DEFAULT_FOLDER) -> None:
        self.ctx = ctx
        self._lock = threading.Lock()
        self._quiet = threading.local()
        self.recorder: Recorder | None = None
        self.last_path: Path | None = None
        self.last_error = ""
        self._final: Recorder | None = None  # the last finished recording, still shown
        self._busy = False
        self._wake = threading.Event()
        self._closed = threading.Event()
        self._publishers: dict[str, TypedPublisher[protocol.Message]] = {}
        self.sent_commands: list[tuple[str, ReplayCommand]] = []
        gui = ctx.server.gui
        with gui.add_folder("Record the bus (MCAP)", expand_by_default=True):
            self.folder = gui.add_text("Folder", str(folder), hint="Recordings go here (created if missing)")
            self.record = gui.add_button("Record", color="red", icon=None,
                                         hint="Record every boxfish/** sample to an MCAP file "
                                              "(Foxglove / PlotJuggler read it)")
            self.stop = gui.add_button("Stop recording", color="gray", visible=False)
            self.rec_info = gui.add_html(_small("not recording"))
        with gui.add_folder("Replay", expand_by_default=True):
            self.replay_banner = gui.add_html(self._banner(None))
            self.play = gui.add_button("Play", color="green", disabled=True)
            self.pause = gui.add_button("Pause", color="yellow", visible=False, disabled=True)
            self.speed = gui.add_slider("Replay speed [x]", 0.25, SPEED_MAX, 0.25, 1.0, disabled=True)
            self.position = gui.add_slider("Time [s]", 0.0, 1.0, 0.1, 0.0, disabled=True,
                                           hint="Drag to seek in the recording")
            self.replay_info = gui.add_html("")
        self.record.on_click(lambda _e: self._start_recording())
        self.stop.on_click(lambda _e: self._stop_recording())
        self.play.on_click(lambda _e: self.send_replay("play"))
        self.pause.on_click(lambda _e: self.send_replay("pause"))
        self.speed.on_update(lambda _e: self._on_user(self.send_replay, "speed", speed=float(self.speed.value)))
        self.position.on_update(lambda _e: self._on_user(self.send_replay, "seek",
                                                         position_s=float(self.position.value)))
        ctx.selection.on_change(lambda _vid: self._wake.set())
        self._shown: dict[str, object] = {}  # what each element shows now (banner, info, ...): sent on change
        self._thread = threading.Thread(target=self._loop, name="ui-record", daemon=True)
        self._thread.start()

    # -- recording --------------------------------------------------------------------------------
    def _start_recording(self) -> None:
        with self._lock:
            if self._busy or self.recorder is not None:
                return
            self._busy = True
        self.record.disabled = True
        self.ctx.submit(self._open_recorder)

    def _open_recorder(self) -> None:
        try:
            folder = Path(self.folder.value.strip() or DEFAULT_FOLDER).expanduser()
            path = folder / recording_name()
            n = 1
            while path.exists():  # two recordings in one second
                path = folder / recording_name().replace(".mcap", f"-{n}.mcap")
                n += 1
            rec = Recorder(self.ctx.link.bus, path)
            with self._lock:
                self.recorder, self.last_path, self.last_error = rec, path, ""
            log.info("recording to %s", path)
        except Exception as e:  # a bad folder: say so in the panel, never crash the GUI
            with self._lock:
                self.last_error = f"{type(e).__name__}: {e}"
            log.warning("could not start recording: %s", e)
        finally:
            with self._lock:
                self._busy = False
            self._show_recording_buttons()
            self._wake.set()

    def _stop_recording(self) -> None:
        with self._lock:
            if self._busy or self.recorder is None:
                return
            self._busy = True
        self.stop.disabled = True
        self.ctx.submit(self._close_recorder)

    def _close_recorder(self) -> None:
        with self._lock:
            rec = self.recorder
        try:
            if rec is not None:
                rec.close()  # drains the queue and writes the MCAP summary
        finally:
            with self._lock:
                self.recorder, self._busy = None, False
                self._final = rec
            self._show_recording_buttons()
            self._wake.set()

    def _show_recording_buttons(self) -> None:
        recording = self.recorder is not None
        self.record.visible, self.record.disabled = not recording, False
        self.stop.visible, self.stop.disabled = recording, False
        self.folder.disabled = recording

    @property
    def recording(self) -> bool:
        with self._lock:
            return self.recorder is not None

    def _rec_html(self) -> str:
        with self._lock:
            rec = self.recorder
            final = self._final
            err = self.last_error
        if err:
            return _small(f'<span style="color:#e03131">could not record: {html.escape(err)}</span>')
        shown = rec or final
        if shown is None:
            return _small("not recording")
        st = shown.stats
        try:
            nbytes = shown.path.stat().st_size
        except OSError:
            nbytes = -1
        if nbytes < 0:
            size = "size ?"
        elif rec is not None and nbytes < CHUNK_BYTES:  # the MCAP writer flushes whole chunks
            size = f"{human_size(nbytes)} on disk so far (1 MiB chunks)"
        else:
            size = human_size(nbytes)
        if rec is not None:
            dur = (time.time_ns() - rec.started_ns) / 1e9
            head = f'<b style="color:#e03131">&#9679; REC</b> {_fmt_time(dur)}'
        else:
            head = "<b>saved</b>"
        drops = st.dropped + st.errors
        drop_txt = (f'<span style="color:#e03131">{st.dropped} dropped, {st.errors} errors</span>' if drops
                    else "0 dropped")
        return _small(f"{head} &nbsp; <b>{html.escape(shown.path.name)}</b><br>"
                      f'<span style="opacity:0.7">in {html.escape(str(shown.path.parent))}</span><br>'
                      f"{st.written:,} messages on {st.channels} channels &middot; {drop_txt} &middot; {size}")

    # -- replay -----------------------------------------------------------------------------------
    def replay_status(self, vid: str | None) -> ReplayStatus | None:
        """The latest ReplayStatus of `vid` if it is recent (the dashboard's link keeps it: ui/gateway.py)."""
        return self.ctx.link.replay_status(vid)

    def _is_replay(self, vid: str | None) -> bool:
        track = self.ctx.fleet.get(vid)
        s = track.latest if track is not None else None
        return s is not None and s.source == "replay"

    def _on_user(self, fn: Callable[..., object], *args: object, **kw: object) -> None:
        if not getattr(self._quiet, "on", False):
            fn(*args, **kw)

    def send_replay(self, action: str, *, position_s: float = 0.0, speed: float = 1.0) -> ReplayCommand | None:
        """Send one ReplayCommand to the selected vehicle (only when it is a replay)."""
        vid = self.ctx.vid
        if vid is None or not (self._is_replay(vid) or self.replay_status(vid) is not None):
            return None
        speed = max(0.0, min(MAX_REPLAY_SPEED, speed))
        cmd = ReplayCommand(action=action, position_s=max(0.0, position_s), speed=speed)
        data = protocol.encode(cmd)  # validated: never send what the replayer would drop
        key = protocol.replay_cmd_key(vid)
        with self._lock:
            pub = self._publishers.get(key)
            if pub is None:
                pub = self._publishers[key] = self.ctx.link.bus.publisher(key)
            self.sent_commands.append((vid, cmd))
        pub.put_raw(data)
        if action in ("play", "pause"):  # show the new state at once; the status confirms it
            self._show_playing(action == "play")
        return cmd

    def _show_playing(self, playing: bool) -> None:
        self.play.visible = not playing
        self.pause.visible = playing

    def _banner(self, vid: str | None, st: ReplayStatus | None = None, replay: bool = False) -> str:
        if vid is None:
            return _small("no vehicle selected")
        if not replay and st is None:
            return _small(f"<b>{vid}</b> is live: replay controls apply to a replayed vehicle "
                          "(<code>boxfish replay FILE.mcap</code>)")
        where = (f'<div style="font-size:0.75em;font-weight:400;letter-spacing:0;opacity:0.9">{st.file}</div>'
                 if st is not None else "")
        return (f'<div style="background:{assets.css("banner", "replay")};color:white;border-radius:4px;'
                'padding:4px 8px;'
                'font-family:system-ui,sans-serif;font-size:0.9em;font-weight:700;letter-spacing:0.08em">'
                f"&#9654; REPLAY &middot; {vid}{where}</div>")

    def _set_quiet(self, handle: _Valued, value: float) -> None:
        self._quiet.on = True
        try:
            handle.value = value
        finally:
            self._quiet.on = False

    def _refresh_replay(self) -> None:
        vid = self.ctx.vid
        st = self.replay_status(vid)
        replay = self._is_replay(vid) or st is not None
        banner = self._banner(vid, st, replay)
        if self._shown.get("banner") != banner:
            self._shown["banner"] = banner
            self.replay_banner.content = banner
        if st is None:
            self._enable(False)
            info = _small("waiting for the replay's status&hellip;") if replay else ""
            if self._shown.get("info") != info:
                self._shown["info"] = info
                self.replay_info.content = info
            return
        if self._shown.get("playing") != st.playing:
            self._shown["playing"] = st.playing
            self._show_playing(st.playing)
        dur = max(0.1, round(st.duration_s, 1))
        if self.position.max != dur:
            self.position.max = dur
        pos = min(dur, round(st.position_s, 1))
        if abs(float(self.position.value) - pos) >= 0.05:
            self._set_quiet(self.position, pos)
        if st.speed > 0 and abs(float(self.speed.value) - st.speed) > 1e-6 and st.speed <= SPEED_MAX:
            self._set_quiet(self.speed, st.speed)
        self._enable(True)  # after the time slider knows the recording's duration (a test waits on this)
        state = "finished" if st.finished else ("playing" if st.playing else "paused")
        speed = "max" if st.speed == 0 else f"{st.speed:g}x"
        info = _small(f"{_fmt_time(st.position_s)} / {_fmt_time(st.duration_s)} &middot; {state} &middot; "
                      f"{speed} &middot; {st.messages_sent:,} messages sent")
        if self._shown.get("info") != info:
            self._shown["info"] = info
            self.replay_info.content = info

    def _enable(self, enabled: bool) -> None:
        if self._shown.get("enabled") != enabled:
            self._shown["enabled"] = enabled
            for h in (self.play, self.pause, self.speed, self.position):
                h.disabled = not enabled

    # -- refresh loop (own thread: the dashboard's UI loop does not know this panel) ---------------
    def _dashboard_stopped(self) -> bool:
        # Dashboard.stop() shuts the context's executor first; the panel has no stop hook of its own.
        return bool(getattr(self.ctx.executor, "_shutdown", False))

    def _loop(self) -> None:
        while not self._closed.is_set():
            if self._dashboard_stopped():
                self.close()  # finish a running recording so the file stays readable
                return
            try:
                rec = self._rec_html()
                if self._shown.get("rec") != rec:
                    self._shown["rec"] = rec
                    self.rec_info.content = rec
                self._refresh_replay()
            except Exception:
                if self._closed.is_set():
                    return
                log.debug("record panel refresh failed", exc_info=True)
            self._wake.wait(REFRESH_S)
            self._wake.clear()

    def close(self) -> None:
        """Stop refreshing and finish a running recording (the file stays valid)."""
        self._closed.set()
        self._wake.set()
        with self._lock:
            rec, self.recorder = self.recorder, None
        if rec is not None:
            rec.close()
