"""`boxfish paper --out DIR`: the paper's experiments in the simulator, as PNG figures and a summary.

The pipeline is the paper's own: identify G(s) from a white-noise experiment (Fig. 3), design the PD
on the *identified* plant by the Bode method with 45 deg of phase margin (Fig. 4), then fly every
closed-loop experiment (Fig. 2, 10-15) with those gains. Experiments run in a process pool (2 by
default); `build_report` is what the dashboard's Analysis tab calls.

Choices where the paper is vague (also written into summary.md):
- Fig. 1: steady forward speed in open water (no walls) after 15 s from rest, averaged over 10 s,
  at 10 angles of attack 0..90 deg (the paper measured it over a 75 cm path).
- Fig. 2: the roll step to pi/2 on the holder at four angles of attack 45..90 deg.
- Fig. 3: white noise u ~ N(0, 0.3) (0.3 read as the standard deviation) for 60 s on the holder, then
  the validation sine u = 0.1 sin(2 pi 0.05 t) for 40 s (sim.experiments, as `boxfish sysid`); u is
  what the fins applied (they latch it at each stroke reversal), the rate what the filter measured.
- Fig. 7 and the "first half second": convergence time = when both roll and pitch errors of the
  complementary filter fall below 2 deg for good, for a fish held still at roll 30 deg / pitch -20 deg
  with the filter started level without its calibration (a cold start). With the start-up calibration
  the first estimate is already the accelerometer's tilt; that time is reported as well.
- Fig. 10: roll step to pi/4 (the bottom-heavy fish can hold at most ~55 deg with |u| <= 0.5) with the
  PD alone, as in the paper; torque = finbeat-averaged k_f u (Eq. 9).
- Fig. 12: roll held at 10, 20, 30, 40 deg on the 2-DoF holder (roll and yaw free, as the paper's
  angular sensors measured them); yaw rate = slope of a line fitted to yaw from t = 5 s.
- Fig. 13: four separate tries (45, -45, 90, -90 deg), each from heading 0, on the holder, roll
  saturated at pi/3. The controller flies by its IMU yaw (no magnetometer): the final error is on that
  estimate; the true heading's error, which adds the gyro's yaw drift, is reported beside it.
- The PD is designed (Bode, 45 deg) on the identified plant with the fins' input delay: they take up
  a new u only at each stroke reversal (half-beat sample-and-hold, mean delay 1/12 s).
- Fig. 14: Eq. 12 (pi/2 sin(2 pi 0.2 t)), 20 s, free swimming in the 2 m x 1 m tank; PD and PD + model
  feedforward (ROLL_FF = 1).
- Fig. 15: the loops mode for 240 s in the 2 m x 1 m tank; loops = total heading change / 360 deg.
--quick shortens the runs (documented in summary.json "durations_s").
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

Progress = Callable[[float, str], None]  # (fraction done 0..1, what just finished)
Job = tuple[str, Callable[..., Any], tuple[Any, ...]]  # (name, experiment function, its arguments)

PAPER = {
    "k": 21.001, "a": 1.923, "phase_margin_deg": 45.0, "estimator_convergence_s": 0.5,
    "sysid_sigma": 0.3, "sine_amp_rad": math.pi / 2, "sine_freq_hz": 0.2, "roll_sat_rad": math.pi / 3,
}
FIGURES: dict[str, tuple[int, str, str]] = {  # key -> (paper figure, file, caption)
    "fig01": (1, "fig01_aoa_speed.png", "forward speed vs fin angle of attack"),
    "fig02": (2, "fig02_aoa_roll_step.png", "roll step to pi/2 at four angles of attack"),
    "fig03": (3, "fig03_sysid_validation.png", "identified model vs white-noise and sine records"),
    "fig04": (4, "fig04_bode.png", "Bode plot of controller, open and closed loop"),
    "fig07": (7, "fig07_estimators.png", "complementary filter vs gyro-only and accel-only"),
    "fig10": (10, "fig10_roll_neutral_bottom_heavy.png", "roll control, neutral vs bottom-heavy"),
    "fig11": (11, "fig11_roll_steps.png", "roll stabilisation at 0, pi/4, pi/2: estimate vs truth"),
    "fig12": (12, "fig12_roll_yaw_coupling.png", "held roll angles and the yaw rate they cause"),
    "fig13": (13, "fig13_yaw_steps.png", "yaw control through roll, four setpoints"),
    "fig14": (14, "fig14_roll_sine.png", "sinusoidal roll tracking (Eq. 12), free swimming"),
    "fig15": (15, "fig15_loops.png", "banked-turn loops around the tank"),
}
SUMMARY_KEYS = (
    "identified_k", "identified_a", "paper_k", "paper_a", "fit_percent", "designed_phase_margin_deg",
    "paper_phase_margin_deg", "estimator_convergence_s", "paper_estimator_convergence_s", "roll_step",
    "sine_rms_error_deg_pd", "sine_rms_error_deg_pd_ff", "yaw_rate_per_roll_slope", "loops_completed",
)

AOA_FIG1_DEG = (0, 10, 20, 30, 40, 50, 60, 70, 80, 90)
AOA_FIG2_DEG = (45, 60, 75, 90)
STEP_TARGETS_DEG = (0, 45, 90)
HELD_ROLL_DEG = (10, 20, 30, 40)
YAW_TARGETS_DEG = (45, -45, 90, -90)
CONVERGENCE_TOL_DEG = 2.0
COLD_START_ATTITUDE_DEG = (30.0, -20.0)


def durations(quick: bool) -> dict[str, float]:
    """Simulated seconds of each experiment (quick: shorter, for tests and the dashboard)."""
    if quick:
        return {"aoa_settle": 5.0, "aoa_average": 2.0, "sysid": 20.0, "sysid_validation": 20.0,
                "estimators": 8.0, "roll_step": 6.0, "held_roll": 10.0, "yaw_try": 15.0, "sine": 12.0,
                "loops": 45.0}
    return {"aoa_settle": 15.0, "aoa_average": 10.0, "sysid": 60.0, "sysid_validation": 40.0,
            "estimators": 12.0, "roll_step": 8.0, "held_roll": 15.0, "yaw_try": 30.0, "sine": 20.0,
            "loops": 240.0}


# -- experiments (top-level functions: they run in worker processes) ----------------------------------
def _cols(res: Any, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    return {n: res.array(n) for n in names if n in res.columns}


ROLL_COLS = ("t", "true_roll", "est_roll", "roll_ref", "u", "true_yaw", "est_yaw", "est_pitch",
             "true_pitch", "yaw_ref", "x", "y", "z", "speed", "in_contact")


def exp_aoa(aoa_deg: float, settle: float, average: float) -> dict[str, Any]:
    """Fig. 1: steady forward speed and roll authority at one angle of attack (open water)."""
    from sim.openloop import aoa_sweep
    from sim.params import neutral

    p = neutral()
    out = aoa_sweep(p, [math.radians(aoa_deg)], settle=settle, average=average)
    return {"aoa_deg": float(aoa_deg), "speed_m_s": float(out["forward_speed_m_s"][0]),
            "k_f": float(out["roll_authority"][0]), "roll_inertia": p.roll_inertia}


def exp_sysid(duration: float, validation_s: float, seed: int = 0) -> dict[str, Any]:
    """Fig. 3: white-noise identification on the holder, validated on the 0.05 Hz sine (sim.experiments:
    the input is what the fins applied, the rate what the onboard filter measured)."""
    from sim.experiments import CONTROL_HZ, holder_experiment, sysid_experiment
    from sim.sysid import identify, simulate_rate, sine_input

    u, p, fs = sysid_experiment(duration, seed=seed, sigma=PAPER["sysid_sigma"])
    amp, freq = 0.1, 0.05
    val = holder_experiment(sine_input(validation_s, float(CONTROL_HZ), freq=freq, amp=amp), seed=seed + 1)
    uv, pv = val["u"], val["p_meas"]
    res = identify(u, p, fs, method="oe", validation=(uv, pv))
    model_p = simulate_rate(res.k, res.a, u, fs) + res.offset
    model_pv = simulate_rate(res.k, res.a, uv, fs)
    roll_v = np.unwrap(val["roll"])
    model_roll = roll_v[0] + np.concatenate([[0.0], np.cumsum(model_pv[:-1]) / fs])  # rate held per sample
    return {"k": res.k, "a": res.a, "fit_percent": res.fit_percent, "fit_on": res.fit_on,
            "fit_estimation_percent": res.fit_estimation_percent, "offset": res.offset, "fs": fs,
            "n_samples": res.n_samples, "u": u, "p": p, "model_p": model_p, "t_v": val["t"] - val["t"][0],
            "u_v": uv, "p_v": pv, "model_p_v": model_pv, "roll_v": roll_v, "model_roll_v": model_roll,
            "sine_amp": amp, "sine_freq": freq, "duration_s": duration}


def cold_start_convergence(hold_s: float = 2.0, seed: int = 0) -> dict[str, Any]:
    """Complementary filter started level (no calibration) on a fish held still at a tilt: time until
    roll and pitch are within CONVERGENCE_TOL_DEG for good; and the same with the start-up calibration."""
    from sim.estimator import ComplementaryFilter
    from sim.frames import euler_to_quat, quat_to_euler, rotation_from_wxyz
    from sim.imu import Imu
    from sim.params import neutral

    params = neutral()
    roll, pitch = (math.radians(a) for a in COLD_START_ATTITUDE_DEG)
    q = euler_to_quat(roll, pitch, 0.0)
    f_body = rotation_from_wxyz(q).inv().apply([0.0, 0.0, -params.g])  # at rest: the reaction to gravity
    imu = Imu(params.imu, seed=seed)
    fs = params.imu.rate_hz
    n = int(round(hold_s * fs))
    samples = [imu.sample((0.0, 0.0, 0.0), tuple(f_body)) for _ in range(n)]
    out: dict[str, Any] = {"true_roll_deg": COLD_START_ATTITUDE_DEG[0],
                           "true_pitch_deg": COLD_START_ATTITUDE_DEG[1], "tol_deg": CONVERGENCE_TOL_DEG,
                           "fs": fs}
    cold = ComplementaryFilter(fs=fs, calibration_s=0.0, initial_quaternion=(1.0, 0.0, 0.0, 0.0))
    for name, filt in (("cold", cold), ("calibrated", ComplementaryFilter(fs=fs))):
        err = np.empty(n)
        for i, (gyr, acc) in enumerate(samples):
            filt.update(gyr, acc)
            r, p, _ = quat_to_euler(*filt.quaternion)
            err[i] = math.degrees(max(abs(r - roll), abs(p - pitch)))
        bad = np.nonzero(err >= CONVERGENCE_TOL_DEG)[0]
        t_conv = 1.0 / fs if bad.size == 0 else (float("inf") if bad[-1] == n - 1 else (bad[-1] + 2) / fs)
        out[f"{name}_error_deg"] = err
        out[f"{name}_convergence_s"] = t_conv
    out["t"] = np.arange(1, n + 1) / fs  # the estimate after sample k
    return out


def exp_estimators(duration: float) -> dict[str, Any]:
    """Fig. 7: one IMU record through the complementary filter, gyro-only and accel-only."""
    from sim.scenarios import estimator_compare

    res = estimator_compare(duration)
    names = ("t", "true_roll", "true_pitch", "fused_roll", "fused_pitch", "gyro_only_roll", "gyro_only_pitch",
             "accel_only_roll", "accel_only_pitch")
    return {"cols": _cols(res, names), "metrics": dict(res.metrics), "cold": cold_start_convergence()}


def exp_roll_step(duration: float, opts: dict[str, Any], params: dict[str, float]) -> dict[str, Any]:
    """Fig. 2, 10, 11, 12: hold a roll reference (on the holder unless opts say tethered=False)."""
    from sim.params import PRESETS
    from sim.scenarios import roll_step

    res = roll_step(duration, opts, params)
    preset = PRESETS[str(opts.get("preset", "neutral"))]()
    aoa = float(opts.get("aoa", preset.fins.aoa))
    k_f = replace(preset, fins=replace(preset.fins, aoa=aoa)).k_f
    return {"cols": _cols(res, ROLL_COLS), "metrics": dict(res.metrics), "opts": dict(opts), "k_f": k_f}


def exp_yaw_try(target_deg: float, duration: float, params: dict[str, float]) -> dict[str, Any]:
    """Fig. 13: one yaw setpoint from heading 0, reached by banking (roll saturated at ROLL_SAT)."""
    from sim.control import Setpoint
    from sim.frames import wrap_angle
    from sim.scenarios import CALIBRATION_S, ScenarioResult, make_vehicle

    veh = make_vehicle({"tethered": True}, params)
    res = ScenarioResult("yaw-try")
    dt = 1.0 / veh.config.control_hz
    sent = False
    for _ in range(int(round(duration / dt))):
        if not sent and veh.t >= CALIBRATION_S - 1e-9:
            veh.set_setpoint(Setpoint(mode="yaw_hold", yaw_ref=math.radians(target_deg)))
            sent = True
        veh.advance(dt)
        res.add(veh.snapshot())
    t, yaw, true_yaw = res.array("t"), res.array("est_yaw"), res.array("true_yaw")
    err = np.degrees([abs(wrap_angle(math.radians(target_deg) - y)) for y in yaw])
    err_true = np.degrees([abs(wrap_angle(math.radians(target_deg) - y)) for y in true_yaw])
    outside = np.nonzero(err > 5.0)[0]
    reach = float(t[outside[-1] + 1] - CALIBRATION_S) if outside.size and outside[-1] < t.size - 1 else (
        float("inf") if outside.size else 0.0)
    metrics = {"target_deg": target_deg, "final_error_deg": float(np.mean(err[-25:])),
               "true_final_error_deg": float(np.mean(err_true[-25:])),
               "within_5deg_after_s": reach,
               "max_abs_roll_deg": math.degrees(float(np.max(np.abs(res.array("true_roll"))))),
               "max_abs_pitch_deg": math.degrees(float(np.max(np.abs(res.array("true_pitch"))))),
               "roll_sat_deg": math.degrees(veh.get_param("ROLL_SAT"))}
    return {"cols": _cols(res, ROLL_COLS), "metrics": metrics}


def exp_sine(duration: float, params: dict[str, float]) -> dict[str, Any]:
    """Fig. 14: track Eq. 12 while swimming freely."""
    from sim.scenarios import roll_sine

    res = roll_sine(duration, {"amp": PAPER["sine_amp_rad"], "freq": PAPER["sine_freq_hz"]}, params)
    return {"cols": _cols(res, ROLL_COLS), "metrics": dict(res.metrics)}


def exp_loops(duration: float, params: dict[str, float]) -> dict[str, Any]:
    """Fig. 15: banked-turn loops around the tank."""
    from sim.params import neutral
    from sim.scenarios import loops

    res = loops(duration, None, params)
    tank = neutral().tank
    return {"cols": _cols(res, ROLL_COLS), "metrics": dict(res.metrics), "tank": [tank.length, tank.width],
            "body_length": neutral().length}


def _call(job: Job) -> tuple[str, Any, float]:
    name, fn, args = job
    t0 = time.perf_counter()
    return name, fn(*args), time.perf_counter() - t0


# -- orchestration ----------------------------------------------------------------------------------
def _stage1(d: dict[str, float]) -> list[Job]:
    jobs: list[Job] = [
        ("sysid", exp_sysid, (d["sysid"], d["sysid_validation"]))]
    jobs += [(f"aoa_{a}", exp_aoa, (a, d["aoa_settle"], d["aoa_average"])) for a in AOA_FIG1_DEG]
    jobs.append(("estimators", exp_estimators, (d["estimators"],)))
    return jobs


def _stage2(d: dict[str, float], gains: dict[str, float]) -> list[Job]:
    """Closed-loop experiments, flown with the gains designed on the identified plant; longest first."""
    g = dict(gains)
    jobs: list[Job] = [("loops", exp_loops, (d["loops"], g))]
    jobs += [(f"yaw_{t}", exp_yaw_try, (t, d["yaw_try"], g)) for t in YAW_TARGETS_DEG]
    jobs += [("sine_pd", exp_sine, (d["sine"], {**g, "ROLL_FF": 0.0})),
             ("sine_ff", exp_sine, (d["sine"], {**g, "ROLL_FF": 1.0}))]
    jobs += [(f"held_{r}", exp_roll_step,
              (d["held_roll"], {"target": math.radians(r)}, g))
             for r in HELD_ROLL_DEG]
    jobs += [(f"aoa_step_{a}", exp_roll_step,
              (d["roll_step"], {"target": math.pi / 2, "aoa": math.radians(a)}, g)) for a in AOA_FIG2_DEG]
    jobs += [(f"step_{t}", exp_roll_step, (d["roll_step"], {"target": math.radians(t)}, g))
             for t in STEP_TARGETS_DEG]
    jobs += [(f"preset_{p}", exp_roll_step, (d["roll_step"], {"target": math.pi / 4, "preset": p}, g))
             for p in ("neutral", "bottom_heavy")]
    return jobs


def design_from(sysid: dict[str, Any]) -> dict[str, Any]:
    """Fig. 4: PD by the Bode method (45 deg) on the identified plant, with its Bode data."""
    from sim.control import DEFAULT_DELAY_S
    from sim.design import bode_data, design_pd, loop_margins
    from sim.vehicle import default_gains

    k, a = sysid["k"], sysid["a"]
    des = design_pd(k, a, pm_deg=PAPER["phase_margin_deg"], delay=DEFAULT_DELAY_S)
    omega = np.logspace(-1, 2, 400)
    pm_paper_plant, _, _ = loop_margins(PAPER["k"], PAPER["a"], des.kp, des.kd, delay=DEFAULT_DELAY_S)
    kp0, kd0 = default_gains()
    return {"design": des.to_dict(), "bode": bode_data(k, a, des.kp, des.kd, omega, delay=DEFAULT_DELAY_S),
            "pm_on_paper_plant_deg": pm_paper_plant, "vehicle_default_kp": kp0, "vehicle_default_kd": kd0}


def run_experiments(quick: bool = False, progress: Progress | None = None, jobs: int | None = None
                    ) -> tuple[dict[str, Any], dict[str, float]]:
    """Every experiment's data, by name, and the wall time each took. Two stages: the identification
    (with the open-loop runs beside it), then the closed-loop flights with the designed gains."""
    d = durations(quick)
    n_jobs = max(1, min(2, os.cpu_count() or 1) if jobs is None else int(jobs))
    stage1 = _stage1(d)
    total = len(stage1) + len(_stage2(d, {})) + 1
    results: dict[str, Any] = {}
    took: dict[str, float] = {}

    def done(name: str, value: Any, seconds: float) -> None:
        results[name] = value
        took[name] = seconds
        if progress is not None:
            progress(len(results) / total, name)

    def after_sysid() -> list[Job]:
        t0 = time.perf_counter()
        done("design", design_from(results["sysid"]), time.perf_counter() - t0)
        des = results["design"]["design"]
        return _stage2(d, {"ROLL_KP": des["kp"], "ROLL_KD": des["kd"]})

    if n_jobs == 1:
        for job in stage1:
            done(*_call(job))
        for job in after_sysid():
            done(*_call(job))
        return results, took
    # spawn, not fork: the caller may be a dashboard with zenoh and viser threads
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(n_jobs) as pool:
        pending = [pool.apply_async(_call, (job,)) for job in stage1]
        stage2_sent = False
        while pending:
            still = []
            for ar in pending:
                if ar.ready():
                    done(*ar.get())
                else:
                    still.append(ar)
            pending = still
            if not stage2_sent and "sysid" in results:
                pending += [pool.apply_async(_call, (job,)) for job in after_sysid()]
                stage2_sent = True
            if pending:
                pending[0].wait(0.05)
    return results, took


# -- summary ----------------------------------------------------------------------------------------
def _finite(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(float(x)) else None


def _floats(metrics: dict[str, Any]) -> dict[str, float | None]:
    return {k: _finite(v) for k, v in metrics.items() if isinstance(v, float)}


def _slope_yaw_rate(held: list[dict[str, Any]], t_from: float = 5.0) -> dict[str, Any]:
    """Yaw rate of each held-roll run (line fitted to unwrapped yaw after t_from) and the slope through
    the origin of yaw rate against roll (deg/s per deg)."""
    rolls, rates = [], []
    for h in held:
        c = h["cols"]
        sel = c["t"] >= t_from
        rates.append(float(np.polyfit(c["t"][sel], np.degrees(np.unwrap(c["true_yaw"][sel])), 1)[0]))
        rolls.append(math.degrees(float(np.mean(c["true_roll"][sel]))))
    r, w = np.asarray(rolls), np.asarray(rates)
    return {"roll_deg": rolls, "yaw_rate_deg_s": rates, "slope": float(r @ w / (r @ r)),
            "t_from_s": t_from}


def summarise(results: dict[str, Any], quick: bool, took: dict[str, float]) -> dict[str, Any]:
    """The numbers of summary.json: ours beside the paper's."""
    sy, de = results["sysid"], results["design"]
    est = results["estimators"]
    held = _slope_yaw_rate([results[f"held_{r}"] for r in HELD_ROLL_DEG])
    steps = {}
    for t in STEP_TARGETS_DEG:
        m = results[f"step_{t}"]["metrics"]
        steps[f"phi_ref_{t}deg"] = {"overshoot_percent": _finite(m.get("overshoot_percent", 0.0)),
                                    "settling_s": _finite(m.get("settling_s", 0.0)),
                                    "rise_s": _finite(m.get("rise_s", 0.0)),
                                    "final_error_deg": _finite(m["final_error_deg"]),
                                    "estimate_rms_error_deg": _finite(m.get("est_rms_error_deg", math.nan))}
    loops_m = results["loops"]["metrics"]
    summary: dict[str, Any] = {
        "identified_k": sy["k"], "identified_a": sy["a"], "paper_k": PAPER["k"], "paper_a": PAPER["a"],
        "fit_percent": sy["fit_percent"], "fit_on": sy["fit_on"],
        "fit_estimation_percent": sy["fit_estimation_percent"],
        "designed_kp": de["design"]["kp"], "designed_kd": de["design"]["kd"],
        "designed_phase_margin_deg": de["design"]["phase_margin_deg"],
        "designed_crossover_rad_s": de["design"]["crossover_rad_s"],
        "designed_gain_margin_db": _finite(de["design"]["gain_margin_db"]),
        "phase_margin_on_paper_plant_deg": de["pm_on_paper_plant_deg"],
        "vehicle_default_kp": de["vehicle_default_kp"], "vehicle_default_kd": de["vehicle_default_kd"],
        "paper_phase_margin_deg": PAPER["phase_margin_deg"],
        "estimator_convergence_s": _finite(est["cold"]["cold_convergence_s"]),
        "estimator_convergence_calibrated_s": _finite(est["cold"]["calibrated_convergence_s"]),
        "paper_estimator_convergence_s": PAPER["estimator_convergence_s"],
        "estimator_rms_deg": {k: v for k, v in est["metrics"].items() if k.endswith("_rms_deg")},
        "roll_step": steps,
        "roll_step_neutral_45deg": _floats(results["preset_neutral"]["metrics"]),
        "roll_step_bottom_heavy_45deg": _floats(results["preset_bottom_heavy"]["metrics"]),
        "aoa_roll_step_settling_s": {f"{a}deg": _finite(results[f"aoa_step_{a}"]["metrics"]["settling_s"])
                                     for a in AOA_FIG2_DEG},
        "aoa_speed_m_s": {f"{a}deg": results[f"aoa_{a}"]["speed_m_s"] for a in AOA_FIG1_DEG},
        "sine_rms_error_deg_pd": results["sine_pd"]["metrics"]["rms_error_deg"],
        "sine_rms_error_deg_pd_ff": results["sine_ff"]["metrics"]["rms_error_deg"],
        "sine_max_error_deg_pd": results["sine_pd"]["metrics"]["max_error_deg"],
        "sine_max_error_deg_pd_ff": results["sine_ff"]["metrics"]["max_error_deg"],
        "yaw_rate_per_roll_slope": held["slope"],
        "yaw_rate_per_roll": held,
        "yaw_steps": {f"{t}deg": {k: _finite(v) for k, v in results[f"yaw_{t}"]["metrics"].items()}
                      for t in YAW_TARGETS_DEG},
        "loops_completed": loops_m["loops_completed"],
        "loops_stayed_inside": bool(loops_m["stayed_inside"]),
        "loops_min_wall_clearance_m": loops_m["min_wall_clearance_m"],
        "loops_mean_speed_m_s": loops_m["mean_speed_m_s"],
        "loops_duration_s": float(results["loops"]["cols"]["t"][-1]),
        "quick": quick,
        "durations_s": durations(quick),
        "experiment_wall_s": {k: round(v, 3) for k, v in took.items()},
        "figures": {k: {"paper_figure": f, "file": name, "caption": cap}
                    for k, (f, name, cap) in FIGURES.items()},
    }
    return summary


