"""Step-response metrics: overshoot, settling time, rise time, final error (pure numpy, no I/O).

Why one module: the Bode design (sim/design.py, the linear step of Fig. 4), the closed-loop scenarios
(sim/experiments/scenarios.py, the roll steps of Fig. 10-11) and the paper report (the yaw tries of Fig. 13 and the
estimator's convergence time of Fig. 7) all ask "when did the record enter its band for good?".
`settling_time` is the one answer and `step_metrics` builds on it, so they cannot disagree.

Definitions:
- overshoot (%): max(0, max z - 1) * 100 with z = (y - initial) / (target - initial);
- settling: the first sample after the last one outside +-band * |target - initial| around target;
  inf if the record ends outside; if it is never outside, the start of the record;
- rise: 10-90 %, from the first sample with z >= 0.1 to the first with z >= 0.9 (inf if never);
- final error: |mean of the last `final_window` samples - target|;
- a step smaller than ZERO_STEP (a "hold still" reference such as phi_ref = 0) has no overshoot,
  settling or rise to speak of: they are 0, and max_deviation says how far the record strayed.

Two choices a reader might expect the other way:
- the band test is |y - target| > band * |span|, not the normalised |z - 1| > band (the same comparison
  up to the last bit of rounding, and defined for a zero step);
- a step smaller than ZERO_STEP (1e-6, in y's units) is a zero step; sim/design.py's wrapper raises
  ValueError for a step of exactly 0 and measures any other step here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

ZERO_STEP = 1e-6  # |target - initial| below this is a zero step (units of y)
FINAL_WINDOW = 25  # samples averaged for the final error (0.5 s at the 50 Hz control rate)


@dataclass(frozen=True)
class StepMetrics:
    """One step record, measured. Times in the units of t, counted from the step (t0) if one was given;
    errors in the units of y."""

    overshoot_percent: float
    settling_s: float
    rise_s: float
    final_error: float
    max_deviation: float
    zero_step: bool

    def as_deg_dict(self) -> dict[str, float]:
        """The metrics of a roll step with y in rad, errors in degrees (sim.experiments.scenarios' ScenarioResult
        keys): final_error_deg, overshoot_percent, settling_s, rise_s, and max_deviation_deg for a
        zero step only."""
        out = {"final_error_deg": math.degrees(self.final_error), "overshoot_percent": self.overshoot_percent,
               "settling_s": self.settling_s, "rise_s": self.rise_s}
        if self.zero_step:
            out["max_deviation_deg"] = math.degrees(self.max_deviation)
        return out


def settling_time(t: npt.ArrayLike, outside: npt.ArrayLike, never: float | None = None) -> float:
    """Time of the first sample after the last one where `outside` holds (the record stays inside its
    band from then on); inf if the record ends outside; `never` (default t[0]) if it never was outside."""
    t = np.asarray(t, dtype=float)
    idx = np.nonzero(np.asarray(outside, dtype=bool))[0]
    if idx.size == 0:
        return float(t[0]) if never is None else float(never)
    if idx[-1] == t.size - 1:
        return math.inf
    return float(t[idx[-1] + 1])


def step_metrics(t: npt.ArrayLike, y: npt.ArrayLike, target: float = 1.0, t0: float | None = None, *,
                 initial: float | None = None, band: float = 0.02,
                 final_window: int = FINAL_WINDOW) -> StepMetrics:
    """Overshoot, `band` settling time, 10-90 % rise time and final error of a step of y towards target.

    t0: the time of the step; samples before it are dropped and the times returned count from it.
    None: the record is the step, its times are returned as they are. initial: the value stepped from;
    None: y at the first sample kept.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t0 is not None:
        sel = t >= t0
        t, y = t[sel] - t0, y[sel]
    y0 = float(y[0]) if initial is None else float(initial)
    span = target - y0
    final_error = abs(float(np.mean(y[-final_window:])) - target)
    max_deviation = float(np.max(np.abs(y - target)))
    if abs(span) < ZERO_STEP:
        return StepMetrics(0.0, 0.0, 0.0, final_error, max_deviation, zero_step=True)
    z = (y - y0) / span
    overshoot = max(0.0, float(np.max(z)) - 1.0) * 100.0
    settling = settling_time(t, np.abs(y - target) > band * abs(span))
    above10, above90 = np.nonzero(z >= 0.1)[0], np.nonzero(z >= 0.9)[0]
    rise = float(t[above90[0]] - t[above10[0]]) if above10.size and above90.size else math.inf
    return StepMetrics(overshoot, settling, rise, final_error, max_deviation, zero_step=False)


def step_metrics_deg(t: npt.ArrayLike, y: npt.ArrayLike, target: float, t0: float | None = None,
                     band: float = 0.02) -> dict[str, float]:
    """`step_metrics` of a roll record in rad, as the dict a ScenarioResult holds (errors in degrees)."""
    return step_metrics(t, y, target, t0, band=band).as_deg_dict()
