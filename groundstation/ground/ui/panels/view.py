"""View tab: camera presets and 3D rate (per browser), truth ghost, body axes, trail.

Cameras and the 3D rate are per client (each researcher orbits their own view, and each browser gets
the rate it can afford: the page script picks Light for software WebGL, docs/design.md "Rendering
budget"); everything else is shared. So their buttons are per client too (viser's client-scoped GUI,
nested in the shared folders): each browser sees its own active camera and rate marked, the active button
filled with a check mark, the others grey. The marks follow the scene's per-browser state
(`TankScene.on_client_change`), whoever changed it: a click, the dashboard's camera on connect, or the
page script switching a software-WebGL page to Light. The page script reaches the rate through one shared,
hidden button group (`rate`: one uuid for every page, so that the one persistent script can press it).

The truth ghost (the simulator's true attitude) is off by default: drawn, it is a translucent outline
around the fish at the fish's own place, labelled "truth (simulator)", so it never reads as a second
vehicle. A vehicle that sends no truth (a real robot, `boxfish sitl --no-truth` behind the bridge) has
nothing to draw: the toggle is then disabled and says why (`ghost_note`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

from viser import Icon

from groundstation.ground.ui.context import UiContext
from groundstation.ground.ui.scene import CAMERA_PRESETS, LIGHT_HZ, TankScene

if TYPE_CHECKING:
    import viser

RATE_FULL = "Full"
RATE_LIGHT = f"Light ({LIGHT_HZ:g} Hz)"
RATES = (RATE_FULL, RATE_LIGHT)
ACTIVE_COLOUR = None  # viser's default: the dashboard's brand colour
INACTIVE_COLOUR: Literal["gray"] = "gray"
GHOST_LABEL = "Truth ghost (simulator)"
GHOST_HINT = ("Translucent green outline around the fish at the simulator's true attitude (the fish itself shows "
              "the vehicle's estimate)")
NO_TRUTH = "no truth: this vehicle sends no simulator truth (a real robot, or a SITL started with --no-truth)"


def ghost_note(truth: bool | None) -> str | None:
    """Why the ghost toggle is off, or None when it can show something. `truth`: whether the selected
    vehicle's latest State carries the simulator's true attitude (None: no State yet, nothing to say)."""
    return NO_TRUTH if truth is False else None


def rate_of(light: bool) -> str:
    return RATE_LIGHT if light else RATE_FULL


@dataclass
class _Buttons:
    """One browser's camera and rate buttons (client-scoped GUI handles)."""

    camera: dict[str, Any] = field(default_factory=dict)
    rate: dict[str, Any] = field(default_factory=dict)


