"""The dashboard's only contact with the bus: telemetry in, commands and parameters out.

Why one module: the UI never knows what is behind the bus (in-process simulator, headless sim
server, MAVLink bridge, replay), so everything bus-shaped lives here and the panels only see
`Fleet`/`Selection` snapshots and a few typed calls. Commands always name a vehicle explicitly:
the caller passes the selected vehicle id, never "the" vehicle.
"""

from __future__ import annotations

import itertools
import logging
import math
import threading
import time
from dataclasses import dataclass, replace

from groundstation import protocol
from groundstation.bus import Bus
from groundstation.protocol import ParamValue, ProtocolError, SimCommand, State
from groundstation.ui.state import Fleet

log = logging.getLogger(__name__)

PARAM_TIMEOUT_S = 2.0


@dataclass(frozen=True)
class Desired:
    """The setpoint the operator asked for (angles in rad, as on the wire)."""

    mode: str = "idle"
    roll_ref: float = 0.0
    yaw_ref: float = 0.0
    sine_amp: float = math.pi / 2  # Eq. 12 (the paper's pi/2 at 0.2 Hz)
    sine_freq: float = 0.2
    excitation_sigma: float = 0.0
    sysid_sigma: float = 0.3  # Fig. 3: u ~ N(0, 0.3)

    def with_(self, **changes: object) -> Desired:
        return replace(self, **changes)  # type: ignore[arg-type]


@dataclass(frozen=True)
class ParamResult:
    name: str
    value: float | None  # the value the vehicle confirmed (None on error)
    error: str | None = None
    spec: ParamValue | None = None


class VehicleLink:
    """Subscribes to every vehicle's state and liveliness; sends setpoints, sim commands, params."""

    def __init__(self, bus: Bus, gs_id: str, fleet: Fleet | None = None) -> None:
        self.bus = bus
        self.gs_id = gs_id
        self.fleet = fleet or Fleet()
        self._seq = itertools.count(1)
        self._lock = threading.Lock()
        self._publishers: dict[str, object] = {}
        self.sent_setpoints = 0
        self.last_setpoint: protocol.Setpoint | None = None
        bus.subscribe(protocol.STATE_SELECTOR, State, self._on_state, on_reject=self._on_reject)
        bus.watch_liveliness(protocol.VEHICLE_ALIVE_SELECTOR, self._on_alive, history=True)
        self.presence = bus.announce_ground_station(gs_id)

    # -- inbound ------------------------------------------------------------------------------------
    def _on_state(self, msg: State, key: str) -> None:
        vid = protocol.parse_vid(key)
        if vid is None or vid != msg.vid:  # a State must be published under its own vehicle id
            self.bus.count("rejected:vid_mismatch")
            if vid is not None:
                self.fleet.track(vid).on_reject()
            return
        self.fleet.track(vid).on_state(msg)

    def _on_reject(self, key: str, _err: ProtocolError) -> None:
        vid = protocol.parse_vid(key)
        if vid is not None:
            self.fleet.track(vid).on_reject()

    def _on_alive(self, key: str, alive: bool) -> None:
        vid = protocol.parse_vid(key)
        if vid is not None:
            self.fleet.track(vid).set_alive(alive)

    # -- outbound -----------------------------------------------------------------------------------
    def _publisher(self, key: str) -> object:
        with self._lock:
            pub = self._publishers.get(key)
            if pub is None:
                pub = self._publishers[key] = self.bus.publisher(key)
            return pub

    def send_setpoint(self, vid: str, d: Desired) -> protocol.Setpoint:
        """Publish the full desired setpoint to `vid` (persistent: ttl 0; the vehicle's link-loss
        failsafe watches this ground station's liveliness and heartbeat instead)."""
        sp = protocol.Setpoint(
            seq=next(self._seq), gs_id=self.gs_id, mode=d.mode,
            roll_ref=max(-math.pi / 2, min(math.pi / 2, d.roll_ref)),
            yaw_ref=max(-2 * math.pi, min(2 * math.pi, d.yaw_ref)),
            sine_amp=max(0.0, min(math.pi / 2, d.sine_amp)), sine_freq=max(0.0, min(2.0, d.sine_freq)),
            excitation_sigma=max(0.0, min(0.5, d.excitation_sigma)),
            sysid_sigma=max(0.0, min(0.5, d.sysid_sigma)), stamp_ns=time.time_ns())
        self._publisher(protocol.setpoint_key(vid)).put(sp)  # type: ignore[attr-defined]
        with self._lock:
            self.sent_setpoints += 1
            self.last_setpoint = sp
        return sp

    def sim_command(self, vid: str, action: str, value: float = 0.0, preset: str = "") -> SimCommand:
        cmd = SimCommand(action=action, value=float(value), preset=preset, gs_id=self.gs_id, seq=next(self._seq))
        self._publisher(protocol.sim_cmd_key(vid)).put(cmd)  # type: ignore[attr-defined]
        return cmd

    def list_params(self, vid: str, timeout: float = PARAM_TIMEOUT_S) -> dict[str, ParamValue]:
        out: dict[str, ParamValue] = {}
        for reply in self.bus.get(protocol.param_list_selector(vid), timeout=timeout):
            if not reply.ok:
                continue
            try:
                pv = reply.decode(ParamValue)
            except ProtocolError:
                self.bus.count("rejected:ParamValue")
                continue
            out[pv.name] = pv
        return out

    def get_param(self, vid: str, name: str, timeout: float = PARAM_TIMEOUT_S) -> ParamResult:
        return self._param_query(vid, name, None, timeout)

    def set_param(self, vid: str, name: str, value: float, timeout: float = PARAM_TIMEOUT_S) -> ParamResult:
        if not math.isfinite(value):
            return ParamResult(name, None, "not a finite number")
        return self._param_query(vid, name, protocol.ParamSet(value=float(value), gs_id=self.gs_id), timeout)

    def _param_query(self, vid: str, name: str, payload: protocol.ParamSet | None, timeout: float) -> ParamResult:
        try:
            replies = self.bus.get(protocol.param_key(vid, name), payload=payload, timeout=timeout)
        except ProtocolError as e:
            return ParamResult(name, None, str(e))
        except Exception as e:  # zenoh errors (closing session): report, never raise into the GUI
            return ParamResult(name, None, f"{type(e).__name__}: {e}")
        if not replies:
            return ParamResult(name, None, "no reply (vehicle gone?)")
        reply = replies[0]
        if not reply.ok:
            return ParamResult(name, None, reply.error)
        try:
            pv = reply.decode(ParamValue)
        except ProtocolError as e:
            return ParamResult(name, None, str(e))
        return ParamResult(name, pv.value, None, pv)

    def close(self) -> None:
        try:
            self.presence.close()
        except Exception:
            log.debug("presence close failed", exc_info=True)
