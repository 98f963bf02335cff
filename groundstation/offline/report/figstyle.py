"""The look shared by every figure of the paper report (matplotlib, Agg), and the Monte Carlo band.

Conventions: angles in degrees on every axis, time in s, titles name the paper figure, the start-up
calibration (t < 1 s) is shaded, references are dashed grey, truth green and the onboard estimate black
(the paper's Fig. 11 colours). Over N seeds a time series is drawn as its mean (line) and the 5-95 %
envelope of the runs (shaded, groundstation.offline.report.stats.band); the caption line under each title says
so. Importing this module selects matplotlib's Agg backend.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import numpy.typing as npt  # noqa: E402
from matplotlib.artist import Artist  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.typing import ColorType  # noqa: E402

from groundstation.offline.report.results import Columns  # noqa: E402
from groundstation.offline.report.stats import band  # noqa: E402

DPI = 120
STYLE = {
    "figure.dpi": DPI, "savefig.dpi": DPI, "font.size": 9, "axes.titlesize": 9.5, "axes.labelsize": 9,
    "legend.fontsize": 8, "axes.grid": True, "grid.alpha": 0.3, "axes.spines.top": False,
    "axes.spines.right": False, "legend.framealpha": 0.85, "lines.linewidth": 1.4,
}
C = {"ref": "0.45", "true": "#2ca02c", "est": "black", "pd": "#1f77b4", "ff": "#d62728", "model": "#ff7f0e",
     "meas": "#1f77b4", "gyro": "#9467bd", "accel": "#8c564b", "vqf": "#17becf", "neutral": "#1f77b4",
     "bottom_heavy": "#d62728", "paper": "#ff7f0e", "default": "#1f77b4", "cal": "0.92", "contact": "#d62728",
     "depth_hold": "#1f77b4", "imu_trim": "#d62728"}
CALIBRATION_S = 1.0
BAND_ALPHA = 0.18


def series_colours(n: int) -> list[ColorType]:
    return [plt.cm.viridis(x) for x in np.linspace(0.0, 0.85, n)]


def deg(x: npt.ArrayLike) -> np.ndarray:
    return np.degrees(np.asarray(x, dtype=float))


def shade_calibration(ax: Axes, label: bool = False) -> None:
    ax.axvspan(0.0, CALIBRATION_S, color=C["cal"], zorder=0, label="calibration" if label else None)


def save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=DPI, bbox_inches="tight")  # nothing clipped, whatever a title's length
    plt.close(fig)
    return path


def legend_below(fig: Figure, axes: Sequence[Axes], ncol: int = 4) -> None:
    """One legend for several panels, below them, so that no curve is hidden behind it."""
    seen: dict[str, Artist] = {}
    for ax in axes:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if not label.startswith("_"):
                seen.setdefault(label, h)
    fig.legend(list(seen.values()), list(seen), loc="outside lower center", ncol=ncol, frameon=False)


def title(fig: Figure, n: int | None, text: str, seeds: int | None = None) -> None:
    """Bold title naming the paper figure; with seeds, a second line saying how the bands are drawn."""
    head = f"Fig. {n} (simulated): {text}" if n is not None else f"{text} (simulated; not a figure of the paper)"
    if seeds is not None and seeds > 1:
        head += f"\n{seeds} seeds: line = mean, shaded = 5-95 % envelope of the runs"
    fig.suptitle(head, fontsize=10.5, fontweight="bold")


def draw_band(ax: Axes, runs: Sequence[Columns], key: str, colour: ColorType, label: str | None = None,
              transform: Callable[[np.ndarray], np.ndarray] = deg, ls: str = "-", lw: float = 1.4,
              fill: bool = True) -> None:
    """Mean line and 5-95 % envelope of column `key` over the runs (all on the first run's time grid)."""
    t = runs[0]["t"]
    b = band(t, [transform(np.asarray(r[key])) for r in runs])
    if fill and b.n > 1:
        ax.fill_between(b.t, b.lo, b.hi, color=colour, alpha=BAND_ALPHA, lw=0)
    ax.plot(b.t, b.mean, color=colour, ls=ls, lw=lw, label=label)


def unwrap_deg(x: np.ndarray) -> np.ndarray:
    return deg(np.unwrap(np.asarray(x, dtype=float)))


def ci_text(mean: float, half: float, nd: int = 3, unit: str = "") -> str:
    """"m ± h unit" by the report's one rule (groundstation.offline.report.text.mean_pm; h NaN: the mean alone)."""
    from groundstation.offline.report.text import mean_pm

    return mean_pm(mean, half, nd, unit)
