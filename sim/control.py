"""Onboard roll/yaw controller: PD roll loop (Eq. 11 design), yaw-through-roll outer loop (Fig. 13),
reference generators (Eq. 12, loops of Fig. 15) and the identification excitation (Fig. 3).

Roll loop (§III, designed in sim/design.py on G(s) = k / (s (s + a)), Eq. 10-11):

    u_pd = Kp (phi_ref - phi) - Kd p_f          derivative on the measured rate p (no kick on steps),
                                                p_f = p through a first-order low-pass (d_filter_hz)
    u_i  = Ki * integral(phi_ref - phi)         optional; clamping anti-windup (beyond the paper)
    u_ff = ff [ (phi_ref'' + a phi_ref' + w_n^2 sin phi_ref) / k + Kd phi_ref' ]
                                                optional model-inverse feedforward from the reference
                                                generator's analytic derivatives (beyond the paper); the
                                                Kd phi_ref' term cancels what the D-on-measurement term
                                                takes away when phi tracks phi_ref, so that with ff = 1 an
                                                exact model gives zero tracking error
    u    = sat(u_pd + u_i + u_ff + u_exc, +-u_max)   |u| <= 0.5 is the range of Eq. 8

Yaw loop (Fig. 13): phi_ref = sat(K_psi wrap(psi_ref - psi), +-roll_sat); a positive roll (starboard
down) banks the fish into a starboard turn (positive yaw rate), so psi_ref > psi asks for positive roll.
Default K_psi = 2 (the paper gives none): on a toy yaw model psi' = c sin(phi), 45-90 deg yaw steps
settle within 5 deg in 15 s for c from 0.15 to 1 rad/s, while K_psi c stays below the ~4 rad/s roll loop.
Loops (Fig. 15): psi_ref ramps at loop_rate (IMU only: the robot has no position sensor), the bank
saturates likewise and the fish circles.
Sysid (Fig. 3): u = clip(N(0, sigma), +-u_max), a new sample every control period (zero-order hold),
or every `sysid_hold` s. Why the option: the flapping fins deliver k_f u (1 + cos 2 w t) (Eq. 9 before
averaging), so an input that changes every 20 ms is modulated by the 6 Hz ripple and the part of its
torque the finbeat-averaged model cannot explain is ~70 % of the signal; held for a half finbeat
(1/6 s, the period of cos 2 w t) the ripple integrates to ~0 over each hold. The hold times are kept on
average exact on the control grid (8 or 9 periods of 20 ms).
With `excitation_on_hold` the same noise is added to the roll_hold output (closed-loop identification;
the excitation is known and exposed as `u_exc` for sim/sysid.py's instrumental-variable method).

All inputs of `update` are estimates. A non-finite estimate is never propagated: the last finite value
is held for up to `fault_timeout` s (flag `input_fault`), then u = 0 until finite estimates return.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim.frames import wrap_angle
from sim.layout import Field, scalars
from sim.params import PAPER_A, PAPER_K

MODES = ("idle", "roll_hold", "roll_sine", "yaw_hold", "loops", "sysid")
U_LIMIT = 0.5  # |u| <= 0.5, the input range of Eq. 8; u_max may lower it, never raise it


# The default PD of sim/design.py: pm 45 deg at wc 4 rad/s on Eq. 11, designed with the fins' input
# delay. The fins take up a new u only at each stroke reversal (every half finbeat, 1/6 s at 3 Hz;
# sim/fins.py at Eq. 8), a sample-and-hold whose mean delay is a quarter finbeat, 1/12 s. Without it
# the roll step to pi/2 overshoots ~33 % on the full model instead of ~15 %. Precomputed so that
# building a controller does not import python-control; tests/test_control.py checks them.
DEFAULT_DELAY_S = 1.0 / 12.0
DEFAULT_KP = 0.6622778890800528
DEFAULT_KD = 0.1313354555026068


@dataclass
class ControlGains:
    """Tunable gains (mutable: the vehicle maps ROLL_KP, ROLL_KD, ROLL_KI, ROLL_FF, YAW_KP, ROLL_SAT here)."""

    kp: float = DEFAULT_KP  # 1/rad, Bode design of sim/design.py (pm 45 deg, wc 4 rad/s, fin delay)
    kd: float = DEFAULT_KD  # s/rad
    ki: float = 0.0  # 1/(rad s); 0 = the paper's PD. sim.design.integral_gain(kp, wc) ~ 0.32
    ff: float = 0.0  # feedforward weight: 0 = off, 1 = full model inverse
    yaw_kp: float = 2.0  # rad of roll per rad of yaw error (Fig. 13): bank saturates for errors > 30 deg
    yaw_kd: float = 0.0  # rad of roll per rad/s of yaw rate (outer-loop damping, beyond the paper)
    roll_sat: float = math.pi / 3  # rad, outer-loop bank limit phi_sat (Fig. 13)
    u_max: float = U_LIMIT
    d_filter_hz: float = 10.0  # Hz, derivative low-pass: 3.6 deg of lag at the 4 rad/s crossover
    plant_k: float = PAPER_K  # model used by the feedforward (Eq. 11)
    plant_a: float = PAPER_A
    plant_wn2: float = 0.0  # rad/s^2, restoring rho V g z_b / J of Eq. 4-5 in the feedforward (0: neutral)
    loop_rate: float = 0.3  # rad/s yaw-reference ramp in "loops" (period ~21 s, Fig. 15)
    sysid_sigma: float = 0.3  # std of the white-noise excitation (Fig. 3: u ~ N(0, 0.3))
    sysid_hold: float = 0.0  # s each excitation sample is held; <= dt: one control period (see module doc)
    fault_timeout: float = 0.25  # s a non-finite estimate is bridged by the last finite one


@dataclass
class Setpoint:
    """What the ground station asks for (cmd/setpoint)."""

    mode: str = "idle"
    roll_ref: float = 0.0  # rad, roll_hold
    yaw_ref: float = 0.0  # rad, yaw_hold
    sine_amp: float = math.pi / 2  # rad, Eq. 12
    sine_freq: float = 0.2  # Hz, Eq. 12 (§IV: 0.2 Hz)
    sysid_sigma: float | None = None  # None: gains.sysid_sigma
    excitation_on_hold: bool = False  # add the white-noise excitation to roll_hold (closed-loop sysid)

    def validate(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"unknown mode {self.mode!r}; expected one of {MODES}")
        for name in ("roll_ref", "yaw_ref", "sine_amp", "sine_freq"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite")
        if self.sine_freq < 0.0:
            raise ValueError("sine_freq must be >= 0")
        if self.sysid_sigma is not None and not (math.isfinite(self.sysid_sigma) and self.sysid_sigma >= 0):
            raise ValueError("sysid_sigma must be finite and >= 0")


# --- scalar helpers: plain Python used by Controller, and compiled as they are by sim._fastcontrol for the
# compiled vehicle loop (one definition for both; a helper here calls no other helper) -------------------
def sine_reference(t: float, amp: float, freq: float, t0: float = 0.0) -> tuple[float, float, float]:
    """Eq. 12: phi_ref = amp sin(2 pi f (t - t0)) and its exact first and second derivatives."""
    w = 2.0 * math.pi * freq
    ph = w * (t - t0)
    return amp * math.sin(ph), amp * w * math.cos(ph), -amp * w * w * math.sin(ph)


def yaw_to_roll(psi_ref: float, psi: float, yaw_kp: float, roll_sat: float, yaw_rate: float = 0.0,
                yaw_kd: float = 0.0) -> float:
    """Fig. 13 outer loop: phi_ref = sat(K_psi wrap(psi_ref - psi) - K_r psi_dot, +-phi_sat)."""
    cmd = yaw_kp * ((psi_ref - psi + math.pi) % (2.0 * math.pi) - math.pi) - yaw_kd * yaw_rate
    return max(-roll_sat, min(roll_sat, cmd))


def yaw_rate_estimate(r: float, roll: float, pitch: float) -> float:
    """psi_dot from the body yaw rate r: exact in a steady banked turn (r = psi_dot cos phi cos theta)."""
    c = max(0.5, abs(math.cos(roll) * math.cos(pitch)))
    return r / c


def loop_governor(loop_psi: float, yaw: float, yaw_kp: float, roll_sat: float) -> float:
    """Loops' reference governor: never lead the heading by more than the error that saturates the bank,
    so a ramp the fish cannot follow does not wind up (and wrap to the opposite turn)."""
    lead_max = roll_sat / yaw_kp if yaw_kp > 0 else math.pi / 2
    lead_max = min(lead_max, math.pi / 2)
    lead = (loop_psi - yaw + math.pi) % (2.0 * math.pi) - math.pi
    if abs(lead) > lead_max:
        return yaw + math.copysign(lead_max, lead)
    return loop_psi


def u_limit(u_max: float) -> float:
    """|u| bound: the gains' u_max, never above U_LIMIT (and U_LIMIT for a non-finite one)."""
    return min(abs(u_max), U_LIMIT) if math.isfinite(u_max) else U_LIMIT


