"""An independent check of loop margins (brute force, numpy only), shared by the design tests."""

from __future__ import annotations

import math

import numpy as np


def independent_margin(k: float, a: float, kp: float, kd: float, delay: float = 0.0) -> tuple[float, float]:
    """(pm deg, wc) by brute force: dense log grid for |L| = 1, then bisection, phase by numpy."""

    def mag(w: float) -> float:
        s = 1j * w
        return abs((kp + kd * s) * k / (s * (s + a)))

    w = np.logspace(-3, 4, 200001)
    s = 1j * w
    m = np.abs((kp + kd * s) * k / (s * (s + a)))
    i = int(np.nonzero(m < 1.0)[0][0])
    lo, hi = w[i - 1], w[i]
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mag(mid) > 1.0 else (lo, mid)
    wc = 0.5 * (lo + hi)
    s = 1j * wc
    loop = (kp + kd * s) * k / (s * (s + a)) * np.exp(-s * delay)
    phase = math.degrees(math.atan2(loop.imag, loop.real))  # in (-180, 180]
    pm = 180.0 + phase if phase <= 0 else phase - 180.0
    return pm, wc
