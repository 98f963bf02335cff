"""`python -m sim.warmup`: compile the numba kernels once (sim._jitcache keeps their cache honest).

A process that finds them in numba's cache flies its first ticks as Python while they load (sim._jit);
without the cache the first compiled call compiles (tens of seconds), which is what `warm` does here."""

from __future__ import annotations

import time

import numpy as np


def warm() -> float:
    """Compile (or load from the cache) the kernels a vehicle run needs, once: the whole vehicle loop, the
    batch loop and the estimator. Why: a first run on a fresh checkout spends tens of seconds compiling,
    which a user would see as a dashboard that does not start and a test as a start-up timeout; `make`
    (after installing) and the test session (before its first test) pay it here instead. Returns seconds."""
    from sim import _jit
    from sim.batch import VehicleBatch
    from sim.estimator import estimate
    from sim.vehicle import Vehicle

    t0 = time.perf_counter()
    _jit.load()  # compiled from here on: the runs below compile what the cache lacks
    Vehicle().advance(0.05)
    VehicleBatch([Vehicle(), Vehicle()]).advance(0.05)
    estimate(np.zeros((4, 3)), np.tile([0.0, 0.0, -9.81], (4, 1)), 200.0)
    return time.perf_counter() - t0


if __name__ == "__main__":
    print(f"numba kernels ready in {warm():.1f} s")
