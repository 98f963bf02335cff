"""The robustness figure (not a figure of the paper; the paper claims robustness and never varies a
parameter): each plant option at 0.7, 1 and 1.3 of its nominal value (groundstation.offline.report.robustness),
flown over the seeds (markers: mean and 95 % t-interval) beside the linear model's prediction (lines).
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes

from groundstation.offline.report.figstyle import save, title
from groundstation.offline.report.results import RobustnessResult, RobustPoint
from groundstation.offline.report.stats import Stat

COLOURS = {"kf_scale": "#1f77b4", "inertia_scale": "#ff7f0e", "kp_scale": "#2ca02c", "zb": "#d62728",
           "delay_scale": "#9467bd", "xcp_scale": "#8c564b"}
NEVER_Y = 0.97  # axes fraction where a flown value that never came (never settled) is marked


def _series(res: RobustnessResult, option: str) -> list[RobustPoint]:
    nominal = [p for p in res.points if p.option == ""]
    return sorted(nominal + [p for p in res.points if p.option == option], key=lambda p: p.relative)


def _flown(ax: Axes, x: np.ndarray, stats: list[Stat], colour: str, label: str | None) -> None:
    mean = np.array([s.mean for s in stats])
    err = np.array([s.half_width if math.isfinite(s.half_width) else 0.0 for s in stats])
    ok = np.isfinite(mean)
    ax.errorbar(x[ok], mean[ok], yerr=err[ok], fmt="o", color=colour, ms=4, capsize=2.5, label=label)
    for xi in x[~ok]:
        ax.plot([xi], [NEVER_Y], marker="x", color=colour, ms=7, transform=ax.get_xaxis_transform(), clip_on=False)


def _ticks() -> tuple[list[float], list[str]]:
    """The x ticks and what each says was varied: the factor, and for z_b the offset it stands for."""
    from groundstation.offline.report.robustness import FACTORS, change_text

    xs = [FACTORS[0], 1.0, FACTORS[1]]
    labels = [f"{change_text('kf_scale', x)}\n(z_b {change_text('zb', x)})" if x != 1.0 else "nominal" for x in xs]
    return xs, labels


def robustness(res: RobustnessResult, path: Path) -> Path:
    from groundstation.offline.report.robustness import OPTIONS, span_text

    fig, axes = plt.subplots(2, 3, figsize=(12.0, 7.4), layout="constrained")
    panels = (("phase margin, linear model (deg)", None, "phase_margin_deg"),
              ("step to 45°: overshoot (%)", "step_overshoot_percent", "overshoot_percent"),
              ("step to 45°: 2 % settling (s), over the seeds that settled", "step_settling_s", "settling_s"),
              ("step to 45°: final error (deg)", "step_final_error_deg", "final_error_deg"),
              ("sine (Eq. 12): RMS error (deg)", "sine_rms_error_deg", "sine_rms_error_deg"))
    offsets = np.linspace(-0.03, 0.03, len(OPTIONS))
    for ax, (label, flown, predicted) in zip(axes.flat, panels, strict=False):
        for off, option in zip(offsets, OPTIONS, strict=True):
            pts = _series(res, option)
            x = np.array([p.relative for p in pts])
            col = COLOURS[option]
            y = np.array([getattr(p.predicted, predicted) for p in pts], dtype=float)
            ax.plot(x, np.where(np.isfinite(y), y, np.nan), color=col, ls="--", lw=1.0)
            if flown is not None:
                _flown(ax, x + off, [getattr(p, flown) for p in pts], col, None)
            else:
                ax.plot(x, y, "o", color=col, ms=4)
        ax.set_title(label, fontsize=9)
        ax.set_xticks(*_ticks())
    fig.supxlabel("one plant parameter changed at a time: a factor of its nominal value (z_b: an absolute offset)",
                  fontsize=9)
    leg = axes.flat[-1]
    leg.axis("off")
    for option, name in OPTIONS.items():
        leg.plot([], [], "o-", color=COLOURS[option], label=name)
    leg.plot([], [], "k--", lw=1.0, label="linear model (sim.design): prediction")
    leg.errorbar([], [], yerr=[], fmt="o", color="k", capsize=2.5, label=f"flown, {res.seeds} seeds: mean ± 95 % CI")
    leg.plot([], [], "x", color="k", ms=7, label="flown: never settled (steady error > 2 %)")
    leg.legend(loc="upper left", frameon=False, fontsize=9)
    leg.text(0.0, 0.12, "one parameter at a time, the PD gains kept;\nstep on the holder (neutral), sine free "
             "(free_swimming);\nz_b: ±0.3 mm about each preset's own z_b", transform=leg.transAxes, fontsize=8,
             va="top")
    title(fig, None, f"Robustness of the Bode-designed PD: plant parameters {span_text('kf_scale')} (z_b "
                     f"{span_text('zb')}), flown vs the linear model")
    return save(fig, path)
