"""PD roll-controller design by the Bode (loop-shaping) method on the identified plant (Eq. 10-11, Fig. 4).

The plant is G(s) = k / (s (s + a)) (Eq. 10; the paper identifies k = 21.001, a = 1.923, Eq. 11), the
controller C(s) = Kp + Kd s, and the loop L = C G (optionally with an input delay e^{-s tau}). Given a
phase margin (the paper uses 45 deg) and a gain-crossover frequency wc, the two conditions

    |L(j wc)| = 1,    arg L(j wc) = -180 deg + pm

fix Kp and Kd in closed form: the PD must add the phase theta = pm - 90 + atan(wc / a) + wc tau and the
gain wc |j wc + a| / k. A PD adds phase in [0, 90) only, which bounds the feasible wc from below (theta
>= 0, else the loop would need a lag: ValueError) and, with a delay, from above (theta < 90).

Default crossover: DEFAULT_WC = 4 rad/s. Reasons: (1) wc >= 2a so the D term, not the plant pole, sets
the phase near crossover (the Bode method of Fig. 4); (2) the delay margin pm / wc = 0.196 s exceeds half
a finbeat (1/6 s at 3 Hz, the latency of the finbeat-averaged torque of Eq. 9); (3) the 50 Hz control
rate is ~80 wc, so the zero-order hold costs only wc T / 2 = 2.3 deg; (4) with |u| <= 0.5 (Eq. 8) a
pi/2 roll step then overshoots ~21 % and settles (2 %) in ~2.2 s on the linear plant sampled at 50 Hz,
inside the <= 30 % / <= 4 s requirement with margin; a larger wc hardly speeds the saturated step up
while it raises the noise gain Kd and shrinks the delay margin.

The step metrics are those of the controller as implemented in sim/control.py: derivative on the
measured rate, u = Kp (r - phi) - Kd p, whose reference-to-roll transfer k Kp / (s^2 + (a + k Kd) s +
k Kp) has no zero (the loop L, hence the margins, is the same as for C in the error path). The
unity-feedback response T = L / (1 + L), with the zero of C, is reported as `overshoot_unity_percent`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import control as ct
import numpy as np
import numpy.typing as npt
from scipy.optimize import brentq

from sim import metrics
from sim.params import PAPER_A, PAPER_K

DEFAULT_PM_DEG = 45.0  # deg, the paper's phase margin (§III, "gamma = 45")
DEFAULT_WC = 4.0  # rad/s, see the module docstring
PADE_ORDER = 6  # order of the Pade approximant of the input delay in time-domain responses

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class PdDesign:
    """Result of `design_pd`: gains, achieved margins and step metrics (derivative on measurement)."""

    kp: float
    kd: float
    phase_margin_deg: float
    gain_margin_db: float  # +inf when the phase never reaches -180 deg (no delay)
    crossover_rad_s: float
    overshoot_percent: float
    settling_s: float  # 2 % band
    rise_s: float  # 10-90 %
    delay_s: float
    k: float
    a: float
    overshoot_unity_percent: float = float("nan")  # the same loop with D in the error path (T = L/(1+L))
    delay_margin_s: float = float("nan")  # pm / wc: extra input delay that brings the loop to instability

    def to_dict(self) -> dict[str, float]:
        return {key: float(value) for key, value in asdict(self).items()}


def plant_tf(k: float = PAPER_K, a: float = PAPER_A) -> ct.TransferFunction:
    """G(s) = k / (s (s + a)) of Eq. 10-11: roll angle per unit fin-amplitude input u."""
    return ct.tf([k], [1.0, a, 0.0])


def pd_tf(kp: float, kd: float) -> ct.TransferFunction:
    """C(s) = Kp + Kd s."""
    return ct.tf([kd, kp], [1.0])


def _delay_tf(delay: float) -> ct.TransferFunction:
    if delay <= 0.0:
        return ct.tf([1.0], [1.0])
    num, den = ct.pade(delay, PADE_ORDER)
    return ct.tf(num, den)


def loop_response(k: float, a: float, kp: float, kd: float, omega: npt.ArrayLike, delay: float = 0.0
                  ) -> npt.NDArray[np.complex128]:
    """L(j w) = (Kp + Kd j w) k / (j w (j w + a)) e^{-j w tau}, evaluated exactly (no Pade)."""
    s = 1j * np.asarray(omega, dtype=float)
    return (kp + kd * s) * k / (s * (s + a)) * np.exp(-s * delay)


def feasible_crossover(k: float = PAPER_K, a: float = PAPER_A, pm_deg: float = DEFAULT_PM_DEG,
                       delay: float = 0.0) -> tuple[float, float]:
    """(w_min, w_max) of crossover frequencies a PD can reach with this phase margin.

    The PD phase theta(w) = pm - 90 + atan(w / a) + w tau (deg) must lie in [0, 90); theta grows with w.
    """
    del k  # the phase conditions do not depend on the gain
    if not 0.0 < pm_deg < 180.0:
        raise ValueError(f"phase margin must be in (0, 180) deg, got {pm_deg}")

    def theta(w: float) -> float:
        return math.radians(pm_deg) - math.pi / 2 + math.atan(w / a) + w * delay

    hi_w = 1e6 if delay <= 0 else (math.pi + math.radians(180.0 - pm_deg)) / delay
    if theta(hi_w) <= 0.0:
        raise ValueError(f"no crossover frequency gives pm = {pm_deg} deg with a PD")
    w_min = 0.0 if theta(0.0) >= 0.0 else brentq(theta, 0.0, hi_w, xtol=1e-12)
    if delay <= 0.0:
        return w_min, math.inf
    w_max = brentq(lambda w: theta(w) - math.pi / 2, w_min, hi_w, xtol=1e-12)
    return w_min, w_max


def loop_margins(k: float, a: float, kp: float, kd: float, delay: float = 0.0) -> tuple[float, float, float]:
    """(phase margin deg, gain margin dB, gain-crossover rad/s) of L = C G e^{-s tau}.

    Without delay: `control.stability_margins` on the rational loop (gain margin +inf: the phase of a PD
    times Eq. 10 stays above -180 deg). With delay: exact frequency-domain evaluation, because the delay
    leaves |L| and hence the (unique, |L| is monotone) crossover unchanged and only subtracts w tau from the
    phase; the phase crossover (gain margin) is found by root-finding on the exact phase.
    """
    if delay <= 0.0:
        gm, pm, _sm, _wpc, wgc, _wms = ct.stability_margins(pd_tf(kp, kd) * plant_tf(k, a))
        gm_db = math.inf if not np.isfinite(gm) else 20.0 * math.log10(float(gm))
        return float(pm), gm_db, float(wgc)

    def mag_minus_one(w: float) -> float:
        return float(abs(loop_response(k, a, kp, kd, w)) - 1.0)

    wc = brentq(mag_minus_one, 1e-6, 1e6, xtol=1e-12)

    def phase(w: float) -> float:  # unwrapped: rational part in (-180, -90) deg plus -w tau
        rational = -math.pi / 2 - math.atan(w / a) + math.atan2(kd * w, kp)
        return rational - w * delay

    pm = math.degrees(phase(wc) + math.pi)
    hi = 1.0
    while phase(hi) > -math.pi:
        hi *= 2.0
    wpc = brentq(lambda w: phase(w) + math.pi, 1e-9, hi, xtol=1e-12)
    gm_db = -20.0 * math.log10(float(abs(loop_response(k, a, kp, kd, wpc))))
    return pm, gm_db, wc


def closed_loop_tf(k: float, a: float, kp: float, kd: float, delay: float = 0.0,
                   structure: str = "measurement") -> ct.TransferFunction:
    """Reference-to-roll transfer. structure="measurement": u = Kp (r - phi) - Kd p (sim/control.py);
    "error": u = C (r - phi), the textbook T = L / (1 + L) with the zero of C."""
    g = plant_tf(k, a) * _delay_tf(delay)
    if structure == "measurement":
        return ct.minreal(kp * ct.feedback(g, pd_tf(kp, kd)), verbose=False)
    if structure == "error":
        return ct.minreal(ct.feedback(pd_tf(kp, kd) * g, 1), verbose=False)
    raise ValueError(f"unknown structure {structure!r} (measurement | error)")


def step_response(k: float, a: float, kp: float, kd: float, t: npt.ArrayLike, delay: float = 0.0,
                  structure: str = "measurement") -> Array:
    """Unit roll step of the linear closed loop (no saturation) at times t (delay via Pade)."""
    t = np.asarray(t, dtype=float)
    resp = ct.step_response(closed_loop_tf(k, a, kp, kd, delay, structure), t)
    return np.asarray(resp.outputs, dtype=float).reshape(-1)


def step_metrics(t: npt.ArrayLike, y: npt.ArrayLike, final: float = 1.0, initial: float = 0.0,
                 band: float = 0.02) -> tuple[float, float, float]:
    """(overshoot %, settling time, 10-90 % rise time) of a step record from `initial` to `final`: the
    tuple view of sim.metrics.step_metrics (the one implementation; definitions there), kept for the
    tuning panel. Times as t gives them; ValueError for a step of zero size."""
    if final == initial:
        raise ValueError("step of zero size")
    m = metrics.step_metrics(t, y, final, initial=initial, band=band)
    return m.overshoot_percent, m.settling_s, m.rise_s


def design_pd(k: float = PAPER_K, a: float = PAPER_A, pm_deg: float = DEFAULT_PM_DEG,
              wc: float | None = None, delay: float = 0.0) -> PdDesign:
    """PD gains with phase margin `pm_deg` at crossover `wc` (default DEFAULT_WC) for k/(s(s+a)).

    Raises ValueError if the PD cannot deliver the requested margin at that crossover (see
    `feasible_crossover`) or the inputs are not finite/positive.
    """
    for name, value in (("k", k), ("a", a), ("pm_deg", pm_deg), ("delay", delay)):
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value}")
    if k <= 0.0 or a < 0.0 or delay < 0.0:
        raise ValueError(f"need k > 0, a >= 0, delay >= 0 (got k={k}, a={a}, delay={delay})")
    wc = DEFAULT_WC if wc is None else float(wc)
    if not (math.isfinite(wc) and wc > 0.0):
        raise ValueError(f"crossover frequency must be positive, got {wc}")
    w_min, w_max = feasible_crossover(k, a, pm_deg, delay)
    theta = math.radians(pm_deg) - math.pi / 2 + math.atan(wc / a) + wc * delay
    if theta < 0.0:
        raise ValueError(
            f"infeasible: pm = {pm_deg} deg at wc = {wc} rad/s needs phase lag from the controller; "
            f"a PD only adds lead, so wc must be >= {w_min:.4g} rad/s for this plant")
    if theta >= math.pi / 2:
        raise ValueError(
            f"infeasible: pm = {pm_deg} deg at wc = {wc} rad/s with delay {delay} s needs >= 90 deg of lead; "
            f"a PD gives less, so wc must be < {w_max:.4g} rad/s")
    gain = wc * math.hypot(wc, a) / k  # |C(j wc)| = 1 / |G(j wc)|
    kp = gain * math.cos(theta)
    kd = gain * math.sin(theta) / wc
    pm, gm_db, wc_got = loop_margins(k, a, kp, kd, delay)
    t = np.linspace(0.0, max(20.0, 40.0 / wc), 8001)
    os_, ts, tr = step_metrics(t, step_response(k, a, kp, kd, t, delay))
    os_unity, _, _ = step_metrics(t, step_response(k, a, kp, kd, t, delay, structure="error"))
    return PdDesign(kp=kp, kd=kd, phase_margin_deg=pm, gain_margin_db=gm_db, crossover_rad_s=wc_got,
                    overshoot_percent=os_, settling_s=ts, rise_s=tr, delay_s=delay, k=k, a=a,
                    overshoot_unity_percent=os_unity, delay_margin_s=math.radians(pm) / wc_got)


def integral_gain(kp: float, wc: float, ratio: float = 0.1) -> float:
    """Ki that puts the PI zero a decade (ratio) below crossover: costs ~atan(ratio) = 5.7 deg of margin.

    Beyond the paper (PD only): used for the bottom-heavy preset, whose restoring torque (Eq. 4) a PD
    can only balance with a steady error.
    """
    return kp * wc * ratio


def bode_data(k: float, a: float, kp: float, kd: float, omega: npt.ArrayLike, delay: float = 0.0
              ) -> dict[str, list[float]]:
    """Magnitudes (dB) and phases (deg, unwrapped) of plant, controller, open loop, closed loop (Fig. 4).

    "closed" is the reference-to-roll response of the implemented controller (derivative on
    measurement), "complementary" T = L / (1 + L) and "sensitivity" S = 1 / (1 + L). Evaluated exactly.
    """
    w = np.asarray(omega, dtype=float)
    s = 1j * w
    plant = k / (s * (s + a)) * np.exp(-s * delay)
    ctrl = kp + kd * s
    loop = ctrl * plant
    closed = kp * plant / (1.0 + loop)
    comp = loop / (1.0 + loop)
    sens = 1.0 / (1.0 + loop)
    out: dict[str, list[float]] = {"omega": w.tolist()}
    for name, h in (("plant", plant), ("controller", ctrl), ("open_loop", loop), ("closed_loop", closed),
                    ("complementary", comp), ("sensitivity", sens)):
        out[f"{name}_mag_db"] = (20.0 * np.log10(np.abs(h))).tolist()
        out[f"{name}_phase_deg"] = np.degrees(np.unwrap(np.angle(h))).tolist()
    return out
