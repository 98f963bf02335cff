"""Compiled flight-control kernels (numba) for the compiled vehicle loop: the 50 Hz roll/yaw controller of
`sim.control` (PD on Eq. 11, feedforward, integral with anti-windup, yaw-through-roll of Fig. 13, the loops
ramp of Fig. 15, the sysid excitation of Fig. 3) and the depth keeper of `sim.depth` (banked-turn trim and
depth hold on the collective amplitude), as scalar code on flat float64 arrays.

`sim.control.Controller` and `sim.depth.DepthKeeper` stay the readable versions; the arithmetic both need is
one set of plain-Python helpers in those modules, compiled here as they are, so each formula is written once.
tests/unit/test_fastloop.py checks, step by step, that both give the same outputs to the bit.

Controller: configuration CG (the gains of `ControlGains` and the setpoint) and state CS (dynamic state and
the outputs the readable class exposes as attributes). Optional values of the readable class (`t_last`,
`loop_psi`, `t_exc`, `t_good`, `sysid_sigma`) are NaN when None. The excitation's normals come from the
controller's own seeded Generator in blocks (array Z, next index CS[ZIDX]): the same stream as the readable
class's one draw at a time (numpy's normal(0, s) is 0 + s N(0, 1)).

Depth keeper: configuration DG, state DS; the depth and reference are NaN before the first reading.
"""

from __future__ import annotations

import math

from sim import control as _ctl
from sim import depth as _dep
from sim._jit import kernels
from sim._jitcache import drop_stale_caches
from sim.control import MODES
from sim.frames import wrap_angle
from sim.layout import offsets, size

drop_stale_caches(__file__, ("_fastcontrol.py", "control.py", "depth.py", "frames.py", "layout.py"))

IDLE, ROLL_HOLD, ROLL_SINE, YAW_HOLD, LOOPS, SYSID = range(6)  # the index of the mode in MODES
assert MODES == ("idle", "roll_hold", "roll_sine", "yaw_hold", "loops", "sysid")

# --- controller configuration CG and state CS: sim.control.CONFIG_FIELDS / STATE_FIELDS, in their orders ---
(KP, KD, KI, FF, YAW_KP, YAW_KD, ROLL_SAT, U_MAX, D_FILTER_HZ, PLANT_K, PLANT_A, PLANT_WN2, LOOP_RATE,
 SYSID_SIGMA, SYSID_HOLD, FAULT_TIMEOUT, DT, MODE, ROLL_REF, YAW_REF, SINE_AMP, SINE_FREQ, SP_SIGMA,
 EXC_ON_HOLD) = offsets(_ctl.CONFIG_FIELDS)
N_CG = size(_ctl.CONFIG_FIELDS)
(INTEG, P_FILT, T_LAST, T_MODE, LOOP_PSI, EXC, T_EXC, GOOD, T_GOOD, ROLL_REF_EFF, ROLL_RATE_REF, YAW_REF_EFF, U,
 U_PD, U_I, U_FF, U_EXC, SATURATED, INPUT_FAULT, FAULT_COUNT, ZIDX) = offsets(_ctl.STATE_FIELDS)
N_CS = size(_ctl.STATE_FIELDS)

# --- depth keeper configuration DG and state DS: sim.depth.CONFIG_FIELDS / STATE_FIELDS ----------------------
D_DT, THRUST_PER_LIFT, TRIM_BANK, HOLD, D_KP, D_KD, D_KI, SENSOR_RATE, RATE_ALPHA = offsets(_dep.CONFIG_FIELDS)
N_DG = size(_dep.CONFIG_FIELDS)
COLLECTIVE, DEPTH_REF, DEPTH, DEPTH_PREV, RATE, INTEGRAL, D_MODE = offsets(_dep.STATE_FIELDS)
N_DS = size(_dep.STATE_FIELDS)

njit = kernels(globals())  # numba.njit, swapped in by sim._jit.load: the module starts as plain Python
_jit = njit(cache=True, error_model="numpy")
_inline = njit(error_model="numpy", inline="always")  # the shared scalar helpers, inlined where called
_wrap = _inline(wrap_angle)
_sine = _inline(_ctl.sine_reference)
_yaw_to_roll = _inline(_ctl.yaw_to_roll)
_yaw_rate = _inline(_ctl.yaw_rate_estimate)
_governor = _inline(_ctl.loop_governor)
_u_limit = _inline(_ctl.u_limit)
_alpha = _inline(_ctl.derivative_alpha)
_feedforward = _inline(_ctl.feedforward)
_integral = _inline(_ctl.integral_step)
_share = _inline(_dep.vertical_share)
_lift = _inline(_dep.hold_lift)
_collective = _inline(_dep.collective_of)
_INTEGRAL_LIMIT = _dep.INTEGRAL_LIMIT


