"""The paper's experiments in the simulator, run in a process pool, returned as typed results.

The pipeline is the paper's own: identify G(s) from a white-noise experiment (Fig. 3), design the PD
on the *identified* plant by the Bode method with 45 deg of phase margin (Fig. 4), then fly every
closed-loop experiment (Fig. 2, 10-15) with those gains. Experiments run in a process pool (2 by
default); each exp_* function is top level because it runs in a worker process, and imports the
simulator lazily so that a worker starts light. Results: groundstation.report.results.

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

import math
import multiprocessing
import os
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any, TypeVar

import numpy as np

from groundstation.report.results import (
    AOA_FIG1_DEG,
    AOA_FIG2_DEG,
    COLD_START_ATTITUDE_DEG,
    CONVERGENCE_TOL_DEG,
    HELD_ROLL_DEG,
    PAPER,
    PRESETS,
    STEP_TARGETS_DEG,
    YAW_TARGETS_DEG,
    AoaResult,
    Columns,
    Convergence,
    DesignResult,
    Durations,
    EstimatorsResult,
    ExperimentResults,
    LoopsMetrics,
    LoopsRun,
    RollRun,
    RollStepMetrics,
    Run,
    SineMetrics,
    SineRun,
    SysidResult,
    YawTry,
    YawTryMetrics,
)

Progress = Callable[[float, str], None]  # (fraction done 0..1, what just finished)
Job = tuple[str, Callable[..., object], tuple[Any, ...]]  # (name, experiment function, its arguments)
T = TypeVar("T")

CHOICES_MARKER = "Choices where the paper is vague (also written into summary.md):"
ROLL_COLS = ("t", "true_roll", "est_roll", "roll_ref", "u", "true_yaw", "est_yaw", "est_pitch",
             "true_pitch", "yaw_ref", "x", "y", "z", "speed", "in_contact")


def choices() -> list[str]:
    """The lines of this module's "choices where the paper is vague", for summary.md."""
    return (__doc__ or "").split(CHOICES_MARKER, 1)[-1].strip().splitlines()


def durations(quick: bool) -> Durations:
    """Simulated seconds of each experiment (quick: shorter, for tests and the dashboard)."""
    if quick:
        return Durations(aoa_settle=5.0, aoa_average=2.0, sysid=20.0, sysid_validation=20.0, estimators=8.0,
                         roll_step=6.0, held_roll=10.0, yaw_try=15.0, sine=12.0, loops=45.0)
    return Durations(aoa_settle=15.0, aoa_average=10.0, sysid=60.0, sysid_validation=40.0, estimators=12.0,
                     roll_step=8.0, held_roll=15.0, yaw_try=30.0, sine=20.0, loops=240.0)


# -- experiments (top-level functions: they run in worker processes) ----------------------------------
def _cols(res: Any, names: tuple[str, ...]) -> Columns:
    return {n: res.array(n) for n in names if n in res.columns}


def exp_aoa(aoa_deg: float, settle: float, average: float) -> AoaResult:
    """Fig. 1: steady forward speed and roll authority at one angle of attack (open water)."""
    from sim.openloop import aoa_sweep
    from sim.params import neutral

    p = neutral()
    out = aoa_sweep(p, [math.radians(aoa_deg)], settle=settle, average=average)
    return AoaResult(aoa_deg=float(aoa_deg), speed_m_s=float(out["forward_speed_m_s"][0]),
                     k_f=float(out["roll_authority"][0]), roll_inertia=p.roll_inertia)


def exp_sysid(duration: float, validation_s: float, seed: int = 0) -> SysidResult:
    """Fig. 3: white-noise identification on the holder, validated on the 0.05 Hz sine (sim.experiments:
    the input is what the fins applied, the rate what the onboard filter measured)."""
    from sim.experiments import CONTROL_HZ, holder_experiment, sysid_experiment
    from sim.sysid import identify, simulate_rate, sine_input

    u, p, fs = sysid_experiment(duration, seed=seed, sigma=PAPER.sysid_sigma)
    amp, freq = 0.1, 0.05
    val = holder_experiment(sine_input(validation_s, float(CONTROL_HZ), freq=freq, amp=amp), seed=seed + 1)
    uv, pv = val["u"], val["p_meas"]
    res = identify(u, p, fs, method="oe", validation=(uv, pv))
    model_p = simulate_rate(res.k, res.a, u, fs) + res.offset
    model_pv = simulate_rate(res.k, res.a, uv, fs)
    roll_v = np.unwrap(val["roll"])
    model_roll = roll_v[0] + np.concatenate([[0.0], np.cumsum(model_pv[:-1]) / fs])  # rate held per sample
    return SysidResult(k=res.k, a=res.a, fit_percent=res.fit_percent, fit_on=res.fit_on,
                       fit_estimation_percent=res.fit_estimation_percent, offset=res.offset, fs=fs,
                       n_samples=res.n_samples, u=u, p=p, model_p=model_p, t_v=val["t"] - val["t"][0],
                       u_v=uv, p_v=pv, model_p_v=model_pv, roll_v=roll_v, model_roll_v=model_roll,
                       sine_amp=amp, sine_freq=freq, duration_s=duration)


