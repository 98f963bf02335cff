"""Small pose arithmetic of the 3D view: quaternions (w, x, y, z), the fins' hinge frames, the Pose the
UI loop hands the scene. Pure functions (unit-tested), shared by scene.py and fishview.py."""

from __future__ import annotations

import math
from dataclasses import dataclass

Quat = tuple[float, float, float, float]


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


def quat_angle(a: Quat, b: Quat) -> float:
    """Rotation angle between two unit quaternions (rad); NaN if either is NaN."""
    dot = abs(sum(x * y for x, y in zip(a, b, strict=True)))
    return 2.0 * math.acos(min(1.0, dot)) if math.isfinite(dot) else math.nan


def rot_z(yaw: float, v: tuple[float, ...]) -> tuple[float, float, float]:
    c, s = math.cos(yaw), math.sin(yaw)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1], float(v[2]))


def add(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float]:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@dataclass
class Pose:
    """What the 3D view draws of the selected vehicle: position, estimated and true attitude, the fins'
    Eq. 8 angles (flapping) and their stroke amplitudes (drawn instead of the flapping at a light rate)."""

    position: tuple[float, float, float]
    est_quat: Quat
    true_quat: Quat | None
    beta_l: float
    beta_r: float
    amp_l: float = 0.0
    amp_r: float = 0.0
