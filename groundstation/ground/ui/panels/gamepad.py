"""Gamepad tab: the pad the browser reports, its live axes, the mapping, a sensitivity setting, and the
pad's commands sent to the selected vehicle through the Control tab (as its sliders send them).

Why this way: viser tells the server about GUI events but not about gamepads, so the page script
(groundstation/ground/ui/page_script.py) polls the browser's Gamepad API and reports the pads, on change
and at most 25 Hz, as the value of one hidden button group (`channel`: one uuid for every page, like the
View tab's 3D-rate channel; a button's value is not copied to the other browsers). Its callback is a
coroutine, so it reads exactly the value of its own message, and hands it to one worker thread: reports
are handled in order, off viser's event loop, and the worker sends at most REPORT_HZ commands a second
(the last one is never dropped: it goes out when the interval is over). What a report means is
groundstation/ground/ui/gamepad_map.py (deadman, STOP, bad input). A pad commands as the sliders do:
through ControlPanel (the Control tab shows the pad's mode and setpoint), GroundClient.send_setpoint,
validated by the contract. While one browser's pad holds its deadman, another browser's pad commands
nothing (noted). A pad or page that goes away with the deadman held leaves the last setpoint: the
vehicle's own failsafe (setpoint ttl, ground-station loss) still applies, STOP stays on the main panel.
"""

from __future__ import annotations

import html
import logging
import math
import queue
import threading
import time
from typing import TYPE_CHECKING, Protocol

from groundstation.ground.ui import gamepad_map as gm
from groundstation.ground.ui.context import UiContext
from groundstation.infra.protocol import SETPOINT_RANGES, Setpoint

if TYPE_CHECKING:
    import viser

log = logging.getLogger(__name__)

CHANNEL_OPTION = "gamepad"  # the hidden button group's one option; the page writes its reports as the value
DISPLAY_HZ = 10.0  # the tab's live view
DEFAULT_ROLL_SAT = math.pi / 3  # the vehicle's ROLL_SAT default (sim/flight.py) until it reports its own
STATE_TEXT: dict[gm.PadState, str] = {
    "none": "no gamepad: connect one and press a button (a browser shows a pad to a page after a press)",
    "released": "deadman released: the sticks send nothing",
    "commanding": "DEADMAN HELD: the pad commands the selected vehicle",
    "disconnected": ("PAD DISCONNECTED while the deadman was held: the last setpoint holds (the vehicle's own "
                     "failsafe still applies; STOP is on the main panel)"),
    "ignored": "this pad's input is ignored: nothing is sent",
}
BUTTON_NAMES = {0: "A", 1: "B", 2: "X", 3: "Y", 4: "LB", 5: "RB", 6: "LT", 7: "RT", 8: "back", 9: "start",
                10: "LS", 11: "RS", 12: "up", 13: "down", 14: "left", 15: "right", 16: "home"}  # standard mapping
STATE_COLOUR: dict[gm.PadState, str] = {"none": "#999", "released": "#aaa", "commanding": "#4caf50",
                                        "disconnected": "#f0a040", "ignored": "#f0a040"}


class Commander(Protocol):
    """What the pad commands through (the Control tab's ControlPanel)."""

    @property
    def desired(self) -> Setpoint: ...

    def stop_now(self) -> None: ...

    def command(self, mode: str, value: float) -> None: ...