def _fmt(x: Any, nd: int = 3, unit: str = "") -> str:
    """A number for the table; None (a time that never came, e.g. never settled) reads "never"."""
    if x is None:
        return "never"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.{nd}g}{unit}"
    return f"{x}{unit}"


def summary_table(s: dict[str, Any]) -> list[tuple[str, str, str, str]]:
    """Rows (quantity, paper, ours, note) of summary.md; the dashboard shows the same table."""
    rows = [
        ("G(s) gain k (Eq. 11)", _fmt(s["paper_k"], 5), _fmt(s["identified_k"], 5),
         f"output-error fit on {s['durations_s']['sysid']:.0f} s of white noise u ~ N(0, 0.3), "
         "holder (Fig. 3)"),
        ("G(s) pole a (Eq. 11)", _fmt(s["paper_a"], 4), _fmt(s["identified_a"], 4), "same identification"),
        ("model fit (%)", "\"good agreement\"", _fmt(s["fit_percent"], 3),
         f"NRMSE fit on the {s['fit_on']} record (0.05 Hz sine)"),
        ("designed phase margin (deg)", _fmt(s["paper_phase_margin_deg"]),
         _fmt(s["designed_phase_margin_deg"], 4),
         f"PD on our identified plant: Kp {s['designed_kp']:.3f}, Kd {s['designed_kd']:.4f}, "
         f"crossover {s['designed_crossover_rad_s']:.2f} rad/s (Fig. 4)"),
        ("same PD on the paper's plant: phase margin (deg)", "45",
         _fmt(s["phase_margin_on_paper_plant_deg"], 4), ""),
        ("estimator convergence (s)", "within \"the first half second\"", _fmt(s["estimator_convergence_s"]),
         f"cold start, fish held at roll {COLD_START_ATTITUDE_DEG[0]:g} / "
         f"pitch {COLD_START_ATTITUDE_DEG[1]:g} "
         f"deg, error < {CONVERGENCE_TOL_DEG:g} deg; "
         f"with the start-up calibration {_fmt(s['estimator_convergence_calibrated_s'], unit=' s')}"),
    ]
    for key, m in s["roll_step"].items():
        deg = key.removeprefix("phi_ref_").removesuffix("deg")
        rows.append((f"roll step to {deg} deg: overshoot / settling (2 %) / final error", "plot (Fig. 11)",
                     f"{_fmt(m['overshoot_percent'], unit=' %')} / {_fmt(m['settling_s'], unit=' s')} / "
                     f"{_fmt(m['final_error_deg'], unit=' deg')}",
                     "holder, PD with the designed gains"))
    bh = s["roll_step_bottom_heavy_45deg"]
    rows += [
        ("bottom-heavy roll step to 45 deg: final error (deg)", "plot (Fig. 10)",
         _fmt(bh.get("final_error_deg")),
         "PD only: the restoring torque leaves a steady error"),
        ("sine tracking RMS error, PD (deg)", "plot (Fig. 14)", _fmt(s["sine_rms_error_deg_pd"]),
         "Eq. 12, pi/2 sin(2 pi 0.2 t), free swimming, after the first period"),
        ("sine tracking RMS error, PD + feedforward (deg)", "-", _fmt(s["sine_rms_error_deg_pd_ff"]),
         "ROLL_FF = 1"),
        ("yaw rate per degree of roll (deg/s per deg)", "linear (Fig. 12)",
         _fmt(s["yaw_rate_per_roll_slope"]),
         "held roll " + ", ".join(f"{r:.0f}" for r in s["yaw_rate_per_roll"]["roll_deg"])
         + " deg, on the holder"),
    ]
    for key, m in s["yaw_steps"].items():
        rows.append((f"yaw step to {key.removesuffix('deg')} deg: final error (deg) / within 5 deg after (s)",
                     "plot (Fig. 13)", f"{_fmt(m['final_error_deg'])} / {_fmt(m['within_5deg_after_s'])}",
                     f"holder, roll saturated at {_fmt(m['roll_sat_deg'])} deg; IMU yaw (true heading "
                     f"{_fmt(m.get('true_final_error_deg'))} deg off: gyro drift)"))
    rows.append(("loops completed", "\"several loops\" (Fig. 15)", _fmt(s["loops_completed"]),
                 f"{s['loops_duration_s']:.0f} s in the 2 m x 1 m tank; stayed clear of the walls: "
                 f"{_fmt(s['loops_stayed_inside'])} "
                 f"(min clearance {s['loops_min_wall_clearance_m'] * 100:.1f} cm)"))
    return rows


