"""View tab: camera presets (per browser), truth ghost, body axes, trail.

Cameras are per client (each researcher orbits their own view), everything else is shared.
"""

from __future__ import annotations

from typing import Any

from groundstation.ui.context import UiContext
from groundstation.ui.scene import CAMERA_PRESETS, GHOST_MODES, TankScene

GHOST_LABELS = {"beside": "Beside (above) the estimate", "overlay": "Overlaid on the estimate", "hidden": "Hidden"}
LABEL_GHOST = {v: k for k, v in GHOST_LABELS.items()}


class ViewPanel:
    def __init__(self, ctx: UiContext, scene: TankScene) -> None:
        self.ctx = ctx
        self.scene = scene
        gui = ctx.server.gui
        self.camera = gui.add_button_group("Camera", CAMERA_PRESETS)
        self.ghost = gui.add_dropdown("Truth ghost (sim)", tuple(GHOST_LABELS[m] for m in GHOST_MODES),
                                      initial_value=GHOST_LABELS["beside"],
                                      hint="Translucent green fish at the simulator's true attitude")
        self.axes = gui.add_checkbox("Body axes", True, hint="x forward (red), y starboard (green), z down (blue)")
        self.clear = gui.add_button("Clear trail")
        self.camera.on_click(self._on_camera)
        self.ghost.on_update(lambda _e: scene.set_ghost_mode(LABEL_GHOST[self.ghost.value]))
        self.axes.on_update(lambda _e: scene.set_body_axes(bool(self.axes.value)))
        self.clear.on_click(lambda _e: scene.clear_trail())

    def _on_camera(self, event: Any) -> None:
        if event.client is not None:
            self.scene.apply_camera(event.client, self.camera.value)
