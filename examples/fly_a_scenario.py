"""Fly a scenario in the simulator, judge it on the truth and plot it.

Shows the public API of the simulator (sim/__init__.py), the one behind `boxfish run`: `sim.roll_step` flies the
paper's roll step (Fig. 10-11) on the full vehicle (plant, IMU, complementary filter, PD roll loop) on the 2-DoF
holder, as fast as the machine allows; `sim.step_metrics` measures overshoot, settling and final error on the
simulator's true roll (the estimate is what the controller sees, the truth what the fish did). The figure shows true
roll, the onboard estimate and the reference.

Run it from the repository root (or anywhere with the project installed in the venv):

    .venv/bin/python examples/fly_a_scenario.py --target-deg 30 --out roll_step.png

It prints one line: ``roll-step 30.0 deg: overshoot 18.5 %, settling 3.90 s, final error 0.09 deg,
estimate rms error 0.33 deg -> roll_step.png`` (seed 0 and the shipped gains; the settling counts from the step).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib
import numpy as np

from sim import CALIBRATION_S, ScenarioResult, StepMetrics, roll_step, step_metrics


def fly(target_deg: float, duration_s: float, seed: int) -> ScenarioResult:
    """The roll step from rest: calibration for CALIBRATION_S (u = 0), then roll hold at the target."""
    return roll_step(duration_s, {"target": math.radians(target_deg), "seed": seed})


def judge(res: ScenarioResult, target_deg: float) -> StepMetrics:
    """Step metrics of the true roll (rad), counted from the step at the end of the calibration."""
    return step_metrics(res.array("t"), res.array("true_roll"), math.radians(target_deg), CALIBRATION_S)


def estimate_rms_deg(res: ScenarioResult) -> float:
    """RMS of estimate minus truth after the calibration: how well the controller knew its roll."""
    t = res.array("t")
    err = (res.array("est_roll") - res.array("true_roll"))[t > CALIBRATION_S]
    return math.degrees(float(np.sqrt(np.mean(err**2))))


def plot(res: ScenarioResult, m: StepMetrics, target_deg: float, out: Path) -> None:
    matplotlib.use("Agg")  # a file only: no display needed
    import matplotlib.pyplot as plt

    t = res.array("t")
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=100)
    ax.plot(t, np.degrees(res.array("true_roll")), color="tab:blue", lw=2, label="true roll (simulator)")
    ax.plot(t, np.degrees(res.array("est_roll")), color="tab:orange", lw=1.2, ls="--",
            label="estimate (complementary filter)")
    ax.plot(t, np.degrees(res.array("roll_ref")), color="black", lw=1.2, ls=":", label="reference")
    ax.axvspan(0.0, CALIBRATION_S, color="0.9", label="start-up calibration")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("roll (deg)")
    ax.set_title(f"Roll step to {target_deg:g} deg on the holder: overshoot {m.overshoot_percent:.1f} %, "
                 f"2 % settling {m.settling_s:.2f} s after the step", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Fly a roll step in the simulator, judge it, plot it.")
    parser.add_argument("--target-deg", type=float, default=30.0, help="roll reference, deg, in (0, 90]")
    parser.add_argument("--duration", type=float, default=8.0, help="simulated seconds, > 2")
    parser.add_argument("--seed", type=int, default=0, help="sensor noise seed")
    parser.add_argument("--out", type=Path, default=Path("roll_step.png"), help="the PNG to write")
    args = parser.parse_args(argv)
    if not 0.0 < args.target_deg <= 90.0:
        parser.error(f"--target-deg {args.target_deg:g}: must be in (0, 90]")
    if not 2.0 < args.duration <= 600.0:
        parser.error(f"--duration {args.duration:g}: must be in (2, 600] s")
    if not args.out.parent.is_dir():
        parser.error(f"--out {args.out}: folder {args.out.parent} does not exist")

    res = fly(args.target_deg, args.duration, args.seed)
    m = judge(res, args.target_deg)
    plot(res, m, args.target_deg, args.out)
    print(f"roll-step {args.target_deg:.1f} deg: overshoot {m.overshoot_percent:.1f} %, "
          f"settling {m.settling_s:.2f} s, final error {math.degrees(m.final_error):.2f} deg, "
          f"estimate rms error {estimate_rms_deg(res):.2f} deg -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
