"""View tab: camera presets and 3D rate (per browser), truth ghost, body axes, trail.

Cameras and the 3D rate are per client (each researcher orbits their own view, and each browser gets
the rate it can afford: the page script picks Light for software WebGL, docs/design.md "Rendering
budget"); everything else is shared. The truth ghost (the simulator's true attitude) is off by default:
drawn, it is a translucent outline around the fish at the fish's own place, labelled "truth
(simulator)", so it never reads as a second vehicle.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from groundstation.ui.context import UiContext
from groundstation.ui.scene import CAMERA_PRESETS, LIGHT_HZ, TankScene

if TYPE_CHECKING:
    import viser

RATE_FULL = "Full"
RATE_LIGHT = f"Light ({LIGHT_HZ:g} Hz)"


class ViewPanel:
    def __init__(self, ctx: UiContext, scene: TankScene) -> None:
        self.ctx = ctx
        self.scene = scene
        gui = ctx.server.gui
        self.camera = gui.add_button_group("Camera", CAMERA_PRESETS)
        self.rate = gui.add_button_group("3D updates", (RATE_FULL, RATE_LIGHT),
                                         hint="This browser only. Light: the 3D view updates a few times a second "
                                              "and shows the fins at their stroke amplitude (chosen by itself for "
                                              "software WebGL, where rendering delays the controls)")
        self.ghost = gui.add_checkbox("Truth ghost (simulator)", scene.ghost_shown,
                                      hint="Translucent green outline around the fish at the simulator's true "
                                           "attitude (the fish itself shows the vehicle's estimate)")
        self.axes = gui.add_checkbox("Body axes", True, hint="x forward (red), y starboard (green), z down (blue)")
        self.clear = gui.add_button("Clear trail")
        self.camera.on_click(self._on_camera)
        self.rate.on_click(self._on_rate)
        self.ghost.on_update(lambda _e: scene.set_ghost(bool(self.ghost.value)))
        self.axes.on_update(lambda _e: scene.set_body_axes(bool(self.axes.value)))
        self.clear.on_click(lambda _e: scene.clear_trail())

    def _on_rate(self, event: viser.GuiEvent[viser.GuiButtonGroupHandle]) -> None:
        if event.client is None:
            return
        light = self.rate.value == RATE_LIGHT
        if self.scene.set_light(event.client.client_id, light):
            body = (f"The 3D view updates at {LIGHT_HZ:g} Hz, fins drawn at their stroke amplitude; View tab, 3D "
                    "updates: Full to change." if light else "The 3D view updates at the full pose rate.")
            try:
                event.client.add_notification("3D updates: " + ("light" if light else "full"), body,
                                              auto_close_seconds=6.0)
            except Exception:  # a page that is just closing
                pass

    def _on_camera(self, event: viser.GuiEvent[viser.GuiButtonGroupHandle]) -> None:
        if event.client is not None:
            self.scene.apply_camera(event.client, self.camera.value)
