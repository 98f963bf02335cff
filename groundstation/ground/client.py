"""The ground-station client: what every program that commands a vehicle does on the bus, written once.

The dashboard (ui/gateway.py's VehicleLink builds on it), `boxfish tune` (groundstation.ground.tune's Tuner)
and scripts (examples/) share it, so there is one seq counter per ground-station id (a vehicle sees one
rising seq from one station, whichever tab or tool sent it), one way to read and set a parameter with the
vehicle's confirmation, and one STOP. It holds no telemetry: a caller that watches State subscribes itself
(groundstation.ground.telemetry for the dashboard's fleet view, the Tuner's recorder, a script's callback).
"""

from __future__ import annotations

import itertools
import logging
import math
import threading
import time
from dataclasses import dataclass

import msgspec

from groundstation.infra import protocol
from groundstation.infra.bus import Bus, Presence, TypedPublisher, new_gs_id
from groundstation.infra.protocol import ParamValue, ProtocolError, SimCommand

log = logging.getLogger(__name__)

PARAM_TIMEOUT_S = 2.0
INFO_TIMEOUT_S = 2.0  # wall s to wait for the vehicle's info (is it on the holder?) ...
INFO_TRIES = 3  # ... asked this many times: a busy vehicle (or a query right after connecting) may miss one


@dataclass(frozen=True)
class ParamResult:
    """The answer to a parameter get or set: the value the vehicle confirmed, or why there is none."""

    name: str
    value: float | None  # the value the vehicle confirmed (None on error)
    error: str | None = None
    spec: ParamValue | None = None


class GroundClient:
    """One ground station on `bus`: presence (liveliness and heartbeat, which the vehicle's link-loss failsafe
    watches), vehicle discovery, setpoints stamped with this station's id and seq, STOP, simulator commands,
    parameters and the vehicle's description. Thread-safe; usable as a context manager."""

    def __init__(self, bus: Bus, gs_id: str | None = None, *, announce: bool = True, prefix: str = "gs") -> None:
        self.bus = bus
        self.gs_id = gs_id or new_gs_id(prefix)
        self._seq = itertools.count(1)
        self._lock = threading.Lock()
        self._publishers: dict[str, TypedPublisher[protocol.Message]] = {}
        self.sent_setpoints = 0
        self.last_setpoint: protocol.Setpoint | None = None
        self.presence: Presence | None = bus.announce_ground_station(self.gs_id) if announce else None

    def __enter__(self) -> GroundClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- discovery ----------------------------------------------------------------------------------
    def vehicles(self, timeout: float = 1.0) -> list[str]:
        """The ids of the vehicles present now (their ``alive`` liveliness tokens), sorted."""
        found = (protocol.parse_vid(key) for key in self.bus.alive(protocol.VEHICLE_ALIVE_SELECTOR, timeout))
        return sorted({vid for vid in found if vid is not None})

    def vehicle_info(self, vid: str, timeout: float = PARAM_TIMEOUT_S) -> protocol.VehicleInfo | None:
        """What the vehicle says it is (its ``info`` queryable), None if it does not answer (an older
        vehicle, or gone); a bad reply is counted and ignored."""
        try:
            replies = self.bus.get(protocol.info_key(vid), timeout=timeout)
        except Exception:  # zenoh errors (closing session): no info, never raise into a caller's loop
            return None
        for reply in replies:
            if reply.ok:
                try:
                    return reply.decode(protocol.VehicleInfo)
                except ProtocolError:
                    self.bus.count("rejected:VehicleInfo")
        return None

    def on_holder(self, vid: str, timeout: float = INFO_TIMEOUT_S) -> tuple[bool, str]:
        """(on the holder, why), from the vehicle's own VehicleInfo.tethered. Every experiment that moves
        the vehicle asks this first: a vehicle that does not say it is on the holder (a MAVLink robot
        cannot) counts as free-swimming."""
        for _ in range(INFO_TRIES):
            try:
                replies = self.bus.get(protocol.info_key(vid), timeout=timeout)
            except Exception as e:  # a bus that cannot ask: as unknown
                return False, f"its info could not be read: {e}"
            for r in replies:
                if r.ok:
                    try:
                        info = r.decode(protocol.VehicleInfo)
                    except ProtocolError:
                        continue
                    if info.tethered:
                        return True, "its info says tethered"
                    return False, "its info says tethered: no"
        return False, "it does not report whether it is tethered"

    # -- commands -----------------------------------------------------------------------------------
    def _publisher(self, key: str) -> TypedPublisher[protocol.Message]:
        with self._lock:
            pub = self._publishers.get(key)
            if pub is None:
                pub = self._publishers[key] = self.bus.publisher(key)
            return pub

    def send_setpoint(self, vid: str, sp: protocol.Setpoint) -> protocol.Setpoint:
        """Publish `sp` to `vid` stamped with this station's id, the next seq and the wall clock; returns
        what was sent. The put validates: a setpoint outside the contract raises ProtocolError, unsent
        (protocol.clamp_setpoint brings an operator's request inside it first)."""
        sent = msgspec.structs.replace(sp, seq=next(self._seq), gs_id=self.gs_id, stamp_ns=time.time_ns())
        self._publisher(protocol.setpoint_key(vid)).put(sent)
        with self._lock:
            self.sent_setpoints += 1
            self.last_setpoint = sent
        return sent

    def stop(self, vid: str) -> protocol.Setpoint:
        """STOP: mode idle (u = 0, the fins beat symmetrically), persistent."""
        return self.send_setpoint(vid, protocol.Setpoint(mode="idle"))

    def sim_command(self, vid: str, action: str, value: float = 0.0, preset: str = "") -> SimCommand:
        cmd = SimCommand(action=action, value=float(value), preset=preset, gs_id=self.gs_id, seq=next(self._seq))
        self._publisher(protocol.sim_cmd_key(vid)).put(cmd)
        return cmd

    # -- parameters ---------------------------------------------------------------------------------
    def list_params(self, vid: str, timeout: float = PARAM_TIMEOUT_S) -> dict[str, ParamValue]:
        """Every parameter of `vid` by name (a bad reply is counted and left out)."""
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
        """Set `name` and return what the vehicle confirmed (it may clamp or refuse: the result says)."""
        if not math.isfinite(value):
            return ParamResult(name, None, "not a finite number")
        return self._param_query(vid, name, protocol.ParamSet(value=float(value), gs_id=self.gs_id), timeout)

    def _param_query(self, vid: str, name: str, payload: protocol.ParamSet | None, timeout: float) -> ParamResult:
        try:
            replies = self.bus.get(protocol.param_key(vid, name), payload=payload, timeout=timeout)
        except ProtocolError as e:
            return ParamResult(name, None, str(e))
        except Exception as e:  # zenoh errors (closing session): report, never raise into a caller's loop
            return ParamResult(name, None, f"{type(e).__name__}: {e}")
        ok = [r for r in replies if r.ok]
        if not ok:
            return ParamResult(name, None, "; ".join(str(r.error) for r in replies) or "no reply (vehicle gone?)")
        try:
            pv = ok[0].decode(ParamValue)
        except ProtocolError as e:
            return ParamResult(name, None, str(e))
        return ParamResult(name, pv.value, None, pv)

    def close(self) -> None:
        """Leave the bus as a ground station (the publishers go with the bus)."""
        if self.presence is not None:
            try:
                self.presence.close()
            except Exception:
                log.debug("presence close failed", exc_info=True)
            self.presence = None
