"""One-click model-based tuning: closed-loop identification on the live vehicle, PD design on
the identified plant, apply with undo. `Tuner` is the flow as a reusable class (the dashboard's Auto-tune tab
drives it); `boxfish tune` is its headless twin.

Identification (Fig. 3, closed loop): the tuner holds the fish at a gentle roll_hold with white noise of
std `sigma` added to u onboard (Setpoint.excitation_sigma), records State from the bus and fits
G(s) = k / (s (s + a)) (Eq. 10) with sim.closed_loop_id (which says how the fins' latch and the closed
loop shape the fit). Timestamps are vehicle time (State.t), so a sim run faster than real time gives
the same record.

Safety:
- Holder first: the excitation rolls the fish up to 45 deg and lets it swim, so a free-swimming fish meets
  a wall or tumbles. identify() refuses to start unless the vehicle reports that it sits on the 2-DoF
  holder (VehicleInfo.tethered, its `info` queryable, GroundClient.on_holder: `boxfish sim --tethered`, the
  SimNode of a tethered Vehicle) or the caller passes free=True (`boxfish tune --free`, the Auto-tune tab's
  confirm step). A vehicle that does not answer `info` (or a MAVLink robot, whose bridge cannot know) counts as free.
- During the run the excitation setpoint is re-sent every 0.2 s with a 1 s ttl (a crashed tuner lets the
  vehicle failsafe); the tuner announces itself as a ground station; |roll| > 45 deg, FAILSAFE or CONTACT
  aborts, and |roll| (or where the roll rate takes it in 0.5 s) past 60 % of that halves the excitation first
  (down to a quarter), so poor gains are tuned, not refused.
- A successful run restores the setpoint the vehicle reported before (mode and references, from State).
- Every abort (safety limit, lost telemetry, operator, an exception in the tuner) puts the vehicle in its
  safe state instead, never back into the mode it flew: `safe_stop` ends in idle (u = 0: the fins beat
  symmetrically, no excitation) and watches the State until the mode is idle and |roll| and |pitch|
  (estimate, and truth where the simulator sends it) stay within UPRIGHT_RAD for UPRIGHT_HOLD_S, within
  RECOVERY_S of vehicle time; the result (a `Recovery`) travels on TuneAborted and says whether the fish
  is upright or that recovery failed. The gains read before are restored.
  Which way to upright, measured in the simulator (docs/design.md, "Auto-tune"): a free-swimming fish
  is idled at once: the free_swimming fish (CG 0.1 mm below CB) aborted at 45-150 deg of roll, often
  pitched up past 80 deg, rights itself in idle in 0.1-5.6 s (24 aborted excitations, 6 start attitudes),
  while a roll hold at 0 with the shipped gains pitches it nose-up past 80 deg, where the Z-Y-X roll the
  PD acts on is ill-defined, and it tumbles for more than 20 s in 2 of 3 runs. Only if idle has not
  righted it after IDLE_RIGHTING_S does a roll hold at 0 (the vehicle's own PD, gains as before the
  run) help, then idle again. On the holder pitch is held and a neutral fish (z_b = 0) has no righting
  moment at all (idle leaves it at whatever roll it had): the roll hold at 0 first, then idle.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import msgspec

from groundstation.ground.client import INFO_TIMEOUT_S, GroundClient, ParamResult
from groundstation.ground.id_record import Excitation, check_identify
from groundstation.infra import protocol
from groundstation.infra.bus import Entity
from groundstation.infra.protocol import Flags
from sim.closed_loop_id import DEFAULT_BEAT_HZ, Identification, Proposal, propose
from sim.control import DEFAULT_DELAY_S

Progress = Callable[[float, str], None]  # (fraction 0..1, what is happening)

DEFAULT_SIGMA = 0.15  # u units: half the paper's 0.3, which rolls a Kp/3 fish past 45 deg on the holder
DEFAULT_DURATION_S = 36.0  # s of vehicle time recorded (after the settle time)
DEFAULT_SETTLE_S = 2.0  # s of vehicle time discarded after the excitation starts (transient)
MAX_ROLL_RAD = math.radians(45.0)
BACKOFF_AT = 0.6  # |roll| past this share of the limit halves the excitation (a poorly damped loop wanders)
BACKOFF_MIN = 0.25  # ... down to this share of the requested sigma, at most once per BACKOFF_EVERY_S
BACKOFF_EVERY_S = 1.0  # s of vehicle time
BACKOFF_LEAD_S = 0.5  # s of vehicle time the back-off looks ahead along the roll rate (_heading_roll)
RESEND_S = 0.2  # wall s between excitation setpoints
SETPOINT_TTL_S = 1.0
STALL_S = 3.0  # wall s without a State before giving up
GAINS = ("ROLL_KP", "ROLL_KD")
UPRIGHT_RAD = math.radians(20.0)  # |roll| and |pitch| within this: upright again after an abort
UPRIGHT_HOLD_S = 0.5  # s of vehicle time upright and idle before the recovery counts as done
IDLE_RIGHTING_S = 8.0  # s of vehicle time idle may take to right a free fish before a roll hold helps
RECOVERY_S = 15.0  # s of vehicle time the recovery may take before it is reported as failed
PARAM_TIMEOUT_S = 3.0  # wall s to wait for a parameter's confirmation


@dataclass(frozen=True)
class Recovery:
    """How the vehicle ended after an abort: idle and upright (ok) within `seconds` of vehicle time, or not."""

    ok: bool
    seconds: float  # vehicle time from the idle command to upright (or to giving up)
    mode: str  # last reported mode ("" if no State came)
    roll_deg: float  # last reported |roll| / |pitch|, the larger of estimate and truth (nan: no State)
    pitch_deg: float
    held: bool = False  # a roll hold at 0 helped before idle (the holder, or idle alone did not right it)
    why: str = ""  # what went wrong when not ok

    def describe(self) -> str:
        if self.ok:
            how = ", after a roll hold at 0" if self.held else ""
            if self.seconds < 0.05:
                return f"the vehicle is idle and upright (it stayed upright{how})"
            return f"the vehicle is idle and upright again ({self.seconds:.1f} s after the abort{how})"
        return (f"RECOVERY FAILED: {self.why} (mode {self.mode or '?'}, roll {self.roll_deg:.0f} deg, "
                f"pitch {self.pitch_deg:.0f} deg): take over the vehicle")


class TuneAborted(RuntimeError):
    """Identification stopped (operator abort, safety limit, lost telemetry); the vehicle was put in its safe
    state (idle) and `recovery` says whether it is upright again; the gains were restored."""

    def __init__(self, reason: str, recovery: Recovery | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.recovery = recovery


# Why an experiment that moves the fish asks first, in one wording for the CLI and the dashboard's tabs.
FREE_SWIMMING_RISK = ("the excitation rolls the fish up to 45 deg while it swims, so a free-swimming fish may reach "
                      "a wall or tumble")
HOLDER_REMEDY = "put it on the 2-DoF holder (boxfish sim --tethered)"


class NotOnHolder(ValueError):
    """identify() on a vehicle that does not report the holder, without free=True: nothing was sent."""

    def __init__(self, vid: str, why: str) -> None:
        super().__init__(f"{vid} is not on the holder ({why}): {FREE_SWIMMING_RISK}; {HOLDER_REMEDY} or confirm "
                         "a free-swimming run")
        self.vid = vid
        self.why = why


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
# The flow on the bus


class Tuner:
    """Identify -> propose -> apply / undo on vehicle `vid` through the ground-station `client` (its setpoints,
    parameters and presence: the dashboard passes its own, `boxfish tune` one of its own).

    Thread use: identify() blocks (run it on a worker thread in a UI); abort() from any thread.
    start() subscribes to the vehicle's State."""

    def __init__(self, client: GroundClient, vid: str) -> None:
        if not protocol.is_valid_vid(vid):
            raise ValueError(f"invalid vehicle id {vid!r}")
        self.client = client
        self.bus = client.bus
        self.vid = vid
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._state: protocol.State | None = None
        self._state_wall = 0.0
        self._recording: list[protocol.State] | None = None
        self._entities: list[Entity] = []
        self._abort = threading.Event()
        self.history: list[HistoryEntry] = []
        self._undo_stack: list[dict[str, float]] = []
        self.running = False

    # -- lifetime ---------------------------------------------------------------------------------
    def start(self) -> Tuner:
        self._entities.append(self.bus.subscribe(protocol.state_key(self.vid), protocol.State, self._on_state))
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
    def get_param(self, name: str, timeout: float = PARAM_TIMEOUT_S) -> float:
        return self._confirmed(self.client.get_param(self.vid, name, timeout))

    def set_param(self, name: str, value: float, timeout: float = PARAM_TIMEOUT_S) -> float:
        """Set and return the value the vehicle confirmed (ValueError with its reason if refused)."""
        return self._confirmed(self.client.set_param(self.vid, name, value, timeout))

    def _confirmed(self, result: ParamResult) -> float:
        if result.value is None:
            raise ValueError(f"parameter {result.name} of {self.vid}: {result.error}")
        return result.value

    def gains(self) -> dict[str, float]:
        return {n: self.get_param(n) for n in GAINS}

    def set_gains(self, gains: dict[str, float]) -> dict[str, float]:
        return {n: self.set_param(n, float(gains[n])) for n in GAINS if n in gains}

    # -- setpoints ------------------------------------------------------------------------------------------
    def _send(self, sp: protocol.Setpoint) -> None:
        self.client.send_setpoint(self.vid, sp)

    @staticmethod
    def setpoint_from_state(s: protocol.State) -> protocol.Setpoint:
        """The setpoint that puts the vehicle back where State says it was (mode and references; the
        sine shape is not in State: defaults). A failsafe's hold is restored as roll_hold 0."""
        return protocol.clamp_setpoint(protocol.Setpoint(mode=s.mode, roll_ref=s.roll_ref, yaw_ref=s.yaw_ref))

    def abort(self) -> None:
        """Ask a running identify() to stop; it puts the vehicle in its safe state and raises TuneAborted."""
        self._abort.set()

    # -- safety ------------------------------------------------------------------------------------------
    def holder(self, timeout: float = INFO_TIMEOUT_S) -> tuple[bool, str]:
        """(on the holder, why): from the vehicle's own VehicleInfo.tethered (the `info` queryable)."""
        return self.client.on_holder(self.vid, timeout)

    def check_holder(self, free: bool = False) -> bool:
        """Whether the vehicle reports the holder; NotOnHolder if it does not and the caller did not accept a
        free-swimming run (free=True)."""
        on, why = self.holder()
        if not on and not free:
            raise NotOnHolder(self.vid, why)
        return on

    def safe_stop(self, recover_s: float = RECOVERY_S, upright: float = UPRIGHT_RAD, *,
                  on_holder: bool = False) -> Recovery:
        """Leave the vehicle idle and upright; watch the State until it is (module docstring, "Safety").

        Free (on_holder False): idle at once (u = 0, no excitation): the swimming fish rights itself; if it is
        still not upright after IDLE_RIGHTING_S, a roll hold at 0 helps, then idle again. On the holder
        (pitch held, so no nose-up tumble; a neutral fish there has no righting moment at all): the roll
        hold at 0 first, then idle. Done when the mode is idle and |roll|, |pitch| stay within `upright` for
        UPRIGHT_HOLD_S; failed after `recover_s` of vehicle time or STALL_S without a State. The command is
        repeated every RESEND_S (the hold with a ttl: a tuner that dies meanwhile lets the vehicle
        failsafe). Never raises: the result says."""
        idle = protocol.Setpoint(mode="idle")
        hold = protocol.Setpoint(mode="roll_hold", roll_ref=0.0, ttl_s=SETPOINT_TTL_S)
        phase = hold if on_holder else idle
        held = on_holder
        self._send(phase)
        wall = last_send = time.monotonic()
        t0: float | None = None
        t_phase: float | None = None
        since: float | None = None
        while True:
            with self._cond:
                self._cond.wait(0.05)
                s, seen = self._state, self._state_wall
            now = time.monotonic()
            if now - last_send >= RESEND_S:
                self._send(phase)
                last_send = now
            if s is None or now - max(seen, wall) > STALL_S:
                return _recovery(False, 0.0 if t0 is None or s is None else s.t - t0, s, held,
                                 f"no telemetry for {STALL_S:g} s, idle sent but not confirmed")
            if seen < wall:
                continue  # only States after the first command count
            t0 = s.t if t0 is None else t0
            t_phase = s.t if t_phase is None else t_phase
            up = _roll_of(s) <= upright and _pitch_of(s) <= upright
            since = (since if since is not None else s.t) if up and s.mode == phase.mode else None
            if since is not None and s.t - since >= UPRIGHT_HOLD_S:
                if phase is idle:
                    return _recovery(True, since - t0, s, held)
                phase, t_phase, since = idle, None, None  # upright on the hold: now idle
                self._send(phase)
                last_send = now
            elif phase is idle and not up and s.t - t_phase > IDLE_RIGHTING_S:
                phase, t_phase, since, held = hold, None, None, True  # idle has not righted it: help
                self._send(phase)
                last_send = now
            if s.t - t0 > recover_s:
                if phase is not idle:
                    self._send(idle)  # giving up: leave it idle, not on a hold that will expire
                why = ("not idle" if s.mode != "idle" else
                       f"not upright (|roll|, |pitch| within {math.degrees(upright):.0f} deg)")
                return _recovery(False, s.t - t0, s, held, f"{why} after {recover_s:g} s")

    # -- 1. identify ---------------------------------------------------------------------------------------------
    def identify(self, sigma: float = DEFAULT_SIGMA, duration: float = DEFAULT_DURATION_S, roll_ref: float = 0.0,
                 progress: Progress | None = None, abort_event: threading.Event | None = None,
                 settle_s: float = DEFAULT_SETTLE_S, max_roll: float = MAX_ROLL_RAD, *, free: bool = False,
                 recover_s: float = RECOVERY_S) -> Identification:
        """Run the closed-loop excitation for `duration` s of vehicle time and fit the plant.

        NotOnHolder (nothing sent) unless the vehicle reports the holder or free=True. Raises TuneAborted
        on abort, a safety limit or lost telemetry, after safe_stop (its Recovery on the exception)."""
        check_identify(sigma, duration, roll_ref)
        report = progress or (lambda f, msg: None)
        self._abort.clear()
        on_holder = self.check_holder(free)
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
        run = Excitation(sigma=float(sigma), sigma_now=float(sigma), settle_s=settle_s, duration=duration,
                          max_roll=max_roll)
        recovery: Recovery | None = None
        try:
            self._excite(run, float(roll_ref), report, abort_event)
        finally:
            with self._lock:
                self._recording = None
            if run.finished:
                self._send(previous_sp)
            else:  # an abort, or an exception on its way out: never back into a mode that moves the fish
                try:  # the progress callback may be what raised: it must not keep the vehicle from its safe state
                    report(1.0, f"aborted: {run.reason or 'tuner error'}; stopping the vehicle and waiting for it "
                                "to be idle and upright")
                except Exception:
                    pass
                recovery = self.safe_stop(recover_s, on_holder=on_holder)
            self.running = False
        if run.reason:
            self._restore_gains(previous_gains)
            report(1.0, f"aborted: {run.reason}; {recovery.describe() if recovery else ''}")
            raise TuneAborted(run.reason, recovery)
        report(1.0, "fitting")
        return run.fit(beat_hz)

    def _excite(self, run: Excitation, roll_ref: float, report: Progress,
                abort_event: threading.Event | None) -> None:
        """The excitation itself: hold `roll_ref` with white noise on u, record the State until `run.t_end`
        (vehicle time), re-send every RESEND_S, back off before the safety limit; `run` says how it ended."""
        sigma = run.sigma
        exc = protocol.Setpoint(mode="roll_hold", roll_ref=roll_ref, excitation_sigma=sigma, ttl_s=SETPOINT_TTL_S)
        self._send(exc)
        t_start = self.wait_state(5.0, lambda s: s.mode == "roll_hold").t
        with self._lock:
            self._recording = run.record
        run.t_rec, run.t_end = t_start + run.settle_s, t_start + run.settle_s + run.duration
        t_end, max_roll = run.t_end, run.max_roll
        last_send = time.monotonic()
        report(0.0, f"exciting: sigma {sigma:g}, {run.duration:g} s")
        sigma_now, t_backoff, backed = sigma, -math.inf, ""
        reason = ""
        while True:
            if self._abort.is_set() or (abort_event is not None and abort_event.is_set()):
                reason = "aborted by the operator"
                break
            now = time.monotonic()
            if now - last_send >= RESEND_S:
                self._send(exc)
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
            if (_heading_roll(s) > BACKOFF_AT * max_roll and sigma_now > BACKOFF_MIN * sigma * 1.0001
                    and s.t - t_backoff >= BACKOFF_EVERY_S):
                # Back off before the safety limit: the fit uses the excitation each State reports
                # (u_exc), so a record with a smaller sigma from here on identifies the same plant.
                sigma_now, t_backoff = max(BACKOFF_MIN * sigma, 0.5 * sigma_now), s.t
                exc = msgspec.structs.replace(exc, excitation_sigma=sigma_now)
                self._send(exc)
                last_send = now
                backed = f", backed off at {math.degrees(_roll_of(s)):.0f} deg roll"
            report(max(0.0, min(1.0, (s.t - t_start) / (t_end - t_start))),
                   f"exciting (sigma {sigma_now:g}{backed if sigma_now < sigma else ''})")
        run.reason, run.sigma_now, run.finished = reason, sigma_now, not reason

    @staticmethod
    def _unsafe(s: protocol.State, max_roll: float) -> str:
        if s.flags & Flags.FAILSAFE:
            return "vehicle in failsafe"
        if s.flags & Flags.CONTACT:
            return "vehicle touches the tank"
        roll = _roll_of(s)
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

    def history_dicts(self) -> list[dict[str, object]]:
        return [asdict(h) for h in self.history]