class GamepadPanel:
    def __init__(self, ctx: UiContext, control: Commander) -> None:
        self.ctx = ctx
        self.control = control
        self.roll_limit = self._limit(DEFAULT_ROLL_SAT)
        self._mappers: dict[int, gm.PadMapper] = {}  # viser client id -> that page's pad state
        self._owner: int | None = None  # the page whose pad holds its deadman
        self._queue: queue.SimpleQueue[tuple[int, str | None] | None] = queue.SimpleQueue()
        self._pending: gm.Command | None = None
        self._last_send = -math.inf
        self._shown: tuple[gm.Outcome, int] | None = None  # the latest outcome and the page it came from
        self._dirty = False
        self._last_display = -math.inf
        self.sent = 0
        gui = ctx.server.gui
        self.status = gui.add_html(self._status_html(None))
        self.sensitivity = gui.add_slider("Sensitivity [%]", 10.0, 100.0, 5.0, 100.0,
                                          hint="Full stick = this share of the roll limit and of the heading rate")
        self.mapping = gui.add_html(self._mapping_html())
        self.channel = gui.add_button_group("gamepad", (CHANNEL_OPTION,), visible=False)  # the page's way in
        self.channel.on_click(self._on_report)
        self.sensitivity.on_update(lambda _e: self._set_dirty())
        ctx.server.on_client_disconnect(self._on_gone)
        self._thread = threading.Thread(target=self._run, name="ui-gamepad", daemon=True)
        self._thread.start()

    # -- in: viser's event loop ---------------------------------------------------------------------
    async def _on_report(self, event: viser.GuiEvent[viser.GuiButtonGroupHandle]) -> None:
        if event.client_id is not None:
            self._queue.put((int(event.client_id), str(self.channel.value)))

    def _on_gone(self, client: viser.ClientHandle) -> None:
        self._queue.put((int(client.client_id), None))

    @staticmethod
    def _limit(roll_sat: float) -> float:
        return min(abs(roll_sat), SETPOINT_RANGES["roll_ref"][1])

    def set_roll_limit(self, roll_sat: float) -> None:
        """The vehicle's confirmed ROLL_SAT (rad): full left stick at 100 % asks for this roll."""
        if math.isfinite(roll_sat):
            self.roll_limit = self._limit(roll_sat)
            self._set_dirty()

    def _set_dirty(self) -> None:
        self._dirty = True
        self._queue.put((-1, ""))  # wake the worker: it redraws when due

    # -- the worker ---------------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            now = time.monotonic()
            due = [t - now for t, on in ((self._last_send + 1.0 / gm.REPORT_HZ, self._pending is not None),
                                         (self._last_display + 1.0 / DISPLAY_HZ, self._dirty)) if on]
            try:
                item = self._queue.get(timeout=max(0.0, min(due)) if due else None)
            except queue.Empty:
                item = (-1, "")
            if item is None:
                return
            try:
                if item[0] >= 0:
                    self._handle(*item)
                self._flush()
            except Exception:
                log.exception("gamepad report failed")

    def _handle(self, client_id: int, text: str | None) -> None:
        mapper = self._mappers.setdefault(client_id, gm.PadMapper())
        if text is None:  # the page closed
            held = self._mappers.pop(client_id).lost()
            if self._owner == client_id:
                self._owner = None
            if held:
                self._show(gm.Outcome(None, "disconnected", None, ["the browser with the pad closed while the "
                                                                   "deadman was held: the last setpoint holds"]),
                           client_id)
            return
        report = gm.parse(text)
        if isinstance(report, str):
            self._show(gm.Outcome(None, "ignored", None, [report]), client_id)
            return
        d = self.control.desired
        track = self.ctx.fleet.get(self.ctx.vid)
        heading = float(track.latest.yaw) if track is not None and track.latest is not None else None
        out = mapper.step(report, float(self.sensitivity.value) / 100.0, self.roll_limit, heading,
                          d.yaw_ref if d.mode == "yaw_hold" else None)
        if self._owner is not None and self._owner != client_id and self._owner in self._mappers:
            out.notes.append(f"a pad on another browser (#{self._owner}) holds the deadman: this pad is ignored")
            out.command = None
        else:
            self._owner = client_id if out.state == "commanding" else None
        if out.command is not None and self.ctx.vid is not None and not self._in_force(out.command, d):
            self._pending = out.command
        self._show(out, client_id)

    @staticmethod
    def _in_force(c: gm.Command, d: Setpoint) -> bool:
        """The command asks for what the operator's setpoint already is (STOP always goes out)."""
        if c.kind == "roll":
            return d.mode == "roll_hold" and abs(d.roll_ref - c.value) < 1e-9
        if c.kind == "yaw":
            return d.mode == "yaw_hold" and abs(math.remainder(d.yaw_ref - c.value, 2 * math.pi)) < 1e-9
        return False

    def _flush(self) -> None:
        now = time.monotonic()
        c = self._pending
        if c is not None and now - self._last_send >= 1.0 / gm.REPORT_HZ:
            self._pending = None
            self._last_send = now
            self.sent += 1
            if c.kind == "stop":
                self.control.stop_now()
            else:
                self.control.command("roll_hold" if c.kind == "roll" else "yaw_hold", c.value)
        if self._dirty and now - self._last_display >= 1.0 / DISPLAY_HZ:
            self._dirty = False
            self._last_display = now
            self.status.content = self._status_html(self._shown)

    def _show(self, out: gm.Outcome, client_id: int) -> None:
        self._shown = (out, client_id)
        self._dirty = True

    # -- what the tab shows -------------------------------------------------------------------------
    def _status_html(self, shown: tuple[gm.Outcome, int] | None) -> str:
        state: gm.PadState = shown[0].state if shown is not None else "none"
        out = shown[0] if shown is not None else None
        pad = out.pad if out is not None else None
        name = html.escape(pad.id) if pad is not None else "none"
        rows = [f'<div><b>Pad:</b> <span data-pad-name="1">{name}</span></div>',
                f'<div style="color:{STATE_COLOUR[state]};font-weight:bold" data-pad-state="{state}">'
                f'{html.escape(STATE_TEXT[state])}</div>']
        if pad is not None:
            rows.append(_axes_html(pad))
            pressed = [BUTTON_NAMES.get(k, str(k)) for k in range(len(pad.b)) if pad.pressed(k)]
            rows.append(f'<div>buttons held: {", ".join(pressed) or "none"}</div>')
        d = self.control.desired
        rows.append(f'<div>Control tab setpoint: {html.escape(_setpoint_text(d))} &middot; sent by the pad: '
                    f'{self.sent}</div>')
        for note in out.notes if out is not None else []:
            rows.append(f'<div data-pad-note="1" style="color:#f0a040">{html.escape(note)}</div>')
        return (f'<div data-gamepad="1" style="font-size:0.8em;padding:2px 14px 4px 8px">{"".join(rows)}</div>')

    def _mapping_html(self) -> str:
        rows = "".join(f"<tr><td><b>{html.escape(k)}</b></td><td>{html.escape(v)}</td></tr>" for k, v in gm.MAPPING)
        return (f'<div style="font-size:0.75em;opacity:0.85;padding:0 14px 0 8px"><div>Mapping (standard gamepad); '
                f'deadzone {gm.DEADZONE:.0%}; roll limit = the vehicle\'s ROLL_SAT; commands on change, at most '
                f'{gm.REPORT_HZ:g} Hz</div><table>{rows}</table></div>')

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join(timeout=2.0)


