"""The wire contract of the boxfish bus: key expressions, messages, encode/decode, validation.

Everything that talks (dashboard, sim node, MAVLink bridge, recorder, tuner) speaks only this module,
so the simulator and the real vehicle are interchangeable behind the bus (DESIGN.md, "Wire contract").

Key expressions (``<vid>`` a vehicle id, ``<gsid>`` a ground-station id, both `ID_PATTERN`):

=================================  ==============  =============================================
``boxfish/<vid>/tel/state``        vehicle -> gs   `State`, 50 Hz
``boxfish/<vid>/tel/imu``          vehicle -> gs   `Imu`, raw samples batched per telemetry tick
``boxfish/<vid>/cmd/setpoint``     gs -> vehicle   `Setpoint`
``boxfish/<vid>/cmd/sim``          gs -> sim       `SimCommand` (simulator only)
``boxfish/<vid>/param/<NAME>``     queryable       get: no payload -> one `ParamValue`;
                                                   set: `ParamSet` payload -> the applied `ParamValue`;
                                                   errors: ``reply_err`` with a UTF-8 reason
``boxfish/<vid>/param/*``          queryable       list: one `ParamValue` reply per parameter, each on
                                                   its own ``param/<NAME>`` key
``boxfish/<vid>/alive``            liveliness      a vehicle is present
``boxfish/gs/<gsid>/alive``        liveliness      a ground station is present
``boxfish/gs/<gsid>/hb``           gs -> vehicles  `GsHeartbeat`, 10 Hz: lets a vehicle see a *hung*
                                                   ground station before the zenoh lease expires
=================================  ==============  =============================================

"gs" is reserved: it can never be a vehicle id, so ``boxfish/*/alive`` only ever matches vehicles.

Messages are `msgspec.Struct`s encoded as msgpack. Every message starts with ``v``, the schema version
(`SCHEMA_VERSION`). Telemetry (`State`, `Imu`) is encoded as arrays (``array_like``: field order is the
contract, a State fits in 300 bytes); commands and parameters are maps (self-describing, rare).
`decode` is strict and raises a single `ProtocolError` with a readable reason for anything wrong:
not msgpack, wrong types, unknown fields, wrong schema version, non-finite numbers, out-of-range values,
unknown modes/actions, over-long strings or lists, payloads above `MAX_PAYLOAD` bytes. All the rules
live in `validate` (one place), and `encode` runs them too, so nothing invalid is ever sent.

Units on the wire: SI; angles in rad, angular rates in rad/s, times in s, ``*_ns`` wall-clock
nanoseconds since the Unix epoch (``time.time_ns()``).
"""

from __future__ import annotations

import enum
import math
import re
from collections.abc import Callable
from functools import cache
from typing import Any, TypeVar

import msgspec

from sim.control import MODES
from sim.params import PRESETS

SCHEMA_VERSION = 1
MAX_PAYLOAD = 4096  # bytes; larger payloads are rejected before decoding
MAX_IMU_SAMPLES = 64  # per Imu batch
MAX_TEXT = 200  # characters of a free-text field (descriptions)

ROOT = "boxfish"
GS = "gs"  # reserved path segment: boxfish/gs/<gsid>/...
ID_PATTERN = r"[A-Za-z0-9][A-Za-z0-9_-]{0,15}"  # vehicle and ground-station ids: 1-16 chars
PARAM_PATTERN = r"[A-Z][A-Z0-9_]{0,15}"  # parameter names: MAVLink's 16-character param_id
_ID_RE = re.compile(ID_PATTERN)
_PARAM_RE = re.compile(PARAM_PATTERN)

SOURCES = ("sim", "mavlink", "replay")
SIM_ACTIONS = ("reset", "pause", "resume", "speed", "preset", "kick", "noise", "aoa")
DEFAULT_VID = "boxfish1"


class ProtocolError(ValueError):
    """A payload, message or key that does not follow the wire contract."""


class Flags(enum.IntFlag):
    """Bits of `State.flags`."""

    FAILSAFE = 1  # the vehicle is in its link-loss failsafe (hold roll 0, then idle)
    CALIBRATING = 2  # start-up sensor calibration (Fig. 2, 14): u is held at 0
    CONTACT = 4  # touching a tank wall, the floor or the surface
    PAUSED = 8  # simulator paused (sim only)
    SATURATED = 16  # the roll command hit |u| = u_max
    LINK_LOST = 32  # no ground station present right now (failsafe follows after the timeout)
    TTL_EXPIRED = 64  # the last setpoint's ttl ran out without a refresh


