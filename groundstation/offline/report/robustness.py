"""Robustness of the paper's design, tested: the plant off by +-30 %, flown, and the linear model's answer.

The paper claims robustness (the abstract: "robustness to noise and parameters uncertainties"; §IV: the
PD "effective, even in the presence of external disturbances") but never varies a parameter. Here the
physical fish changes under the flight software, which keeps the gains designed for the nominal fish
(Fig. 4): one option at a time (sim.experiments.scenarios.PLANT_OPTIONS, sim.experiments.scenarios.perturb) at 0.7
and 1.3 of its nominal value:

- k_f (kf_scale), the roll authority of Eq. 9; J = Ixx + m44 (inertia_scale), the roll inertia of Eq. 4;
  k_p (kp_scale), the roll damping of Eq. 4; x_cp (xcp_scale), the fins' lever ahead of the CG (it turns
  the banked fish, Fig. 12; the linear roll model does not contain it);
- the fins' input delay (delay_scale): the latch's mean delay 1 / (4 f), changed through the beat
  frequency with the lift coefficient rescaled so that every finbeat-mean force stays (sim.experiments.scenarios.perturb
  says why not a pure delay);
- z_b (zb): nominal + (factor - 1) x ZB_SPAN, i.e. +-0.3 mm (30 % of the bottom-heavy preset's 1 mm): the
  nominal z_b of the holder runs is 0, of which +-30 % is nothing.

Flown through the sweep (groundstation.offline.sweep: a SweepSpec per option and experiment, its plan and run_chunk,
on the same workers as the rest of the report), over the report's seeds: the roll step to pi/4 on the
holder (Fig. 11: overshoot, 2 % settling, final error) and the sine of Eq. 12 swimming freely (Fig. 14:
RMS error, contact). The nominal point is the report's own Fig. 11 / Fig. 14 runs (the same runs).

Predicted by the linear model of Eq. 10 with the restoring term of Eq. 5, G(s) = k / (s^2 + a s + w_n^2),
w_n^2 = rho V g z_b / J, and the fins' delay e^{-s tau}: k = k_id kf / J, a = a_id kp / J (k_id, a_id the
identified plant the PDs were designed on), tau = DEFAULT_DELAY_S x delay. Phase margin: sim.design
(loop_margins) for w_n^2 = 0, the same exact frequency-domain evaluation with the w_n^2 term otherwise.
Step: sim.design's time response (python-control, Pade delay) of the implemented loop (derivative on the
measurement), linear, so without the |u| <= 0.5 saturation. Sine: the exact closed-loop response at 0.2 Hz,
RMS error |1 - T(j w)| A / sqrt(2) in steady state. The step's plant is the holder's (z_b = 0 + dz), the
sine's the free-swimming fish's (z_b = 0.1 mm + dz).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from groundstation.offline.report.results import Prediction, RobustnessResult, RobustPoint, RollRun, SineRun
from groundstation.offline.report.runner import Job
from groundstation.offline.report.stats import t_interval
from groundstation.offline.report.trials import FREE_PRESET, HOLDER_PRESET, SINE_OPTS

if TYPE_CHECKING:
    from groundstation.offline.sweep import SweepSpec

OPTIONS: dict[str, str] = {"kf_scale": "k_f", "inertia_scale": "J = Ixx + m44", "kp_scale": "k_p",
                           "zb": "z_b", "delay_scale": "fin delay", "xcp_scale": "x_cp"}
SYMBOLS: dict[str, str] = {"kf_scale": "k_f", "inertia_scale": "J", "kp_scale": "k_p", "zb": "z_b",
                           "delay_scale": "delay", "xcp_scale": "x_cp"}  # short names for labels
FACTORS = (0.7, 1.3)
ZB_SPAN = 1.0e-3  # m: zb = nominal + (factor - 1) * ZB_SPAN (module docstring)
STEP_TARGET = math.pi / 4
RUNS_PER_JOB_S = 300.0  # simulated seconds per job (load balance over the workers)


def _nominal_zb(preset: str) -> float:
    from sim.params import PRESETS

    return float(PRESETS[preset]().z_b)


def option_value(option: str, factor: float, preset: str) -> float:
    """The scenario option's value for a factor: the factor itself, or for zb the offset position (m)."""
    if option == "zb":
        return _nominal_zb(preset) + (factor - 1.0) * ZB_SPAN
    return factor


def change_text(option: str, relative: float) -> str:
    """What was varied, as it was varied: a factor ("×0.7") or, for z_b, the offset ("-0.3 mm");
    the nominal plant ("" or "nominal") is "nominal"."""
    from groundstation.offline.report.text import signed

    if option in ("", "nominal"):
        return "nominal"
    if option == "zb":
        return signed((relative - 1.0) * ZB_SPAN * 1e3, 1, " mm")
    return f"×{relative:.2g}"


