"""What a gamepad's state means for the vehicle: the page's pad report, which pad commands, and the
setpoint change (if any) that one report asks for. Pure: no GUI, no bus, unit-testable.

Why apart from the panel: the rules are safety rules (a deadman, STOP always, bad input commands
nothing), and they are easiest to read and test as one small state machine fed one report at a time.

The page script (groundstation/ground/ui/page_script.py) reports the browser's pads as JSON at most
25 Hz, on change (and while the heading moves). The standard mapping (W3C Gamepad, "standard"):
  LB (button 4) held     deadman: the sticks and the hold buttons command only while it is held
  left stick x (axis 0)  roll setpoint = stick x sensitivity x the roll limit (Roll hold)
  right stick x (axis 2) heading setpoint moves at stick x sensitivity x YAW_RATE_DEG_S (Yaw hold)
  B (button 1)           STOP (mode idle), with or without the deadman
  X (button 2)           Roll hold at the left stick's roll (deadman)
  Y (button 3)           Yaw hold at the fish's heading (deadman)
Stick values inside DEADZONE count as centred; the stick that left the centre last picks the mode.
Releasing the deadman sends nothing (the vehicle keeps the last setpoint, as after a slider move). A pad
that disconnects while the deadman is held leaves the last setpoint too, and the panel says so.
Ignored, with a note, commanding nothing: a second pad (the first usable pad commands), a pad without the
standard mapping or with fewer than MIN_AXES axes, a report with NaN or out-of-range axes. A pad commands
only after it has been seen with its deadman released (a new pad, a pad back after a disconnect or after
a bad report), so that nothing starts on its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated, Literal

import msgspec

DEADMAN, STOP, ROLL_HOLD, YAW_HOLD = 4, 1, 2, 3  # standard-mapping button indices: LB, B, X, Y
ROLL_AXIS, YAW_AXIS = 0, 2  # left stick x, right stick x
MIN_AXES = 4
MIN_BUTTONS = DEADMAN + 1
DEADZONE = 0.1  # of full stick travel
YAW_RATE_DEG_S = 30.0  # heading rate at full right stick and 100 % sensitivity
REPORT_HZ = 25.0  # the page reports, and the panel sends, at most this often
MAX_DT_S = 0.1  # a longer gap between two reports (a busy page) moves the heading as if this long
ROLL_STEP_DEG = 0.1  # setpoints are rounded to this: stick noise below it sends nothing
YAW_STEP_DEG = 0.1
AXIS_LIMIT = 1.001  # a standard axis is in [-1, 1]; beyond this a report is bad input

MAPPING: tuple[tuple[str, str], ...] = (
    ("LB (hold)", "deadman: sticks and hold buttons command only while held"),
    ("left stick x", "roll setpoint, full stick = the roll limit x sensitivity (Roll hold)"),
    ("right stick x", f"heading setpoint moves, up to {YAW_RATE_DEG_S:g}°/s x sensitivity (Yaw hold)"),
    ("B", "STOP: mode idle (no deadman needed)"),
    ("X", "Roll hold at the left stick (deadman)"),
    ("Y", "Yaw hold at the fish's heading (deadman)"),
)


class Pad(msgspec.Struct, frozen=True):
    """One pad as the page saw it: index, id (the pad's name), mapping, axes (None where the browser gave
    NaN: JSON has no NaN), buttons as a string of 0/1."""

    i: int
    id: Annotated[str, msgspec.Meta(max_length=200)]
    m: Annotated[str, msgspec.Meta(max_length=40)]
    a: Annotated[list[float | None], msgspec.Meta(max_length=32)]
    b: Annotated[str, msgspec.Meta(max_length=64, pattern="^[01]*$")]

    def pressed(self, k: int) -> bool:
        return len(self.b) > k and self.b[k] == "1"


class Report(msgspec.Struct, frozen=True):
    """One report of one page: its random token, its sequence number, the page's clock (ms) and pads."""

    tok: Annotated[str, msgspec.Meta(max_length=32)]
    seq: int
    t: float
    pads: Annotated[list[Pad], msgspec.Meta(max_length=8)]


def parse(text: str) -> Report | str:
    """The page's report, or why it is not one (the text of a note)."""
    try:
        return msgspec.json.decode(text, type=Report)
    except (msgspec.ValidationError, msgspec.DecodeError) as e:
        return f"a malformed gamepad report was ignored ({str(e)[:80]})"


def unusable(pad: Pad) -> str | None:
    """Why `pad` cannot command (None: it can)."""
    if pad.m != "standard":
        return f"pad {pad.i} ({pad.id[:40]}) has no standard mapping: ignored"
    if len(pad.a) < MIN_AXES:
        return f"pad {pad.i} ({pad.id[:40]}) has {len(pad.a)} axes, needs {MIN_AXES}: ignored"
    if len(pad.b) < MIN_BUTTONS:
        return f"pad {pad.i} ({pad.id[:40]}) has {len(pad.b)} buttons, needs {MIN_BUTTONS}: ignored"
    return None


def bad_axes(pad: Pad) -> bool:
    return any(v is None or not math.isfinite(v) or abs(v) > AXIS_LIMIT for v in pad.a)


def shaped(v: float | None) -> float:
    """A stick value with the deadzone taken out, rescaled to [-1, 1] (0 inside the deadzone)."""
    if v is None or abs(v) <= DEADZONE:
        return 0.0
    return math.copysign(min(1.0, (abs(v) - DEADZONE) / (1.0 - DEADZONE)), v)