def cold_start_convergence(hold_s: float = 2.0, seed: int = 0) -> Convergence:
    """Complementary filter started level (no calibration) on a fish held still at a tilt: time until
    roll and pitch are within CONVERGENCE_TOL_DEG for good; and the same with the start-up calibration."""
    from sim.estimator import ComplementaryFilter
    from sim.frames import euler_to_quat, quat_to_euler, rotation_from_wxyz
    from sim.imu import Imu
    from sim.metrics import settling_time
    from sim.params import neutral

    params = neutral()
    roll, pitch = (math.radians(a) for a in COLD_START_ATTITUDE_DEG)
    q = euler_to_quat(roll, pitch, 0.0)
    f_body = rotation_from_wxyz(q).inv().apply([0.0, 0.0, -params.g])  # at rest: the reaction to gravity
    imu = Imu(params.imu, seed=seed)
    fs = params.imu.rate_hz
    n = int(round(hold_s * fs))
    samples = [imu.sample((0.0, 0.0, 0.0), tuple(f_body)) for _ in range(n)]
    t = np.arange(1, n + 1) / fs  # the estimate after sample k
    errors: list[np.ndarray] = []
    cold = ComplementaryFilter(fs=fs, calibration_s=0.0, initial_quaternion=(1.0, 0.0, 0.0, 0.0))
    for filt in (cold, ComplementaryFilter(fs=fs)):
        err = np.empty(n)
        for i, (gyr, acc) in enumerate(samples):
            filt.update(gyr, acc)
            r, p, _ = quat_to_euler(*filt.quaternion)
            err[i] = math.degrees(max(abs(r - roll), abs(p - pitch)))
        errors.append(err)
    cold_err, cal_err = errors
    return Convergence(true_roll_deg=COLD_START_ATTITUDE_DEG[0], true_pitch_deg=COLD_START_ATTITUDE_DEG[1],
                       tol_deg=CONVERGENCE_TOL_DEG, fs=fs, t=t,
                       cold_error_deg=cold_err, cold_convergence_s=settling_time(t, cold_err >= CONVERGENCE_TOL_DEG),
                       calibrated_error_deg=cal_err,
                       calibrated_convergence_s=settling_time(t, cal_err >= CONVERGENCE_TOL_DEG))


def exp_estimators(duration: float) -> EstimatorsResult:
    """Fig. 7: one IMU record through the complementary filter, gyro-only and accel-only."""
    from sim.scenarios import estimator_compare

    res = estimator_compare(duration)
    names = ("t", "true_roll", "true_pitch", "fused_roll", "fused_pitch", "gyro_only_roll", "gyro_only_pitch",
             "accel_only_roll", "accel_only_pitch")
    return EstimatorsResult(cols=_cols(res, names), metrics=dict(res.metrics), convergence=cold_start_convergence())


def exp_roll_step(duration: float, opts: dict[str, Any], params: dict[str, float]) -> RollRun:
    """Fig. 2, 10, 11, 12: hold a roll reference (on the holder unless opts say tethered=False)."""
    from sim.params import PRESETS as SIM_PRESETS
    from sim.scenarios import roll_step

    res = roll_step(duration, opts, params)
    name = str(opts.get("preset", "neutral"))
    preset = SIM_PRESETS[name]()
    aoa = float(opts.get("aoa", preset.fins.aoa))
    k_f = replace(preset, fins=replace(preset.fins, aoa=aoa)).k_f
    return RollRun(cols=_cols(res, ROLL_COLS), metrics=RollStepMetrics(**res.metrics), preset=name, aoa_rad=aoa,
                   k_f=k_f)