def change_label(option: str, relative: float) -> str:
    """change_text with the parameter's symbol: "k_f ×0.7", "z_b -0.3 mm", "nominal"."""
    change = change_text(option, relative)
    return change if change == "nominal" else f"{SYMBOLS[option]} {change}"


def span_text(option: str) -> str:
    """The range an option is varied over: "± 30 %", for z_b "± 0.3 mm"."""
    from groundstation.offline.report.text import plain

    half = max(abs(f - 1.0) for f in FACTORS)
    return f"± {plain(half * ZB_SPAN * 1e3)} mm" if option == "zb" else f"± {plain(100 * half)} %"


def specs(roll_step_s: float, sine_s: float, gains: Mapping[str, float], n_seeds: int) -> list[SweepSpec]:
    """Every sweep of the section: per option, the roll step (holder) and the sine (free swimming)."""
    from groundstation.offline.sweep import SweepSpec

    out = []
    for option in OPTIONS:
        step_values = tuple(option_value(option, f, HOLDER_PRESET) for f in FACTORS)
        sine_values = tuple(option_value(option, f, FREE_PRESET) for f in FACTORS)
        out.append(SweepSpec("roll-step", roll_step_s, ((option, step_values),), n_seeds, 0, dict(gains),
                             {"target": STEP_TARGET, "preset": HOLDER_PRESET}))
        out.append(SweepSpec("roll-sine", sine_s, ((option, sine_values),), n_seeds, 0,
                             {**gains, "ROLL_FF": 0.0}, dict(SINE_OPTS)))
    return out


