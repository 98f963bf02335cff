"""Pectoral fin kinematics (Eq. 8) and quasi-steady fin forces (Eq. 7, 9), plus the passive caudal fin.

Each pectoral fin beats as beta(t) = alpha (0.5 +- u) sin(omega t) (Eq. 8); its centre of pressure,
r_cp along the span, moves at U = r_cp dbeta/dt and the fin produces the quasi-steady force
F = 0.5 rho A C_L U^2 (the integrand of Eq. 7). That force acts along a direction fixed in the body,
tilted by the fin angle of attack `aoa`: cos(aoa) of it is forward thrust (+x body) and sin(aoa) is
lift towards the back of the fish (-z body, i.e. upwards when level). Both fins lift the same way, at
(x_cp, -d, 0) for the left (port) fin and (x_cp, +d, 0) for the right one, so the lift difference
gives the roll torque of Eq. 7, tau_x = 0.5 rho A C_L d sin(aoa) (U_l^2 - U_r^2), positive (starboard
down) for u > 0. Raising the angle of attack trades thrust for roll authority (Fig. 1-2).

Eq. 8 with a u that changes mid-stroke would make beta jump, which a servo cannot do. Reading: the fin
driver latches the amplitude split u at each stroke reversal / neutral crossing, where sin(omega t) = 0
and beta = 0 (every half-beat, 1/6 s at 3 Hz), so beta stays continuous and u is constant over each
half-beat (sim.dynamics integrates up to the reversal, latches, and carries on; `Plant.u_applied` is
the latched value). Over a half-beat with u held, U_l^2 - U_r^2 = 2 u (r_cp alpha omega)^2 cos^2(omega t),
so the flapping roll torque is k_f u (1 + cos 2 omega t) and its mean over every half-beat is exactly
k_f u (Eq. 9 holds per half-beat); the plant sees the command through a half-beat sample-and-hold, the
"half a finbeat" input delay a controller design can allow for. The averaged mode replaces every fin
force and torque by its finbeat mean and applies u at once (no latch).

Collective amplitude (beyond Eq. 8, for depth keeping; sim/depth.py): both beat amplitudes are scaled
by c >= 0, beta_l,r = alpha c (0.5 +- u) sin(omega t); c = 1 is Eq. 8. U and hence every fin force scale
by c^2, so c changes lift, thrust and roll authority together (k_f c^2 for Eq. 9). The driver latches c
with u at each stroke reversal.

Wrenches are body-frame 6-vectors (f_x, f_y, f_z, tau_x, tau_y, tau_z) about the centre of mass.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from sim.params import RHO_WATER, FinParams

FloatArray = npt.NDArray[np.float64]


def fin_angles(phase: float, u: float, amplitude: float, collective: float = 1.0) -> tuple[float, float]:
    """(beta_l, beta_r) in rad, Eq. 8, with phase = omega t and u in [-0.5, 0.5] (the latched u), both
    amplitudes scaled by the latched collective factor."""
    s = math.sin(phase) * amplitude * collective
    return (0.5 + u) * s, (0.5 - u) * s


def fin_rates(phase: float, u: float, amplitude: float, omega: float, collective: float = 1.0
              ) -> tuple[float, float]:
    """(dbeta_l/dt, dbeta_r/dt) in rad/s for u and the collective held (as they are over each half-beat)."""
    c = omega * math.cos(phase) * amplitude * collective
    return (0.5 + u) * c, (0.5 - u) * c


def fin_omega(fins: FinParams) -> float:
    """Beat angular frequency omega = 2 pi f (rad/s)."""
    return 2.0 * math.pi * fins.freq_hz


def fin_force_constant(fins: FinParams, rho: float = RHO_WATER) -> float:
    """K = 0.5 rho A C_L (r_cp alpha omega)^2 in N: the peak fin force per unit (0.5 +- u)^2."""
    return 0.5 * rho * fins.area * fins.c_lift * (fins.r_cp * fins.amplitude * fin_omega(fins)) ** 2


def roll_authority(fins: FinParams, rho: float = RHO_WATER) -> float:
    """k_f of Eq. 9 (N m per unit u): K d sin(aoa)."""
    return fin_force_constant(fins, rho) * fins.d * math.sin(fins.aoa)


def _wrench_from_fin_forces(f_l: float, f_r: float, fins: FinParams) -> FloatArray:
    """Body wrench of the two fin forces (magnitudes f_l, f_r) along the fixed thrust/lift direction."""
    ca, sa = math.cos(fins.aoa), math.sin(fins.aoa)
    total, diff = f_l + f_r, f_l - f_r
    return np.array([
        total * ca,  # thrust along +x body
        0.0,
        -total * sa,  # lift along -z body (upwards when level)
        fins.d * sa * diff,  # Eq. 7: lift difference on the lever d
        fins.x_cp * sa * total,  # lift ahead of (x_cp > 0) the CG pitches the nose up
        fins.d * ca * diff,  # thrust difference on the lever d yaws towards the weaker fin
    ])


def flapping_wrench(phase: float, u: float, fins: FinParams, rho: float = RHO_WATER, collective: float = 1.0
                    ) -> FloatArray:
    """Instantaneous quasi-steady wrench of both fins at beat phase omega t (Eq. 7-8)."""
    db_l, db_r = fin_rates(phase, u, fins.amplitude, fin_omega(fins), collective)
    u_l, u_r = fins.r_cp * db_l, fins.r_cp * db_r  # centre-of-pressure speeds U_l, U_r
    q = 0.5 * rho * fins.area * fins.c_lift
    return _wrench_from_fin_forces(q * u_l * u_l, q * u_r * u_r, fins)


def averaged_wrench(u: float, fins: FinParams, rho: float = RHO_WATER, collective: float = 1.0) -> FloatArray:
    """Finbeat-averaged wrench (Eq. 9): mean of cos^2 is 1/2, so each fin gives K c^2 (0.5 +- u)^2 / 2.

    Its roll torque is exactly k_f c^2 u; thrust and lift are K c^2 (0.25 + u^2) (cos aoa, sin aoa).
    """
    k = fin_force_constant(fins, rho) * collective * collective
    return _wrench_from_fin_forces(0.5 * k * (0.5 + u) ** 2, 0.5 * k * (0.5 - u) ** 2, fins)


def mean_thrust(u: float, fins: FinParams, rho: float = RHO_WATER) -> float:
    """Finbeat-mean forward thrust of both fins (N)."""
    return fin_force_constant(fins, rho) * (0.25 + u * u) * math.cos(fins.aoa)


def mean_lift(u: float, fins: FinParams, rho: float = RHO_WATER) -> float:
    """Finbeat-mean body-vertical lift of both fins (N); k_f / (4 d) at u = 0."""
    return fin_force_constant(fins, rho) * (0.25 + u * u) * math.sin(fins.aoa)


def caudal_wrench(v_body: FloatArray, omega_body: FloatArray, fins: FinParams,
                  rho: float = RHO_WATER) -> FloatArray:
    """Passive caudal fin: a vertical plate at (caudal_x, 0, 0) behind the CG (weathervane, §III).

    The local side-slip velocity v_c = v + r x_c meets a plate of lift slope a: side force
    F_y = -0.5 rho S a |V_c| v_c (lift a beta V^2 at small slip, a plate-drag-like a |v| v broadside),
    yaw moment x_c F_y. It only removes energy (F . V_c <= 0).
    """
    xc = fins.caudal_x
    vy = v_body[1] + omega_body[2] * xc
    speed = math.hypot(v_body[0], vy)
    fy = -0.5 * rho * fins.caudal_area * fins.caudal_lift_slope * speed * vy
    return np.array([0.0, fy, 0.0, 0.0, 0.0, xc * fy])
