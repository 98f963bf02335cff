"""One-click model-based tuning (issue 8): closed-loop identification on the live vehicle, PD design on
the identified plant, apply with undo. `Tuner` is the flow as a reusable class (the dashboard's Tune tab
drives it); `boxfish tune` is its headless twin.

Identification (Fig. 3, closed loop). The tuner holds the fish at a gentle roll_hold with white noise of
std `sigma` added to u onboard (Setpoint.excitation_sigma), records State from the bus and fits
G(s) = k / (s (s + a)) (Eq. 10) with sim/sysid.py. Two facts shape the fit:
- The fins latch u at each stroke reversal (Eq. 8, sim/fins.py): the plant integrates a half-beat
  sample-and-hold of the command, not the 50 Hz u. State's differential amplitudes amp_l/amp_r are
  those of the latched u (amp (0.5 +- u_applied)), so the applied input is read back from them and its
  switch times are located on the half-beat grid (phase fitted to the observed changes). The fit uses
  the mean applied u over each telemetry interval, the convention of sim/experiments.py.
- The data are closed loop: u depends on the noisy measurements. The fit is sim/sysid.py's output
  error ("oe") on the measured applied input (the direct closed-loop method): the one-step model
  prediction depends on past inputs only, and the measurement noise of the fed-back rate is white, so it
  stays consistent. The instrumental-variable method on the known excitation (State.u_exc, "iv") was
  tried and on this vehicle is far noisier: the half-beat latch decorrelates the 50 Hz excitation from
  the applied input (measured: k and a 5-30 % off for OE's 2-3 % / 5-7 %, seeds 0-2, tethered fish,
  Kp/3, sigma 0.15). `fit_record(method="iv")` keeps it available; it needs the excitation.
The record is split: the first 75 % identifies, the last 25 % validates (NRMSE fit, initial rate fitted).
Timestamps are vehicle time (State.t), so a sim run faster than real time gives the same record.

Safety: the excitation setpoint is re-sent every 0.2 s with a 1 s ttl (a crashed tuner lets the vehicle
failsafe); the tuner announces itself as a ground station; |roll| > 45 deg, FAILSAFE or CONTACT aborts.
Abort (operator or automatic) restores the setpoint the vehicle reported before (mode and references,
from State) and the gains read before.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from groundstation import protocol
from groundstation.bus import Bus, add_bus_arguments, config_from_args, new_gs_id, open_session
from groundstation.protocol import Flags
from sim import sysid
from sim.control import DEFAULT_DELAY_S

Array = npt.NDArray[np.float64]
Progress = Callable[[float, str], None]  # (fraction 0..1, what is happening)

DEFAULT_SIGMA = 0.15  # u units: half the paper's 0.3, which rolls a Kp/3 fish past 45 deg on the holder
DEFAULT_DURATION_S = 36.0  # s of vehicle time recorded (after the settle time)
DEFAULT_SETTLE_S = 2.0  # s of vehicle time discarded after the excitation starts (transient)
DEFAULT_BEAT_HZ = 3.0  # fin beat frequency when FIN_FREQ cannot be read
MAX_ROLL_RAD = math.radians(45.0)
RESEND_S = 0.2  # wall s between excitation setpoints
SETPOINT_TTL_S = 1.0
STALL_S = 3.0  # wall s without a State before giving up
ESTIMATION_SHARE = 0.75
GAINS = ("ROLL_KP", "ROLL_KD")


class TuneAborted(RuntimeError):
    """Identification stopped (operator abort, safety limit, lost telemetry); the vehicle was restored."""


# ----------------------------------------------------------------------------------------------------
# Results as plain data


@dataclass(frozen=True)
class Identification:
    """Identified plant and the record behind it (arrays as lists: ready for JSON and plots)."""

    k: float
    a: float
    fit_percent: float  # NRMSE fit on the held-out validation part
    fit_estimation_percent: float
    method: str
    n_samples: int
    fs: float
    offset: float
    sigma: float
    duration_s: float
    max_roll_deg: float
    input_shift: int = 0  # samples: State n + shift's input paired with State n's rate (see fit_record)
    t: list[float] = field(default_factory=list)  # s, vehicle time of the validation samples
    u: list[float] = field(default_factory=list)  # applied u (mean over each sample interval)
    p: list[float] = field(default_factory=list)  # rad/s, measured roll rate
    p_model: list[float] = field(default_factory=list)  # rad/s, model rate on the same input
    stamp: float = 0.0  # wall time.time() at the end

    def to_dict(self, samples: bool = True) -> dict[str, Any]:
        d = asdict(self)
        if not samples:
            for key in ("t", "u", "p", "p_model"):
                d.pop(key)
        return d


@dataclass(frozen=True)
class Proposal:
    """Proposed PD gains for an identified plant, with margins and step responses (proposed vs current)."""

    k: float
    a: float
    kp: float
    kd: float
    pm_deg: float  # requested
    wc: float | None  # requested crossover (None: sim.design default)
    delay_s: float
    phase_margin_deg: float
    gain_margin_db: float
    crossover_rad_s: float
    overshoot_percent: float
    settling_s: float
    current_kp: float
    current_kd: float
    current_phase_margin_deg: float
    current_gain_margin_db: float
    current_crossover_rad_s: float
    t: list[float] = field(default_factory=list)
    step_proposed: list[float] = field(default_factory=list)
    step_current: list[float] = field(default_factory=list)

    def to_dict(self, samples: bool = True) -> dict[str, Any]:
        d = asdict(self)
        if not samples:
            for key in ("t", "step_proposed", "step_current"):
                d.pop(key)
        return d


@dataclass(frozen=True)
class HistoryEntry:
    """One applied gain set: when, on which identified plant, what the vehicle confirmed, what it replaced."""

    stamp: float
    k: float
    a: float
    gains: dict[str, float]
    previous: dict[str, float]
    action: str = "apply"  # apply | undo


# ----------------------------------------------------------------------------------------------------
# Fitting (pure functions)


def applied_from_amplitudes(u_cmd: Array, amp_l: Array, amp_r: Array) -> Array:
    """u the fins execute, from the differential amplitudes amp (0.5 +- u) (Eq. 8); where the
    amplitudes are unknown (zero) the command stands in."""
    total = amp_l + amp_r
    ok = total > 1e-9
    out = np.array(u_cmd, dtype=float)
    out[ok] = (amp_l[ok] - amp_r[ok]) / (2.0 * total[ok])
    return out


def latch_phase(t: Array, u_obs: Array, half_beat: float, steps: int = 400) -> float | None:
    """Offset t0 in [0, half_beat) of the latch grid t0 + n half_beat that best explains the observed
    changes of the applied u (each change lies between two samples); None if u never changes."""
    changed = np.nonzero(np.abs(np.diff(u_obs)) > 1e-9)[0]
    if changed.size == 0:
        return None
    lo, hi = t[changed], t[changed + 1]
    cands = np.arange(steps) * (half_beat / steps)
    # a latch t0 + n h lies in (lo, hi] iff floor((hi - t0)/h) >= ceil((lo - t0)/h) with lo excluded
    score = np.array([np.count_nonzero(np.floor((hi - c) / half_beat) - np.floor((lo - c) / half_beat) >= 1)
                      for c in cands])
    best = np.nonzero(score == score.max())[0]
    # the best offsets form a circular run: take its middle
    if best[0] == 0 and best[-1] == steps - 1 and best.size < steps:
        gaps = np.nonzero(np.diff(best) > 1)[0]
        if gaps.size:
            best = np.concatenate([best[gaps[0] + 1:], best[:gaps[0] + 1] + steps])
    mid = best[best.size // 2] if np.all(np.diff(best) == 1) else best[0]
    return float(cands[mid % steps]) if mid < steps else float(cands[mid - steps])


def applied_input(t: Array, u_obs: Array, half_beat: float) -> tuple[Array, Array]:
    """Piecewise-constant applied input: breakpoints b (len m+1) and values v (len m) on [b_i, b_i+1).

    Values change only at latch times (the half-beat grid); each latch interval takes the median of
    the samples inside it (the previous value if none)."""
    t0 = latch_phase(t, u_obs, half_beat)
    if t0 is None:
        return np.array([t[0], t[-1] + 1.0]), np.array([u_obs[0]])
    n0 = math.floor((t[0] - t0) / half_beat)
    n1 = math.ceil((t[-1] - t0) / half_beat) + 1
    b = t0 + half_beat * np.arange(n0, n1 + 1)
    idx = np.searchsorted(b, t, side="right") - 1  # latch interval of each sample
    v = np.empty(b.size - 1)
    last = float(u_obs[0])
    for i in range(v.size):
        inside = u_obs[idx == i]
        last = float(np.median(inside)) if inside.size else last
        v[i] = last
    return b, v


def interval_means(b: Array, v: Array, grid: Array) -> Array:
    """Mean of the piecewise-constant input over each [grid_n, grid_n+1] (exact, via its integral)."""
    cum = np.concatenate([[0.0], np.cumsum(v * np.diff(b))])
    integral = np.interp(grid, b, cum)
    return np.diff(integral) / np.diff(grid)


def fit_record(t: npt.ArrayLike, p: npt.ArrayLike, u_cmd: npt.ArrayLike, u_exc: npt.ArrayLike,
               amp_l: npt.ArrayLike, amp_r: npt.ArrayLike, *, beat_hz: float = DEFAULT_BEAT_HZ,
               sigma: float = float("nan"), max_roll_deg: float = float("nan"), method: str = "oe",
               shifts: tuple[int, ...] = (-1, 0, 1)) -> Identification:
    """Identify k, a from a closed-loop State record (see module docstring).

    `shifts`: input/output alignments tried, in samples (the input columns of State n + s paired with
    the rate of State n); the one whose model fits the estimation part best is kept (delay estimation).
    Why: a telemetry path may pair quantities of different ticks. Measured: through the MAVLink bridge a
    State carries the rate of tick n with the actuators of tick n - 1 (ATTITUDE is sent, and triggers
    the State, before ACTUATOR_OUTPUT_STATUS), which unaligned biases a by +10 %.
    """
    cols = [np.asarray(x, dtype=float).reshape(-1) for x in (t, p, u_cmd, u_exc, amp_l, amp_r)]
    order = np.argsort(cols[0], kind="stable")
    cols = [c[order] for c in cols]
    keep = np.concatenate([[True], np.diff(cols[0]) > 1e-6])
    t, p, u_cmd, u_exc, amp_l, amp_r = (c[keep] for c in cols)
    if t.size < 40:
        raise ValueError(f"only {t.size} telemetry samples: too few to identify")
    best: Identification | None = None
    for shift in shifts:
        out, inp = slice(max(0, -shift), t.size - max(0, shift)), slice(max(0, shift), t.size - max(0, -shift))
        ident = _fit_aligned(t[out], p[out], u_cmd[inp], u_exc[inp], amp_l[inp], amp_r[inp], beat_hz, method,
                             sigma, max_roll_deg, shift)
        if best is None or ident.fit_estimation_percent > best.fit_estimation_percent:
            best = ident
    assert best is not None
    return best


def _fit_aligned(t: Array, p: Array, u_cmd: Array, u_exc: Array, amp_l: Array, amp_r: Array, beat_hz: float,
                 method: str, sigma: float, max_roll_deg: float, shift: int) -> Identification:
    dt = float(np.median(np.diff(t)))
    fs = 1.0 / dt
    grid = t[0] + dt * np.arange(int(math.floor((t[-1] - t[0]) / dt)) + 1)
    u_obs = applied_from_amplitudes(u_cmd, amp_l, amp_r)
    b, v = applied_input(t, u_obs, 0.5 / beat_hz)
    u = interval_means(b, v, np.append(grid, grid[-1] + dt))
    pg = np.interp(grid, t, p)
    rg = u_exc[np.clip(np.searchsorted(t, grid + 1e-9, side="right") - 1, 0, t.size - 1)]
    n_est = int(ESTIMATION_SHARE * grid.size)
    est, val = slice(0, n_est), slice(n_est, grid.size)
    res = sysid.identify(u[est], pg[est], fs, method=method, excitation=rg[est] if method != "oe" else None,
                         validation=(u[val], pg[val]))
    model = _model_rate(res.k, res.a, res.offset, u[val], pg[val], fs)
    return Identification(k=res.k, a=res.a, fit_percent=res.fit_percent,
                          fit_estimation_percent=res.fit_estimation_percent, method=res.method,
                          n_samples=int(grid.size), fs=fs, offset=res.offset, sigma=float(sigma),
                          duration_s=float(t[-1] - t[0]), max_roll_deg=float(max_roll_deg), input_shift=shift,
                          t=grid[val].tolist(), u=u[val].tolist(), p=pg[val].tolist(), p_model=model.tolist(),
                          stamp=time.time())


def _model_rate(k: float, a: float, c: float, u: Array, p: Array, fs: float) -> Array:
    """Model rate on a record with the best initial rate (what the validation fit compares)."""
    base = sysid.simulate_rate(k, a, u, fs) + c
    decay = math.exp(-a / fs) ** np.arange(u.size)
    p0 = float(decay @ (p - base) / (decay @ decay))
    return base + p0 * decay


def propose(ident: Identification, current: dict[str, float], pm_deg: float = 45.0, wc: float | None = None,
            delay: float = DEFAULT_DELAY_S, horizon_s: float = 6.0) -> Proposal:
    """PD gains for the identified plant by sim.design (Bode method, Fig. 4) plus the linear step
    responses of the proposed and the current gains (derivative on measurement, fin delay)."""
    from sim import design

    d = design.design_pd(ident.k, ident.a, pm_deg=pm_deg, wc=wc, delay=delay)
    kp0, kd0 = float(current["ROLL_KP"]), float(current["ROLL_KD"])
    t = np.linspace(0.0, horizon_s, 301)
    y_new = design.step_response(ident.k, ident.a, d.kp, d.kd, t, delay)
    try:
        pm0, gm0, wc0 = design.loop_margins(ident.k, ident.a, kp0, kd0, delay)
        y_old = design.step_response(ident.k, ident.a, kp0, kd0, t, delay)
    except (ValueError, ZeroDivisionError):  # e.g. zero gains: no crossover
        pm0 = gm0 = wc0 = float("nan")
        y_old = np.full_like(t, np.nan)
    return Proposal(k=ident.k, a=ident.a, kp=d.kp, kd=d.kd, pm_deg=pm_deg, wc=wc, delay_s=delay,
                    phase_margin_deg=d.phase_margin_deg, gain_margin_db=d.gain_margin_db,
                    crossover_rad_s=d.crossover_rad_s, overshoot_percent=d.overshoot_percent,
                    settling_s=d.settling_s, current_kp=kp0, current_kd=kd0, current_phase_margin_deg=pm0,
                    current_gain_margin_db=gm0, current_crossover_rad_s=wc0, t=t.tolist(),
                    step_proposed=y_new.tolist(), step_current=y_old.tolist())


# ----------------------------------------------------------------------------------------------------
# The flow on the bus


class Tuner:
    """Identify -> propose -> apply / undo on vehicle `vid` over `bus`.

    Thread use: identify() blocks (run it on a worker thread in a UI); abort() from any thread.
    start() subscribes to the vehicle's State and announces the tuner as a ground station."""

    def __init__(self, bus: Bus, vid: str, gs_id: str | None = None, *, announce: bool = True) -> None:
        if not protocol.is_valid_vid(vid):
            raise ValueError(f"invalid vehicle id {vid!r}")
        self.bus = bus
        self.vid = vid
        self.gs_id = gs_id or new_gs_id("tune")
        self._announce = announce
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._state: protocol.State | None = None
        self._state_wall = 0.0
        self._recording: list[protocol.State] | None = None
        self._entities: list[Any] = []
        self._abort = threading.Event()
        self._seq = 0
        self.history: list[HistoryEntry] = []
        self._undo_stack: list[dict[str, float]] = []
        self.running = False

    # -- lifetime ---------------------------------------------------------------------------------
    def start(self) -> Tuner:
        self._entities.append(self.bus.subscribe(protocol.state_key(self.vid), protocol.State, self._on_state))
        if self._announce:
            self._entities.append(self.bus.announce_ground_station(self.gs_id))
        return self

    def close(self) -> None:
        self.abort()
        for e in reversed(self._entities):
            self.bus.undeclare(e)
        self._entities.clear()

    def __enter__(self) -> Tuner:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- telemetry ------------------------------------------------------------------------------------
    def _on_state(self, m: protocol.State, key: str) -> None:
        with self._cond:
            self._state = m
            self._state_wall = time.monotonic()
            if self._recording is not None:
                self._recording.append(m)
            self._cond.notify_all()

    def latest_state(self) -> protocol.State | None:
        with self._lock:
            return self._state

    def wait_state(self, timeout: float = 5.0,
                   pred: Callable[[protocol.State], bool] | None = None) -> protocol.State:
        """The next State (satisfying `pred`) within `timeout` wall s, else TimeoutError."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                s = self._state
                if s is not None and (pred is None or pred(s)):
                    return s
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"no telemetry from {self.vid!r} within {timeout:g} s")
                self._cond.wait(left)

    # -- parameters ---------------------------------------------------------------------------------------
    def get_param(self, name: str, timeout: float = 3.0) -> float:
        replies = self.bus.get(protocol.param_key(self.vid, name), timeout=timeout)
        return self._one(name, replies).value

    def set_param(self, name: str, value: float, timeout: float = 3.0) -> float:
        """Set and return the value the vehicle confirmed (ValueError with its reason if refused)."""
        replies = self.bus.get(protocol.param_key(self.vid, name),
                               payload=protocol.ParamSet(value=float(value), gs_id=self.gs_id), timeout=timeout)
        return self._one(name, replies).value

    def _one(self, name: str, replies: list[Any]) -> protocol.ParamValue:
        ok = [r for r in replies if r.ok]
        if not ok:
            reason = "; ".join(str(r.error) for r in replies) or "no reply"
            raise ValueError(f"parameter {name} of {self.vid}: {reason}")
        return ok[0].decode(protocol.ParamValue)

    def gains(self) -> dict[str, float]:
        return {n: self.get_param(n) for n in GAINS}

    def set_gains(self, gains: dict[str, float]) -> dict[str, float]:
        return {n: self.set_param(n, float(gains[n])) for n in GAINS if n in gains}

    # -- setpoints ------------------------------------------------------------------------------------------
    def _send(self, sp: protocol.Setpoint) -> None:
        self._seq += 1
        sp.seq, sp.gs_id, sp.stamp_ns = self._seq, self.gs_id, time.time_ns()
        self.bus.put(protocol.setpoint_key(self.vid), sp)

    @staticmethod
    def setpoint_from_state(s: protocol.State) -> protocol.Setpoint:
        """The setpoint that puts the vehicle back where State says it was (mode and references; the
        sine shape is not in State: defaults). A failsafe's hold is restored as roll_hold 0."""
        ref = max(-math.pi / 2, min(math.pi / 2, s.roll_ref))
        yaw = max(-2 * math.pi, min(2 * math.pi, s.yaw_ref))
        return protocol.Setpoint(mode=s.mode, roll_ref=ref, yaw_ref=yaw)

    def abort(self) -> None:
        """Ask a running identify() to stop; it restores the vehicle and raises TuneAborted."""
        self._abort.set()

    # -- 1. identify ---------------------------------------------------------------------------------------------
    def identify(self, sigma: float = DEFAULT_SIGMA, duration: float = DEFAULT_DURATION_S, roll_ref: float = 0.0,
                 progress: Progress | None = None, abort_event: threading.Event | None = None,
                 settle_s: float = DEFAULT_SETTLE_S, max_roll: float = MAX_ROLL_RAD) -> Identification:
        """Run the closed-loop excitation for `duration` s of vehicle time and fit the plant.

        Raises TuneAborted (vehicle restored) on abort, a safety limit or lost telemetry."""
        if not 0.0 < sigma <= 0.5:
            raise ValueError("sigma must be in (0, 0.5]")
        if not duration > 0.0:
            raise ValueError("duration must be positive")
        if not abs(roll_ref) <= math.radians(30.0):
            raise ValueError("roll_ref of the identification hold must be within +-30 deg")
        report = progress or (lambda f, msg: None)
        self._abort.clear()
        s0 = self.wait_state(5.0)
        if s0.flags & Flags.CALIBRATING:
            report(0.0, "waiting for the vehicle's sensor calibration")
            s0 = self.wait_state(15.0, lambda s: not s.flags & Flags.CALIBRATING)
        previous_sp = self.setpoint_from_state(s0)
        previous_gains = self.gains()
        try:
            beat_hz = self.get_param("FIN_FREQ")
        except ValueError:
            beat_hz = DEFAULT_BEAT_HZ
        self.running = True
        exc = protocol.Setpoint(mode="roll_hold", roll_ref=float(roll_ref), excitation_sigma=float(sigma),
                                ttl_s=SETPOINT_TTL_S)
        rec: list[protocol.State] = []
        reason = ""
        try:
            self._send(msgspec_copy(exc))
            t_start = self.wait_state(5.0, lambda s: s.mode == "roll_hold").t
            with self._lock:
                self._recording = rec
            t_rec, t_end = t_start + settle_s, t_start + settle_s + duration
            last_send = time.monotonic()
            report(0.0, f"exciting: sigma {sigma:g}, {duration:g} s")
            while True:
                if self._abort.is_set() or (abort_event is not None and abort_event.is_set()):
                    reason = "aborted by the operator"
                    break
                now = time.monotonic()
                if now - last_send >= RESEND_S:
                    self._send(msgspec_copy(exc))
                    last_send = now
                with self._cond:
                    self._cond.wait(0.05)
                    s, wall = self._state, self._state_wall
                if s is None or time.monotonic() - wall > STALL_S:
                    reason = f"no telemetry for {STALL_S:g} s"
                    break
                reason = self._unsafe(s, max_roll)
                if reason:
                    break
                if s.t >= t_end:
                    break
                report(max(0.0, min(1.0, (s.t - t_start) / (t_end - t_start))), "exciting")
        finally:
            with self._lock:
                self._recording = None
            self._send(msgspec_copy(previous_sp))
            self.running = False
        if reason:
            self._restore_gains(previous_gains)
            report(1.0, f"aborted: {reason}")
            raise TuneAborted(reason)
        data = [m for m in rec if t_rec <= m.t <= t_end and m.mode == "roll_hold"]
        report(1.0, "fitting")
        cols = np.array([(m.t, m.p, m.u, m.u_exc, m.amp_l, m.amp_r) for m in data], dtype=float).reshape(-1, 6)
        rolls = [abs(m.true_roll if m.true_roll is not None else m.roll) for m in data] or [0.0]
        return fit_record(*cols.T, beat_hz=beat_hz, sigma=sigma, max_roll_deg=math.degrees(max(rolls)))

    @staticmethod
    def _unsafe(s: protocol.State, max_roll: float) -> str:
        if s.flags & Flags.FAILSAFE:
            return "vehicle in failsafe"
        if s.flags & Flags.CONTACT:
            return "vehicle touches the tank"
        roll = max(abs(s.roll), abs(s.true_roll) if s.true_roll is not None else 0.0)
        if roll > max_roll:
            return f"roll {math.degrees(roll):.0f} deg beyond {math.degrees(max_roll):.0f} deg"
        return ""

    def _restore_gains(self, gains: dict[str, float]) -> None:
        try:
            if self.gains() != gains:
                self.set_gains(gains)
        except ValueError:  # the vehicle is gone: nothing to restore on
            pass

    # -- 2. propose ------------------------------------------------------------------------------------------------
    def propose(self, ident: Identification, pm_deg: float = 45.0, wc: float | None = None,
                delay: float = DEFAULT_DELAY_S) -> Proposal:
        return propose(ident, self.gains(), pm_deg=pm_deg, wc=wc, delay=delay)

    # -- 3. apply / undo ------------------------------------------------------------------------------------------
    def apply(self, proposal: Proposal) -> dict[str, float]:
        """Write ROLL_KP/ROLL_KD; returns what the vehicle confirmed (restores the old set on a refusal)."""
        previous = self.gains()
        try:
            confirmed = self.set_gains({"ROLL_KP": proposal.kp, "ROLL_KD": proposal.kd})
        except ValueError:
            self.set_gains(previous)
            raise
        self._undo_stack.append(previous)
        self.history.append(HistoryEntry(time.time(), proposal.k, proposal.a, confirmed, previous))
        return confirmed

    def undo(self) -> dict[str, float]:
        """Restore the gains the last apply replaced; returns the confirmed values."""
        if not self._undo_stack:
            raise ValueError("nothing to undo")
        previous = self._undo_stack.pop()
        current = self.gains()
        confirmed = self.set_gains(previous)
        last = self.history[-1] if self.history else None
        self.history.append(HistoryEntry(time.time(), last.k if last else math.nan, last.a if last else math.nan,
                                         confirmed, current, action="undo"))
        return confirmed

    def history_dicts(self) -> list[dict[str, Any]]:
        return [asdict(h) for h in self.history]


