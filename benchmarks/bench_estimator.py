"""Cost and accuracy of the sensor fusion: the 200 Hz vehicle loop pays the cost every IMU tick.

Cost figures (medians over repeats):
- estimator_samples_per_s: `estimate()` (compiled kernel) over a 1e5-sample record of rolling-fish data.
- estimator_update_us: one streaming `ComplementaryFilter.update` (after calibration).
- imu_sample_us: one `Imu.sample`.

Accuracy figures: tilt RMSE (deg; angle between true and estimated gravity in the sensor frame, so
heading does not enter) of cf (ours), vqf and gyro (gyro only), mean over SEEDS, on the hard-motion
records of `sim.motion_library` (60 s each, at rest for 3 s at both ends) with the paper's sensor and
a modern MEMS one (the 15 rad/s rotation on the MEMS sensor only: the paper's gyro saturates at
500 deg/s), and on the paper's experiments run on the simulated vehicle (Fig. 7, 11, 14, from t = 1 s).
`long_run_*`: one 10-minute record (rotation and translation combined), finite and bounded.
Named `tilt_rmse_deg.<case>.<sensor>.<estimator>`; a table is printed as well.
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

from sim import motion_library as ml
from sim.estimator import ComplementaryFilter, estimate, estimate_with
from sim.frames import GRAVITY
from sim.imu import Imu
from sim.params import ImuParams

N_RECORD = 100_000
FS = 200.0
SEEDS = (0, 1, 2)
ESTIMATORS = ("cf", "vqf", "gyro")


def _record(n: int) -> tuple[np.ndarray, np.ndarray]:
    """IMU readings of a fish rolling pi/2 sin(2 pi 0.2 t) (Eq. 12) about its x axis."""
    t = np.arange(n) / FS
    roll = (math.pi / 2) * np.sin(2 * math.pi * 0.2 * t)
    p = np.gradient(roll, 1.0 / FS)
    omega = np.column_stack([p, np.zeros(n), np.zeros(n)])
    force = np.column_stack([np.zeros(n), -GRAVITY * np.sin(roll), -GRAVITY * np.cos(roll)])
    return Imu(ImuParams(), seed=0).sample_many(omega, force)


def _per_call_us(fn, args_list: list, repeats: int) -> float:  # noqa: ANN001
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for a, b in args_list:
            fn(a, b)
        times.append((time.perf_counter() - t0) / len(args_list) * 1e6)
    return statistics.median(times)


def _costs() -> dict[str, float]:
    gyr, acc = _record(N_RECORD)
    estimate(gyr[:10], acc[:10], FS)  # compile or load the kernel before timing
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
    return {"estimator_samples_per_s": float(statistics.median(rates)), "estimator_update_us": float(update_us),
            "imu_sample_us": float(imu_us)}


def _tilt_rmse(rec: ml.MotionRecord, name: str, t_from: float = 0.0) -> float:
    q = estimate_with(name, rec.gyr, rec.acc, rec.fs)
    return ml.rms(ml.tilt_error_deg(q, rec.q_true)[rec.t >= t_from])


def accuracy(seeds: tuple[int, ...] = SEEDS, duration: float = 60.0) -> dict[str, float]:
    """Mean tilt RMSE per (case, sensor, estimator) over seeds, hard motions and paper experiments."""
    out: dict[str, float] = {}
    jobs: list[tuple[str, str, object]] = []
    for case in ml.CASES:
        for sensor in ml.SENSORS:
            if ml.sensor_fits(case, sensor):
                jobs.append((case, sensor, lambda s, c=case, n=sensor: ml.make_record(c, n, duration, FS, s)))
    for name in ml.PAPER_EXPERIMENTS:
        jobs.append((name, "paper", lambda s, n=name: ml.paper_record(n, seed=s)))
    for case, sensor, make in jobs:
        t_from = 1.0 if case in ml.PAPER_EXPERIMENTS else 0.0
        sums = dict.fromkeys(ESTIMATORS, 0.0)
        for s in seeds:
            rec = make(s)  # type: ignore[operator]
            for name in ESTIMATORS:
                sums[name] += _tilt_rmse(rec, name, t_from) / len(seeds)
        for name in ESTIMATORS:
            out[f"tilt_rmse_deg.{case}.{sensor}.{name}"] = sums[name]
    return out


def long_run(duration: float = 600.0) -> dict[str, float]:
    """10 minutes of rotation and translation with the paper's sensor: no NaN, no divergence."""
    rec = ml.make_record("combined", "paper", duration, FS, seed=1)
    q = estimate(rec.gyr, rec.acc, rec.fs)
    err = ml.tilt_error_deg(q, rec.q_true)
    last = rec.t >= duration - 60.0
    return {"long_run_finite": float(np.all(np.isfinite(q))), "long_run_tilt_rmse_deg": ml.rms(err),
            "long_run_last_minute_max_deg": float(np.max(err[last])),
            "long_run_vqf_tilt_rmse_deg": _tilt_rmse(rec, "vqf")}


def table(fig: dict[str, float]) -> str:
    """The accuracy figures as a text table: cf, vqf, gyro, cf / vqf per case and sensor."""
    rows = sorted({tuple(k.split(".")[1:3]) for k in fig if k.startswith("tilt_rmse_deg.")},
                  key=lambda r: (r[0] not in ml.CASES, (list(ml.CASES) + list(ml.PAPER_EXPERIMENTS)).index(r[0]), r[1]))
    lines = [f"{'case':<26}{'sensor':<8}{'cf':>8}{'vqf':>8}{'gyro':>8}{'cf/vqf':>8}  (tilt RMSE, deg)"]
    for case, sensor in rows:
        v = [fig[f"tilt_rmse_deg.{case}.{sensor}.{n}"] for n in ESTIMATORS]
        lines.append(f"{case:<26}{sensor:<8}{v[0]:8.3f}{v[1]:8.3f}{v[2]:8.3f}{v[0] / v[1]:8.2f}")
    return "\n".join(lines)


def run() -> dict[str, float]:
    figures = _costs()
    acc = accuracy()
    figures.update(acc)
    figures.update(long_run())
    print(table(acc), flush=True)
    return figures


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:<60} {value:.4g}")
