"""Frames and attitude conventions shared by the whole project.

World frame (the tank): x along the tank's length, y across it, z down (depth), origin at a top
corner of the tank, so the water occupies [0, L] x [0, W] x [0, D]. Gravity is +z.
Body frame (Fig. 5): x forward (nose), y to starboard (right fin), z down (Fossen/SNAME convention).
Attitude: unit quaternion q = (w, x, y, z) taking body vectors to world vectors, v_w = R(q) v_b.
Euler angles are Z-Y-X (yaw psi, pitch theta, roll phi); positive roll puts the starboard fin down.

Hot-path helpers take and return plain floats/tuples and allocate nothing beyond the result; batch
conversions use scipy's Rotation (which stores quaternions scalar-last: convert at the boundary), imported
when first needed (it costs a quarter of a second of start-up that a simulation run does not need).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation

GRAVITY = 9.80665  # m/s^2, standard gravity


def quat_to_euler(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad from a unit quaternion, Z-Y-X convention; pitch clipped at +-90 deg."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    pitch = math.asin(max(-1.0, min(1.0, s)))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def euler_to_quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) from Z-Y-X Euler angles in rad."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quats_to_euler(q_wxyz: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Batch (N, 4) w-first quaternions -> (N, 3) roll, pitch, yaw in rad."""
    from scipy.spatial.transform import Rotation

    q = np.atleast_2d(np.asarray(q_wxyz, dtype=float))
    zyx = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_euler("ZYX")
    return zyx[:, ::-1].copy()


def rotation_from_wxyz(q_wxyz: npt.ArrayLike) -> Rotation:
    """scipy Rotation from w-first quaternion(s)."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(q_wxyz, dtype=float)
    return Rotation.from_quat(q[..., [1, 2, 3, 0]])


def wrap_angle(a: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