def jobs(roll_step_s: float, sine_s: float, gains: Mapping[str, float], n_seeds: int) -> list[Job]:
    """The sweeps as jobs for groundstation.offline.report.runner: groundstation.offline.sweep.run_chunk on chunks of
    runs."""
    from groundstation.offline import sweep

    out: list[Job] = []
    for spec in specs(roll_step_s, sine_s, gains, n_seeds):
        tasks = sweep.plan(spec)
        assert spec.duration is not None  # specs() gives each its experiment's duration
        size = max(1, int(RUNS_PER_JOB_S // float(spec.duration)))
        name = spec.grid_names[0]
        for i in range(0, len(tasks), size):
            out.append((f"robust_{spec.scenario}_{name}#{i // size}", sweep.run_chunk, (spec, tasks[i:i + size])))
    return out


# -- the linear model ------------------------------------------------------------------------------
def phase_margin(k: float, a: float, wn2: float, kp: float, kd: float, delay: float) -> float:
    """Phase margin (deg) of (Kp + Kd s) k e^{-s tau} / (s^2 + a s + w_n^2): sim.design.loop_margins for
    w_n^2 = 0; otherwise the exact phase at the highest gain crossover (|L| = 1)."""
    from scipy.optimize import brentq

    from sim.design import loop_margins

    if wn2 == 0.0:
        return float(loop_margins(k, a, kp, kd, delay)[0])

    def mag(w: float) -> float:
        s = 1j * w
        return float(abs((kp + kd * s) * k / (s * s + a * s + wn2))) - 1.0

    grid = np.logspace(-3, 3, 2000)
    m = np.array([mag(w) for w in grid])
    idx = np.nonzero((m[:-1] >= 0.0) & (m[1:] < 0.0))[0]
    if idx.size == 0:
        return math.inf  # |L| < 1 everywhere: no crossover
    wc = brentq(mag, grid[idx[-1]], grid[idx[-1] + 1], xtol=1e-12)
    phase = math.atan2(kd * wc, kp) - math.atan2(a * wc, wn2 - wc * wc) - wc * delay
    return math.degrees(phase + math.pi)


def closed_loop_response(k: float, a: float, wn2: float, kp: float, kd: float, delay: float, w: float) -> complex:
    """T(j w) of the implemented loop, u = Kp (r - phi) - Kd p: k Kp e^{-s tau} / (s^2 + a s + w_n^2 +
    k (Kp + Kd s) e^{-s tau}), exact."""
    s = 1j * w
    d = np.exp(-s * delay)
    return complex(k * kp * d / (s * s + a * s + wn2 + k * (kp + kd * s) * d))


def predict(k: float, a: float, wn2_step: float, wn2_sine: float, kp: float, kd: float, delay: float,
            step_s: float) -> Prediction:
    """The linear model's phase margin, step (to STEP_TARGET over step_s) and sine RMS error (Eq. 12)."""
    import control as ct

    from groundstation.offline.report.results import PAPER
    from sim.design import PADE_ORDER, pd_tf
    from sim.metrics import step_metrics

    g = ct.tf([k], [1.0, a, wn2_step])
    if delay > 0.0:
        g = g * ct.tf(*ct.pade(delay, PADE_ORDER))
    t = np.arange(0.0, step_s, 0.02)
    y = STEP_TARGET * np.asarray(ct.step_response(kp * ct.feedback(g, pd_tf(kp, kd)), t).outputs).reshape(-1)
    m = step_metrics(t, y, STEP_TARGET, initial=0.0)
    w = 2.0 * math.pi * PAPER.sine_freq_hz
    rms = abs(1.0 - closed_loop_response(k, a, wn2_sine, kp, kd, delay, w)) * PAPER.sine_amp_rad / math.sqrt(2.0)
    return Prediction(k=k, a=a, wn2=wn2_step, delay_s=delay,
                      phase_margin_deg=phase_margin(k, a, wn2_step, kp, kd, delay),
                      overshoot_percent=m.overshoot_percent, settling_s=m.settling_s,
                      final_error_deg=math.degrees(m.final_error), sine_rms_error_deg=math.degrees(rms))


def predict_for(option: str, value: float, k0: float, a0: float, kp: float, kd: float, step_s: float) -> Prediction:
    """predict() for the plant with one option at `value` (option "" is the nominal plant)."""
    from sim.control import DEFAULT_DELAY_S
    from sim.params import PRESETS

    fish = PRESETS[HOLDER_PRESET]()
    rho_v_g = fish.rho * fish.volume * fish.g
    j = fish.roll_inertia
    k, a, tau = k0, a0, DEFAULT_DELAY_S
    zb_step, zb_sine = _nominal_zb(HOLDER_PRESET), _nominal_zb(FREE_PRESET)
    if option == "kf_scale":
        k = k0 * value
    elif option == "inertia_scale":
        k, a, j = k0 / value, a0 / value, j * value
    elif option == "kp_scale":
        a = a0 * value
    elif option == "delay_scale":
        tau = DEFAULT_DELAY_S * value
    elif option == "zb":
        dz = value - zb_step
        zb_step, zb_sine = value, zb_sine + dz
    return predict(k, a, rho_v_g * zb_step / j, rho_v_g * zb_sine / j, kp, kd, tau, step_s)


# -- assembling the section --------------------------------------------------------------------------
def _relative(option: str, value: float, preset: str) -> float:
    return 1.0 + (value - _nominal_zb(preset)) / ZB_SPAN if option == "zb" else value


def _number(row: Mapping[str, object], key: str) -> float:
    """A sweep row's number (a metric, the seed); TypeError for anything else."""
    value = row[key]
    if not isinstance(value, int | float):
        raise TypeError(f"robustness row {key} = {value!r} is not a number")
    return float(value)


def assemble(rows: Sequence[Mapping[str, object]], nominal_step: Sequence[RollRun], nominal_sine: Sequence[SineRun],
             k0: float, a0: float, kp: float, kd: float, step_s: float) -> RobustnessResult:
    """The section from the sweeps' rows (groundstation.offline.sweep.run_chunk) and the report's own nominal runs.
    A run that failed fails the report: a robustness figure with holes would say less than it seems to."""
    failed = [r for r in rows if r.get("error")]
    if failed:
        raise RuntimeError(f"{len(failed)} robustness runs failed, e.g. {failed[0]['error']}")
    nominal = RobustPoint(
        option="", value=1.0, relative=1.0,
        step_overshoot_percent=t_interval(r.metrics.overshoot_percent for r in nominal_step),
        step_settling_s=t_interval(r.metrics.settling_s for r in nominal_step),
        step_final_error_deg=t_interval(r.metrics.final_error_deg for r in nominal_step),
        sine_rms_error_deg=t_interval(r.metrics.rms_error_deg for r in nominal_sine),
        sine_contact_fraction=t_interval(r.metrics.contact_fraction for r in nominal_sine),
        predicted=predict_for("", 1.0, k0, a0, kp, kd, step_s))
    points = [nominal]
    for option in OPTIONS:
        for factor in FACTORS:
            v_step, v_sine = option_value(option, factor, HOLDER_PRESET), option_value(option, factor, FREE_PRESET)
            step = sorted((r for r in rows if r.get(option) == v_step and "overshoot_percent" in r),
                          key=lambda r: int(_number(r, "seed")))
            sine = sorted((r for r in rows if r.get(option) == v_sine and "rms_error_deg" in r),
                          key=lambda r: int(_number(r, "seed")))
            points.append(RobustPoint(
                option=option, value=v_step, relative=_relative(option, v_step, HOLDER_PRESET),
                step_overshoot_percent=t_interval(_number(r, "overshoot_percent") for r in step),
                step_settling_s=t_interval(_number(r, "settling_s") for r in step),
                step_final_error_deg=t_interval(_number(r, "final_error_deg") for r in step),
                sine_rms_error_deg=t_interval(_number(r, "rms_error_deg") for r in sine),
                sine_contact_fraction=t_interval(_number(r, "contact_fraction") for r in sine),
                predicted=predict_for(option, v_step, k0, a0, kp, kd, step_s)))
    return RobustnessResult(points=tuple(points), step_target_rad=STEP_TARGET, seeds=len(nominal_step))
