"""Plant speed: simulated seconds per wall second at 1 kHz RK4 with flapping fins.

Driven like the vehicle loop drives it: step(u, n=5) between 200 Hz IMU samples, u changing at 50 Hz
(the flapping fins latch it at their stroke reversals, splitting those steps). Also the same on the
2-DoF holder (constraint applied after every step).
"""

from __future__ import annotations

import math
import statistics
import time

from sim.dynamics import Plant
from sim.params import neutral


def _realtime_factor(backend: str, sim_seconds: float, repeats: int, holder: bool = False) -> float:
    factors = []
    for _ in range(repeats):
        plant = Plant(neutral(), fin_mode="flapping", backend=backend,
                      holder=(1.0, 0.5, 0.5) if holder else None)
        n_calls = int(round(sim_seconds / (5 * plant.dt)))
        t0 = time.perf_counter()
        for i in range(n_calls):
            plant.step(0.3 * math.sin(0.05 * (i // 4)), 5)
        factors.append(plant.t / (time.perf_counter() - t0))
    return statistics.median(factors)


def run() -> dict[str, float]:
    """Median realtime factors over 5 repeats (compiled: 20 s of simulation each, free and on the
    holder; reference: 1 s)."""
    Plant(neutral()).step(0.0, 5)  # compile / load the numba cache outside the timing
    return {
        "plant_flapping_realtime_factor": _realtime_factor("numba", 20.0, 5),
        "plant_reference_realtime_factor": _realtime_factor("reference", 1.0, 5),
        "plant_holder_realtime_factor": _realtime_factor("numba", 20.0, 5, holder=True),
    }


if __name__ == "__main__":
    for name, value in run().items():
        print(f"{name}: {value:.1f}")
