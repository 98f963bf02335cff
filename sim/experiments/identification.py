"""The identification experiments of Fig. 3 on the simulated robot: the plant on the 2-DoF holder of
Fig. 6, its IMU and the complementary filter at the vehicle's rates, the input applied open loop.

Why a module of its own: with flapping fins the fins latch u at each stroke reversal (Eq. 8, see
sim.fins), so the input the roll integrates is not the 50 Hz command but the latched value, which
changes every half-beat (1/6 s at 3 Hz), in the middle of a control period. The identification must
use what the fins really applied: here the mean applied u over each control period, from the plant's
running integral (`Plant.u_applied_integral`). The measured rate is the estimator's bias-corrected
gyro (sim.estimator), sampled at the control instants, as the robot would log it.

Both functions return (u, p_measured, fs) with u[n] the input over [t_n, t_n+1] and p[n] the rate at
t_n, the convention of sim.sysid.identify and of `boxfish sysid` (groundstation/cli/design.py).
The loop mirrors sim.vehicle.Vehicle (physics 1 kHz, IMU + filter 200 Hz, control 50 Hz, 1 s of
start-up calibration at u = 0) but drives u directly, since the onboard controller has no open-loop
sine mode for the validation record of Fig. 3.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from sim import sysid
from sim.dynamics import Plant
from sim.estimator import ComplementaryFilter
from sim.imu import Imu
from sim.params import PRESETS, BoxfishParams

FloatArray = npt.NDArray[np.float64]
Progress = Callable[[float], None]

PHYSICS_HZ, IMU_HZ, CONTROL_HZ = 1000, 200, 50  # sim.vehicle.VehicleConfig defaults
CALIBRATION_S = 1.0


def holder_experiment(u: npt.ArrayLike, *, params: BoxfishParams | None = None, seed: int = 0,
                      fin_mode: str = "flapping", noise_scale: float = 1.0,
                      progress: Progress | None = None) -> dict[str, FloatArray]:
    """Apply u[n] (one value per 20 ms control period, after the 1 s calibration) to the fish on the
    holder and log, per control period: t, u_cmd, u (mean applied over the period), p_meas (estimated
    rate at the period's start), p_true, roll (true)."""
    p = params or PRESETS["neutral"]()
    tank = p.tank
    anchor = (0.5 * tank.length, 0.5 * tank.width, 0.5 * tank.depth)
    plant = Plant(p, fin_mode=fin_mode, dt=1.0 / PHYSICS_HZ, position=anchor, holder=anchor, seed=seed)
    imu = Imu(p.imu, seed=seed)
    if noise_scale != 1.0:
        imu.params = replace(imu.params, noise_scale=float(noise_scale))
    est = ComplementaryFilter(fs=float(IMU_HZ), calibration_s=CALIBRATION_S)
    steps_per_imu = PHYSICS_HZ // IMU_HZ
    imu_per_control = IMU_HZ // CONTROL_HZ
    period = 1.0 / CONTROL_HZ

    def tick(command: float) -> None:
        plant.step(command, steps_per_imu)
        gyr, acc = imu.sample(plant.omega_body, plant.specific_force_body)
        est.update(gyr, acc)

    for _ in range(int(round(CALIBRATION_S * IMU_HZ))):  # start-up calibration, fins beating at u = 0
        tick(0.0)
    u = np.asarray(u, dtype=float)
    n = u.size
    cols = {name: np.empty(n) for name in ("t", "u_cmd", "u", "p_meas", "p_true", "roll")}
    report = max(1, n // 100)
    for i in range(n):
        cmd = float(np.clip(u[i], -0.5, 0.5))
        cols["t"][i] = plant.t
        cols["u_cmd"][i] = cmd
        cols["p_meas"][i] = est.rate[0]
        cols["p_true"][i] = plant.omega_body[0]
        cols["roll"][i] = plant.euler[0]
        before = plant.u_applied_integral
        for _ in range(imu_per_control):
            tick(cmd)
        cols["u"][i] = (plant.u_applied_integral - before) / period
        if progress is not None and i % report == 0:
            progress(i / n)
    if progress is not None:
        progress(1.0)
    return cols


def sysid_experiment(duration: float = 60.0, seed: int = 0, sigma: float = 0.3,
                     progress: Progress | None = None) -> tuple[FloatArray, FloatArray, float]:
    """Fig. 3 top: white noise u ~ N(0, sigma) clipped to |u| <= 0.5, a new value every control
    period, `duration` s on the holder. Returns (mean applied u per period, measured rate, fs)."""
    cmd = sysid.white_noise_input(duration, float(CONTROL_HZ), sigma, seed=seed)
    rec = holder_experiment(cmd, seed=seed, progress=progress)
    return rec["u"], rec["p_meas"], float(CONTROL_HZ)


def sysid_validation_experiment(duration: float = 40.0, seed: int = 1,
                                progress: Progress | None = None) -> tuple[FloatArray, FloatArray, float]:
    """Fig. 3 centre: the 0.05 Hz sine input (sim.sysid.sine_input) on the holder, for validation.
    Returns (mean applied u per period, measured rate, fs)."""
    cmd = sysid.sine_input(duration, float(CONTROL_HZ))
    rec = holder_experiment(cmd, seed=seed, progress=progress)
    return rec["u"], rec["p_meas"], float(CONTROL_HZ)
