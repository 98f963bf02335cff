"""One-line verdicts of the paper report's table: does our number bear out what the paper says?

Why a module of its own: a verdict is a rule, and the rules should be read in one place and be the same
for every row. They are computed from the Monte Carlo numbers (groundstation.report.stats.Stat: mean and
95 % t-interval over the seeds), never written by hand:
- a paper value is matched when it lies inside our 95 % interval, or within CLOSE_PERCENT of our mean;
- a phase margin matches the paper's design when within MARGIN_TOL_DEG;
- "within the paper's limit" means the interval's upper end (the mean when N = 1) is below it, and a
  seed that never got there is counted;
- a step "settles" when every seed settled (2 % band) and "holds" when the final error's upper end is
  below HOLD_TOL_DEG; a sine "tracks" when the RMS error is below TRACK_FRACTION of the amplitude;
- yaw rate is proportional to roll (Fig. 12) when every held roll's rate is within PROPORTIONAL_PERCENT of
  the line through the origin;
- a heading is held in truth when the true error's upper end is below HEADING_TOL_DEG (the IMU heading
  is reached when its error's upper end is below HOLD_TOL_DEG);
- loops are "several, in the plane" with at least SEVERAL_LOOPS loops flown free, contact below
  CONTACT_LIMIT of the samples and a depth band below DEPTH_BAND_M (the must-show of the loops issue);
- robustness: the loop "settles" when every flown step settled at every point, is "stable" when the
  final error stays below UNSTABLE_ERROR_DEG; the linear model "predicts" a trend when flown and
  predicted overshoot change the same way at every point.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

from groundstation.report.stats import Stat

if TYPE_CHECKING:
    from groundstation.report.results import LoopsSummary, RobustRow, StepSummary, YawStepSummary

CLOSE_PERCENT = 5.0
MARGIN_TOL_DEG = 1.0
HOLD_TOL_DEG = 2.0
TRACK_FRACTION = 0.1
HEADING_TOL_DEG = 5.0
SEVERAL_LOOPS = 3.0
CONTACT_LIMIT = 0.02
DEPTH_BAND_M = 0.15
FIT_GOOD_PERCENT = 80.0
PROPORTIONAL_PERCENT = 15.0
FLAT_OVERSHOOT_PERCENT = 0.5  # a parameter that moves the overshoot less than this "does not matter"
UNSTABLE_ERROR_DEG = 30.0


def _upper(s: Stat) -> float:
    return s.hi if math.isfinite(s.hi) else s.mean


def close_to(s: Stat, paper: float) -> str:
    off = 100.0 * (s.mean - paper) / paper
    inside = math.isfinite(s.lo) and s.lo <= paper <= s.hi
    if inside or abs(off) <= CLOSE_PERCENT:
        return f"agrees ({off:+.1f} %{', inside our interval' if inside else ''})"
    return f"differs by {off:+.1f} %"


def fit(s: Stat) -> str:
    return ("agrees: good fit" if s.mean >= FIT_GOOD_PERCENT else "poorer fit than the paper's \"good agreement\"")


def margin(ours: float, paper: float) -> str:
    return "as the paper's design" if abs(ours - paper) <= MARGIN_TOL_DEG else f"{ours - paper:+.1f} deg off the design"


def delay_cost(as_designed: float, with_delay: float) -> str:
    return f"the paper's design loses {as_designed - with_delay:.0f} deg to the fins' delay it ignores"


def shipped(eq11: float, with_delay: float, paper: float) -> str:
    return (f"{eq11 - paper:+.0f} deg more than the paper's on Eq. 11 as the paper designs; "
            f"{'45' if abs(with_delay - paper) <= MARGIN_TOL_DEG else f'{with_delay:.0f}'} with the delay")


def below(s: Stat, limit: float, text: str) -> str:
    if s.never:
        return f"{text} in {s.n_finite} of {s.n} seeds; {s.never} never (for good)"
    return text if _upper(s) < limit else f"not {text} (upper end {_upper(s):.3g})"


def fusion(rms: Mapping[str, Stat]) -> str:
    single = min(rms["gyro_only_roll_rms_deg"].mean, rms["accel_only_roll_rms_deg"].mean)
    parts = [f"{name} {'beats' if rms[key].mean < single else 'does not beat'} either sensor alone"
             for name, key in (("CF", "fused_roll_rms_deg"), ("VQF", "vqf_roll_rms_deg"))]
    return "; ".join(parts) + " (Fig. 7: fusion should)"


def holds(m: StepSummary) -> str:
    return "holds level" if _upper(m.final_error_deg) < HOLD_TOL_DEG else "drifts from level"


def step(m: StepSummary) -> str:
    held = "holds the reference" if _upper(m.final_error_deg) < HOLD_TOL_DEG else "misses the reference"
    if m.settling_s.never:
        return (f"{held} (final error < {HOLD_TOL_DEG:g} deg); {m.settling_s.never} of {m.settling_s.n} seeds stay "
                "outside the 2 % band to the end")
    return f"settles (2 %) and {held}, every seed"


def compare_pds(default: StepSummary, paper: StepSummary) -> str:
    d, p = default.overshoot_percent.mean, paper.overshoot_percent.mean
    return (f"paper's PD overshoots {'more' if p > d else 'less'} ({p:.0f} vs {d:.0f} %): "
            f"it has less margin with the delay" if p > d else f"paper's PD overshoots less ({p:.0f} vs {d:.0f} %)")


def restoring(m: StepSummary) -> str:
    return ("steady error, as Fig. 10 (solid)" if m.final_error_deg.mean > HOLD_TOL_DEG
            else "no steady error to speak of")


def tracking(s: Stat, amp_rad: float) -> str:
    amp = math.degrees(amp_rad)
    return ("tracks" if _upper(s) < TRACK_FRACTION * amp
            else f"tracks with a large error ({100 * s.mean / amp:.0f} % of the amplitude): lags")


def feedforward(pd: Stat, ff: Stat) -> str:
    return (f"feedforward cuts the error {pd.mean / ff.mean:.1f}x" if ff.mean < pd.mean
            else "feedforward does not help")


def coupling(slope: Stat, rates: Mapping[int, Stat]) -> str:
    if not slope.mean > 0.0:
        return "no turn from the bank"
    off = max(abs(rates[r].mean / (slope.mean * r) - 1.0) for r in rates) * 100.0
    if off <= PROPORTIONAL_PERCENT:
        return f"banking turns the fish at a rate proportional to roll (within {off:.0f} %), as Fig. 12"
    return (f"banking turns the fish, faster with more roll, but not in proportion (up to {off:.0f} % off the "
            "line through the origin)")


def heading(y: YawStepSummary) -> str:
    imu = "reaches its IMU heading" if _upper(y.final_error_deg) < HOLD_TOL_DEG else "misses even its IMU heading"
    if _upper(y.true_final_error_deg) < HEADING_TOL_DEG:
        return f"{imu} and holds the true heading"
    worst = max(v for v in y.true_final_error_deg.values if math.isfinite(v))
    return (f"{imu}; the true heading ends {y.true_final_error_deg.mean:.0f} deg off on average (up to {worst:.0f}): "
            "gyro drift, no magnetometer")


def loops(lo: LoopsSummary) -> str:
    free, contact, band = lo.loops_completed_free.mean, lo.contact_fraction.mean, lo.depth_band_m.mean
    in_plane = _upper(lo.contact_fraction) <= CONTACT_LIMIT and _upper(lo.depth_band_m) < DEPTH_BAND_M
    plane = (f"in the plane ({band * 100:.1f} cm depth band, {contact * 100:.1f} % contact)" if in_plane else
             f"not in the plane ({band * 100:.0f} cm depth band, {contact * 100:.0f} % of the samples in contact)")
    count = "several loops flown free" if free >= SEVERAL_LOOPS else f"only {free:.1f} loops flown free"
    return f"{count}, {plane}"


def robust(nominal: RobustRow, points: Sequence[RobustRow]) -> str:
    never = sum(p.step_settling_s.never for p in points)
    runs = sum(p.step_settling_s.n for p in points)
    stable = all(_upper(p.step_final_error_deg) < UNSTABLE_ERROR_DEG for p in points)
    worst = max(p.step_final_error_deg.mean for p in points)
    same_way = all((p.step_overshoot_percent.mean - nominal.step_overshoot_percent.mean)
                   * (p.predicted_overshoot_percent - nominal.predicted_overshoot_percent) >= 0.0 for p in points)
    pm = [p.predicted_phase_margin_deg for p in points]
    if not stable:
        flown = "loses the reference"
    elif worst > HOLD_TOL_DEG:
        flown = f"stable, but a steady error of up to {worst:.0f} deg (the PD alone)"
    elif never:
        flown = f"stable, holds within {HOLD_TOL_DEG:g} deg; {runs - never} of {runs} runs settle (2 %)"
    else:
        flown = "stable and settles"
    flat = all(abs(p.predicted_overshoot_percent - nominal.predicted_overshoot_percent) < FLAT_OVERSHOOT_PERCENT
               and abs(p.step_overshoot_percent.mean - nominal.step_overshoot_percent.mean) < FLAT_OVERSHOOT_PERCENT
               for p in points)
    if flat:  # e.g. x_cp: it turns the banked fish but is not in the roll loop
        return f"{flown}; PM {min(pm):.0f}-{max(pm):.0f} deg; the roll loop does not depend on it (flown and linear)"
    return (f"{flown}; PM {min(pm):.0f}-{max(pm):.0f} deg; the linear model {'predicts' if same_way else 'misses'} "
            "the overshoot trend")