def exp_yaw_try(target_deg: float, duration: float, params: dict[str, float]) -> YawTry:
    """Fig. 13: one yaw setpoint from heading 0, reached by banking (roll saturated at ROLL_SAT)."""
    from sim.control import Setpoint
    from sim.frames import wrap_angle
    from sim.metrics import settling_time
    from sim.scenarios import CALIBRATION_S, ScenarioResult, after_calibration, make_vehicle

    veh = make_vehicle({"tethered": True}, params)
    res = ScenarioResult("yaw-try")
    dt = 1.0 / veh.config.control_hz
    sp_at = after_calibration(Setpoint(mode="yaw_hold", yaw_ref=math.radians(target_deg)))
    for _ in range(int(round(duration / dt))):
        sp = sp_at(veh.t)
        if sp is not None:
            veh.set_setpoint(sp)
        veh.advance(dt)
        res.add(veh.snapshot())
    t, yaw, true_yaw = res.array("t"), res.array("est_yaw"), res.array("true_yaw")
    err = np.degrees([abs(wrap_angle(math.radians(target_deg) - y)) for y in yaw])
    err_true = np.degrees([abs(wrap_angle(math.radians(target_deg) - y)) for y in true_yaw])
    metrics = YawTryMetrics(
        target_deg=float(target_deg), final_error_deg=float(np.mean(err[-25:])),
        true_final_error_deg=float(np.mean(err_true[-25:])),
        within_5deg_after_s=settling_time(t - CALIBRATION_S, err > 5.0, never=0.0),
        max_abs_roll_deg=math.degrees(float(np.max(np.abs(res.array("true_roll"))))),
        max_abs_pitch_deg=math.degrees(float(np.max(np.abs(res.array("true_pitch"))))),
        roll_sat_deg=math.degrees(veh.get_param("ROLL_SAT")))
    return YawTry(cols=_cols(res, ROLL_COLS), metrics=metrics)


def exp_sine(duration: float, params: dict[str, float]) -> SineRun:
    """Fig. 14: track Eq. 12 while swimming freely."""
    from sim.scenarios import roll_sine

    res = roll_sine(duration, {"amp": PAPER.sine_amp_rad, "freq": PAPER.sine_freq_hz}, params)
    return SineRun(cols=_cols(res, ROLL_COLS), metrics=SineMetrics(**res.metrics))


def exp_loops(duration: float, params: dict[str, float]) -> LoopsRun:
    """Fig. 15: banked-turn loops around the tank."""
    from sim.params import neutral
    from sim.scenarios import loops

    res = loops(duration, None, params)
    tank = neutral().tank
    return LoopsRun(cols=_cols(res, ROLL_COLS), metrics=LoopsMetrics(**res.metrics), tank=(tank.length, tank.width),
                    body_length=neutral().length)


def design_from(sysid: SysidResult) -> DesignResult:
    """Fig. 4: PD by the Bode method (45 deg) on the identified plant, with its Bode data."""
    from sim.control import DEFAULT_DELAY_S, DEFAULT_KD, DEFAULT_KP
    from sim.design import bode_data, design_pd, loop_margins

    k, a = sysid.k, sysid.a
    des = design_pd(k, a, pm_deg=PAPER.phase_margin_deg, delay=DEFAULT_DELAY_S)
    omega = np.logspace(-1, 2, 400)
    pm_paper_plant, _, _ = loop_margins(PAPER.k, PAPER.a, des.kp, des.kd, delay=DEFAULT_DELAY_S)
    return DesignResult(design=des, bode=bode_data(k, a, des.kp, des.kd, omega, delay=DEFAULT_DELAY_S),
                        pm_on_paper_plant_deg=pm_paper_plant, vehicle_default_kp=DEFAULT_KP,
                        vehicle_default_kd=DEFAULT_KD)


def _call(job: Job) -> tuple[str, object, float]:
    name, fn, args = job
    t0 = time.perf_counter()
    return name, fn(*args), time.perf_counter() - t0


# -- the job plan -----------------------------------------------------------------------------------
def _name(kind: str, key: object) -> str:
    """A job's name: the progress label and its key in summary.json "experiment_wall_s"."""
    return f"{kind}_{key}"


def _stage1(d: Durations) -> list[Job]:
    jobs: list[Job] = [("sysid", exp_sysid, (d.sysid, d.sysid_validation))]
    jobs += [(_name("aoa", a), exp_aoa, (a, d.aoa_settle, d.aoa_average)) for a in AOA_FIG1_DEG]
    jobs.append(("estimators", exp_estimators, (d.estimators,)))
    return jobs


