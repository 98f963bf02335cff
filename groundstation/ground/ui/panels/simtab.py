"""Sim tab: pause/resume, reset, speed, buoyancy preset, fin angle of attack, sensor noise, kick.

These are `SimCommand`s on ``cmd/sim`` of the selected vehicle; a real vehicle ignores that key, so
the tab says so (and disables itself) when the selected vehicle's source is not the simulator.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

from groundstation.ground.telemetry import TelemetrySnapshot
from groundstation.ground.ui.context import UiContext
from groundstation.infra.protocol import Flags

PRESET_LABELS = {"neutral": "Neutral (z_b = 0, pitch unstable free)",
                 "free_swimming": "Free-swimming trim (z_b = 0.1 mm)",
                 "bottom_heavy": "Bottom-heavy (z_b = 1 mm)"}
LABEL_PRESETS = {v: k for k, v in PRESET_LABELS.items()}
BOTTOM_HEAVY_NOTE = ("Bottom-heavy: the restoring torque (Eq. 4) caps the roll it can hold with |u| &le; 0.5 "
                     "at about 55&deg;.")


class SimPanel:
    def __init__(self, ctx: UiContext) -> None:
        self.ctx = ctx
        self._quiet = threading.local()
        gui = ctx.server.gui
        self.note = gui.add_html(self._note(None))
        self.pause = gui.add_button("Pause", icon=None, hint="Freeze the simulation clock")
        self.resume = gui.add_button("Resume", visible=False)
        self.reset = gui.add_button("Reset", color="gray", hint="Restart the simulated vehicle (pose, filter, time)")
        self.speed = gui.add_slider("Speed [x real time]", 0.1, 4.0, 0.1, 1.0)
        self.preset = gui.add_dropdown("Buoyancy", tuple(PRESET_LABELS.values()),
                                       initial_value=PRESET_LABELS["free_swimming"])
        self.preset_note = gui.add_html("")
        self.aoa = gui.add_slider("Fin angle of attack [deg]", 0.0, 90.0, 1.0, 60.0,
                                  hint="Fig. 1-2: more angle of attack = more roll authority, less thrust")
        self.noise = gui.add_slider("Sensor noise [x datasheet]", 0.0, 5.0, 0.1, 1.0)
        with gui.add_folder("Disturbance", expand_by_default=True):
            self.kick_size = gui.add_slider("Kick roll rate [deg/s]", -300.0, 300.0, 10.0, 120.0)
            self.kick = gui.add_button("Kick!", color="orange", hint="Add a roll-rate impulse (a push)")
        self.pause.on_click(lambda _e: self._send("pause"))
        self.resume.on_click(lambda _e: self._send("resume"))
        self.reset.on_click(lambda _e: self._send("reset"))
        self.speed.on_update(lambda _e: self._send("speed", float(self.speed.value)))
        self.preset.on_update(lambda _e: self._on_preset())
        self.aoa.on_update(lambda _e: self._send("aoa", math.radians(float(self.aoa.value))))
        self.noise.on_update(lambda _e: self._send("noise", float(self.noise.value)))
        self.kick.on_click(lambda _e: self._send("kick", math.radians(float(self.kick_size.value))))
        self._last_note = ""
        self._paused: bool | None = None
        self.on_action: list[Callable[[str], None]] = []  # after a command went out (e.g. reset: clear trail)

    def show_aoa(self, deg: float) -> None:
        """Reflect the vehicle's FIN_AOA without sending it back."""
        self._quiet.on = True
        try:
            self.aoa.value = float(round(deg))
        finally:
            self._quiet.on = False

    def command(self, action: str, value: float = 0.0, preset: str = "") -> None:
        """Send a sim command to the selected vehicle as this tab's buttons do (the main panel's Reset fish
        uses it, so the dashboard's after-reset hooks run either way)."""
        self._send(action, value, preset)

    def _send(self, action: str, value: float = 0.0, preset: str = "") -> None:
        if getattr(self._quiet, "on", False):
            return
        vid = self.ctx.vid
        if vid is None:
            return
        self.ctx.link.sim_command(vid, action, value, preset)
        if action in ("pause", "resume"):
            self._show_paused(action == "pause")
        for fn in self.on_action:
            fn(action)

    def _on_preset(self) -> None:
        name = LABEL_PRESETS[self.preset.value]
        self.preset_note.content = (f'<div style="font-size:0.75em;opacity:0.8">{BOTTOM_HEAVY_NOTE}</div>'
                                    if name == "bottom_heavy" else "")
        self._send("preset", preset=name)

    def _show_paused(self, paused: bool) -> None:
        if paused == self._paused:
            return
        self._paused = paused
        self.pause.visible = not paused
        self.resume.visible = paused

    @staticmethod
    def _note(link: TelemetrySnapshot | None) -> str:
        if link is None or link.source == "?":
            text = "waiting for telemetry"
        elif link.source == "sim":
            text = "simulator controls for the selected vehicle"
        else:
            text = f"the selected vehicle is <b>{link.source}</b>: simulator commands do not apply"
        return f'<div style="font-size:0.8em;opacity:0.8">{text}</div>'

    def refresh(self, link: TelemetrySnapshot | None) -> None:
        note = self._note(link)
        if note != self._last_note:
            self._last_note = note
            self.note.content = note
            is_sim = link is not None and link.source == "sim"
            for h in (self.pause, self.resume, self.reset, self.speed, self.preset, self.aoa, self.noise,
                      self.kick_size, self.kick):
                h.disabled = not is_sim
        if link is not None and link.source == "sim":
            self._show_paused(bool(link.flags & Flags.PAUSED))
