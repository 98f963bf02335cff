"""The 3D view: tank, boxfish (fins flapping with the reported fin angles), truth ghost, trail.

Coordinates are the project's world frame (sim/frames.py: x along the tank, y across, z down,
origin at a top corner) shown with viser's up direction set to -z, so no conversion is needed
anywhere: positions and body->world quaternions from the bus go straight to the scene nodes.
Why one class: every per-frame update happens here, batched by the caller in `server.atomic()`.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from groundstation.ui import assets
from sim.params import TankParams

Quat = tuple[float, float, float, float]

GHOST_MODES = ("beside", "overlay", "hidden")
# Camera presets. "Follow fish" keeps a fixed world-frame offset (translation only: steady whatever the
# fish does); "Behind (roll)" and "Side (pitch)" ride in the fish's heading frame (smoothed yaw), so the
# roll or the pitch angle is seen directly on screen; "Tank overview" is fixed to the tank.
CAMERA_PRESETS = ("Follow fish", "Behind (roll)", "Side (pitch)", "Tank overview")
FOLLOW_WORLD = (-0.34, 0.34, -0.20)  # m, world frame: from the tank's near long side, above
FOLLOW_HEADING: dict[str, tuple[float, float, float]] = {
    "Behind (roll)": (-0.42, 0.0, -0.04),  # m, heading frame: straight behind
    "Side (pitch)": (0.0, -0.50, -0.04),  # m, heading frame: port side
}
HEADING_TAU_S = 0.6  # s, smoothing of the heading the riding cameras follow
# "beside": the truth ghost floats one fish length above the estimate (world -z), where every camera
# preset sees both and the tall, narrow 3D view between the side panels has room for it.
GHOST_OFFSET = (0.0, 0.0, -0.12)
CAMERA_FOV_DEG = 50.0  # narrower than viser's 75 deg: less distortion at the edges of a close view
TRAIL_SECONDS = 30.0
TRAIL_SPACING_M = 0.004  # a new trail point once the fish moved this far
POSITION_EPS_M = 0.0003  # smaller moves are not sent
FOLLOW_EPS_M = 0.005  # the follow camera re-aims once the fish moved this far ...
FOLLOW_EPS_RAD = math.radians(1.0)  # ... or turned this much
ORBIT_EPS_M = 0.03  # a reported camera this far from the commanded one was moved by the user


def quat_mul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def axis_quat(axis: int, angle: float) -> Quat:
    h = 0.5 * angle
    v = [0.0, 0.0, 0.0]
    v[axis] = math.sin(h)
    return (math.cos(h), v[0], v[1], v[2])


def fin_quats(aoa: float, beta_l: float, beta_r: float) -> tuple[Quat, Quat]:
    """(port, starboard) fin-frame orientations in the body frame.

    The fin's hinge is the fin frame's x axis, tilted about body y by (aoa - pi/2): at aoa = pi/2 the
    fins beat up and down about the body x axis (all lift, Fig. 2), at 0 they row fore and aft (all
    thrust, Fig. 1). Eq. 8 angles: starboard rotates by +beta_r, port by -beta_l, so equal angles
    flap both fins the same way (symmetric stroke).
    """
    tilt = axis_quat(1, aoa - math.pi / 2)
    return quat_mul(tilt, axis_quat(0, -beta_l)), quat_mul(tilt, axis_quat(0, beta_r))


def yaw_of(q: Quat) -> float:
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@dataclass
class Pose:
    position: tuple[float, float, float]
    est_quat: Quat
    true_quat: Quat | None
    beta_l: float
    beta_r: float


class TankScene:
    """Builds the static scene once and exposes cheap per-frame setters."""

    def __init__(self, server: Any, tank: TankParams | None = None) -> None:
        self.server = server
        self.tank = tank or TankParams()
        self._lock = threading.Lock()
        self._aoa = math.pi / 3
        self._ghost_mode = "beside"
        self._has_truth = False
        self._trail: deque[tuple[float, float, float]] = deque(maxlen=2000)
        self._trail_dirty = False
        self._last_pos: tuple[float, float, float] = (self.tank.length / 2, self.tank.width / 2,
                                                      self.tank.depth / 2)
        self._follow: dict[int, _Follow] = {}  # client id -> its following camera
        self._watched: set[int] = set()  # clients whose camera reports we listen to
        self._last_yaw = 0.0  # smoothed heading (rad), see _track_heading
        self._heading_t = math.inf
        self._sent_pos: tuple[float, float, float] = (math.nan, math.nan, math.nan)
        self._ghost_pos: tuple[float, float, float] = (math.nan, math.nan, math.nan)
        scene = server.scene
        scene.set_up_direction("-z")
        scene.world_axes.visible = False
        # No shadow maps: viser's default cascaded shadows cost several extra render passes per frame,
        # which software-rendered browsers (and laptops on battery) feel at 50 Hz; the tank reads fine
        # without them.
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        self._build_tank()
        self._build_fish()
        self._trail_handle = scene.add_line_segments(
            "/trail", points=np.zeros((1, 2, 3), dtype=np.float32), colors=assets.rgb("trail", "new"),
            thickness=2.0, thickness_units="screen")
        self._trail_handle.visible = False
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
        scene.add_box("/tank/water", color=assets.rgb("tank", "water"), dimensions=(L, W, D), opacity=0.10,
                      side="back", cast_shadow=False, receive_shadow=False, position=(L / 2, W / 2, D / 2))
        scene.add_grid("/tank/floor", width=L, height=W, plane="xy", cell_size=0.1, section_size=0.5,
                       cell_color=assets.rgb("tank", "floor_cell"),
                       section_color=assets.rgb("tank", "floor_section"), plane_color=assets.rgb("tank", "water"),
                       plane_opacity=0.35, shadow_opacity=0.3, position=(L / 2, W / 2, D))
        scene.add_label("/tank/label", f"tank {L:g} x {W:g} x {D:g} m", position=(0.0, 0.0, -0.03),
                        font_screen_scale=0.8)
        scene.add_light_hemisphere("/light/sky", sky_color=(220, 235, 255), ground_color=(40, 70, 100),
                                   intensity=1.2)
        scene.add_light_directional("/light/sun", color=(255, 250, 240), intensity=1.8, cast_shadow=False,
                                    wxyz=(0.924, 0.383, 0.0, 0.0), position=(L / 2, W / 2, -1.0))

    def _build_fish(self) -> None:
        a = assets.boxfish()
        scene = self.server.scene
        self.fish = scene.add_frame("/fish", show_axes=False, position=self._last_pos)
        scene.add_glb("/fish/body", a.body_glb)
        scene.add_glb("/fish/caudal", a.caudal_glb)
        port_q, stbd_q = fin_quats(self._aoa, 0.0, 0.0)
        self.fin_port = scene.add_frame("/fish/fin_port", show_axes=False, position=a.fin_port.root, wxyz=port_q)
        scene.add_glb("/fish/fin_port/mesh", a.fin_port.glb)
        self.fin_stbd = scene.add_frame("/fish/fin_stbd", show_axes=False, position=a.fin_starboard.root,
                                        wxyz=stbd_q)
        scene.add_glb("/fish/fin_stbd/mesh", a.fin_starboard.glb)
        self.body_axes = scene.add_frame("/fish/axes", show_axes=True, axes_length=0.09, axes_radius=0.0018,
                                         origin_radius=0.003)
        self.ghost = scene.add_frame("/ghost", show_axes=False, position=self._last_pos, visible=False)
        scene.add_mesh_simple("/ghost/hull", a.ghost_vertices, a.ghost_faces, color=assets.rgb("ghost"),
                              opacity=0.45, cast_shadow=False, receive_shadow=False)
        scene.add_frame("/ghost/axes", show_axes=True, axes_length=0.07, axes_radius=0.0012,
                        origin_radius=0.002)
        self.ghost_label = scene.add_label("/ghost/label", "truth", position=(0.0, 0.0, -0.05),
                                           font_screen_scale=0.7)

    def _set_initial_camera(self) -> None:
        pos, look = self._camera_for("Tank overview", self._last_pos, 0.0)
        cam = self.server.initial_camera
        cam.fov = math.radians(CAMERA_FOV_DEG)
        cam.position = pos
        cam.look_at = look
        cam.up = (0.0, 0.0, -1.0)

    # ---- per-frame -------------------------------------------------------------------------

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

    def set_ghost_mode(self, mode: str) -> None:
        if mode not in GHOST_MODES:
            raise ValueError(f"ghost mode must be one of {GHOST_MODES}")
        self._ghost_mode = mode
        self.ghost.visible = self._has_truth and mode != "hidden"

    def set_body_axes(self, visible: bool) -> None:
        self.body_axes.visible = visible

    def update(self, pose: Pose) -> None:
        """Move the fish; call from the UI thread inside server.atomic().

        Positions that moved less than POSITION_EPS_M are not re-sent (invisible at any zoom the
        tank allows, and each pose write costs a message to every browser)."""
        moved = not math.dist(pose.position, self._sent_pos) < POSITION_EPS_M  # (NaN at start: moved)
        if moved:
            self.fish.position = pose.position
            self._sent_pos = pose.position
        self.fish.wxyz = pose.est_quat
        port_q, stbd_q = fin_quats(self._aoa, pose.beta_l, pose.beta_r)
        self.fin_port.wxyz = port_q
        self.fin_stbd.wxyz = stbd_q
        has_truth = pose.true_quat is not None
        if has_truth != self._has_truth:
            self._has_truth = has_truth
            self.ghost.visible = has_truth and self._ghost_mode != "hidden"
        if has_truth and self._ghost_mode != "hidden":
            assert pose.true_quat is not None
            p = pose.position
            if self._ghost_mode == "beside":
                p = _add(p, GHOST_OFFSET)
            if moved or p != self._ghost_pos:
                self.ghost.position = p
                self._ghost_pos = p
            self.ghost.wxyz = pose.true_quat
        with self._lock:
            last = self._trail[-1] if self._trail else None
            if last is None or math.dist(last, pose.position) >= TRAIL_SPACING_M:
                self._trail.append(pose.position)
                self._trail_dirty = True
            self._last_pos = pose.position
            self._track_heading(pose.est_quat)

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
            self._trail_dirty = True

    def flush_trail(self) -> None:
        """Re-send the trail polyline (a few Hz is plenty)."""
        with self._lock:
            if not self._trail_dirty:
                return
            pts = np.asarray(self._trail, dtype=np.float32)
            self._trail_dirty = False
        if len(pts) < 2:
            self._trail_handle.visible = False
            return
        seg = np.stack([pts[:-1], pts[1:]], axis=1)
        age = np.linspace(0.0, 1.0, len(seg), dtype=np.float32)[:, None]  # 0 oldest, 1 newest
        new = np.asarray(assets.rgb("trail", "new"), dtype=np.float32)
        old = np.asarray(assets.rgb("trail", "old"), dtype=np.float32)
        col = (old + (new - old) * age**1.5).astype(np.uint8)
        self._trail_handle.points = seg
        self._trail_handle.colors = np.repeat(col[:, None, :], 2, axis=1)
        self._trail_handle.visible = True

    def trail_points(self) -> npt.NDArray[np.float64]:
        with self._lock:
            return np.asarray(self._trail, dtype=float).reshape(-1, 3)

    # ---- cameras -----------------------------------------------------------------------------

    def _camera_for(self, preset: str, fish: tuple[float, float, float], yaw: float
                    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        if preset == "Follow fish":
            return _add(fish, FOLLOW_WORLD), fish
        if preset in FOLLOW_HEADING:
            return _add(fish, _rot_z(yaw, FOLLOW_HEADING[preset])), fish
        L, W, D = self.tank.length, self.tank.width, self.tank.depth
        return (L / 2 - 0.3, W + 1.4, -1.1), (L / 2, W / 2, D * 0.55)

    def apply_camera(self, client: Any, preset: str) -> None:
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
            first = cid not in self._watched
            self._watched.add(cid)
        if first:
            client.camera.on_update(lambda cam, cid=cid: self._camera_reported(cid, cam))
        with client.atomic():
            client.camera.up_direction = (0.0, 0.0, -1.0)
            client.camera.position = pos  # (viser moves look_at along with the position ...)
            client.camera.look_at = look  # ... so aim afterwards

    def _camera_reported(self, cid: int, cam: Any) -> None:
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
            expected = _rot_z(f.yaw, f.offset)
            if math.dist(world, expected) > ORBIT_EPS_M and math.hypot(*world) > 1e-3:
                f.offset = _rot_z(-f.yaw, world)

    def forget_client(self, client_id: int) -> None:
        with self._lock:
            self._follow.pop(client_id, None)
            self._watched.discard(client_id)

    def follows(self, client_id: int) -> bool:
        with self._lock:
            return client_id in self._follow

    def follow_clients(self, clients: dict[int, Any]) -> None:
        """Keep each following camera at its offset in the fish's heading frame (10 Hz is plenty)."""
        with self._lock:
            fish, yaw = self._last_pos, self._last_yaw
            follows = {cid: (f.offset, f.yaw, f.look, f.ride) for cid, f in self._follow.items() if cid in clients}
        for cid, (offset, yaw_then, look_then, ride) in follows.items():
            if not ride:
                yaw = 0.0  # world-frame offset
            turned = abs(math.remainder(yaw - yaw_then, 2 * math.pi))
            if math.dist(look_then, fish) < FOLLOW_EPS_M and turned < FOLLOW_EPS_RAD:
                continue  # the fish hardly moved: leave the camera alone
            cam = clients[cid].camera
            pos = _add(fish, _rot_z(yaw, offset))
            with clients[cid].atomic():
                cam.position = pos  # moves look_at by the same step ...
                cam.look_at = fish  # ... then aim exactly
            with self._lock:
                f = self._follow.get(cid)
                if f is not None:
                    f.yaw, f.look = yaw, fish


@dataclass
class _Follow:
    """A following camera: offset from the fish in its heading frame, and what we last commanded."""

    offset: tuple[float, float, float]
    yaw: float  # heading the offset was last applied with (0 for world-frame offsets)
    look: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    ride: bool = True  # offset in the heading frame (else world frame)


def _rot_z(yaw: float, v: tuple[float, ...]) -> tuple[float, float, float]:
    c, s = math.cos(yaw), math.sin(yaw)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1], float(v[2]))


def _add(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float]:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])