def _edge(pad: Pad, prev: Pad | None, k: int) -> bool:
    """Button `k` went down between the previous report and this one."""
    return pad.pressed(k) and not (prev is not None and prev.pressed(k))


@dataclass(frozen=True)
class Command:
    """What one report asks of the vehicle: STOP, a roll hold (rad) or a yaw hold (rad)."""

    kind: Literal["stop", "roll", "yaw"]
    value: float = 0.0


PadState = Literal["none", "released", "commanding", "disconnected", "ignored"]


@dataclass
class Outcome:
    """One report's result: a command (None: nothing to send), what the panel shows."""

    command: Command | None
    state: PadState
    pad: Pad | None
    notes: list[str] = field(default_factory=list)


@dataclass
class PadMapper:
    """One page's pad state: which pad is in use, whether it is armed, which stick leads, the heading."""

    pad_key: tuple[int, str] | None = None
    armed: bool = False
    held: bool = False  # the deadman was held in the last good report
    active: Literal["roll", "yaw"] | None = None
    yaw_ref: float = 0.0
    last_t: float | None = None
    prev: Pad | None = None

    def step(self, report: Report, sensitivity: float, roll_limit: float, heading: float | None,
             yaw_base: float | None) -> Outcome:
        """One report. `heading`: the vehicle's reported yaw (rad; None: unknown); `yaw_base`: the yaw
        setpoint already in force in Yaw hold (None: not in Yaw hold), where the heading starts."""
        notes: list[str] = []
        usable = []
        for listed in sorted(report.pads, key=lambda p: p.i):
            why = unusable(listed)
            if why is None:
                usable.append(listed)
            else:
                notes.append(why)
        pad = next((p for p in usable if (p.i, p.id) == self.pad_key), None)
        if pad is None:  # the pad in use is gone (or there was none): the first usable one, unarmed
            was_held = self.held
            self._reset()
            if was_held:
                return Outcome(None, "disconnected", None, notes + ["pad disconnected while the deadman was "
                                                                    "held: the last setpoint holds"])
            pad = usable[0] if usable else None
            if pad is None:
                return Outcome(None, "ignored" if notes else "none", None, notes)
            self.pad_key = (pad.i, pad.id)
        notes += [f"second pad {p.i} ({p.id[:40]}) ignored: pad {pad.i} commands" for p in usable if p is not pad]
        if bad_axes(pad):
            self._reset(keep_pad=True)
            return Outcome(None, "ignored", pad, notes + [f"pad {pad.i} reports NaN or out-of-range axes: "
                                                          "ignored, nothing sent"])
        dt = 0.0 if self.last_t is None else min(MAX_DT_S, max(0.0, (report.t - self.last_t) / 1000.0))
        self.last_t = report.t
        command = self._command(pad, dt, sensitivity, roll_limit, heading, yaw_base)
        self.prev = pad
        state: PadState = "commanding" if self.held and self.armed else "released"
        return Outcome(command, state, pad, notes)

    def _command(self, pad: Pad, dt: float, sensitivity: float, roll_limit: float, heading: float | None,
                 yaw_base: float | None) -> Command | None:
        prev = self.prev
        stop_edge = _edge(pad, prev, STOP)
        self.held = pad.pressed(DEADMAN)
        if not self.held:
            self.armed = True
        if stop_edge:
            self.active = None
            return Command("stop")
        if not (self.held and self.armed) or pad.pressed(STOP):
            self.active = None
            return None
        roll_x, yaw_x = shaped(pad.a[ROLL_AXIS]), shaped(pad.a[YAW_AXIS])
        was = (0.0, 0.0) if prev is None else (shaped(prev.a[ROLL_AXIS]), shaped(prev.a[YAW_AXIS]))
        yaw_edge, roll_edge = _edge(pad, prev, YAW_HOLD), _edge(pad, prev, ROLL_HOLD)
        if yaw_edge or (yaw_x != 0.0 and was[1] == 0.0) or (yaw_x != 0.0 and self.active is None):
            if self.active != "yaw" or yaw_edge:
                base = heading if yaw_edge or yaw_base is None else yaw_base
                if base is None:
                    return None  # no heading to start from yet
                self.yaw_ref = base
            self.active = "yaw"
        elif roll_edge or (roll_x != 0.0 and (was[0] == 0.0 or self.active is None)):
            self.active = "roll"
        if self.active == "roll":
            roll = roll_x * sensitivity * roll_limit
            return Command("roll", math.radians(round(math.degrees(roll) / ROLL_STEP_DEG) * ROLL_STEP_DEG))
        if self.active == "yaw":
            self.yaw_ref = math.remainder(self.yaw_ref + yaw_x * sensitivity * math.radians(YAW_RATE_DEG_S) * dt,
                                          2 * math.pi)
            return Command("yaw", math.radians(round(math.degrees(self.yaw_ref) / YAW_STEP_DEG) * YAW_STEP_DEG))
        return None

    def _reset(self, keep_pad: bool = False) -> None:
        """Forget the pad's motion: it must be seen with the deadman released before it commands again."""
        if not keep_pad:
            self.pad_key = None
        self.armed = self.held = False
        self.active = None
        self.last_t = None
        self.prev = None

    def lost(self) -> bool:
        """The page went away: True if its deadman was held (the last setpoint holds)."""
        was = self.held
        self._reset()
        return was