# ----------------------------------------------------------------------------------------------------
# Key expressions


def is_valid_id(s: object) -> bool:
    """A vehicle or ground-station id: 1-16 of [A-Za-z0-9_-], not starting with _ or -."""
    return isinstance(s, str) and _ID_RE.fullmatch(s) is not None


def is_valid_vid(s: object) -> bool:
    """A vehicle id: a valid id other than the reserved "gs"."""
    return is_valid_id(s) and s != GS


def is_valid_param_name(s: object) -> bool:
    return isinstance(s, str) and _PARAM_RE.fullmatch(s) is not None


def _vid(vid: str) -> str:
    if not is_valid_vid(vid):
        raise ProtocolError(f"invalid vehicle id {vid!r}: 1-16 of [A-Za-z0-9_-], and not {GS!r}")
    return vid


def _gsid(gsid: str) -> str:
    if not is_valid_id(gsid):
        raise ProtocolError(f"invalid ground-station id {gsid!r}: 1-16 of [A-Za-z0-9_-]")
    return gsid


def state_key(vid: str) -> str:
    return f"{ROOT}/{_vid(vid)}/tel/state"


def imu_key(vid: str) -> str:
    return f"{ROOT}/{_vid(vid)}/tel/imu"


def setpoint_key(vid: str) -> str:
    return f"{ROOT}/{_vid(vid)}/cmd/setpoint"


def sim_cmd_key(vid: str) -> str:
    return f"{ROOT}/{_vid(vid)}/cmd/sim"


def cmd_selector(vid: str) -> str:
    """Every command key of one vehicle."""
    return f"{ROOT}/{_vid(vid)}/cmd/*"


def param_key(vid: str, name: str) -> str:
    if not is_valid_param_name(name):
        raise ProtocolError(f"invalid parameter name {name!r}: {PARAM_PATTERN}")
    return f"{ROOT}/{_vid(vid)}/param/{name}"


def param_list_selector(vid: str) -> str:
    """``boxfish/<vid>/param/*``: a get on it returns one `ParamValue` reply per parameter."""
    return f"{ROOT}/{_vid(vid)}/param/*"


def vehicle_alive_key(vid: str) -> str:
    return f"{ROOT}/{_vid(vid)}/alive"


def gs_alive_key(gsid: str) -> str:
    return f"{ROOT}/{GS}/{_gsid(gsid)}/alive"


def gs_hb_key(gsid: str) -> str:
    return f"{ROOT}/{GS}/{_gsid(gsid)}/hb"


VEHICLE_ALIVE_SELECTOR = f"{ROOT}/*/alive"
GS_ALIVE_SELECTOR = f"{ROOT}/{GS}/*/alive"
GS_HB_SELECTOR = f"{ROOT}/{GS}/*/hb"
STATE_SELECTOR = f"{ROOT}/*/tel/state"  # every vehicle's state


def parse_vid(key: str) -> str | None:
    """The vehicle id of a ``boxfish/<vid>/...`` key, or None (ground-station keys give None)."""
    parts = str(key).split("/")
    if len(parts) >= 3 and parts[0] == ROOT and is_valid_vid(parts[1]):
        return parts[1]
    return None


def parse_gsid(key: str) -> str | None:
    """The ground-station id of a ``boxfish/gs/<gsid>/...`` key, or None."""
    parts = str(key).split("/")
    if len(parts) >= 4 and parts[0] == ROOT and parts[1] == GS and is_valid_id(parts[2]):
        return parts[2]
    return None


def parse_param_name(key: str) -> str | None:
    """NAME of a concrete ``boxfish/<vid>/param/NAME`` key, or None (also for wildcards)."""
    parts = str(key).split("/")
    if (len(parts) == 4 and parts[0] == ROOT and is_valid_vid(parts[1]) and parts[2] == "param"
            and is_valid_param_name(parts[3])):
        return parts[3]
    return None


# ----------------------------------------------------------------------------------------------------
# Messages


