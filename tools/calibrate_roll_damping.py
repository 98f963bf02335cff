"""Calibrate the roll authority k_f and the roll damping split (k_p, k_|p|) of the full model so that
the paper's white-noise identification (Fig. 3) returns Eq. 11.

Why both: with flapping fins the fins latch u at each stroke reversal and deliver k_f u (1 + cos 2wt)
per half-beat; identifying the averaged first-order model of Eq. 6 from 50 Hz samples of that
response returns k and a about 3 % below k_f / J and -k_p / J (even for an all-linear plant). The
paper's 21.001 and 1.923 are what the identification returned, so the fish's k_f and k_p are chosen
to make the identification return them.

Procedure (written down in sim.params.roll_damping_split):
1. Fix the quadratic share k_|p| (argument --k-abs).
2. Run the white-noise experiment on the full 6-DOF model on the 2-DoF holder (Fig. 6), neutral
   preset, flapping fins: u ~ N(0, 0.3) clipped to [-0.5, 0.5], a new value every 20 ms control
   period, 60 s from rest; the input is the u the fins really applied, averaged over each control
   period (the fins latch u at stroke reversals), the output the true roll rate p at 50 Hz.
3. Identify (k, a) of each record by the flight software's output-error method (sim.sysid, "oe")
   and average over the seeds.
4. Newton iteration on (log k_f, k_p) until the mean identified (k, a) is (21.001, 1.923).
It then reports fresh seeds and the small-step check (u = 0.02 from rest, 3 s, against G(s)).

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

from sim.experiments.openloop import identify_roll_plant, run_open_loop  # noqa: E402
from sim.params import PAPER_A, PAPER_K, derive_c_lift, neutral, trim_ballast  # noqa: E402


def fish(k_f: float, k_p: float, k_abs: float):  # noqa: ANN201 - BoxfishParams
    """The neutral preset with roll authority k_f (via C_L, ballast re-sized) and damping (k_p, k_|p|)."""
    p = neutral()
    fins = replace(p.fins, c_lift=derive_c_lift(p.fins, k_f, p.rho))
    return trim_ballast(replace(p, fins=fins, k_p=k_p, k_p_abs=k_abs))


def identified(k_f: float, k_p: float, k_abs: float, seeds: np.ndarray) -> np.ndarray:
    """(mean k, mean a, std k, std a) over one white-noise record per seed."""
    est = identify_roll_plant(fish(k_f, k_p, k_abs), seeds)  # columns a, k
    return np.array([est[:, 1].mean(), est[:, 0].mean(), est[:, 1].std(), est[:, 0].std()])


def calibrate(k_abs: float, seeds: np.ndarray, tol: float = 2e-4) -> tuple[float, float]:
    """(k_f, k_p) such that the mean identified (k, a) is (PAPER_K, PAPER_A), for the given k_|p|."""
    j = neutral().roll_inertia
    x = np.array([np.log(PAPER_K * j), -PAPER_A * j])  # (log k_f, k_p): the all-linear values
    target = np.array([PAPER_K, PAPER_A])
    for _ in range(8):
        f = identified(np.exp(x[0]), x[1], k_abs, seeds)[:2]
        err = (f - target) / target
        if np.max(np.abs(err)) < tol:
            break
        jac = np.empty((2, 2))  # finite-difference Jacobian of (k, a) in (log k_f, k_p)
        for i, h in enumerate((0.01, 0.01 * abs(x[1]))):
            xh = x.copy()
            xh[i] += h
            jac[:, i] = (identified(np.exp(xh[0]), xh[1], k_abs, seeds)[:2] - f) / h
        x = x - np.linalg.solve(jac, f - target)
    return float(np.exp(x[0])), float(x[1])


def small_step_error(k_f: float, k_p: float, k_abs: float, u: float = 0.02, duration: float = 3.0) -> float:
    """max |roll - roll_G| / roll_G(end) over the step, full model (flapping), G(s) of Eq. 11."""
    cols = run_open_loop(fish(k_f, k_p, k_abs), u, duration, rate_hz=1000.0)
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
    k_f, k_p = calibrate(args.k_abs, seeds)
    j = neutral().roll_inertia
    cal = identified(k_f, k_p, args.k_abs, seeds)
    chk = identified(k_f, k_p, args.k_abs, np.arange(1000, 1000 + args.seeds))
    print(f"k_|p| = {args.k_abs:.4e} N m s^2  ->  k_f = {k_f:.5e} N m (k_f/J = {k_f / j:.3f}), "
          f"k_p = {k_p:.5e} N m s/rad (-k_p/J = {-k_p / j:.4f})")
    print(f"calibration seeds 0..{args.seeds - 1}: k = {cal[0]:.3f} (record std {cal[2]:.3f}), "
          f"a = {cal[1]:.4f} (record std {cal[3]:.4f})")
    print(f"check seeds 1000..: k = {chk[0]:.3f} (std {chk[2]:.3f}), a = {chk[1]:.4f} (std {chk[3]:.4f})")
    print(f"small step u=0.02, 3 s: max roll error {100 * small_step_error(k_f, k_p, args.k_abs):.2f} % of G(s)")
    print(f"({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