@_jit
def ctl_setpoint(CS, CG, mode, roll_ref, yaw_ref, amp, freq, sigma, exc_on_hold, t):  # noqa: ANN001
    """Controller.set_setpoint on the arrays (already validated): a new mode resets the integrator and the
    references; a new sine restarts its phase at t."""
    new_mode = mode != CG[MODE]
    if new_mode:
        CS[INTEG] = 0.0
        CS[LOOP_PSI] = math.nan
        CS[T_EXC] = math.nan
    if new_mode or (mode == ROLL_SINE and (amp != CG[SINE_AMP] or freq != CG[SINE_FREQ])):
        t_last = CS[T_LAST] if CS[T_LAST] == CS[T_LAST] else 0.0
        CS[T_MODE] = t if math.isfinite(t) else t_last
    CG[MODE], CG[ROLL_REF], CG[YAW_REF], CG[SINE_AMP], CG[SINE_FREQ] = mode, roll_ref, yaw_ref, amp, freq
    CG[SP_SIGMA], CG[EXC_ON_HOLD] = sigma, exc_on_hold


@_jit
def _excitation(CS, CG, Z, t, sigma, u_max):  # noqa: ANN001
    """Clipped white noise, a new sample when due (Controller._excitation)."""
    dt = CG[DT]
    hold = CG[SYSID_HOLD] if math.isfinite(CG[SYSID_HOLD]) else 0.0
    hold = max(hold, dt)
    te = CS[T_EXC]
    none = te != te
    if none or t >= te - 1e-3 * dt or t < te - 2.0 * hold:
        if sigma > 0:
            k = int(CS[ZIDX])
            CS[ZIDX] = k + 1
            CS[EXC] = min(max(0.0 + sigma * Z[k], -u_max), u_max)
        else:
            CS[EXC] = 0.0
        CS[T_EXC] = t + hold if none or abs(t - te) > hold else te + hold
    return CS[EXC]


@_jit
def _clean(CS, CG, t, roll, pitch, yaw, p, r):  # noqa: ANN001
    """Controller._clean_inputs: (usable, roll, pitch, yaw, p, r) with a non-finite estimate replaced by the
    last finite one; not usable once that is too old."""
    if math.isfinite(roll) and math.isfinite(pitch) and math.isfinite(yaw) and math.isfinite(p) and math.isfinite(r):
        CS[GOOD], CS[GOOD + 1], CS[GOOD + 2], CS[GOOD + 3], CS[GOOD + 4] = roll, pitch, yaw, p, r
        CS[T_GOOD] = t
        CS[INPUT_FAULT] = 0.0
        return True, roll, pitch, yaw, p, r
    CS[INPUT_FAULT] = 1.0
    CS[FAULT_COUNT] += 1.0
    tg = CS[T_GOOD]
    if tg != tg or t - tg > CG[FAULT_TIMEOUT]:
        return False, roll, pitch, yaw, p, r
    return (True, roll if math.isfinite(roll) else CS[GOOD], pitch if math.isfinite(pitch) else CS[GOOD + 1],
            yaw if math.isfinite(yaw) else CS[GOOD + 2], p if math.isfinite(p) else CS[GOOD + 3],
            r if math.isfinite(r) else CS[GOOD + 4])