class State(msgspec.Struct, array_like=True, forbid_unknown_fields=True, kw_only=True):
    """Vehicle state at one telemetry tick (``tel/state``, 50 Hz). Array-encoded: order is the contract.

    Estimated attitude/rates are what the onboard complementary filter knows; ``true_*`` and ``x/y/z``
    are simulation truth (None from a real vehicle). ``beta_*`` are the fin angles (Eq. 8), ``amp_*``
    the differential amplitudes, ``u`` the roll command in [-0.5, 0.5] and ``u_exc`` its identification
    excitation part (Fig. 3).
    """

    v: int = SCHEMA_VERSION
    vid: str
    source: str  # one of SOURCES
    seq: int  # +1 per published State: gaps show losses
    t: float  # s, vehicle time
    stamp_ns: int  # wall clock at publish (latency measurements)
    mode: str  # one of sim.control.MODES
    flags: int = 0  # Flags bits
    roll: float = 0.0  # rad, estimated (Z-Y-X Euler, sim/frames.py)
    pitch: float = 0.0  # rad
    yaw: float = 0.0  # rad
    p: float = 0.0  # rad/s, estimated body rates
    q: float = 0.0
    r: float = 0.0
    roll_ref: float = 0.0  # rad, effective roll reference of the roll loop
    yaw_ref: float = 0.0  # rad
    u: float = 0.0  # roll command, |u| <= 0.5 (Eq. 8)
    u_exc: float = 0.0  # excitation part of u
    beta_l: float = 0.0  # rad, left/right fin angle (Eq. 8)
    beta_r: float = 0.0
    amp_l: float = 0.0  # rad, left/right beat amplitude
    amp_r: float = 0.0
    speed: float = 0.0  # m/s, forward body velocity
    rejected: int = 0  # commands (cmd/*, parameter sets) rejected so far: malformed, invalid or refused
    commands: int = 0  # commands (cmd/*, parameter sets) accepted so far
    last_cmd_from: str = ""  # gs id of the last accepted setpoint ("" none yet)
    true_roll: float | None = None  # rad, sim truth
    true_pitch: float | None = None
    true_yaw: float | None = None
    true_p: float | None = None  # rad/s
    true_q: float | None = None
    true_r: float | None = None
    x: float | None = None  # m, world frame (tank corner origin, z down)
    y: float | None = None
    z: float | None = None


class Imu(msgspec.Struct, array_like=True, forbid_unknown_fields=True, kw_only=True):
    """Raw IMU samples since the previous batch (``tel/imu``): sample i was taken at t0 + i dt.

    gyro in rad/s, accel (specific force) in m/s^2, both body frame.
    """

    v: int = SCHEMA_VERSION
    vid: str
    seq: int
    t0: float  # s, vehicle time of the first sample
    dt: float  # s, sample period (1/200 Hz)
    gyro: list[tuple[float, float, float]]
    accel: list[tuple[float, float, float]]
    gyro_bias: tuple[float, float, float] | None = None  # rad/s, the estimator's current bias estimate


