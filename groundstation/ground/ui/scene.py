"""The 3D view: the shared tank, and per browser the fish (fins flapping with the reported fin angles),
truth ghost and trail (fishview.py), at the 3D rate that browser can afford.

Coordinates are the project's world frame (sim/frames.py: x along the tank, y across, z down,
origin at a top corner) shown with viser's up direction set to -z, so no conversion is needed
anywhere: positions and body->world quaternions from the bus go straight to the scene nodes.
Why one class: every 3D update happens here; the UI loop calls `update` (remember the pose, cheap)
and `draw` (send what each browser is due).

Rendering budget (docs/design.md): a browser without a GPU renders WebGL in software, where a frame
costs time for every draw, triangle and covered pixel, and the page handles no key press while a frame
renders. So the scene is lines and small meshes: tank edges and a floor grid drawn as line segments (no
translucent water box, no shader grid plane), our own two lights (no environment map, no viser default
lights), a ~2k-triangle fish (assets.boxfish_light), the truth ghost off by default; poses that did not
visibly change are not re-sent (each scene message makes viser render for 250 ms); and a browser marked
light (the page script does it for software WebGL: `set_light`) gets its 3D updates at LIGHT_HZ only.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from groundstation.ground.ui import assets
from groundstation.ground.ui.fishview import LABEL_SCALE, FishView, has_truth
from groundstation.ground.ui.geometry import Pose, Quat, add, axis_quat, fin_quats, quat_mul, rot_z
from sim.params import TankParams

if TYPE_CHECKING:
    import viser

log = logging.getLogger(__name__)

# The pose arithmetic lives in geometry.py; these names stay importable from here (tests/unit/test_ui_mesh.py).
__all__ = ["CAMERA_PRESETS", "LIGHT_HZ", "Pose", "TankScene", "axis_quat", "fin_quats", "floor_grid", "quat_mul"]

CAMERA_PRESETS = ("Follow fish", "Behind (roll)", "Side (pitch)", "Tank overview")
FOLLOW_WORLD = (-0.44, 0.44, -0.26)  # m, world frame: from the tank's near long side, above
FOLLOW_HEADING: dict[str, tuple[float, float, float]] = {
    "Behind (roll)": (-0.50, 0.0, -0.05),  # m, heading frame: straight behind
    "Side (pitch)": (0.0, -0.60, -0.05),  # m, heading frame: port side
}
HEADING_TAU_S = 0.6  # s, smoothing of the heading the riding cameras follow
FLOOR_CELL_M = 0.1  # floor grid: a line every 10 cm, another colour every 50 cm
FLOOR_SECTION_M = 0.5
CAMERA_FOV_DEG = 50.0  # narrower than viser's 75 deg: less distortion at the edges of a close view
TRAIL_SPACING_M = 0.004  # a new trail point once the fish moved this far
LIGHT_HZ = 2.0  # 3D updates of a light browser (software WebGL): see the module docstring
TRAIL_HZ = 2.0  # trail re-sent at most this often
FOLLOW_HZ = 10.0  # follow cameras re-aimed at most this often
FOLLOW_EPS_M = 0.005  # the follow camera re-aims once the fish moved this far ...
FOLLOW_EPS_RAD = math.radians(1.0)  # ... or turned this much
ORBIT_EPS_M = 0.03  # a reported camera this far from the commanded one was moved by the user


def floor_grid(L: float, W: float, D: float) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8]]:
    """The tank floor as line segments (every FLOOR_CELL_M, brighter every FLOOR_SECTION_M): segment
    points (n, 2, 3) and colours (n, 2, 3). Lines instead of viser's grid plane, whose shader covers the
    whole floor on screen (software WebGL pays for every covered pixel)."""
    segs: list[tuple[tuple[float, float, float], tuple[float, float, float]]] = []
    cols: list[tuple[int, int, int]] = []
    cell, section = assets.rgb("tank", "floor_cell"), assets.rgb("tank", "floor_section")

    def ticks(extent: float) -> list[float]:
        n = int(round(extent / FLOOR_CELL_M))
        return [min(extent, k * FLOOR_CELL_M) for k in range(1, n)]

    def colour(v: float) -> tuple[int, int, int]:
        k = v / FLOOR_SECTION_M
        return section if abs(k - round(k)) < 1e-6 else cell

    for x in ticks(L):
        segs.append(((x, 0.0, D), (x, W, D)))
        cols.append(colour(x))
    for y in ticks(W):
        segs.append(((0.0, y, D), (L, y, D)))
        cols.append(colour(y))
    points = np.asarray(segs, dtype=np.float32).reshape(-1, 2, 3)
    colours = np.repeat(np.asarray(cols, dtype=np.uint8)[:, None, :], 2, axis=1)
    return points, colours


class TankScene:
    """The shared static scene, the per-browser fish views and the cameras."""

    def __init__(self, server: viser.ViserServer, tank: TankParams | None = None) -> None:
        self.server = server
        self.tank = tank or TankParams()
        self._lock = threading.Lock()
        self._aoa = math.pi / 3
        self._show_ghost = False  # the truth ghost: off by default (View tab toggle)
        self._show_axes = True
        self._trail: deque[tuple[float, float, float]] = deque(maxlen=2000)
        self._trail_version = 0
        self._last_pos: tuple[float, float, float] = (self.tank.length / 2, self.tank.width / 2,
                                                      self.tank.depth / 2)
        self.pose: Pose | None = None  # the latest pose handed in (what the views draw)
        self._views: dict[int, _View] = {}  # client id -> its fish view
        self._follow: dict[int, _Follow] = {}  # client id -> its following camera
        self._watched: set[int] = set()  # clients whose camera reports we listen to
        self._last_yaw = 0.0  # smoothed heading (rad), see _track_heading
        self._heading_t = math.inf
        self._camera: dict[int, str] = {}  # client id -> the camera preset it last took
        self._truth: bool | None = None  # the latest pose carries the simulator's truth (None: no pose yet)
        self._client_listeners: list[Callable[[int], None]] = []
        self._truth_listeners: list[Callable[[bool], None]] = []
        scene = server.scene
        scene.set_up_direction("-z")
        scene.world_axes.visible = False
        # Lighting is ours (a hemisphere and one sun, _build_tank): no environment map and no viser default
        # lights (two more directional lights, shadow maps). Every light and the image-based lighting of the
        # environment map are computed for every pixel of the fish, which software WebGL pays in full.
        scene.configure_environment_map(hdri=None)
        scene.configure_default_lights(enabled=False, cast_shadow=False)
        self._build_tank()
        self._set_initial_camera()

    # ---- static geometry -------------------------------------------------------------------

    def _build_tank(self) -> None:
        L, W, D = self.tank.length, self.tank.width, self.tank.depth
        scene = self.server.scene
        corners = np.array([[x, y, z] for x in (0, L) for y in (0, W) for z in (0, D)], dtype=np.float32)
        edges = [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6),
                 (3, 7)]
        scene.add_line_segments("/tank/edges", points=corners[np.array(edges)], colors=assets.rgb("tank", "edge"),
                                thickness=1.5, thickness_units="screen")
        points, colours = floor_grid(L, W, D)
        scene.add_line_segments("/tank/floor", points=points, colors=colours, thickness=1.0,
                                thickness_units="screen")
        scene.add_label("/tank/label", f"tank {L:g} x {W:g} x {D:g} m", position=(0.0, 0.0, -0.03),
                        font_screen_scale=LABEL_SCALE)
        scene.add_light_hemisphere("/light/sky", sky_color=(220, 235, 255), ground_color=(40, 70, 100),
                                   intensity=1.2)
        scene.add_light_directional("/light/sun", color=(255, 250, 240), intensity=1.8, cast_shadow=False,
                                    wxyz=(0.924, 0.383, 0.0, 0.0), position=(L / 2, W / 2, -1.0))

    def _set_initial_camera(self) -> None:
        pos, look = self._camera_for("Tank overview", self._last_pos, 0.0)
        cam = self.server.initial_camera
        cam.fov = math.radians(CAMERA_FOV_DEG)
        cam.position = pos
        cam.look_at = look
        cam.up = (0.0, 0.0, -1.0)

    # ---- per browser ---------------------------------------------------------------------------

    def attach(self, client: viser.ClientHandle, light: bool = False) -> None:
        """Build the fish view in a browser's own scene (call when it connects)."""
        with self._lock:
            pos = self._last_pos
            if client.client_id in self._views:
                return
        view = FishView(client.scene, pos, show_ghost=self._show_ghost, show_axes=self._show_axes, light=light)
        with self._lock:
            self._views[client.client_id] = _View(view, light)

    def set_light(self, client_id: int, light: bool) -> bool:
        """Light 3D for one browser (software WebGL): updates at LIGHT_HZ, fins at their stroke amplitude."""
        with self._lock:
            v = self._views.get(client_id)
            if v is None:
                return False
            v.light = light
            v.view.set_light(light)
        self._client_changed(client_id)
        return True

    def light_of(self, client_id: int) -> bool:
        """Whether that browser gets light 3D updates (False for one not attached yet: views start full)."""
        with self._lock:
            v = self._views.get(client_id)
            return v is not None and v.light

    def camera_of(self, client_id: int) -> str | None:
        """The camera preset that browser last took (None before its first one)."""
        with self._lock:
            return self._camera.get(client_id)

    def on_client_change(self, fn: Callable[[int], None]) -> None:
        """Call fn(client_id) after a browser's camera preset or 3D rate changed, whoever changed it (a click,
        the dashboard on connect, the page script going light), so that what marks them follows the scene."""
        self._client_listeners.append(fn)

    def on_truth(self, fn: Callable[[bool], None]) -> None:
        """Call fn(has_truth) when the selected vehicle starts or stops sending the simulator's truth."""
        self._truth_listeners.append(fn)

    @property
    def truth(self) -> bool | None:
        """The latest pose carries the simulator's true attitude (None: no pose yet)."""
        return self._truth

    def _client_changed(self, client_id: int) -> None:
        for fn in list(self._client_listeners):
            try:
                fn(client_id)
            except Exception:
                log.exception("client change listener failed")

    # ---- per frame -------------------------------------------------------------------------------

    def set_tank(self, tank: TankParams) -> bool:
        """Draw another tank (the selected vehicle's own, from its VehicleInfo); True if it changed."""
        if (tank.length, tank.width, tank.depth) == (self.tank.length, self.tank.width, self.tank.depth):
            return False
        self.tank = tank
        self._build_tank()  # same node names: viser replaces them
        self.clear_trail()
        return True

    def set_fin_aoa(self, aoa: float) -> None:
        if math.isfinite(aoa):
            self._aoa = aoa

    def set_ghost(self, show: bool) -> None:
        """Show the truth ghost (only a simulator reports truth; without it nothing is drawn)."""
        self._show_ghost = bool(show)

    @property
    def ghost_shown(self) -> bool:
        return self._show_ghost

    def set_body_axes(self, visible: bool) -> None:
        self._show_axes = bool(visible)

    def update(self, pose: Pose) -> None:
        """The selected vehicle's latest pose (UI thread, pose rate): remembered for `draw`, the trail
        and the follow cameras; nothing is sent here."""
        with self._lock:
            self.pose = pose
            last = self._trail[-1] if self._trail else None
            if last is None or math.dist(last, pose.position) >= TRAIL_SPACING_M:
                self._trail.append(pose.position)
                self._trail_version += 1
            self._last_pos = pose.position
            self._track_heading(pose.est_quat)
            truth = has_truth(pose)
            changed = truth != self._truth
            self._truth = truth
        if changed:
            for fn in list(self._truth_listeners):
                try:
                    fn(truth)
                except Exception:
                    log.exception("truth listener failed")

    def draw(self, tick: int, pose_hz: float, clients: Mapping[int, viser.ClientHandle]) -> int:
        """UI-loop tick `tick` at `pose_hz`: send each connected browser what it is due, in one atomic
        batch per browser (pose every tick, or every pose_hz / LIGHT_HZ ticks when light; trail at
        TRAIL_HZ, or with every light update; follow camera at FOLLOW_HZ, or with every light update).
        Returns the number of browsers drawn."""
        with self._lock:
            pose, aoa = self.pose, self._aoa
            due = [(cid, v) for cid, v in self._views.items() if cid in clients]
            trail_version = self._trail_version
        drawn = 0
        points: npt.NDArray[np.float32] | None = None
        light_every = max(1, round(pose_hz / LIGHT_HZ))
        trail_every = max(1, round(pose_hz / TRAIL_HZ))
        follow_every = max(1, round(pose_hz / FOLLOW_HZ))
        for cid, v in due:
            if v.light and tick % light_every:
                continue
            v.view.set_options(show_ghost=self._show_ghost, show_axes=self._show_axes)
            client = clients[cid]
            with client.atomic():
                if pose is not None:
                    v.view.draw(pose, aoa)
                if (v.light or tick % trail_every == 0) and v.view.trail_stale(trail_version):
                    if points is None:
                        points = self.trail_points().astype(np.float32)
                    v.view.draw_trail(points, trail_version)
                if v.light or tick % follow_every == 0:
                    self._follow_one(cid, client)
            drawn += 1
        return drawn

    def _track_heading(self, q: Quat) -> None:
        """Low-passed heading of the body x axis in the horizontal plane (held when the fish points
        nearly straight up or down, where the Euler yaw is meaningless)."""
        w, x, y, z = q
        fx, fy = 1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + w * z)  # body x axis in world x, y
        if math.hypot(fx, fy) < 0.3:
            return
        now = time.monotonic()
        dt = min(0.5, now - self._heading_t) if math.isfinite(self._heading_t) else 1e9
        self._heading_t = now
        target = math.atan2(fy, fx)
        alpha = 1.0 if dt > 1e8 else min(1.0, dt / HEADING_TAU_S)
        self._last_yaw = math.remainder(self._last_yaw + alpha * math.remainder(target - self._last_yaw,
                                                                               2 * math.pi), 2 * math.pi)

    def clear_trail(self) -> None:
        with self._lock:
            self._trail.clear()
            self._trail_version += 1

    def trail_points(self) -> npt.NDArray[np.float64]:
        with self._lock:
            return np.asarray(self._trail, dtype=float).reshape(-1, 3)

    # ---- cameras -----------------------------------------------------------------------------

    def _camera_for(self, preset: str, fish: tuple[float, float, float], yaw: float
                    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        if preset == "Follow fish":
            return add(fish, FOLLOW_WORLD), fish
        if preset in FOLLOW_HEADING:
            return add(fish, rot_z(yaw, FOLLOW_HEADING[preset])), fish
        L, W, D = self.tank.length, self.tank.width, self.tank.depth
        return (L / 2 - 0.3, W + 1.4, -1.1), (L / 2, W / 2, D * 0.55)

    def apply_camera(self, client: viser.ClientHandle, preset: str) -> None:
        with self._lock:
            fish, yaw = self._last_pos, self._last_yaw
        pos, look = self._camera_for(preset, fish, yaw)
        cid = client.client_id
        with self._lock:
            if preset == "Follow fish":
                self._follow[cid] = _Follow(offset=FOLLOW_WORLD, yaw=0.0, look=fish, ride=False)
            elif preset in FOLLOW_HEADING:
                self._follow[cid] = _Follow(offset=FOLLOW_HEADING[preset], yaw=yaw, look=fish)
            else:
                self._follow.pop(cid, None)
            self._camera[cid] = preset
            first = cid not in self._watched
            self._watched.add(cid)
        if first:
            def reported(cam: viser.CameraHandle) -> None:
                self._camera_reported(cid, cam)

            client.camera.on_update(reported)
        with client.atomic():
            client.camera.up_direction = (0.0, 0.0, -1.0)
            client.camera.position = pos  # (viser moves look_at along with the position ...)
            client.camera.look_at = look  # ... so aim afterwards
        self._client_changed(cid)

    def _camera_reported(self, cid: int, cam: viser.CameraHandle) -> None:
        """The browser reported its camera: if it differs from what we last commanded by more than
        the fish's motion explains, the user orbited or zoomed; keep that offset from now on."""
        with self._lock:
            f = self._follow.get(cid)
            if f is None:
                return
            look = tuple(np.asarray(cam.look_at))
            if not math.dist(look, f.look) < FOLLOW_EPS_M:
                return  # a report from before our last command arrived (orbiting keeps the target)
            world = tuple(np.asarray(cam.position) - np.asarray(look))
            expected = rot_z(f.yaw, f.offset)
            if math.dist(world, expected) > ORBIT_EPS_M and math.hypot(*world) > 1e-3:
                f.offset = rot_z(-f.yaw, world)

    def forget_client(self, client_id: int) -> None:
        """The browser left: drop its view and camera state (its scene went with it)."""
        with self._lock:
            self._follow.pop(client_id, None)
            self._camera.pop(client_id, None)
            self._watched.discard(client_id)
            self._views.pop(client_id, None)

    def follows(self, client_id: int) -> bool:
        with self._lock:
            return client_id in self._follow

    def _follow_one(self, cid: int, client: viser.ClientHandle) -> None:
        """Keep a following camera at its offset in the fish's heading frame (call inside the client's
        atomic(); from `draw`, at FOLLOW_HZ or with each light update)."""
        with self._lock:
            f = self._follow.get(cid)
            if f is None:
                return
            fish, yaw = self._last_pos, self._last_yaw
            offset, yaw_then, look_then, ride = f.offset, f.yaw, f.look, f.ride
        if not ride:
            yaw = 0.0  # world-frame offset
        turned = abs(math.remainder(yaw - yaw_then, 2 * math.pi))
        if math.dist(look_then, fish) < FOLLOW_EPS_M and turned < FOLLOW_EPS_RAD:
            return  # the fish hardly moved: leave the camera alone
        cam = client.camera
        cam.position = add(fish, rot_z(yaw, offset))  # moves look_at by the same step ...
        cam.look_at = fish  # ... then aim exactly
        with self._lock:
            f = self._follow.get(cid)
            if f is not None:
                f.yaw, f.look = yaw, fish


@dataclass
class _View:
    """One browser's fish view and its 3D rate."""

    view: FishView
    light: bool = False


@dataclass
class _Follow:
    """A following camera: offset from the fish in its heading frame, and what we last commanded."""

    offset: tuple[float, float, float]
    yaw: float  # heading the offset was last applied with (0 for world-frame offsets)
    look: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    ride: bool = True  # offset in the heading frame (else world frame)