def _stage2(d: Durations, gains: dict[str, float]) -> list[Job]:
    """Closed-loop experiments, flown with the gains designed on the identified plant; longest first."""
    g = dict(gains)
    jobs: list[Job] = [("loops", exp_loops, (d.loops, g))]
    jobs += [(_name("yaw", t), exp_yaw_try, (t, d.yaw_try, g)) for t in YAW_TARGETS_DEG]
    jobs += [("sine_pd", exp_sine, (d.sine, {**g, "ROLL_FF": 0.0})),
             ("sine_ff", exp_sine, (d.sine, {**g, "ROLL_FF": 1.0}))]
    jobs += [(_name("held", r), exp_roll_step, (d.held_roll, {"target": math.radians(r)}, g))
             for r in HELD_ROLL_DEG]
    jobs += [(_name("aoa_step", a), exp_roll_step,
              (d.roll_step, {"target": math.pi / 2, "aoa": math.radians(a)}, g)) for a in AOA_FIG2_DEG]
    jobs += [(_name("step", t), exp_roll_step, (d.roll_step, {"target": math.radians(t)}, g))
             for t in STEP_TARGETS_DEG]
    jobs += [(_name("preset", p), exp_roll_step, (d.roll_step, {"target": math.pi / 4, "preset": p}, g))
             for p in PRESETS]
    return jobs


def _take(raw: dict[str, object], name: str, kind: type[T]) -> T:
    value = raw[name]
    if not isinstance(value, kind):
        raise TypeError(f"experiment {name!r} returned {type(value).__name__}, not {kind.__name__}")
    return value


def _assemble(raw: dict[str, object], d: Durations, wall_s: dict[str, float]) -> ExperimentResults:
    """The finished jobs, by name, as the typed results of every figure."""
    return ExperimentResults(
        sysid=_take(raw, "sysid", SysidResult), design=_take(raw, "design", DesignResult),
        estimators=_take(raw, "estimators", EstimatorsResult),
        aoa={a: _take(raw, _name("aoa", a), AoaResult) for a in AOA_FIG1_DEG},
        aoa_steps={a: _take(raw, _name("aoa_step", a), RollRun) for a in AOA_FIG2_DEG},
        presets={p: _take(raw, _name("preset", p), RollRun) for p in PRESETS},
        steps={t: _take(raw, _name("step", t), RollRun) for t in STEP_TARGETS_DEG},
        held={r: _take(raw, _name("held", r), RollRun) for r in HELD_ROLL_DEG},
        yaw={t: _take(raw, _name("yaw", t), Run) for t in YAW_TARGETS_DEG},
        sine_pd=_take(raw, "sine_pd", Run), sine_ff=_take(raw, "sine_ff", Run),
        loops=_take(raw, "loops", LoopsRun), durations=d, wall_s=wall_s)


def run_experiments(quick: bool = False, progress: Progress | None = None, jobs: int | None = None
                    ) -> ExperimentResults:
    """Every experiment's data and the wall time each took. Two stages: the identification (with the
    open-loop runs beside it), then the closed-loop flights with the designed gains."""
    d = durations(quick)
    n_jobs = max(1, min(2, os.cpu_count() or 1) if jobs is None else int(jobs))
    stage1 = _stage1(d)
    total = len(stage1) + len(_stage2(d, {})) + 1
    raw: dict[str, object] = {}
    took: dict[str, float] = {}

    def done(name: str, value: object, seconds: float) -> None:
        raw[name] = value
        took[name] = seconds
        if progress is not None:
            progress(len(raw) / total, name)

    def after_sysid() -> list[Job]:
        t0 = time.perf_counter()
        design = design_from(_take(raw, "sysid", SysidResult))
        done("design", design, time.perf_counter() - t0)
        return _stage2(d, {"ROLL_KP": design.design.kp, "ROLL_KD": design.design.kd})

    if n_jobs == 1:
        for job in stage1:
            done(*_call(job))
        for job in after_sysid():
            done(*_call(job))
        return _assemble(raw, d, took)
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
            if not stage2_sent and "sysid" in raw:
                pending += [pool.apply_async(_call, (job,)) for job in after_sysid()]
                stage2_sent = True
            if pending:
                pending[0].wait(0.05)
    return _assemble(raw, d, took)