def derivative_alpha(d_filter_hz: float, dt: float) -> float:
    """Gain of the first-order low-pass on the measured rate over dt (exact for a held input)."""
    return 1.0 - math.exp(-2.0 * math.pi * d_filter_hz * dt) if d_filter_hz > 0 else 1.0


def feedforward(ff: float, kd: float, plant_k: float, plant_a: float, plant_wn2: float, ref: float,
                ref_d: float, ref_dd: float) -> float:
    """u_ff = ff [(phi_ref'' + a phi_ref' + w_n^2 sin phi_ref) / k + Kd phi_ref'] (module docstring); 0 off."""
    if ff != 0.0 and plant_k > 0.0:
        model = (ref_dd + plant_a * ref_d + plant_wn2 * math.sin(ref)) / plant_k
        return ff * (model + kd * ref_d)
    return 0.0


def integral_step(integ: float, ki: float, err: float, v: float, saturated: bool, dt: float, u_max: float
                  ) -> float:
    """Clamping anti-windup: integrate unless saturated and the error pushes further into saturation."""
    if ki == 0.0:
        return 0.0
    if not (saturated and err * v > 0.0):
        integ += ki * err * dt
    return max(-u_max, min(u_max, integ))


# --- the controller as the compiled loop holds it (sim._fastcontrol's CG and CS, in these orders) ---------
# configuration CG: the ControlGains fields, the period, the setpoint (mode as its index in MODES)
GAIN_FIELDS = ("kp", "kd", "ki", "ff", "yaw_kp", "yaw_kd", "roll_sat", "u_max", "d_filter_hz", "plant_k",
               "plant_a", "plant_wn2", "loop_rate", "sysid_sigma", "sysid_hold", "fault_timeout")