def summary_markdown(s: dict[str, Any]) -> str:
    lines = ["# Paper report: Barbera, Pi, Deng, attitude control of a pectoral-fin robotic fish", "",
             f"Simulated ({'quick run' if s['quick'] else 'full run'}). Figures: "
             + ", ".join(f"[Fig. {v['paper_figure']}]({v['file']})" for v in s["figures"].values()), "",
             "| quantity | paper | ours | note |", "|---|---|---|---|"]
    for row in summary_table(s):
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in row) + " |")
    lines += ["", "## How the experiments were run", ""]
    doc = __doc__ or ""
    marker = "Choices where the paper is vague (also written into summary.md):"
    lines += doc.split(marker, 1)[-1].strip().splitlines()
    runs = ", ".join(f"{k} {v:g}" for k, v in s["durations_s"].items())
    lines += ["", f"Simulated durations (s): {runs}", ""]
    return "\n".join(lines)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.floating | np.integer):
        return o.item()
    raise TypeError(type(o).__name__)


def _clean(o: Any) -> Any:
    """JSON has no inf/nan: None instead."""
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_clean(v) for v in o]
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def build_report(out_dir: str | Path, quick: bool = False, progress: Progress | None = None,
                 jobs: int | None = None) -> dict[str, Any]:
    """Run the experiments, write every figure PNG, summary.json and summary.md into out_dir.

    progress(fraction, label) is called as experiments and figures finish. Returns the summary dict,
    with "figures" (key -> {paper_figure, file, caption, path}) and "table" (rows of summary.md).
    """
    from groundstation import report_figures as rf

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    frac_runs = 0.85

    def sub(frac: float, label: str) -> None:
        if progress is not None:
            progress(frac_runs * frac, label)

    results, took = run_experiments(quick, sub, jobs)
    summary = summarise(results, quick, took)
    made = rf.make_all(results, summary, out, FIGURES,
                       progress=None if progress is None else
                       (lambda f, label: progress(frac_runs + (1 - frac_runs) * f, label)))
    for key, path in made.items():
        summary["figures"][key]["path"] = str(path)
    summary["table"] = [list(r) for r in summary_table(summary)]
    summary["wall_s"] = round(time.perf_counter() - t0, 2)
    clean = _clean(summary)
    (out / "summary.json").write_text(json.dumps(clean, indent=2, default=_json_default))
    (out / "summary.md").write_text(summary_markdown(summary))
    return clean


# -- CLI -------------------------------------------------------------------------------------------
def _cmd_paper(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    bar = tqdm(total=1000, desc="paper", unit="", bar_format="{l_bar}{bar}| {elapsed} {postfix}")

    def progress(frac: float, label: str) -> None:
        bar.n = int(round(1000 * frac))
        bar.set_postfix_str(label)
        bar.refresh()

    try:
        summary = build_report(args.out, quick=args.quick, progress=progress, jobs=args.jobs)
    finally:
        bar.close()
    for row in summary["table"]:
        print(f"  {row[0]}: paper {row[1]}, ours {row[2]}")
    print(f"wrote {len(summary['figures'])} figures, summary.json and summary.md to {args.out} "
          f"in {summary['wall_s']:.1f} s", flush=True)
    return 0


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("paper", help="run the paper's experiments; write figures and a summary")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--quick", action="store_true", help="shorter runs (tests, previews)")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default 2; 1 = in-process)")
    p.set_defaults(func=_cmd_paper)