def _roll_of(s: protocol.State) -> float:
    """|roll| the safety limit looks at: the larger of the estimate and (in the simulator) the truth."""
    return max(abs(s.roll), abs(s.true_roll) if s.true_roll is not None else 0.0)


def _heading_roll(s: protocol.State) -> float:
    """|roll| the excitation back-off looks at: the larger of _roll_of and where the estimated roll rate takes
    the estimate in BACKOFF_LEAD_S. A poorly damped swing covers the last 18 deg to the 45 deg limit in about
    a quarter of a second of vehicle time, about as long as a State takes to reach the tuner and the smaller
    excitation to reach the vehicle (four times that at a 4x simulator): judged by where the roll is, the
    back-off can come after the abort."""
    return max(_roll_of(s), abs(s.roll + BACKOFF_LEAD_S * s.p))


def _pitch_of(s: protocol.State) -> float:
    """|pitch|, the larger of the estimate and (in the simulator) the truth."""
    return max(abs(s.pitch), abs(s.true_pitch) if s.true_pitch is not None else 0.0)


def _recovery(ok: bool, seconds: float, s: protocol.State | None, held: bool, why: str = "") -> Recovery:
    if s is None:
        return Recovery(False, seconds, "", math.nan, math.nan, held, why)
    return Recovery(ok, seconds, s.mode, math.degrees(_roll_of(s)), math.degrees(_pitch_of(s)), held, why)