class Setpoint(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """What a ground station asks the vehicle to do (``cmd/setpoint``).

    ttl_s = 0: persistent. ttl_s > 0: the vehicle enters failsafe if no fresh setpoint arrives within
    ttl_s (wall clock). excitation_sigma > 0 adds white-noise excitation of that std to roll_hold
    (closed-loop identification); sysid_sigma is the std of the open-loop "sysid" mode (None: the
    vehicle's SYSID_SIGMA parameter).
    """

    v: int = SCHEMA_VERSION
    seq: int = 0
    gs_id: str = ""
    mode: str = "idle"  # one of sim.control.MODES
    roll_ref: float = 0.0  # rad, roll_hold, in [-pi/2, pi/2]
    yaw_ref: float = 0.0  # rad, yaw_hold, in [-2 pi, 2 pi]
    sine_amp: float = math.pi / 2  # rad, roll_sine amplitude (Eq. 12), in [0, pi/2]
    sine_freq: float = 0.2  # Hz, roll_sine frequency (Eq. 12), in [0, 2]
    excitation_sigma: float = 0.0  # u units, in [0, 0.5]
    sysid_sigma: float | None = None  # u units, in [0, 0.5]
    ttl_s: float = 0.0  # s, in [0, 60]
    stamp_ns: int = 0


class SimCommand(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """A simulator command (``cmd/sim``); a real vehicle ignores this key.

    reset | pause | resume: no value. speed: real-time factor in [0.1, 10]. preset: ``preset`` names a
    buoyancy preset (sim.params.PRESETS). kick: roll-rate impulse in rad/s, |value| <= 10.
    noise: sensor noise scale in [0, 10]. aoa: fin angle of attack in rad, [0, pi/2].
    """

    v: int = SCHEMA_VERSION
    action: str
    value: float = 0.0
    preset: str = ""
    gs_id: str = ""
    seq: int = 0


class ParamValue(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """One onboard parameter with its unit and inclusive range: the reply of a param get/set/list."""

    v: int = SCHEMA_VERSION
    name: str
    value: float
    unit: str
    minimum: float
    maximum: float
    default: float
    description: str = ""


class ParamSet(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Query payload that sets ``param/<NAME>`` to ``value``."""

    v: int = SCHEMA_VERSION
    value: float
    gs_id: str = ""


class GsHeartbeat(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """A ground station's 10 Hz sign of life (``boxfish/gs/<gsid>/hb``)."""

    v: int = SCHEMA_VERSION
    gs_id: str
    seq: int
    stamp_ns: int


Message = State | Imu | Setpoint | SimCommand | ParamValue | ParamSet | GsHeartbeat
M = TypeVar("M", State, Imu, Setpoint, SimCommand, ParamValue, ParamSet, GsHeartbeat)
MESSAGE_TYPES: tuple[type, ...] = (State, Imu, Setpoint, SimCommand, ParamValue, ParamSet, GsHeartbeat)


# ----------------------------------------------------------------------------------------------------
# Validation: every rule, in one place

INT64_MAX = 2**63 - 1
_INF = math.inf

# (minimum, maximum) of numeric fields, inclusive; floats must always be finite.
_RANGES: dict[type, dict[str, tuple[float, float]]] = {
    State: {"seq": (0, INT64_MAX), "stamp_ns": (0, INT64_MAX), "flags": (0, 2**16 - 1),
            "rejected": (0, INT64_MAX), "commands": (0, INT64_MAX), "u": (-1.0, 1.0),
            "u_exc": (-1.0, 1.0)},
    Imu: {"seq": (0, INT64_MAX), "dt": (1e-5, 1.0)},
    Setpoint: {"seq": (0, INT64_MAX), "roll_ref": (-math.pi / 2, math.pi / 2),
               "yaw_ref": (-2 * math.pi, 2 * math.pi), "sine_amp": (0.0, math.pi / 2),
               "sine_freq": (0.0, 2.0), "excitation_sigma": (0.0, 0.5), "sysid_sigma": (0.0, 0.5),
               "ttl_s": (0.0, 60.0), "stamp_ns": (0, INT64_MAX)},
    SimCommand: {"seq": (0, INT64_MAX)},
    ParamValue: {},
    ParamSet: {},
    GsHeartbeat: {"seq": (0, INT64_MAX), "stamp_ns": (0, INT64_MAX)},
}
_SIM_VALUE_RANGES: dict[str, tuple[float, float]] = {
    "speed": (0.1, 10.0), "kick": (-10.0, 10.0), "noise": (0.0, 10.0), "aoa": (0.0, math.pi / 2),
}
_ID_FIELDS = {"vid": is_valid_vid, "gs_id": is_valid_id, "last_cmd_from": is_valid_id}


def _check_finite(cls_name: str, name: str, value: Any) -> None:
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ProtocolError(f"{cls_name}.{name}: not a finite number ({value})")
    elif isinstance(value, (tuple, list)):
        for i, item in enumerate(value):
            _check_finite(cls_name, f"{name}[{i}]", item)


def validate(msg: Message) -> None:
    """Raise ProtocolError unless `msg` follows every rule of the contract (see module docstring)."""
    cls = type(msg)
    name = cls.__name__
    if cls not in _RANGES:
        raise ProtocolError(f"not a protocol message: {name}")
    if msg.v != SCHEMA_VERSION:
        raise ProtocolError(f"{name}: schema version {msg.v}, this build speaks {SCHEMA_VERSION}")
    ranges = _RANGES[cls]
    for field in msg.__struct_fields__:
        value = getattr(msg, field)
        _check_finite(name, field, value)
        if field in ranges and value is not None:
            lo, hi = ranges[field]
            if not lo <= value <= hi:
                raise ProtocolError(f"{name}.{field}: {value} outside [{lo}, {hi}]")
        if field in _ID_FIELDS and value != "" and not _ID_FIELDS[field](value):
            raise ProtocolError(f"{name}.{field}: invalid id {value!r}")
    rule = _RULES.get(cls)
    if rule is not None:
        rule(msg)


def _rule_state(m: State) -> None:
    if not is_valid_vid(m.vid):
        raise ProtocolError(f"State.vid: invalid vehicle id {m.vid!r}")
    if m.source not in SOURCES:
        raise ProtocolError(f"State.source: {m.source!r} not one of {SOURCES}")
    if m.mode not in MODES:
        raise ProtocolError(f"State.mode: unknown mode {m.mode!r}; expected one of {MODES}")


def _rule_imu(m: Imu) -> None:
    if not is_valid_vid(m.vid):
        raise ProtocolError(f"Imu.vid: invalid vehicle id {m.vid!r}")
    if len(m.gyro) != len(m.accel):
        raise ProtocolError(f"Imu: {len(m.gyro)} gyro samples but {len(m.accel)} accel samples")
    if len(m.gyro) > MAX_IMU_SAMPLES:
        raise ProtocolError(f"Imu: {len(m.gyro)} samples, at most {MAX_IMU_SAMPLES}")


def _rule_setpoint(m: Setpoint) -> None:
    if m.mode not in MODES:
        raise ProtocolError(f"Setpoint.mode: unknown mode {m.mode!r}; expected one of {MODES}")


def _rule_sim(m: SimCommand) -> None:
    if m.action not in SIM_ACTIONS:
        raise ProtocolError(f"SimCommand.action: unknown action {m.action!r}; expected one of {SIM_ACTIONS}")
    if m.action in _SIM_VALUE_RANGES:
        lo, hi = _SIM_VALUE_RANGES[m.action]
        if not lo <= m.value <= hi:
            raise ProtocolError(f"SimCommand {m.action}: value {m.value} outside [{lo}, {hi}]")
    if m.action == "preset" and m.preset not in PRESETS:
        raise ProtocolError(f"SimCommand preset: unknown preset {m.preset!r}; expected one of {sorted(PRESETS)}")
    if m.action != "preset" and m.preset:
        raise ProtocolError(f"SimCommand {m.action}: 'preset' is only for the preset action")


def _rule_param_value(m: ParamValue) -> None:
    if not is_valid_param_name(m.name):
        raise ProtocolError(f"ParamValue.name: invalid parameter name {m.name!r}")
    if not m.minimum <= m.maximum:
        raise ProtocolError(f"ParamValue {m.name}: minimum {m.minimum} > maximum {m.maximum}")
    if len(m.unit) > 16 or len(m.description) > MAX_TEXT:
        raise ProtocolError(f"ParamValue {m.name}: unit or description too long")


def _rule_hb(m: GsHeartbeat) -> None:
    if not is_valid_id(m.gs_id):
        raise ProtocolError(f"GsHeartbeat.gs_id: invalid id {m.gs_id!r}")


_RULES: dict[type, Callable[[Any], None]] = {
    State: _rule_state, Imu: _rule_imu, Setpoint: _rule_setpoint, SimCommand: _rule_sim,
    ParamValue: _rule_param_value, GsHeartbeat: _rule_hb,
}


# ----------------------------------------------------------------------------------------------------
# Encode / decode

_ENCODER = msgspec.msgpack.Encoder()
_PATH_RE = re.compile(r"\$\[(\d+)\]")


class _Version(msgspec.Struct):
    """The one field every map-encoded payload must carry (a missing ``v`` is not "current")."""

    v: int


@cache
def _decoder(cls: type) -> msgspec.msgpack.Decoder:
    return msgspec.msgpack.Decoder(cls, strict=True)


def encode(msg: Message, *, check: bool = True) -> bytes:
    """msgpack bytes of `msg`; with `check` (default) it is validated first (ProtocolError if not)."""
    if check:
        validate(msg)
    return _ENCODER.encode(msg)


def _peek_version(payload: bytes | bytearray | memoryview) -> object:
    """The schema version of a payload that did not decode as expected, or None if unreadable."""
    try:
        raw = msgspec.msgpack.decode(payload)
    except (msgspec.DecodeError, ValueError, TypeError, RecursionError):
        return None
    if isinstance(raw, dict):
        return raw.get("v")
    if isinstance(raw, list) and raw:
        return raw[0]
    return None


def _readable(cls: type, message: str) -> str:
    """Replace array positions ($[3]) of array-like structs by field names."""
    fields = cls.__struct_fields__

    def sub(m: re.Match[str]) -> str:
        i = int(m.group(1))
        return f"`{fields[i]}`" if i < len(fields) else m.group(0)

    return _PATH_RE.sub(sub, message, count=1) if cls.__struct_config__.array_like else message


def decode(payload: object, cls: type[M]) -> M:
    """Strictly decode and validate a payload as message type `cls`; ProtocolError if anything is off."""
    name = cls.__name__
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise ProtocolError(f"{name}: payload must be bytes, got {type(payload).__name__}")
    if len(payload) > MAX_PAYLOAD:
        raise ProtocolError(f"{name}: payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    if len(payload) == 0:
        raise ProtocolError(f"{name}: empty payload")
    try:
        msg = _decoder(cls).decode(payload)
        if not cls.__struct_config__.array_like:  # array-like: v is positional, always present
            _decoder(_Version).decode(payload)
    except msgspec.ValidationError as e:
        version = _peek_version(payload)
        if isinstance(version, int) and not isinstance(version, bool) and version != SCHEMA_VERSION:
            raise ProtocolError(f"{name}: schema version {version}, this build speaks {SCHEMA_VERSION}") from None
        raise ProtocolError(f"{name}: {_readable(cls, str(e))}") from None
    except (msgspec.DecodeError, RecursionError, ValueError, TypeError) as e:
        raise ProtocolError(f"{name}: not valid msgpack ({e})") from None
    validate(msg)
    return msg


def error_text(payload: bytes | bytearray | memoryview) -> str:
    """The reason carried by a ``reply_err`` payload (UTF-8 text)."""
    return bytes(payload).decode("utf-8", errors="replace")


# -- replay control (recording issue) ---------------------------------------------------------------
class ReplayCommand(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """Dashboard -> replay (``boxfish/<vid>/cmd/replay``): action play | pause | toggle | seek | speed."""

    v: int = SCHEMA_VERSION
    action: str
    position_s: float = 0.0  # seek: seconds from the start of the recording
    speed: float = 1.0  # speed: time scale, 0 = as fast as possible


class ReplayStatus(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """Replay -> dashboard (``boxfish/<vid>/tel/replay``), 5 Hz and on every change."""

    v: int = SCHEMA_VERSION
    position_s: float
    duration_s: float
    playing: bool
    speed: float
    finished: bool
    file: str
    messages_sent: int


REPLAY_ACTIONS = ("play", "pause", "toggle", "seek", "speed")
MAX_REPLAY_SPEED = 1000.0


def replay_cmd_key(vid: str) -> str:
    return f"{ROOT}/{_vid(vid)}/cmd/replay"


def replay_status_key(vid: str) -> str:
    return f"{ROOT}/{_vid(vid)}/tel/replay"


def decode_replay_command(payload: bytes) -> ReplayCommand:
    """Strict decode + validation of a ReplayCommand (ValueError with the reason)."""
    try:
        cmd = msgspec.msgpack.decode(payload, type=ReplayCommand, strict=True)
    except (msgspec.DecodeError, msgspec.ValidationError) as e:
        raise ValueError(f"ReplayCommand: {e}") from None
    if cmd.v != SCHEMA_VERSION:
        raise ValueError(f"ReplayCommand: schema version {cmd.v}")
    if cmd.action not in REPLAY_ACTIONS:
        raise ValueError(f"ReplayCommand: unknown action {cmd.action!r}; one of {REPLAY_ACTIONS}")
    if not (math.isfinite(cmd.position_s) and math.isfinite(cmd.speed)):
        raise ValueError("ReplayCommand: position and speed must be finite")
    if not 0.0 <= cmd.speed <= MAX_REPLAY_SPEED:
        raise ValueError(f"ReplayCommand: speed {cmd.speed} outside [0, {MAX_REPLAY_SPEED}]")
    return cmd