def msgspec_copy(sp: protocol.Setpoint) -> protocol.Setpoint:
    """A fresh Setpoint with the same fields (each send stamps its own seq)."""
    import msgspec

    return msgspec.structs.replace(sp)


# ----------------------------------------------------------------------------------------------------
# `boxfish tune`


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("tune", help="identify the roll plant on the live vehicle and design the PD",
                              description="Closed-loop identification (white noise on a gentle roll hold), "
                                          "PD design for a phase margin, optional apply.")
    add_bus_arguments(p)
    p.add_argument("--vehicle-id", default=protocol.DEFAULT_VID, help="vehicle id (default boxfish1)")
    p.add_argument("--pm", type=float, default=45.0, help="phase margin, deg (default 45, the paper's)")
    p.add_argument("--wc", type=float, default=None, help="crossover, rad/s (default: sim.design's 4)")
    p.add_argument("--delay", type=float, default=DEFAULT_DELAY_S, help="fin input delay in the design, s")
    p.add_argument("--sigma", type=float, default=DEFAULT_SIGMA, help="excitation std, u units")
    p.add_argument("--duration", type=float, default=DEFAULT_DURATION_S, help="excitation, s of vehicle time")
    p.add_argument("--apply", action="store_true", help="write the proposed gains to the vehicle")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--connect-timeout", type=float, default=10.0, help="s to wait for the vehicle's telemetry")
    p.set_defaults(func=run_cli)


