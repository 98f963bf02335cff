"""Control tab: mode, roll/yaw setpoints, sine reference, identification excitation; the STOP and
nudge actions the main panel's buttons and the keys call (`stop_now`, `nudge`).

Every change publishes the full setpoint to the selected vehicle at once (slider-to-vehicle latency
is one bus hop). Interpretive choice: moving the roll slider selects "Roll hold" and moving the yaw
slider selects "Yaw hold" (the slider is the operator's intent); the sine sliders switch to "Roll
sine". The readout underneath shows what the vehicle itself reports, not what we asked for. Until the
operator commands anything, the Mode list follows the vehicle's own mode (the in-process simulator
starts circling the tank by itself, docs/design.md "The first minute"), so it never claims "Idle"
while the fish loops. The System ID excitation moves the fish as the Auto-tune tab's does: on a vehicle that
does not report the holder it is sent only after the operator confirms (GroundClient.on_holder). The setpoint is
the contract's `protocol.Setpoint`; what is sent is clamped into its ranges (`protocol.clamp_setpoint`).
"""

from __future__ import annotations

import html
import math
import threading

import msgspec

from groundstation.ground.telemetry import TelemetrySnapshot, references
from groundstation.ground.tune import FREE_SWIMMING_RISK, HOLDER_REMEDY
from groundstation.ground.ui.context import UiContext
from groundstation.infra import protocol
from groundstation.infra.protocol import SETPOINT_RANGES, Setpoint

SetpointChange = str | float  # a mode name or a reference value: the fields a slider or key changes

MODE_LABELS: dict[str, str] = {
    "idle": "Idle (fins beat symmetrically: swims straight)",
    "roll_hold": "Roll hold",
    "roll_sine": "Roll sine (Eq. 12)",
    "yaw_hold": "Yaw hold (banked turn)",
    "loops": "Loops around the tank",
    "sysid": "System ID excitation (white noise)",
}
LABEL_MODES = {v: k for k, v in MODE_LABELS.items()}


def _deg_range(field: str) -> tuple[float, float]:
    """The contract's range of a setpoint angle in whole degrees: the slider spans exactly what is sent."""
    lo, hi = SETPOINT_RANGES[field]
    return float(round(math.degrees(lo))), float(round(math.degrees(hi)))


def _deg(rad: float) -> str:
    return f"{math.degrees(rad):+.1f}&deg;" if math.isfinite(rad) else "none in this mode"