CONFIG_FIELDS: tuple[Field, ...] = scalars(*GAIN_FIELDS, "dt", "mode", "roll_ref", "yaw_ref", "sine_amp",
                                           "sine_freq", "sp_sigma", "exc_on_hold")
# state CS: _State (optional times NaN when None; last_good as roll, pitch, yaw, p, r), the outputs the
# class exposes as attributes, and the next index into the block of excitation normals
STATE_FIELDS: tuple[Field, ...] = (
    *scalars("integ", "p_filt", "t_last", "t_mode", "loop_psi", "exc", "t_exc"), ("good", 5), ("t_good", 1),
    *scalars("roll_ref_eff", "roll_rate_ref", "yaw_ref_eff", "u", "u_pd", "u_i", "u_ff", "u_exc", "saturated",
             "input_fault", "fault_count", "zidx"))


@dataclass
class _State:
    integ: float = 0.0  # integral contribution to u (already multiplied by Ki)
    p_filt: float = 0.0
    t_last: float | None = None
    t_mode: float = 0.0  # time the current mode (or sine) started
    loop_psi: float | None = None  # loops: ramping yaw reference (unwrapped)
    exc: float = 0.0  # held excitation sample
    t_exc: float | None = None  # time the next excitation sample is due
    last_good: dict[str, float] = field(default_factory=dict)
    t_good: float | None = None


