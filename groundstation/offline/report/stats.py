"""Monte Carlo statistics of the paper report: a number over N seeds, and a time series over N seeds.

Why apart: every closed-loop experiment of the report (Fig. 2, 7, 10-15 and the robustness runs) is flown
over N seeds (the IMU's noise and bias draws, the pressure sensor's, the excitation's), so each summary
number is a sample, not a value. This module says how a sample is summarised and nothing else; it imports
nothing of the report.

- A number: `Stat` = mean, 95 % interval of the mean (Student's t with N - 1 degrees of freedom, mean +-
  t_{0.975, N-1} s / sqrt(N), s the sample standard deviation), the standard deviation and the per-seed
  values. Non-finite values (a step that never settled: inf) are not averaged: the mean and interval are
  over the finite ones and `n_finite` says how many there were; none finite gives NaN. Fewer than
  MIN_INTERVAL_N finite values give no interval (NaN; the report says "n too small"): from two values
  the t-interval is +- 12.7 standard errors, a number that says nothing but looks like a result.
- In summary.json a Stat named x becomes the keys x_mean, x_ci95 ([low, high]), x_sd, x_n, x_per_seed
  (`flatten_stat`); NaN and inf are written as null.
- A time series: `Band` = the mean over seeds at each sample and the 5-95 % percentile envelope of the
  runs (numpy's linear interpolation between order statistics), drawn as a line and a shaded band. The
  envelope says where the runs went, the t-interval of a summary number where their mean is.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import stats as sps

CONFIDENCE = 0.95
MIN_INTERVAL_N = 3  # finite values needed for an interval (module docstring)
ENVELOPE_PERCENTILES = (5.0, 95.0)
INTERVAL_TEXT = ("95 % t-interval of the mean over the seeds (Student's t, N - 1 degrees of freedom; "
                 "non-finite values, e.g. never settled, left out and counted; from fewer than "
                 f"{MIN_INTERVAL_N} values no interval: the mean alone, \"n too small\")")
BAND_TEXT = "mean over the seeds (line) and the 5-95 % percentile envelope of the runs (shaded)"


@dataclass(frozen=True)
class Stat:
    """One summary number over N seeds: mean, 95 % t-interval of the mean (lo, hi), sample standard
    deviation, the number of seeds and of finite values, and the per-seed values in seed order."""

    mean: float
    lo: float
    hi: float
    sd: float
    n: int
    n_finite: int
    values: tuple[float, ...]

    @property
    def half_width(self) -> float:
        """hi - mean (the interval is symmetric): the "+-" of the table; NaN without an interval."""
        return self.hi - self.mean

    @property
    def has_interval(self) -> bool:
        """Whether there is an interval (at least MIN_INTERVAL_N finite values)."""
        return math.isfinite(self.lo) and math.isfinite(self.hi)

    @property
    def never(self) -> int:
        """How many seeds had no finite value (e.g. never settled)."""
        return self.n - self.n_finite


def t_interval(values: Iterable[float], confidence: float = CONFIDENCE) -> Stat:
    """The Stat of a sample: mean and t-interval of the finite values (module docstring)."""
    vals = tuple(float(v) for v in values)
    fin = np.asarray([v for v in vals if math.isfinite(v)], dtype=float)
    n_fin = int(fin.size)
    if n_fin == 0:
        return Stat(math.nan, math.nan, math.nan, math.nan, len(vals), 0, vals)
    mean = float(np.mean(fin))
    sd = float(np.std(fin, ddof=1)) if n_fin > 1 else math.nan
    if n_fin < MIN_INTERVAL_N:
        return Stat(mean, math.nan, math.nan, sd, len(vals), n_fin, vals)
    half = float(sps.t.ppf(0.5 + 0.5 * confidence, n_fin - 1)) * sd / math.sqrt(n_fin)
    return Stat(mean, mean - half, mean + half, sd, len(vals), n_fin, vals)


def fraction(flags: Iterable[bool]) -> Stat:
    """A yes/no per seed as the Stat of 0/1 values: the mean is the fraction of seeds with yes."""
    return t_interval(1.0 if f else 0.0 for f in flags)


def _json_number(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def flatten_stat(name: str, s: Stat) -> dict[str, object]:
    """summary.json's keys of one Stat: name_mean, name_ci95 [lo, hi], name_sd, name_n, name_per_seed."""
    return {f"{name}_mean": _json_number(s.mean),
            f"{name}_ci95": [_json_number(s.lo), _json_number(s.hi)],
            f"{name}_sd": _json_number(s.sd),
            f"{name}_n": s.n,
            f"{name}_per_seed": [_json_number(v) for v in s.values]}


def ci95_keys(doc: object, prefix: str = "") -> list[str]:
    """Every key ending in _ci95 in a JSON document (dotted paths), e.g. to check a summary."""
    out: list[str] = []
    if isinstance(doc, dict):
        for k, v in doc.items():
            path = f"{prefix}.{k}" if prefix else str(k)
            if str(k).endswith("_ci95"):
                out.append(path)
            out.extend(ci95_keys(v, path))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out.extend(ci95_keys(v, f"{prefix}[{i}]"))
    return out


@dataclass(frozen=True)
class Band:
    """A time series over N seeds on one time grid: mean, 5-95 % envelope (lo, hi), N."""

    t: npt.NDArray[np.float64]
    mean: npt.NDArray[np.float64]
    lo: npt.NDArray[np.float64]
    hi: npt.NDArray[np.float64]
    n: int


def band(t: npt.ArrayLike, runs: Sequence[npt.ArrayLike], percentiles: tuple[float, float] = ENVELOPE_PERCENTILES
         ) -> Band:
    """The Band of runs sampled on the same grid t (runs of different lengths are cut to the shortest)."""
    if not runs:
        raise ValueError("a band needs at least one run")
    n = min(len(np.asarray(r)) for r in runs)
    t = np.asarray(t, dtype=float)[:n]
    stack = np.vstack([np.asarray(r, dtype=float)[:n] for r in runs])
    lo, hi = np.percentile(stack, percentiles, axis=0)
    return Band(t, np.mean(stack, axis=0), lo, hi, len(runs))