class ControlPanel:
    def __init__(self, ctx: UiContext) -> None:
        self.ctx = ctx
        self._lock = threading.Lock()
        # The operator's setpoint, from the contract's defaults; System ID starts at the paper's sigma.
        self._desired = Setpoint(sysid_sigma=protocol.PAPER_SYSID_SIGMA)
        initial = self._desired
        self._quiet = threading.local()  # set while we write GUI values ourselves
        self._touched = False  # has this operator commanded the selected vehicle yet?
        gui = ctx.server.gui
        self.mode = gui.add_dropdown("Mode", tuple(MODE_LABELS.values()), initial_value=MODE_LABELS["idle"],
                                     hint="What the vehicle's controller does")
        self.free_note = gui.add_html("", visible=False)
        self.free_btn = gui.add_button("Start excitation free-swimming", color="orange", visible=False,
                                       hint="send the System ID excitation to a fish that is not on the holder")
        self._free_ok: str | None = None  # the vehicle whose free-swimming excitation the operator confirmed
        roll_lo, roll_hi = _deg_range("roll_ref")
        self.roll = gui.add_slider("Roll setpoint [deg]", roll_lo, roll_hi, 1.0, 0.0,
                                   marks=((-90, "-90"), (-45, "-45"), (0, "0"), (45, "45"), (90, "90")),
                                   hint="Roll hold reference; moving it selects Roll hold")
        self.yaw = gui.add_slider("Yaw setpoint [deg]", -180.0, 180.0, 1.0, 0.0,
                                  marks=((-180, "-180"), (-90, "-90"), (0, "0"), (90, "90"), (180, "180")),
                                  hint="Heading reference reached by banking (Fig. 13); selects Yaw hold")
        with gui.add_folder("Sine reference (Eq. 12)", expand_by_default=True):
            self.sine_amp = gui.add_slider("Amplitude [deg]", *_deg_range("sine_amp"), 1.0,
                                           float(round(math.degrees(initial.sine_amp))))
            self.sine_freq = gui.add_slider("Frequency [Hz]", *SETPOINT_RANGES["sine_freq"], 0.01, initial.sine_freq)
        with gui.add_folder("Identification (Fig. 3)", expand_by_default=False):
            self.sysid_sigma = gui.add_slider("White-noise sigma [u]", *SETPOINT_RANGES["sysid_sigma"], 0.01,
                                              protocol.PAPER_SYSID_SIGMA,
                                              hint="std of u in System ID mode (paper: 0.3)")
        self.readout = gui.add_html(self._readout_html(None))
        self._last_readout = ""

        self.mode.on_update(lambda _e: self._changed(mode=LABEL_MODES[self.mode.value]))
        self.roll.on_update(lambda _e: self._changed(roll_ref=math.radians(self.roll.value), mode="roll_hold"))
        self.yaw.on_update(lambda _e: self._changed(yaw_ref=math.radians(self.yaw.value), mode="yaw_hold"))
        self.sine_amp.on_update(lambda _e: self._changed(sine_amp=math.radians(self.sine_amp.value),
                                                         mode="roll_sine"))
        self.sine_freq.on_update(lambda _e: self._changed(sine_freq=float(self.sine_freq.value), mode="roll_sine"))
        self.sysid_sigma.on_update(lambda _e: self._changed(sysid_sigma=float(self.sysid_sigma.value)))
        self.free_btn.on_click(lambda _e: self.confirm_free())
        ctx.selection.on_change(self._on_select)
        if ctx.vid is not None:
            self._on_select(ctx.vid)

    @property
    def desired(self) -> Setpoint:
        with self._lock:
            return self._desired

    def _changed(self, **changes: SetpointChange) -> None:
        """A GUI value changed (browser or Python): update the desired setpoint and publish it."""
        if getattr(self._quiet, "on", False):
            return
        vid = self.ctx.vid
        with self._lock:
            d = msgspec.structs.replace(self._desired, **changes)
            starts_excitation = d.mode == "sysid" and self._desired.mode != "sysid"
        if starts_excitation and vid is not None and not self._may_excite(vid):
            self._show_mode(self.desired.mode)  # nothing sent: the list shows what the vehicle still does
            return
        with self._lock:
            self._desired = d
            self._touched = True
        self._show_mode(d.mode)
        if vid is not None:
            self.ctx.link.send_setpoint(vid, protocol.clamp_setpoint(d))

    def _show_mode(self, mode: str) -> None:
        label = MODE_LABELS[mode]
        if self.mode.value != label:
            self._quiet.on = True
            try:
                self.mode.value = label
            finally:
                self._quiet.on = False

    def _may_excite(self, vid: str) -> bool:
        """Whether the System ID excitation may go to `vid`: it reports the holder, or the operator confirmed
        a free-swimming run of it. If not, the risk and the confirm button are shown."""
        if self._free_ok == vid:
            return True
        on, why = self.ctx.link.on_holder(vid, timeout=1.0)
        if on:
            return True
        self.free_note.content = (
            '<div style="font-size:0.85em;color:#f0a040;padding:2px 0">'
            f'<b>{html.escape(vid)} is not on the holder</b> ({html.escape(why)}): {html.escape(FREE_SWIMMING_RISK)}. '
            f'Nothing was sent: {html.escape(HOLDER_REMEDY)}, or confirm below.</div>')
        self.free_note.visible = True
        self.free_btn.visible = True
        return False

    def confirm_free(self) -> None:
        """The operator accepts a free-swimming excitation of the selected vehicle: send it."""
        self._free_ok = self.ctx.vid
        self.free_note.visible = False
        self.free_btn.visible = False
        self._changed(mode="sysid")

    def stop_now(self) -> None:
        """STOP (button, Space, Esc): mode idle to the selected vehicle."""
        self._changed(mode="idle")

    def nudge(self, axis: str, deg: float) -> None:
        """Move the roll or heading setpoint by `deg` and send it (selecting Roll hold or Yaw hold, as a
        slider move does). Outside Yaw hold the heading nudge starts from the vehicle's reported heading
        (a nudge turns the fish a little, whatever it did); the heading wraps around +-180 deg."""
        with self._lock:
            d = self._desired
        if axis == "roll":
            base = math.degrees(d.roll_ref) if d.mode == "roll_hold" else 0.0
            lo, hi = _deg_range("roll_ref")
            value = float(max(lo, min(hi, round(base + deg))))
            field, mode, slider = "roll_ref", "roll_hold", self.roll
        elif axis == "yaw":
            track = self.ctx.fleet.get(self.ctx.vid)
            s = track.latest if track is not None else None
            base = math.degrees(d.yaw_ref) if d.mode == "yaw_hold" or s is None else math.degrees(s.yaw)
            value = float(round(math.remainder(base + deg, 360.0)))
            field, mode, slider = "yaw_ref", "yaw_hold", self.yaw
        else:
            raise ValueError(f"nudge axis must be roll or yaw, not {axis!r}")
        self._quiet.on = True
        try:
            slider.value = value
        finally:
            self._quiet.on = False
        change: dict[str, SetpointChange] = {field: math.radians(value), "mode": mode}
        self._changed(**change)

    def command(self, mode: str, value: float) -> None:
        """Another input's (the gamepad's) Roll hold or Yaw hold reference `value` (rad): its slider shows
        it and it goes out as that slider's move does."""
        field, slider = ("roll_ref", self.roll) if mode == "roll_hold" else ("yaw_ref", self.yaw)
        self._quiet.on = True
        try:
            slider.value = float(round(math.degrees(math.remainder(value, 2 * math.pi))))
        finally:
            self._quiet.on = False
        change: dict[str, SetpointChange] = {field: value, "mode": mode}
        self._changed(**change)

    def _on_select(self, vid: str | None) -> None:
        """A new vehicle: show its current setpoint (from its telemetry) without commanding anything."""
        self._touched = False
        self._free_ok = None
        self.free_note.visible = False
        self.free_btn.visible = False
        self._adopt(vid)

    def _adopt(self, vid: str | None) -> None:
        track = self.ctx.fleet.get(vid)
        s = track.latest if track is not None else None
        if s is None:
            return
        with self._lock:
            d = msgspec.structs.replace(self._desired, mode=s.mode)
            if s.mode == "roll_hold":
                d = msgspec.structs.replace(d, roll_ref=s.roll_ref)
            if s.mode == "yaw_hold":
                d = msgspec.structs.replace(d, yaw_ref=s.yaw_ref)
            self._desired = d
        self._quiet.on = True
        try:
            self.mode.value = MODE_LABELS[d.mode]
            self.roll.value = float(round(math.degrees(d.roll_ref)))
            self.yaw.value = float(round(math.degrees(math.remainder(d.yaw_ref, 2 * math.pi))))
        finally:
            self._quiet.on = False

    # -- readout ------------------------------------------------------------------------------------
    def _readout_html(self, link: TelemetrySnapshot | None, roll_ref: float = 0.0, yaw_ref: float = 0.0) -> str:
        if link is None or link.mode == "?":
            body = "no telemetry from the selected vehicle yet"
        else:  # a reference the mode does not use (NaN, telemetry.references) is not shown as one
            body = (f"vehicle reports <b>{MODE_LABELS.get(link.mode, link.mode)}</b> &middot; roll ref "
                    f"<b>{_deg(roll_ref)}</b> &middot; yaw ref <b>{_deg(yaw_ref)}</b>")
        return f'<div style="font-size:0.8em;opacity:0.85;padding:2px 0 4px 0">{body}</div>'

    def refresh(self, link: TelemetrySnapshot | None) -> None:
        """UI-loop tick (a few Hz): the vehicle-reported readout if it changed; while untouched, the Mode
        list follows the vehicle's own mode."""
        track = self.ctx.fleet.get(self.ctx.vid)
        s = track.latest if track is not None else None
        if s is not None and not self._touched and s.mode != self.desired.mode and s.mode in MODE_LABELS:
            self._adopt(self.ctx.vid)
        roll_ref, yaw_ref = references(s) if s is not None else (math.nan, math.nan)
        html = self._readout_html(link, roll_ref, yaw_ref)
        if html != self._last_readout:
            self._last_readout = html
            self.readout.content = html
