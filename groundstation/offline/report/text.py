"""How the paper report writes a number for a reader: one rule for every table cell and figure label.

Why a module of its own: summary.md, the dashboard's table and the figures' labels show the same Monte
Carlo numbers (groundstation.offline.report.stats.Stat), and a reader should meet one format everywhere:
- a mean with its 95 % interval is "mean ± half-width": the half-width to two significant digits when its
  leading digits are below 355, else to one (the Particle Data Group's rule), the mean to the same decimal
  place, so that no digit is shown that the interval does not support ("21.03 ± 0.12", "95.0 ± 0.5");
- an interval of zero width (every seed gave the same value) is the value and "(all N seeds)";
- no interval (fewer than stats.MIN_INTERVAL_N finite values) is the mean to `nd` significant digits and
  "(n too small: k of N seeds gave a value)" ("(n = 2 too small)" when every seed did), never a
  t-interval from two seeds;
- seeds with no finite value (never settled, never converged) are counted: "(2 of 5 never)", "never
  (all 5 seeds)";
- a range of two means (e.g. the lowest and the deepest depth) is "lo-hi unit (± h)", both ends to the
  decimal place of the wider half-width, h that half-width;
- a plain number (no seeds) has `nd` significant digits in fixed notation, never "4.39e-06".
"""

from __future__ import annotations

import math

from groundstation.offline.report.stats import Stat

NEVER = "never"


def half_decimals(half: float) -> int:
    """Decimal places of a half-width (and of its mean) by the rule above; negative: round to tens etc."""
    exp = math.floor(math.log10(half))
    lead = half / 10.0**exp  # in [1, 10)
    digits = 2 if lead < 3.55 else 1
    if digits == 1 and round(lead) >= 10:  # 0.96 -> "1.0": one decade up, two digits
        exp, digits = exp + 1, 2
    return digits - 1 - exp


def fixed(x: float, decimals: int) -> str:
    """x rounded to `decimals` places (negative: to tens, hundreds), without a minus sign on a zero."""
    if decimals >= 0:
        out = f"{x:.{decimals}f}"
    else:
        out = f"{round(x, decimals):.0f}"
    return out[1:] if out.startswith("-") and float(out) == 0.0 else out


def plain(x: float, nd: int = 3, unit: str = "") -> str:
    """A number without an interval: `nd` significant digits, fixed notation (trailing zeros dropped)."""
    if not math.isfinite(x):
        return NEVER
    if x == 0.0:
        return f"0{unit}"
    decimals = max(0, nd - 1 - math.floor(math.log10(abs(x))))
    out = fixed(x, decimals)
    if "." in out:
        out = out.rstrip("0").rstrip(".")
    return out + unit


def mean_pm(mean: float, half: float, nd: int = 3, unit: str = "") -> str:
    """"mean ± half unit" by the rule above; half NaN: the mean alone (nd significant digits)."""
    if not math.isfinite(half) or half <= 0.0:
        return plain(mean, nd, unit)
    dec = half_decimals(half)
    return f"{fixed(mean, dec)} ± {fixed(half, dec)}{unit}"


def _seeds(n: int, noun: str = "seed") -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def stat(s: Stat, nd: int = 3, unit: str = "", scale: float = 1.0, noun: str = "seed") -> str:
    """A Stat for the table: mean ± half-width, or why there is no interval; nevers counted. `noun` is
    what the values are of (a Stat pooled over two experiments' runs: "run")."""
    if s.n_finite == 0:
        return NEVER if s.n <= 1 else f"{NEVER} (all {_seeds(s.n, noun)})"
    mean = s.mean * scale
    if not s.has_interval:
        if s.n_finite == s.n:  # the run has too few seeds for any interval
            return f"{plain(mean, nd, unit)} (n = {s.n} too small)"
        return f"{plain(mean, nd, unit)} (n too small: {s.n_finite} of {_seeds(s.n, noun)} gave a value)"
    half = s.half_width * abs(scale)
    if half == 0.0:
        out = f"{plain(mean, nd, unit)} (all {_seeds(s.n_finite, noun)})"
    else:
        out = mean_pm(mean, half, nd, unit)
    if s.never:
        out += f" ({s.never} of {s.n} never)"
    return out


def _span(a: str, b: str) -> str:
    return f"{a} to {b}" if a.startswith("-") or b.startswith("-") else f"{a}-{b}"


def value_range(lo: Stat, hi: Stat, nd: int = 3, unit: str = "", scale: float = 1.0) -> str:
    """Two means as "lo-hi unit (± h)" (h the wider half-width, both ends to its decimal place; "lo to hi"
    when an end is negative)."""
    if lo.n_finite == 0 or hi.n_finite == 0:
        return NEVER
    a, b = lo.mean * scale, hi.mean * scale
    if not (lo.has_interval and hi.has_interval):
        return f"{_span(plain(a, nd), plain(b, nd))}{unit} (n too small for an interval)"
    half = max(lo.half_width, hi.half_width) * abs(scale)
    if half == 0.0:
        return f"{_span(plain(a, nd), plain(b, nd))}{unit} (all {_seeds(lo.n_finite)})"
    dec = half_decimals(half)
    return f"{_span(fixed(a, dec), fixed(b, dec))}{unit} (± {fixed(half, dec)})"


def signed(x: float, decimals: int = 1, unit: str = "") -> str:
    """A change with its sign ("+0.3 mm", "-0.3 mm"); zero without one."""
    out = fixed(x, decimals)
    return (out if out.startswith("-") or float(out) == 0.0 else "+" + out) + unit
