"""Cost of the sensors and the sensor fusion: the 200 Hz vehicle loop pays both every IMU tick.

Figures (medians over repeats):
- estimator_samples_per_s: `estimate()` over a 1e5-sample record of rolling-fish IMU data.
- estimator_update_us: one `ComplementaryFilter.update` (streaming, after calibration).
- imu_sample_us: one `Imu.sample`.
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

from sim.estimator import ComplementaryFilter, estimate
from sim.frames import GRAVITY
from sim.imu import Imu
from sim.params import ImuParams

N_RECORD = 100_000
FS = 200.0


def _record(n: int) -> tuple[np.ndarray, np.ndarray]:
    """IMU readings of a fish rolling pi/2 sin(2 pi 0.2 t) (Eq. 12) about its x axis."""
    t = np.arange(n) / FS
    roll = (math.pi / 2) * np.sin(2 * math.pi * 0.2 * t)
    p = np.gradient(roll, 1.0 / FS)
    omega = np.column_stack([p, np.zeros(n), np.zeros(n)])
    force = np.column_stack([np.zeros(n), -GRAVITY * np.sin(roll), -GRAVITY * np.cos(roll)])
    return Imu(ImuParams(), seed=0).sample_many(omega, force)


def _per_call_us(fn, args_list: list, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for a, b in args_list:
            fn(a, b)
        times.append((time.perf_counter() - t0) / len(args_list) * 1e6)
    return statistics.median(times)


def run() -> dict[str, float]:
    gyr, acc = _record(N_RECORD)
    rates = []
    for _ in range(5):
        t0 = time.perf_counter()
        estimate(gyr, acc, FS)
        rates.append(N_RECORD / (time.perf_counter() - t0))

    pairs = list(zip(gyr[:20_000].tolist(), acc[:20_000].tolist(), strict=True))
    cf = ComplementaryFilter(FS, calibration_s=0.0, boost_s=0.0)
    update_us = _per_call_us(cf.update, pairs, repeats=7)

    imu = Imu(ImuParams(), seed=1)
    truth = [((0.1, -0.2, 0.05), (0.3, -1.0, -GRAVITY))] * 20_000
    imu_us = _per_call_us(imu.sample, truth, repeats=7)
    return {
        "estimator_samples_per_s": float(statistics.median(rates)),
        "estimator_update_us": float(update_us),
        "imu_sample_us": float(imu_us),
    }
