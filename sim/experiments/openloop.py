"""Open-loop runs of the plant: constant-u runs, the angle-of-attack sweep of Fig. 1 and the white-noise
roll experiment of Fig. 3 on the 2-DoF holder (used to calibrate the roll damping split, see
params.roll_damping_split).

Everything returns plain column dicts (name -> 1-D array) so callers can write CSV/JSON or plot.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from sim import sysid
from sim.dynamics import Plant
from sim.fins import roll_authority
from sim.params import BoxfishParams, TankParams, trim_ballast

FloatArray = npt.NDArray[np.float64]

OPEN_LOOP_COLUMNS = ("t", "u", "u_applied", "roll", "pitch", "yaw", "p", "q", "r", "x", "y", "z", "u_body",
                     "beta_l", "beta_r")
OPEN_LOOP_UNITS = {"t": "s", "u": "1 (amplitude split, Eq. 8)",
                   "u_applied": "1 (u the fins execute, latched at stroke reversals)", "roll": "rad", "pitch": "rad",
                   "yaw": "rad", "p": "rad/s", "q": "rad/s", "r": "rad/s", "x": "m", "y": "m",
                   "z": "m (down)", "u_body": "m/s", "beta_l": "rad", "beta_r": "rad"}

# A tank large enough that no wall is met within a run ("open water").
OPEN_WATER = TankParams(length=1.0e4, width=1.0e4, depth=1.0e4)
OPEN_WATER_START = (5.0e3, 5.0e3, 5.0e3)


def run_open_loop(params: BoxfishParams, u: float | Callable[[float], float], duration: float, *,
                  fin_mode: str = "flapping", dt: float = 1e-3, rate_hz: float = 100.0,
                  position: npt.ArrayLike = (1.0, 0.5, 0.3),
                  attitude_wxyz: npt.ArrayLike = (1.0, 0.0, 0.0, 0.0)) -> dict[str, FloatArray]:
    """Run the plant from rest with u (constant, or a function of t held over each sample period).

    Samples at rate_hz (t = 0 included). Columns: OPEN_LOOP_COLUMNS (angles rad, rates rad/s, world
    position m with z down, u_body = forward body velocity m/s, fin angles rad). u is the command
    held from this sample to the next; u_applied the value the fins execute at the sample (flapping:
    the command latched at the last stroke reversal, Eq. 8).
    """
    steps = max(1, int(round(1.0 / (rate_hz * dt))))
    n = int(round(duration / (steps * dt)))
    plant = Plant(params, fin_mode=fin_mode, dt=dt, position=position, attitude_wxyz=attitude_wxyz)
    out = {name: np.empty(n + 1) for name in OPEN_LOOP_COLUMNS}
    u_of_t = u if callable(u) else (lambda _t, _u=float(u): _u)
    for i in range(n + 1):
        u_i = min(0.5, max(-0.5, float(u_of_t(plant.t))))
        _sample(plant, out, i, u_i)
        if i < n:
            plant.step(u_i, steps)
    return out


def _sample(plant: Plant, out: dict[str, FloatArray], i: int, u: float) -> None:
    roll, pitch, yaw = plant.euler
    w = plant.omega_body
    pos = plant.position
    bl, br = plant.fin_angles
    vals = (plant.t, u, plant.u_applied, roll, pitch, yaw, w[0], w[1], w[2], pos[0], pos[1], pos[2],
            plant.velocity_body[0], bl, br)
    for name, v in zip(OPEN_LOOP_COLUMNS, vals, strict=True):
        out[name][i] = v


def steady_forward_speed(params: BoxfishParams, *, fin_mode: str = "flapping", settle: float = 15.0,
                         average: float = 10.0, dt: float = 1e-3) -> float:
    """Mean forward body speed (m/s) over `average` s after `settle` s from rest at u = 0, open water."""
    plant = Plant(replace(params, tank=OPEN_WATER), fin_mode=fin_mode, dt=dt, position=OPEN_WATER_START)
    plant.step(0.0, int(round(settle / dt)))
    per = max(1, int(round(0.01 / dt)))
    m = int(round(average / (per * dt)))
    acc = 0.0
    for _ in range(m):
        plant.step(0.0, per)
        acc += plant.velocity_body[0]
    return acc / m


def aoa_sweep(params: BoxfishParams, aoas: npt.ArrayLike | None = None, *, fin_mode: str = "flapping",
              settle: float = 15.0, average: float = 10.0) -> dict[str, FloatArray]:
    """Forward speed and roll authority k_f against fin angle of attack (Fig. 1-2), beat 3 Hz, pi/4.

    Only the angle of attack changes (C_L stays that of the nominal fin). The trim ballast is re-sized
    for each setting (`trim_ballast`), as if the fish were re-trimmed before each run of Fig. 1: so the
    speed measures thrust against drag, not a climb or a dive.
    """
    a = np.linspace(0.0, math.pi / 2, 10) if aoas is None else np.asarray(aoas, dtype=float)
    speed = np.empty(a.size)
    k_f = np.empty(a.size)
    for i, aoa in enumerate(a):
        p = trim_ballast(replace(params, fins=replace(params.fins, aoa=float(aoa))))
        speed[i] = steady_forward_speed(p, fin_mode=fin_mode, settle=settle, average=average)
        k_f[i] = roll_authority(p.fins, p.rho)
    return {"aoa_rad": a, "aoa_deg": np.degrees(a), "forward_speed_m_s": speed, "roll_authority": k_f}


# --- white-noise roll identification experiment (Fig. 3), on the 2-DoF holder ---------------------
HOLDER_ANCHOR = (1.0, 0.5, 0.5)  # m, mid-tank (default tank)


def white_noise_input(seed: int, duration: float = 60.0, sigma: float = 0.3,
                      control_hz: float = 50.0) -> FloatArray:
    """u ~ N(0, sigma) (sigma read as the standard deviation) clipped to [-0.5, 0.5], one value per
    control period (held in between), as in the identification of Fig. 3."""
    rng = np.random.default_rng(seed)
    return np.clip(rng.normal(0.0, sigma, int(round(duration * control_hz))), -0.5, 0.5)


def holder_roll_record(params: BoxfishParams, u: FloatArray, *, fin_mode: str = "flapping",
                       control_hz: float = 50.0, dt: float = 1e-3) -> dict[str, FloatArray]:
    """The plant on the 2-DoF holder (Fig. 6) driven by the commands u, one per control period.

    Returns len(u) samples: u (command held over [t_n, t_n+1]), u_applied (what the fins execute at
    t_n: the command latched at the last stroke reversal), u_fins (the mean applied u over
    [t_n, t_n+1], what the roll really integrates), p (true body roll rate at t_n), roll.
    """
    steps = int(round(1.0 / (control_hz * dt)))
    period = steps * dt
    plant = Plant(params, fin_mode=fin_mode, dt=dt, position=HOLDER_ANCHOR, holder=HOLDER_ANCHOR)
    n = u.size
    out = {"u": np.asarray(u, dtype=float).copy(), "u_applied": np.empty(n), "u_fins": np.empty(n),
           "p": np.empty(n), "roll": np.empty(n)}
    for i, u_i in enumerate(u):
        plant.step(float(u_i), 0)  # sets the command (latched at t = 0: a reversal)
        out["u_applied"][i] = plant.u_applied
        out["p"][i] = plant.omega_body[0]
        out["roll"][i] = plant.euler[0]
        before = plant.u_applied_integral
        plant.step(float(u_i), steps)
        out["u_fins"][i] = (plant.u_applied_integral - before) / period
    return out


def identify_roll_plant(params: BoxfishParams, seeds: npt.ArrayLike, *, duration: float = 60.0,
                        fin_mode: str = "flapping", control_hz: float = 50.0,
                        sigma: float = 0.3) -> FloatArray:
    """(a, k) identified from one white-noise experiment per seed on the holder, by the flight
    software's output-error method (sim.sysid.identify, "oe") on the applied input and the true
    roll rate: array of shape (len(seeds), 2)."""
    rows = []
    for s in np.atleast_1d(seeds):
        u = white_noise_input(int(s), duration, sigma=sigma, control_hz=control_hz)
        rec = holder_roll_record(params, u, fin_mode=fin_mode, control_hz=control_hz)
        res = sysid.identify(rec["u_fins"], rec["p"], control_hz, method="oe")
        rows.append((res.a, res.k))
    return np.array(rows)
