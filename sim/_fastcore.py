"""Compiled fast path of the 6-DOF plant (numba): n RK4 steps per call, no allocation in the loop.

This is the same model as the readable reference in `sim.dynamics` (which names the equations), written
out in scalars so that numba can compile it to straight-line code. `tests/test_dynamics.py` checks that
both give the same trajectories. Parameters travel as one flat float64 vector `P` laid out by the
index constants below (`sim.dynamics.pack_constants` fills it); the state is
x = (x, y, z world; q_w, q_x, q_y, q_z body->world; u, v, w; p, q, r body).

The first call compiles (a few seconds); `cache=True` keeps the machine code in __pycache__.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# --- layout of the parameter vector P ---------------------------------------------------------------
MASS, RHOVG, GRAV, ZB = 0, 1, 2, 3
MINV = 4  # 36 entries, row-major inverse of M = M_RB + M_A (Eq. 3)
IXX, IYY, IZZ, IXZ = 40, 41, 42, 43  # rigid-body inertia tensor (Eq. 2), CG at the origin
MA_LIN = 44  # m11, m22, m33 (3 entries)
MA_ROT = 47  # m44, m55, m66 (3 entries)
DLIN = 50  # 6 positive linear damping coefficients (roll = -k_p)
DQUAD = 56  # 6 positive quadratic damping coefficients (roll = -k_|p|)
FIN_K, COS_AOA, SIN_AOA, FIN_D, FIN_XCP, FIN_AMP, FIN_OMEGA = 62, 63, 64, 65, 66, 67, 68
CAUDAL_X, CAUDAL_C = 69, 70  # C = 0.5 rho S a
TANK_L, TANK_W, TANK_D, TANK_K, TANK_C, HULL_R = 71, 72, 73, 74, 75, 76
DAMPING_ON, FINS_ON, CONTACT_ON, AVERAGED = 77, 78, 79, 80
KEEL_X, KEEL_C = 81, 82  # carapace trimming surface, C = 0.5 rho S a
N_PARAMS = 83

N_STATE = 13


@njit(cache=True)
def _wall(pos: float, vel: float, radius: float, length: float, k: float, c: float) -> float:
    """Unilateral spring-damper force of the two walls bounding one world axis (pushes only)."""
    f = 0.0
    pen = radius - pos
    if pen > 0.0:
        push = k * pen - c * vel
        if push > 0.0:
            f += push
    pen = pos + radius - length
    if pen > 0.0:
        push = k * pen + c * vel
        if push > 0.0:
            f -= push
    return f


@njit(cache=True)
def derivative(x, phase, u, P, ext, out):  # noqa: ANN001 - numba kernel, arrays documented above
    """dx/dt at state x, fin phase `phase` and control u, written into out (13)."""
    qw, qx, qy, qz = x[3], x[4], x[5], x[6]
    vu, vv, vw = x[7], x[8], x[9]
    p, q, r = x[10], x[11], x[12]

    # rotation body -> world
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)

    # kinematics
    out[0] = r00 * vu + r01 * vv + r02 * vw
    out[1] = r10 * vu + r11 * vv + r12 * vw
    out[2] = r20 * vu + r21 * vv + r22 * vw
    out[3] = 0.5 * (-qx * p - qy * q - qz * r)
    out[4] = 0.5 * (qw * p + qy * r - qz * q)
    out[5] = 0.5 * (qw * q - qx * r + qz * p)
    out[6] = 0.5 * (qw * r + qx * q - qy * p)

    m = P[MASS]
    m11, m22, m33 = P[MA_LIN], P[MA_LIN + 1], P[MA_LIN + 2]
    # Coriolis, rigid body + added mass: omega x (M_v v); omega x (M_w omega) + v x (M_A,v v)
    a0, a1, a2 = (m + m11) * vu, (m + m22) * vv, (m + m33) * vw
    c0 = q * a2 - r * a1
    c1 = r * a0 - p * a2
    c2 = p * a1 - q * a0
    b0 = (P[IXX] + P[MA_ROT]) * p + P[IXZ] * r
    b1 = (P[IYY] + P[MA_ROT + 1]) * q
    b2 = P[IXZ] * p + (P[IZZ] + P[MA_ROT + 2]) * r
    e0, e1, e2 = m11 * vu, m22 * vv, m33 * vw
    c3 = q * b2 - r * b1 + vv * e2 - vw * e1
    c4 = r * b0 - p * b2 + vw * e0 - vu * e2
    c5 = p * b1 - q * b0 + vu * e1 - vv * e0

    # restoring: net weight (m - rho V) R^T g and buoyancy torque about the CG, CB at (0, 0, -z_b)
    wnet = m * P[GRAV] - P[RHOVG]
    t0 = wnet * r20 + ext[0] - c0
    t1 = wnet * r21 + ext[1] - c1
    t2 = wnet * r22 + ext[2] - c2
    bz = P[ZB] * P[RHOVG]
    t3 = -bz * r21 + ext[3] - c3
    t4 = bz * r20 + ext[4] - c4
    t5 = ext[5] - c5

    if P[DAMPING_ON] != 0.0:
        t0 -= (P[DLIN] + P[DQUAD] * abs(vu)) * vu
        t1 -= (P[DLIN + 1] + P[DQUAD + 1] * abs(vv)) * vv
        t2 -= (P[DLIN + 2] + P[DQUAD + 2] * abs(vw)) * vw
        t3 -= (P[DLIN + 3] + P[DQUAD + 3] * abs(p)) * p
        t4 -= (P[DLIN + 4] + P[DQUAD + 4] * abs(q)) * q
        t5 -= (P[DLIN + 5] + P[DQUAD + 5] * abs(r)) * r
        # passive caudal fin
        xc = P[CAUDAL_X]
        vy = vv + r * xc
        fy = -P[CAUDAL_C] * math.sqrt(vu * vu + vy * vy) * vy
        t1 += fy
        t5 += xc * fy
        # carapace trimming lift (horizontal surface at keel_x)
        xk = P[KEEL_X]
        wk = vw - q * xk
        fz = -P[KEEL_C] * math.sqrt(vu * vu + wk * wk) * wk
        t2 += fz
        t4 -= xk * fz

    if P[FINS_ON] != 0.0:
        k = P[FIN_K]
        if P[AVERAGED] != 0.0:
            cc = 0.5
        else:
            cph = math.cos(phase)
            cc = cph * cph
        fl = k * (0.5 + u) * (0.5 + u) * cc
        fr = k * (0.5 - u) * (0.5 - u) * cc
        tot, dif = fl + fr, fl - fr
        ca, sa = P[COS_AOA], P[SIN_AOA]
        t0 += tot * ca
        t2 -= tot * sa
        t3 += P[FIN_D] * sa * dif
        t4 += P[FIN_XCP] * sa * tot
        t5 += P[FIN_D] * ca * dif

    if P[CONTACT_ON] != 0.0:
        rad, kk, cd = P[HULL_R], P[TANK_K], P[TANK_C]
        fx = _wall(x[0], out[0], rad, P[TANK_L], kk, cd)
        fyw = _wall(x[1], out[1], rad, P[TANK_W], kk, cd)
        fz = _wall(x[2], out[2], rad, P[TANK_D], kk, cd)
        if fx != 0.0 or fyw != 0.0 or fz != 0.0:
            t0 += r00 * fx + r10 * fyw + r20 * fz
            t1 += r01 * fx + r11 * fyw + r21 * fz
            t2 += r02 * fx + r12 * fyw + r22 * fz

    for i in range(6):
        j = MINV + 6 * i
        out[7 + i] = (P[j] * t0 + P[j + 1] * t1 + P[j + 2] * t2
                      + P[j + 3] * t3 + P[j + 4] * t4 + P[j + 5] * t5)


@njit(cache=True)
def step_n(x, phase, u, n, dt, P, ext, k1, k2, k3, k4, xt):  # noqa: ANN001
    """Advance x in place by n RK4 steps of dt with u held; returns the new fin phase in [0, 2 pi)."""
    w = P[FIN_OMEGA]
    h2 = 0.5 * dt
    two_pi = 2.0 * math.pi
    for _ in range(n):
        derivative(x, phase, u, P, ext, k1)
        for i in range(N_STATE):
            xt[i] = x[i] + h2 * k1[i]
        derivative(xt, phase + w * h2, u, P, ext, k2)
        for i in range(N_STATE):
            xt[i] = x[i] + h2 * k2[i]
        derivative(xt, phase + w * h2, u, P, ext, k3)
        for i in range(N_STATE):
            xt[i] = x[i] + dt * k3[i]
        derivative(xt, phase + w * dt, u, P, ext, k4)
        for i in range(N_STATE):
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        nq = math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
        for i in range(3, 7):
            x[i] /= nq
        phase += w * dt
        if phase >= two_pi:
            phase -= two_pi
    return phase


def warm_up() -> None:
    """Compile (or load from cache) both kernels on dummy data."""
    x = np.zeros(N_STATE)
    x[3] = 1.0
    P = np.zeros(N_PARAMS)
    for i in range(6):
        P[MINV + 7 * i] = 1.0
    buf = [np.zeros(N_STATE) for _ in range(5)]
    step_n(x, 0.0, 0.0, 1, 1e-3, P, np.zeros(6), *buf)
