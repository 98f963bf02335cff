"""The moving part of the 3D view in one browser: the fish (body, caudal fin, flapping pectoral fins,
body axes), the truth ghost and the trail.

Why per browser: every scene message makes viser render for a quarter of a second, and a browser
that renders WebGL in software handles no key press while it renders (docs/design.md "Rendering
budget"). With the moving nodes in each client's own scene (viser's `client.scene`), each browser gets
the 3D rate it can afford: full for a GPU, light (a few Hz, fins shown at their stroke amplitude instead
of flapping) for software WebGL, while the static tank stays shared. A view re-sends nothing that did
not visibly change (a still fish makes its browser render nothing).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from groundstation.ground.ui import assets
from groundstation.ground.ui.geometry import Pose, Quat, fin_quats, quat_angle

if TYPE_CHECKING:
    import viser

POSITION_EPS_M = 0.0003  # smaller moves are not sent
ATTITUDE_EPS_RAD = math.radians(0.2)  # smaller rotations of the fish are not sent ...
FIN_EPS_RAD = math.radians(1.0)  # ... nor smaller fin strokes
AXES_M = 0.09  # length of the drawn body axes
GHOST_SCALE = 1.12  # the ghost hull around the fish (an outline, not a second vehicle)
GHOST_LABEL = "truth (simulator)"
# Scene labels (the ghost's, the tank's): the em is 12 CSS px x this (viser's screen-size labels), drawn into the
# WebGL canvas, which a software-WebGL page renders at half resolution (?fixedDpr=0.5, page_script.py): at 0.7
# the em was 4.2 canvas pixels and the text unreadable; at 1.5 it is 9, readable on viser's label box (looked
# at in a screenshot).
LABEL_SCALE = 1.5
NAN3 = (math.nan, math.nan, math.nan)
NAN4 = (math.nan, math.nan, math.nan, math.nan)


def has_truth(pose: Pose) -> bool:
    """The pose carries the simulator's true attitude. A real robot, or `boxfish sitl --no-truth` behind the
    bridge, sends none: its State's true_* are None (NaN once through a recording or a CSV), and then the
    ghost has nothing to show."""
    q = pose.true_quat
    return q is not None and all(math.isfinite(c) for c in q)


def trail_segments(points: npt.NDArray[np.float32]) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8]]:
    """Line segments (n-1, 2, 3) of a trail polyline and their colours, fading from old to new."""
    seg = np.stack([points[:-1], points[1:]], axis=1)
    age = np.linspace(0.0, 1.0, len(seg), dtype=np.float32)[:, None]  # 0 oldest, 1 newest
    new = np.asarray(assets.rgb("trail", "new"), dtype=np.float32)
    old = np.asarray(assets.rgb("trail", "old"), dtype=np.float32)
    col = (old + (new - old) * age**1.5).astype(np.uint8)
    return seg, np.repeat(col[:, None, :], 2, axis=1)


class FishView:
    """Scene nodes of the fish for one scene API (a client's `client.scene`); `draw` sends changes only."""

    def __init__(self, scene: viser.SceneApi, position: tuple[float, float, float], *, show_ghost: bool = False,
                 show_axes: bool = True, light: bool = False) -> None:
        self.light = light
        a = assets.boxfish_light()
        self.fish = scene.add_frame("/fish", show_axes=False, position=position)
        scene.add_glb("/fish/body", a.body_glb)
        scene.add_glb("/fish/caudal", a.caudal_glb)
        port_q, stbd_q = fin_quats(math.pi / 3, 0.0, 0.0)
        self.fin_port = scene.add_frame("/fish/fin_port", show_axes=False, position=a.fin_port.root, wxyz=port_q)
        scene.add_glb("/fish/fin_port/mesh", a.fin_port.glb)
        self.fin_stbd = scene.add_frame("/fish/fin_stbd", show_axes=False, position=a.fin_starboard.root,
                                        wxyz=stbd_q)
        scene.add_glb("/fish/fin_stbd/mesh", a.fin_starboard.glb)
        # Body axes as three line segments (x red, y green, z blue): viser's frame axes are cylinders and
        # a sphere of some 4k triangles, more than the whole low-polygon fish.
        axes = np.array([[[0, 0, 0], [AXES_M, 0, 0]], [[0, 0, 0], [0, AXES_M, 0]], [[0, 0, 0], [0, 0, AXES_M]]],
                        dtype=np.float32)
        colours = np.array([[assets.rgb("axes", k)] * 2 for k in ("x", "y", "z")], dtype=np.uint8)
        self.body_axes = scene.add_line_segments("/fish/axes", points=axes, colors=colours, thickness=3.0,
                                                 thickness_units="screen", visible=show_axes)
        # The truth ghost: the simulator's true attitude drawn at the fish's own place, a translucent hull
        # slightly larger than the fish so that it reads as an outline around it, labelled.
        self.ghost = scene.add_frame("/ghost", show_axes=False, position=position, visible=False)
        scene.add_mesh_simple("/ghost/hull", a.ghost_vertices * GHOST_SCALE, a.ghost_faces,
                              color=assets.rgb("ghost"), opacity=0.28, cast_shadow=False, receive_shadow=False)
        scene.add_label("/ghost/label", GHOST_LABEL, position=(0.0, 0.0, -0.06), font_screen_scale=LABEL_SCALE,
                        anchor="bottom-center")
        self.trail = scene.add_line_segments("/trail", points=np.zeros((1, 2, 3), dtype=np.float32),
                                             colors=assets.rgb("trail", "new"), thickness=2.0,
                                             thickness_units="screen", visible=False)
        self._show_ghost = show_ghost
        self._show_axes = show_axes
        self._ghost_on = False
        self._sent_pos: tuple[float, float, float] = NAN3
        self._sent_quat: Quat = NAN4
        self._sent_fins: tuple[float, float, float] = NAN3  # aoa, port angle, starboard angle
        self._sent_truth: Quat = NAN4
        self._trail_version = -1
        self.messages = 0  # node properties written (for the tests and the benchmark)

    def set_light(self, light: bool) -> None:
        """Light 3D (fins at their stroke amplitude) or full (fins flapping); the fins are redrawn."""
        self.light = light
        self._sent_fins = NAN3

    def set_options(self, *, show_ghost: bool, show_axes: bool) -> None:
        if show_axes != self._show_axes:
            self._show_axes = show_axes
            self.body_axes.visible = show_axes
            self.messages += 1
        if show_ghost != self._show_ghost:
            self._show_ghost = show_ghost
            self._sent_truth = NAN4  # re-send when it comes back

    def draw(self, pose: Pose, aoa: float) -> None:
        """Move the nodes to `pose`; call inside the client's atomic(). What did not visibly change is not
        re-sent: moves under POSITION_EPS_M, rotations under ATTITUDE_EPS_RAD, fin strokes under
        FIN_EPS_RAD. In light mode the fins are drawn at their stroke amplitude (a flapping sampled at a
        few Hz would only alias)."""
        moved = not math.dist(pose.position, self._sent_pos) < POSITION_EPS_M  # (NaN at start: moved)
        if moved:
            self.fish.position = pose.position
            self._sent_pos = pose.position
            self.messages += 1
        if not quat_angle(pose.est_quat, self._sent_quat) < ATTITUDE_EPS_RAD:
            self.fish.wxyz = pose.est_quat
            self._sent_quat = pose.est_quat
            self.messages += 1
        fins = (aoa, pose.amp_l, pose.amp_r) if self.light else (aoa, pose.beta_l, pose.beta_r)
        if not max(abs(a - b) for a, b in zip(fins, self._sent_fins, strict=True)) < FIN_EPS_RAD:
            port_q, stbd_q = fin_quats(*fins)
            self.fin_port.wxyz = port_q
            self.fin_stbd.wxyz = stbd_q
            self._sent_fins = fins
            self.messages += 2
        ghost = self._show_ghost and has_truth(pose)
        if ghost != self._ghost_on:
            self._ghost_on = ghost
            self.ghost.visible = ghost
            self.messages += 1
        if ghost:
            assert pose.true_quat is not None
            if moved or not math.dist(pose.position, tuple(self.ghost.position)) < POSITION_EPS_M:
                self.ghost.position = pose.position
                self.messages += 1
            if not quat_angle(pose.true_quat, self._sent_truth) < ATTITUDE_EPS_RAD:
                self.ghost.wxyz = pose.true_quat
                self._sent_truth = pose.true_quat
                self.messages += 1

    def trail_stale(self, version: int) -> bool:
        return version != self._trail_version

    def draw_trail(self, points: npt.NDArray[np.float32], version: int) -> None:
        """Re-send the trail polyline if it changed since this view last drew it (`version` counts changes)."""
        if version == self._trail_version:
            return
        self._trail_version = version
        if len(points) < 2:
            self.trail.visible = False
            return
        seg, col = trail_segments(points)
        self.trail.points = seg
        self.trail.colors = col
        self.trail.visible = True
        self.messages += 3
