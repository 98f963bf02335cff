"""Medians over independent runs of a benchmark that starts its own processes (a dashboard, a browser): one run
is one sample of a noisy machine, so the figure is the median of several, each printed as it ends."""

from __future__ import annotations

import os
import statistics
from collections.abc import Callable


def median_of_runs(run_once: Callable[[], dict[str, float]], runs: int) -> dict[str, float]:
    """`runs` calls of `run_once`; every figure's median, and `runs`."""
    results = []
    for k in range(runs):
        r = run_once()
        results.append(r)
        shown = ", ".join(f"{key} {value:.3g}" for key, value in r.items())
        print(f"   run {k + 1}/{runs} (load {os.getloadavg()[0]:.1f}): {shown}", flush=True)
    out = {key: statistics.median(r[key] for r in results) for key in results[0]}
    out["runs"] = float(runs)
    return out