class ViewPanel:
    def __init__(self, ctx: UiContext, scene: TankScene) -> None:
        self.ctx = ctx
        self.scene = scene
        self._lock = threading.Lock()  # marks are read from the scene and written as one step
        self._buttons: dict[int, _Buttons] = {}
        gui = ctx.server.gui
        self.camera_box = gui.add_folder("Camera (this browser)", expand_by_default=True)
        self.rate_box = gui.add_folder("3D updates (this browser)", expand_by_default=True)
        # The page script's way in (see the module docstring): never shown.
        self.rate = gui.add_button_group("3D updates", RATES, visible=False)
        self.ghost = gui.add_checkbox(GHOST_LABEL, scene.ghost_shown, hint=GHOST_HINT)
        self.ghost_note = gui.add_html("")
        self.axes = gui.add_checkbox("Body axes", True, hint="x forward (red), y starboard (green), z down (blue)")
        self.clear = gui.add_button("Clear trail")
        self.rate.on_click(self._on_rate_request)
        self.ghost.on_update(lambda _e: scene.set_ghost(bool(self.ghost.value)))
        self.axes.on_update(lambda _e: scene.set_body_axes(bool(self.axes.value)))
        self.clear.on_click(lambda _e: scene.clear_trail())
        scene.on_client_change(self.mark)
        scene.on_truth(self.show_truth)
        self.show_truth(scene.truth)
        ctx.server.on_client_connect(self._attach)
        ctx.server.on_client_disconnect(self._detach)

    # -- per browser ---------------------------------------------------------------------------------
    def _attach(self, client: viser.ClientHandle) -> None:
        """Build this browser's camera and rate buttons inside the shared folders, then mark them."""
        b = _Buttons()
        with self.camera_box:
            for preset in CAMERA_PRESETS:
                h = client.gui.add_button(preset, color=INACTIVE_COLOUR)
                h.on_click(self._camera_handler(preset))
                b.camera[preset] = h
        with self.rate_box:
            for rate in RATES:
                h = client.gui.add_button(rate, color=INACTIVE_COLOUR, hint=(
                    "This browser only. Light: the 3D view updates a few times a second and shows the fins at "
                    "their stroke amplitude (chosen by itself for software WebGL, where rendering delays the "
                    "controls)"))
                h.on_click(self._rate_handler(rate))
                b.rate[rate] = h
        with self._lock:
            self._buttons[client.client_id] = b
        self.mark(client.client_id)

    def _camera_handler(self, preset: str) -> Callable[[viser.GuiEvent[viser.GuiButtonHandle]], None]:
        return lambda event: self._on_camera(event, preset)

    def _rate_handler(self, rate: str) -> Callable[[viser.GuiEvent[viser.GuiButtonHandle]], None]:
        return lambda event: self._on_rate(event, rate)

    def _detach(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self._buttons.pop(client.client_id, None)

    def active(self, client_id: int) -> tuple[str, str]:
        """(camera preset, rate) that browser has now, as the scene holds them. Before the dashboard's first
        camera for a new browser: its default, "Follow fish"."""
        return self.scene.camera_of(client_id) or CAMERA_PRESETS[0], rate_of(self.scene.light_of(client_id))

    def mark(self, client_id: int) -> None:
        """Fill and tick the active camera and rate buttons of that browser, grey the others."""
        with self._lock:
            b = self._buttons.get(client_id)
            if b is None:
                return  # not built yet: _attach marks it
            camera, rate = self.active(client_id)
            for group, on in ((b.camera, camera), (b.rate, rate)):
                for label, h in group.items():
                    want = label == on
                    colour = ACTIVE_COLOUR if want else INACTIVE_COLOUR
                    if h.color != colour:
                        h.color = colour
                        h.icon = Icon.CHECK if want else None

    def _on_camera(self, event: viser.GuiEvent[Any], preset: str) -> None:
        if event.client is not None:
            self.scene.apply_camera(event.client, preset)

    def _on_rate_request(self, event: viser.GuiEvent[viser.GuiButtonGroupHandle]) -> None:
        """The hidden group: the page script asks for Light for its own browser."""
        self._on_rate(event, str(self.rate.value))

    def _on_rate(self, event: viser.GuiEvent[Any], rate: str) -> None:
        if event.client is None:
            return
        light = rate == RATE_LIGHT
        was = self.scene.light_of(event.client.client_id)
        if self.scene.set_light(event.client.client_id, light) and was != light:
            body = (f"The 3D view updates at {LIGHT_HZ:g} Hz, fins drawn at their stroke amplitude; View tab, 3D "
                    "updates: Full to change." if light else "The 3D view updates at the full pose rate.")
            try:
                event.client.add_notification("3D updates: " + ("light" if light else "full"), body,
                                              auto_close_seconds=6.0)
            except Exception:  # a page that is just closing
                pass

    # -- the truth ghost -------------------------------------------------------------------------------
    def show_truth(self, truth: bool | None) -> None:
        """Enable the ghost toggle, or disable it with the reason, as the selected vehicle sends truth or not."""
        note = ghost_note(truth)
        self.ghost.disabled = note is not None
        self.ghost.hint = GHOST_HINT if note is None else f"{note[0].upper()}{note[1:]}."
        self.ghost_note.content = ("" if note is None else
                                   f'<div data-ghost-note style="font-size:0.8em;opacity:0.85;padding:0 10px 0.5em">'
                                   f'{note[0].upper()}{note[1:]}; the fish shows its own estimate.</div>')