def run_cli(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    with open_session(cfg) as bus, Tuner(bus, args.vehicle_id) as tuner:
        try:
            tuner.wait_state(args.connect_timeout)
            previous = tuner.gains()

            def progress(f: float, msg: str) -> None:
                if not args.json:
                    print(f"\r{msg} {100 * f:5.1f} %", end="", file=sys.stderr, flush=True)

            ident = tuner.identify(sigma=args.sigma, duration=args.duration, progress=progress)
            prop = tuner.propose(ident, pm_deg=args.pm, wc=args.wc, delay=args.delay)
            confirmed = tuner.apply(prop) if args.apply else previous
        except (TuneAborted, TimeoutError, ValueError) as e:
            print(f"boxfish tune: {e}", file=sys.stderr, flush=True)
            return 1
    out = {"vid": args.vehicle_id, "k": ident.k, "a": ident.a, "fit_percent": ident.fit_percent,
           "method": ident.method, "n_samples": ident.n_samples, "kp": prop.kp, "kd": prop.kd,
           "phase_margin_deg": prop.phase_margin_deg, "gain_margin_db": prop.gain_margin_db,
           "crossover_rad_s": prop.crossover_rad_s, "overshoot_percent": prop.overshoot_percent,
           "settling_s": prop.settling_s, "applied": bool(args.apply), "confirmed": confirmed,
           "previous": previous, "max_roll_deg": ident.max_roll_deg, "fs": ident.fs,
           "input_shift": ident.input_shift}
    if args.json:
        print(json.dumps({k: _jsonable(v) for k, v in out.items()}))
    else:
        print(file=sys.stderr)
        print(f"plant   k = {ident.k:.3f}  a = {ident.a:.3f}  (fit {ident.fit_percent:.1f} % on validation, "
              f"{ident.method}, {ident.n_samples} samples)")
        print(f"design  Kp = {prop.kp:.4f}  Kd = {prop.kd:.4f}  pm {prop.phase_margin_deg:.1f} deg  "
              f"gm {prop.gain_margin_db:.1f} dB  wc {prop.crossover_rad_s:.2f} rad/s")
        print(f"gains   {'applied, confirmed' if args.apply else 'not applied, current'}: {confirmed}")
    return 0


def _jsonable(v: object) -> object:
    """JSON has no inf/nan: such numbers (an infinite gain margin) are printed as null."""
    return None if isinstance(v, float) and not math.isfinite(v) else v