class Controller:
    """The 50 Hz roll/yaw controller. `update` returns u in [-u_max, u_max] and never NaN."""

    def __init__(self, gains: ControlGains, dt: float = 0.02, seed: int | None = 0) -> None:
        if not dt > 0.0:
            raise ValueError("dt must be positive")
        self.gains = gains
        self.dt = float(dt)
        self.setpoint = Setpoint()
        self._seed = seed
        self._rng = np.random.default_rng(seed)
        self._s = _State()
        self._clear_outputs()

    @property
    def rng(self) -> np.random.Generator:
        """The excitation's noise stream: the compiled loop draws its blocks of normals from it."""
        return self._rng

    def _clear_outputs(self) -> None:
        self.roll_ref_eff = 0.0
        self.roll_rate_ref = 0.0
        self.yaw_ref_eff = 0.0
        self.u = 0.0
        self.u_pd = 0.0
        self.u_i = 0.0
        self.u_ff = 0.0
        self.u_exc = 0.0
        self.saturated = False
        self.input_fault = False
        self.fault_count = 0

    def reset(self) -> None:
        """Forget all dynamic state (integrator, filter, references, held inputs); keep gains/setpoint."""
        self._s = _State()
        self._rng = np.random.default_rng(self._seed)
        self._clear_outputs()

    def set_setpoint(self, sp: Setpoint, t: float) -> None:
        """Switch the setpoint at time t. A new mode resets the integrator and restarts references
        (sine phase at t, loops ramp from the current heading); a new reference in the same mode keeps
        the integrator. Raises ValueError on an invalid setpoint (the old one stays)."""
        sp.validate()
        old = self.setpoint
        new_mode = sp.mode != old.mode
        if new_mode:
            self._s.integ = 0.0
            self._s.loop_psi = None
            self._s.t_exc = None
        if new_mode or (sp.mode == "roll_sine" and (sp.sine_amp, sp.sine_freq) != (old.sine_amp, old.sine_freq)):
            self._s.t_mode = float(t) if math.isfinite(t) else (self._s.t_last or 0.0)
        self.setpoint = Setpoint(**vars(sp))

    # --- helpers -----------------------------------------------------------------------------------

    def _clean_inputs(self, t: float, vals: dict[str, float]) -> dict[str, float] | None:
        """Replace non-finite estimates by the last finite ones; None once that is too old."""
        s = self._s
        bad = [k for k, v in vals.items() if not math.isfinite(v)]
        if not bad:
            s.last_good = dict(vals)
            s.t_good = t
            self.input_fault = False
            return vals
        self.input_fault = True
        self.fault_count += 1
        if s.t_good is None or t - s.t_good > self.gains.fault_timeout:
            return None
        return {k: (s.last_good.get(k, 0.0) if k in bad else v) for k, v in vals.items()}

    def _excitation(self, t: float, sigma: float, u_max: float) -> float:
        """Clipped white noise, a new sample when due (every control period or every sysid_hold s)."""
        s = self._s
        hold = self.gains.sysid_hold if math.isfinite(self.gains.sysid_hold) else 0.0
        hold = max(hold, self.dt)
        if s.t_exc is None or t >= s.t_exc - 1e-3 * self.dt or t < s.t_exc - 2.0 * hold:
            s.exc = float(np.clip(self._rng.normal(0.0, sigma), -u_max, u_max)) if sigma > 0 else 0.0
            # Next due time on an exact grid (no accumulation of the rounding to control periods).
            s.t_exc = t + hold if s.t_exc is None or abs(t - s.t_exc) > hold else s.t_exc + hold
        return s.exc

    def _references(self, t: float, x: dict[str, float], dt: float) -> tuple[float, float, float]:
        """(phi_ref, phi_ref', phi_ref'') for the current mode; sets yaw_ref_eff."""
        g, sp, s = self.gains, self.setpoint, self._s
        mode = sp.mode
        self.yaw_ref_eff = x["yaw"]
        if mode == "roll_hold":
            return sp.roll_ref, 0.0, 0.0
        if mode == "roll_sine":
            return sine_reference(t, sp.sine_amp, sp.sine_freq, s.t_mode)
        if mode == "yaw_hold":
            self.yaw_ref_eff = wrap_angle(sp.yaw_ref)
            return yaw_to_roll(sp.yaw_ref, x["yaw"], g.yaw_kp, g.roll_sat, self._yaw_rate(x), g.yaw_kd), 0.0, 0.0
        if mode == "loops":
            if s.loop_psi is None:
                s.loop_psi = x["yaw"]
            s.loop_psi += g.loop_rate * dt
            s.loop_psi = loop_governor(s.loop_psi, x["yaw"], g.yaw_kp, g.roll_sat)
            self.yaw_ref_eff = wrap_angle(s.loop_psi)
            return yaw_to_roll(s.loop_psi, x["yaw"], g.yaw_kp, g.roll_sat, self._yaw_rate(x), g.yaw_kd), 0.0, 0.0
        return 0.0, 0.0, 0.0

    @staticmethod
    def _yaw_rate(x: dict[str, float]) -> float:
        return yaw_rate_estimate(x["r"], x["roll"], x["pitch"])

    # --- the 50 Hz step ----------------------------------------------------------------------------

    def update(self, t: float, roll: float, pitch: float, yaw: float, p: float, r: float) -> float:
        """One control step from attitude/rate estimates (rad, rad/s); returns u."""
        g, sp, s = self.gains, self.setpoint, self._s
        t = float(t)
        if not math.isfinite(t):
            t = (s.t_last + self.dt) if s.t_last is not None else 0.0
        dt = self.dt
        if s.t_last is not None and 0.0 < t - s.t_last < 5.0 * self.dt:
            dt = t - s.t_last
        s.t_last = t
        u_max = u_limit(g.u_max)
        self.u_pd = self.u_i = self.u_ff = self.u_exc = 0.0
        self.saturated = False

        x = self._clean_inputs(t, {"roll": float(roll), "pitch": float(pitch), "yaw": float(yaw),
                                   "p": float(p), "r": float(r)})
        if sp.mode == "sysid":
            sigma = g.sysid_sigma if sp.sysid_sigma is None else sp.sysid_sigma
            self.u_exc = self._excitation(t, sigma, u_max)
            self.roll_ref_eff = self.roll_rate_ref = 0.0
            self.u = self.u_exc
            return self.u
        if sp.mode == "idle" or x is None:
            self.u = 0.0
            return self.u

        s.p_filt += derivative_alpha(g.d_filter_hz, dt) * (x["p"] - s.p_filt)  # derivative on a low-passed rate

        ref, ref_d, ref_dd = self._references(t, x, dt)
        self.roll_ref_eff, self.roll_rate_ref = ref, ref_d
        err = wrap_angle(ref - x["roll"])
        self.u_pd = g.kp * err - g.kd * s.p_filt
        self.u_ff = feedforward(g.ff, g.kd, g.plant_k, g.plant_a, g.plant_wn2, ref, ref_d, ref_dd)
        if sp.mode == "roll_hold" and sp.excitation_on_hold:
            sigma = g.sysid_sigma if sp.sysid_sigma is None else sp.sysid_sigma
            self.u_exc = self._excitation(t, sigma, u_max)
        self.u_i = s.integ if g.ki != 0.0 else 0.0
        v = self.u_pd + self.u_i + self.u_ff + self.u_exc
        if not math.isfinite(v):  # e.g. a NaN gain: never command it
            self.input_fault = True
            self.u = 0.0
            return self.u
        u = max(-u_max, min(u_max, v))
        self.saturated = u != v
        s.integ = integral_step(s.integ, g.ki, err, v, self.saturated, dt, u_max)
        self.u = u
        return u
