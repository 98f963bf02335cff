"""Calibrate the roll damping split (k_p, k_|p|) of the full model against Eq. 11.

Procedure (written down in sim.params.roll_damping_split):
1. Fix the quadratic share k_|p| (argument --k-abs).
2. Run the paper's white-noise experiment (Fig. 3) on the full 6-DOF model, neutral preset, flapping
   fins: u ~ N(0, 0.3) clipped to [-0.5, 0.5], held over each 20 ms control period, 60 s, from rest,
   true roll rate p sampled at 50 Hz; one record per seed.
3. Fit p_dot = -a p + k u to each record by least squares (sim.openloop.fit_first_order_zoh) and take
   the mean a over the seeds.
4. Adjust k_p (secant iteration) until the mean identified a equals 1.923 (Eq. 11).
It then reports the small-step check (u = 0.02 from rest, 3 s, roll against G(s) of Eq. 11).

Usage: .venv/bin/python tools/calibrate_roll_damping.py [--k-abs -2.5e-5] [--seeds 64]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sim.openloop import identify_roll_plant, run_open_loop  # noqa: E402
from sim.params import PAPER_A, PAPER_K, neutral  # noqa: E402


def mean_identified_a(k_p: float, k_abs: float, seeds: np.ndarray) -> tuple[float, float, float]:
    """(mean a, std a, mean k) over one white-noise experiment per seed."""
    est = identify_roll_plant(replace(neutral(), k_p=k_p, k_p_abs=k_abs), seeds)
    return float(est[:, 0].mean()), float(est[:, 0].std()), float(est[:, 1].mean())


def calibrate(k_abs: float, seeds: np.ndarray, tol: float = 1e-5) -> float:
    """k_p such that the mean identified a is PAPER_A, for the given k_|p|."""
    j = neutral().roll_inertia
    x0 = -PAPER_A * j
    f0 = mean_identified_a(x0, k_abs, seeds)[0] - PAPER_A
    x1 = x0 + f0 * j  # a ~ -k_p / J: first correction
    f1 = mean_identified_a(x1, k_abs, seeds)[0] - PAPER_A
    for _ in range(8):
        if abs(f1) < tol:
            break
        x0, x1 = x1, x1 - f1 * (x1 - x0) / (f1 - f0)
        f0, f1 = f1, mean_identified_a(x1, k_abs, seeds)[0] - PAPER_A
    return x1


def small_step_error(k_p: float, k_abs: float, u: float = 0.02, duration: float = 3.0) -> float:
    """max |roll - roll_G| / roll_G(end) over the step, full model (flapping), G(s) of Eq. 11."""
    cols = run_open_loop(replace(neutral(), k_p=k_p, k_p_abs=k_abs), u, duration, rate_hz=1000.0)
    t = cols["t"]
    pred = u * PAPER_K * (t / PAPER_A - (1.0 - np.exp(-PAPER_A * t)) / PAPER_A**2)
    return float(np.max(np.abs(cols["roll"] - pred)) / pred[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--k-abs", type=float, default=-2.5e-5, help="quadratic roll damping k_|p|, N m s^2")
    ap.add_argument("--seeds", type=int, default=64, help="number of 60 s white-noise records")
    args = ap.parse_args()
    seeds = np.arange(args.seeds)
    t0 = time.perf_counter()
    k_p = calibrate(args.k_abs, seeds)
    a_mean, a_std, k_mean = mean_identified_a(k_p, args.k_abs, seeds)
    check = np.arange(1000, 1000 + args.seeds)
    a_chk, a_chk_std, k_chk = mean_identified_a(k_p, args.k_abs, check)
    print(f"k_|p| = {args.k_abs:.4e} N m s^2   ->   k_p = {k_p:.5e} N m s/rad")
    print(f"calibration seeds 0..{args.seeds - 1}: a = {a_mean:.4f} (record std {a_std:.3f}), k = {k_mean:.3f}")
    print(f"check seeds 1000..: a = {a_chk:.4f} (record std {a_chk_std:.3f}), k = {k_chk:.3f}")
    print(f"small step u=0.02, 3 s: max roll error {100 * small_step_error(k_p, args.k_abs):.2f} % of G(s)")
    print(f"({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