@_jit
def ctl_update(CS, CG, Z, t, roll, pitch, yaw, p, r):  # noqa: ANN001 - Controller.update, on the arrays
    """One control step from attitude/rate estimates (rad, rad/s); returns u (Controller.update)."""
    dt = CG[DT]
    tl = CS[T_LAST]
    if not math.isfinite(t):
        t = tl + dt if tl == tl else 0.0
    if tl == tl and 0.0 < t - tl < 5.0 * CG[DT]:
        dt = t - tl
    CS[T_LAST] = t
    u_max = _u_limit(CG[U_MAX])
    CS[U_PD] = CS[U_I] = CS[U_FF] = CS[U_EXC] = 0.0
    CS[SATURATED] = 0.0
    good, roll, pitch, yaw, p, r = _clean(CS, CG, t, roll, pitch, yaw, p, r)
    mode = int(CG[MODE])
    sigma = CG[SYSID_SIGMA] if CG[SP_SIGMA] != CG[SP_SIGMA] else CG[SP_SIGMA]
    if mode == SYSID:
        CS[U_EXC] = _excitation(CS, CG, Z, t, sigma, u_max)
        CS[ROLL_REF_EFF] = CS[ROLL_RATE_REF] = 0.0
        CS[U] = CS[U_EXC]
        return CS[U]
    if mode == IDLE or not good:
        CS[U] = 0.0
        return 0.0

    CS[P_FILT] += _alpha(CG[D_FILTER_HZ], dt) * (p - CS[P_FILT])
    ref, ref_d, ref_dd = 0.0, 0.0, 0.0
    CS[YAW_REF_EFF] = yaw
    if mode == ROLL_HOLD:
        ref = CG[ROLL_REF]
    elif mode == ROLL_SINE:
        ref, ref_d, ref_dd = _sine(t, CG[SINE_AMP], CG[SINE_FREQ], CS[T_MODE])
    elif mode == YAW_HOLD:
        CS[YAW_REF_EFF] = _wrap(CG[YAW_REF])
        ref = _yaw_to_roll(CG[YAW_REF], yaw, CG[YAW_KP], CG[ROLL_SAT], _yaw_rate(r, roll, pitch), CG[YAW_KD])
    elif mode == LOOPS:
        if CS[LOOP_PSI] != CS[LOOP_PSI]:
            CS[LOOP_PSI] = yaw
        CS[LOOP_PSI] += CG[LOOP_RATE] * dt
        CS[LOOP_PSI] = _governor(CS[LOOP_PSI], yaw, CG[YAW_KP], CG[ROLL_SAT])
        CS[YAW_REF_EFF] = _wrap(CS[LOOP_PSI])
        ref = _yaw_to_roll(CS[LOOP_PSI], yaw, CG[YAW_KP], CG[ROLL_SAT], _yaw_rate(r, roll, pitch), CG[YAW_KD])
    CS[ROLL_REF_EFF], CS[ROLL_RATE_REF] = ref, ref_d
    err = _wrap(ref - roll)
    CS[U_PD] = CG[KP] * err - CG[KD] * CS[P_FILT]
    CS[U_FF] = _feedforward(CG[FF], CG[KD], CG[PLANT_K], CG[PLANT_A], CG[PLANT_WN2], ref, ref_d, ref_dd)
    if mode == ROLL_HOLD and CG[EXC_ON_HOLD] != 0.0:
        CS[U_EXC] = _excitation(CS, CG, Z, t, sigma, u_max)
    CS[U_I] = CS[INTEG] if CG[KI] != 0.0 else 0.0
    v = CS[U_PD] + CS[U_I] + CS[U_FF] + CS[U_EXC]
    if not math.isfinite(v):  # e.g. a NaN gain: never command it
        CS[INPUT_FAULT] = 1.0
        CS[U] = 0.0
        return 0.0
    u = max(-u_max, min(u_max, v))
    saturated = u != v
    CS[SATURATED] = 1.0 if saturated else 0.0
    CS[INTEG] = _integral(CS[INTEG], CG[KI], err, v, saturated, dt, u_max)
    CS[U] = u
    return u


@_jit
def depth_measure(DS, DG, depth_m):  # noqa: ANN001
    """DepthKeeper.measure: a reading of the depth sensor."""
    if not math.isfinite(depth_m):
        return
    prev = DS[DEPTH_PREV]
    if prev == prev:
        raw = (depth_m - prev) * DG[SENSOR_RATE]
        DS[RATE] += DG[RATE_ALPHA] * (raw - DS[RATE])
    DS[DEPTH_PREV] = depth_m
    DS[DEPTH] = depth_m


@_jit
def depth_update(DS, DG, mode, roll, pitch):  # noqa: ANN001
    """DepthKeeper.update: the collective for the mode and the estimated attitude."""
    if mode != DS[D_MODE]:
        DS[D_MODE] = mode
        DS[DEPTH_REF] = DS[DEPTH]
        DS[INTEGRAL] = 0.0
    tilt = _share(roll, pitch, DG[THRUST_PER_LIFT])
    steering = mode == YAW_HOLD or mode == LOOPS
    bank = DG[TRIM_BANK] != 0.0 and steering
    holding = DG[HOLD] != 0.0 and steering and DS[DEPTH] == DS[DEPTH] and DS[DEPTH_REF] == DS[DEPTH_REF]
    lift = 1.0
    if holding:
        err = DS[DEPTH] - DS[DEPTH_REF]
        if DG[D_KI] > 0.0:
            DS[INTEGRAL] = max(-_INTEGRAL_LIMIT, min(_INTEGRAL_LIMIT, DS[INTEGRAL] + DG[D_KI] * err * DG[D_DT]))
        lift = _lift(err, DS[INTEGRAL], DS[RATE], DG[D_KP], DG[D_KD])
    DS[COLLECTIVE] = _collective(tilt, lift, holding, bank)
    return DS[COLLECTIVE]