def _setpoint_text(d: Setpoint) -> str:
    if d.mode == "roll_hold":
        return f"Roll hold {math.degrees(d.roll_ref):+.1f}°"
    if d.mode == "yaw_hold":
        return f"Yaw hold {math.degrees(d.yaw_ref):+.1f}°"
    return d.mode


def _axes_html(pad: gm.Pad) -> str:
    """The first four axes as bars centred on zero, with their values."""
    names = ("left x", "left y", "right x", "right y")
    cells = []
    for k, v in enumerate(pad.a[:4]):
        ok = v is not None and math.isfinite(v)
        x = max(-1.0, min(1.0, v)) if ok and v is not None else 0.0
        left, width = (50 + 50 * min(0.0, x)), 50 * abs(x)
        cells.append(
            f'<div style="display:flex;align-items:center;gap:6px"><span style="width:48px">{names[k]}</span>'
            f'<span style="position:relative;flex:1;height:8px;background:#333;border-radius:2px">'
            f'<span style="position:absolute;left:{left:.1f}%;width:{width:.1f}%;height:8px;background:#3a8ee6">'
            f'</span></span><span data-axis="{k}" style="width:44px;text-align:right">'
            f'{(f"{v:+.2f}" if ok and v is not None else "NaN")}</span></div>')
    return "".join(cells)

