"""The closed-loop identification's record and its fit (groundstation.ground.tune's Tuner runs the excitation).

Timestamps are vehicle time (State.t), so a simulator run faster than real time gives the same record; the
fit (sim.closed_loop_id.fit_record, Eq. 10) reads the excitation each State reports (u_exc) and the input the
fins applied, so a record whose excitation backed off part way identifies the same plant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from groundstation.infra import protocol
from sim.closed_loop_id import Identification, fit_record


def check_identify(sigma: float, duration: float, roll_ref: float) -> None:
    """ValueError for an identification the tuner refuses to start (nothing is sent)."""
    if not 0.0 < sigma <= 0.5:
        raise ValueError("sigma must be in (0, 0.5]")
    if not duration > 0.0:
        raise ValueError("duration must be positive")
    if not abs(roll_ref) <= math.radians(30.0):
        raise ValueError("roll_ref of the identification hold must be within +-30 deg")


@dataclass
class Excitation:
    """One identification run: what was asked (sigma, times, limit), the State record and how it ended."""

    sigma: float  # requested
    sigma_now: float  # the smallest the record used (the requested one unless the excitation backed off)
    settle_s: float
    duration: float
    max_roll: float
    record: list[protocol.State] = field(default_factory=list)
    t_rec: float = 0.0  # vehicle time the record starts counting (after the settle time) ...
    t_end: float = 0.0  # ... and ends
    reason: str = ""  # why it stopped early ("" it ran to t_end)
    finished: bool = False

    def fit(self, beat_hz: float) -> Identification:
        """The plant fitted to the roll-hold States between t_rec and t_end."""
        data = [m for m in self.record if self.t_rec <= m.t <= self.t_end and m.mode == "roll_hold"]
        cols = np.array([(m.t, m.p, m.u, m.u_exc, *applied_amplitudes(m)) for m in data], dtype=float).reshape(-1, 6)
        rolls = [abs(m.true_roll if m.true_roll is not None else m.roll) for m in data] or [0.0]
        return fit_record(*cols.T, beat_hz=beat_hz, sigma=self.sigma_now, max_roll_deg=math.degrees(max(rolls)))


def applied_amplitudes(m: protocol.State) -> tuple[float, float]:
    """The differential amplitudes of the input the fins applied: from State.u_applied when the vehicle
    reports it (amplitudes (0.5 +- u), Eq. 8), else the reported amplitudes (the fit reads u back)."""
    if m.u_applied is not None:
        return 0.5 + m.u_applied, 0.5 - m.u_applied
    return m.amp_l, m.amp_r

