"""A simulated boxfish that speaks MAVLink 2: sim.Vehicle behind a MAVLink endpoint (SITL).

It is how the bridge, and other ground stations (MAVProxy, QGroundControl), are tested without the
robot. The message set is vocab.py's. Two placements of control, as on the robot:
- `onboard`: the vehicle runs its own estimator and controller (sim/vehicle.py) and takes setpoints;
- `ground`: the vehicle streams every 200 Hz IMU sample and applies the fin command u of
  SET_ACTUATOR_CONTROL_TARGET (the tethered set-up of the paper, with the loop closed on the
  ground). If fin commands stop for `fin_timeout` the vehicle falls back to its onboard failsafe.
Vehicle-side failsafe: once a ground station has been heard, no GCS HEARTBEAT for FAILSAFE_S + 1 s
(wall clock: FAILSAFE_S after the 1 Hz heartbeat that was due) while not idle -> `Vehicle.enter_failsafe`.

The loop is single-threaded: simulated time follows the wall clock (times `speed`) in 5 ms IMU ticks;
telemetry is scheduled in simulated time, so a late tick catches up with every sample it owes.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass

from groundstation.infra import protocol
from groundstation.vehicle.endpoint import flight_setpoint as to_vehicle_setpoint
from groundstation.vehicle.mavlink import dialect as d
from groundstation.vehicle.mavlink import vocab as v
from groundstation.vehicle.mavlink.link import MavLink, Received
from groundstation.vehicle.mavlink.param_server import ParamTable
from sim.control import MODES, Setpoint
from sim.params import PRESETS
from sim.vehicle import Vehicle, VehicleConfig, VehicleSnapshot

log = logging.getLogger(__name__)

FTP_OPEN_RO = 4
FTP_NAK = 129
FTP_ERR_FILE_NOT_FOUND = 10
FTP_ERR_UNKNOWN_COMMAND = 7
GCS_HEARTBEAT_PERIOD = 1.0  # s, MAVLink's usual GCS heartbeat: the loss timeout is FAILSAFE_S after it
MAX_CATCHUP_TICKS = 40  # at most 0.2 s of simulation per loop turn; beyond that the sim runs slow
VERSION = (0, 1, 0)
ImuSample = tuple[float, tuple[float, float, float], tuple[float, float, float]]  # (t, gyro, accel)


@dataclass
class SitlConfig:
    mavlink: str = "udpout:127.0.0.1:14550"
    system_id: int = 1
    component_id: int = d.MAV_COMP_ID_AUTOPILOT1
    control: str = "onboard"  # "onboard" | "ground"
    key: bytes | None = None
    preset: str = "neutral"
    seed: int | None = 0
    speed: float = 1.0  # simulated seconds per wall second
    truth: bool = True  # stream SIM_STATE and LOCAL_POSITION_NED (simulator truth)
    tethered: bool = False
    fin_timeout: float = 0.5  # s (wall) without fin commands before the onboard failsafe (ground mode)
    heartbeat_hz: float = 1.0


class _Stream:
    __slots__ = ("default", "interval", "due")

    def __init__(self, interval: float) -> None:
        self.default = interval
        self.interval = interval  # s of simulated time; <= 0: disabled
        self.due = 0.0


class Sitl:
    """The simulated vehicle and its MAVLink endpoint."""

    def __init__(self, cfg: SitlConfig, link: MavLink | None = None, vehicle: Vehicle | None = None) -> None:
        if cfg.control not in ("onboard", "ground"):
            raise ValueError("control must be 'onboard' or 'ground'")
        if cfg.preset not in PRESETS:
            raise ValueError(f"unknown preset {cfg.preset!r}; choose one of {sorted(PRESETS)}")
        if not (cfg.speed > 0 and math.isfinite(cfg.speed)):
            raise ValueError("speed must be a positive number")
        self.cfg = cfg
        self.ground = cfg.control == "ground"
        self.link = link or MavLink(cfg.mavlink, system_id=cfg.system_id, component_id=cfg.component_id,
                                    key=cfg.key)
        self.mav = self.link.mav
        self.veh = vehicle or Vehicle(
            params=PRESETS[cfg.preset](), config=VehicleConfig(seed=cfg.seed, tethered=cfg.tethered))
        self.dt = 1.0 / self.veh.config.imu_hz
        self._ground_u_active = False  # a ground fin command is in force (--control ground)
        specs = self.veh.param_specs()
        self.params = ParamTable([s.name for s in specs], self.veh.get_param, self.veh.set_param)
        sp0 = self.veh.setpoint
        # The reference shape (CMD_SET_SHAPE) is kept here: a failsafe replaces the vehicle's setpoint.
        self._shape: dict[str, float | None] = {"sine_amp": sp0.sine_amp, "sine_freq": sp0.sine_freq,
                                                "sysid_sigma": None, "excitation_sigma": 0.0}
        att = 1.0 / 50.0
        self.streams: dict[int, _Stream] = {
            d.MAVLINK_MSG_ID_HEARTBEAT: _Stream(1.0 / cfg.heartbeat_hz),
            d.MAVLINK_MSG_ID_SYS_STATUS: _Stream(0.5),
            d.MAVLINK_MSG_ID_ATTITUDE: _Stream(att),
            d.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: _Stream(att),
            d.MAVLINK_MSG_ID_ATTITUDE_TARGET: _Stream(att),
            d.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: _Stream(att),
            d.MAVLINK_MSG_ID_NAMED_VALUE_INT: _Stream(att),
            d.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: _Stream(1.0 / self.veh.params.pressure.rate_hz),
            d.MAVLINK_MSG_ID_HIGHRES_IMU: _Stream(self.dt if self.ground else att),
        }
        if cfg.truth:  # the simulated position is truth too: an IMU-only robot reports none
            self.streams[d.MAVLINK_MSG_ID_LOCAL_POSITION_NED] = _Stream(0.1)
            self.streams[d.MAVLINK_MSG_ID_SIM_STATE] = _Stream(att)
        # ATTITUDE last in each tick: the bridge publishes a State when it arrives, so the actuator,
        # flag and truth messages of the same tick must already be in.
        self.streams[d.MAVLINK_MSG_ID_ATTITUDE] = self.streams.pop(d.MAVLINK_MSG_ID_ATTITUDE)
        self._builders = {
            d.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            d.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            d.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            d.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            d.MAVLINK_MSG_ID_ATTITUDE_TARGET: self._attitude_target,
            d.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: self._actuators,
            d.MAVLINK_MSG_ID_NAMED_VALUE_INT: self._flags,
            d.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: self._depth,
            d.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position,
            d.MAVLINK_MSG_ID_SIM_STATE: self._sim_state,
            d.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
        }
        self._handlers = {
            "HEARTBEAT": self._on_heartbeat,
            "PARAM_REQUEST_LIST": self._on_param_list,
            "PARAM_REQUEST_READ": self._on_param_read,
            "PARAM_SET": self._on_param_set,
            "COMMAND_LONG": self._on_command,
            "SET_ATTITUDE_TARGET": self._on_attitude_target,
            "SET_ACTUATOR_CONTROL_TARGET": self._on_actuator_target,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
        }
        self._snap: VehicleSnapshot = self.veh.snapshot()
        self._imu: list[ImuSample] = []
        self._last_imu: ImuSample | None = None
        self._last_gcs_hb: float | None = None
        self._gcs_failsafe_latched = False
        self._last_fin: float | None = None
        self._last_mode = (self._snap.mode, self._snap.failsafe)
        self._busy = 0.0
        self._busy_t0 = time.monotonic()
        self.load = 0.0
        self.counts: dict[str, int] = {"commands": 0, "setpoints": 0, "param_sets": 0, "fin_commands": 0,
                                       "ignored": 0, "failsafes": 0, "sim_commands": 0}
        self._speed = float(cfg.speed)
        self._paused = False
        self._wall0, self._sim0 = time.monotonic(), self.veh.t

    # -- main loop --------------------------------------------------------------------------------
    def _reanchor(self) -> None:
        """Simulated time follows the wall clock from now (after a reset, pause, speed change, stall)."""
        self._wall0, self._sim0 = time.monotonic(), self.veh.t

    def run(self, stop: threading.Event | None = None, duration: float | None = None) -> None:
        stop = stop or threading.Event()
        self._reanchor()
        end = None if duration is None else self._wall0 + duration
        while not stop.is_set() and (end is None or time.monotonic() < end):
            now = time.monotonic()
            target = self._sim0 + (now - self._wall0) * self._speed if not self._paused else self.veh.t
            out: list[d.MAVLink_message] = []
            ticks = 0
            busy0 = time.perf_counter()
            while self.veh.t + 0.5 * self.dt <= target and ticks < MAX_CATCHUP_TICKS:
                self._tick(out)
                ticks += 1
            if ticks == MAX_CATCHUP_TICKS or self._paused:  # too slow to keep up: simulated time lags
                self._reanchor()
            self._watchdogs(now, out)
            if out:
                self.link.send(*out)
            self._busy += time.perf_counter() - busy0
            step = self.dt if not self._paused else 0.02
            next_wall = self._wall0 + (self.veh.t + step - self._sim0) / self._speed
            for r in self.link.poll(max(0.0, next_wall - time.monotonic())):
                self._dispatch(r)
            self._update_load()

    def _update_load(self) -> None:
        now = time.monotonic()
        if now - self._busy_t0 >= 1.0:
            self.load = self._busy / (now - self._busy_t0)
            self._busy, self._busy_t0 = 0.0, now

    def _tick(self, out: list[d.MAVLink_message]) -> None:
        self.veh.advance(self.dt)
        self._imu = self.veh.drain_imu()
        if self._imu:
            self._last_imu = self._imu[-1]
        self._snap = s = self.veh.snapshot()
        state = (s.mode, s.failsafe)
        if state != self._last_mode:  # a mode or failsafe change is announced at once
            self._last_mode = state
            self.streams[d.MAVLINK_MSG_ID_HEARTBEAT].due = s.t
        for msg_id, st in self.streams.items():
            if st.interval <= 0 or s.t + 1e-9 < st.due:
                continue
            st.due = st.due + st.interval if st.due + st.interval > s.t else s.t + st.interval
            if msg_id == d.MAVLINK_MSG_ID_HIGHRES_IMU:
                samples = self._imu if st.interval <= self.dt + 1e-9 else self._imu[-1:]
                out.extend(self._highres_imu(sample) for sample in samples)
            else:
                out.append(self._builders[msg_id]())

    def _watchdogs(self, now: float, out: list[d.MAVLink_message]) -> None:
        veh = self.veh
        if self._last_gcs_hb is not None:
            timeout = veh.get_param("FAILSAFE_S") + GCS_HEARTBEAT_PERIOD
            lost = now - self._last_gcs_hb > timeout
            if lost and not self._gcs_failsafe_latched:
                self._gcs_failsafe_latched = True
                if veh.setpoint.mode != "idle" and not veh.failsafe:
                    self._failsafe(f"no GCS heartbeat for {timeout:.1f} s")
        if self.ground and self._ground_u_active:
            if self._last_fin is None or now - self._last_fin > self.cfg.fin_timeout:
                self._ground_u_active = False
                veh.set_external_u(None)
                if not veh.failsafe and veh.setpoint.mode != "idle":
                    self._failsafe("fin commands lost")

    def _failsafe(self, reason: str) -> None:
        log.warning("failsafe: %s", reason)
        self.counts["failsafes"] += 1
        self.veh.enter_failsafe(reason)

    # -- telemetry builders --------------------------------------------------------------------------
    def _ms(self) -> int:
        return int(self._snap.t * 1000.0) & 0xFFFFFFFF

    def _heartbeat(self) -> d.MAVLink_message:
        s = self._snap
        return self.mav.heartbeat_encode(
            d.MAV_TYPE_SUBMARINE, d.MAV_AUTOPILOT_GENERIC,
            v.base_mode(s.mode, stabilizing_onboard=not self.ground or s.failsafe),
            v.MODE_IDS.get(s.mode, 0), v.system_status(s.mode, s.failsafe, s.calibrating))

    def _sys_status(self) -> d.MAVLink_message:
        s = self._snap
        present, enabled, health = v.sys_status_bits(
            s.mode, onboard_control=not self.ground, truth=self.cfg.truth, calibrating=s.calibrating,
            saturated=s.saturated, imu_ok=self._last_imu is not None)
        st = self.link.stats()
        bad = st["malformed"] + st["bad_signature"] + st["unsigned"] + st["replayed"] + st["stale"]
        drop = min(10000, int(10000 * bad / max(1, st["chunks"])))
        return self.mav.sys_status_encode(present, enabled, health, min(1000, int(self.load * 1000)),
                                          0xFFFF, -1, -1, drop, min(0xFFFF, bad), 0, 0, 0, 0)

    def _attitude(self) -> d.MAVLink_message:
        s = self._snap
        return self.mav.attitude_encode(self._ms(), s.est_roll, s.est_pitch, s.est_yaw, s.est_p, s.est_q, s.est_r)

    def _attitude_quaternion(self) -> d.MAVLink_message:
        s = self._snap
        w, x, y, z = s.est_quat
        return self.mav.attitude_quaternion_encode(self._ms(), w, x, y, z, s.est_p, s.est_q, s.est_r)

    def _attitude_target(self) -> d.MAVLink_message:
        s = self._snap
        return self.mav.attitude_target_encode(self._ms(), v.ATTITUDE_TYPE_MASK, v.setpoint_quat(s.roll_ref, s.yaw_ref),
                                               0.0, 0.0, 0.0, 0.0)

    def _actuators(self) -> d.MAVLink_message:
        s = self._snap
        act = [0.0] * 32
        act[v.ACT_U], act[v.ACT_U_EXC] = s.u, s.u_exc
        act[v.ACT_BETA_L], act[v.ACT_BETA_R] = s.beta_l, s.beta_r
        act[v.ACT_AMP_L], act[v.ACT_AMP_R] = s.amp_l, s.amp_r
        act[v.ACT_U_APPLIED] = s.u_applied
        act[v.ACT_COLLECTIVE] = s.collective
        return self.mav.actuator_output_status_encode(int(s.t * 1e6), (1 << v.ACT_COUNT) - 1, act)

    def _flags(self) -> d.MAVLink_message:
        s = self._snap
        bits = v.pack_flags(s.mode, s.failsafe, s.calibrating, s.in_contact, s.saturated)
        return self.mav.named_value_int_encode(self._ms(), v.FLAGS_NAME.encode(), bits)

    def _local_position(self) -> d.MAVLink_message:
        s = self._snap
        w, x, y, z = s.true_quat  # forward body axis in the tank frame
        fx, fy, fz = 1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)
        return self.mav.local_position_ned_encode(self._ms(), s.x, s.y, s.z, s.speed * fx, s.speed * fy, s.speed * fz)

    def _depth(self) -> d.MAVLink_message:
        depth = self._snap.depth
        return self.mav.named_value_float_encode(self._ms(), v.DEPTH_NAME.encode(),
                                                 depth if math.isfinite(depth) else float("nan"))

    def _sim_state(self) -> d.MAVLink_message:
        s = self._snap
        acc = self._last_imu[2] if self._last_imu else (0.0, 0.0, 0.0)
        w, x, y, z = s.true_quat
        return self.mav.sim_state_encode(w, x, y, z, s.true_roll, s.true_pitch, s.true_yaw, acc[0], acc[1], acc[2],
                                         s.true_p, s.true_q, s.true_r, 0.0, 0.0, -s.z, 0.0, 0.0, 0.0, 0.0, 0.0)

    def _highres_imu(self, sample: ImuSample) -> d.MAVLink_message:
        t, g, a = sample
        return self.mav.highres_imu_encode(int(round(t * 1e6)), a[0], a[1], a[2], g[0], g[1], g[2],
                                           0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0b111111)

    def _autopilot_version(self) -> d.MAVLink_message:
        caps = (d.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | d.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | d.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET | d.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION)
        sw = (VERSION[0] << 24) | (VERSION[1] << 16) | (VERSION[2] << 8) | d.FIRMWARE_VERSION_TYPE_DEV
        return self.mav.autopilot_version_encode(caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                                 self.cfg.system_id)

    # -- incoming ---------------------------------------------------------------------------------------
    def _dispatch(self, r: Received) -> None:
        handler = self._handlers.get(r.msg.get_type())
        if handler is None:
            return
        try:
            handler(r)
        except Exception:  # a message must never take the vehicle down
            log.exception("handling %s", r.msg.get_type())

    def _for_me(self, msg: d.MAVLink_message) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        ok = ts in (0, self.cfg.system_id) and tc in (0, self.cfg.component_id)
        if not ok:
            self.counts["ignored"] += 1
        return ok

    def _on_heartbeat(self, r: Received) -> None:
        if r.msg.type == d.MAV_TYPE_GCS:
            self._last_gcs_hb = r.t
            self._gcs_failsafe_latched = False

    def _on_param_list(self, r: Received) -> None:
        if self._for_me(r.msg):
            self.link.send(*self.params.all_msgs(self.mav), to=r.addr)

    def _on_param_read(self, r: Received) -> None:
        m = r.msg
        if not self._for_me(m):
            return
        i = self.params.lookup(m.param_id, m.param_index)
        if i is not None:
            self.link.send(self.params.value_msg(self.mav, i), to=r.addr)

    def _on_param_set(self, r: Received) -> None:
        m = r.msg
        if not self._for_me(m):
            return
        res = self.params.set(m.param_id, m.param_value)
        if res is None:
            return
        self.counts["param_sets"] += 1
        if not res.accepted:
            log.info("PARAM_SET refused: %s", res.error)
        # Broadcast (the sender is a peer): every ground station learns the value now in force.
        self.link.send(self.params.value_msg(self.mav, res.index))

    def _on_sim_command(self, m: d.MAVLink_message) -> int:
        """CMD_SIM: the bus's cmd/sim (vocab.CMD_SIM), with the contract's own value ranges."""
        action = v.SIM_ACTION_NAMES.get(int(m.param1)) if math.isfinite(m.param1) else None
        preset = v.PRESET_BY_ID.get(int(m.param3), "") if action == "preset" and math.isfinite(m.param3) else ""
        if action is None:
            return d.MAV_RESULT_DENIED
        try:
            cmd = protocol.SimCommand(action=action, value=float(m.param2), preset=preset)
            protocol.validate(cmd)
            if action == "pause":
                self._paused = True
            elif action == "resume":
                self._paused = False
            elif action == "speed":
                self._speed = float(cmd.value)
            else:
                self.veh.apply_sim_action(action, cmd.value, cmd.preset)
                if action == "reset":  # vehicle time starts again at 0: so do the telemetry schedules
                    for st in self.streams.values():
                        st.due = 0.0
        except ValueError as e:
            log.warning("SITL: simulator command %s refused: %s", action, e)
            return d.MAV_RESULT_DENIED
        self._reanchor()
        self._snap = self.veh.snapshot()
        self.counts["sim_commands"] += 1
        return d.MAV_RESULT_ACCEPTED

    def _ack(self, r: Received, command: int, result: int) -> None:
        m = r.msg
        self.link.send(self.mav.command_ack_encode(command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent()),
                       to=r.addr)

    def _apply_setpoint(self, **changes: object) -> int:
        """Compose the vehicle setpoint from its current mode/references, `changes` and the stored shape
        (the same wire -> vehicle mapping as the sim node), and apply it if it changes anything."""
        cur = self.veh.setpoint
        fields_: dict[str, object] = {"mode": cur.mode, "roll_ref": cur.roll_ref, "yaw_ref": cur.yaw_ref,
                                      **self._shape}
        fields_.update(changes)
        try:
            sp: Setpoint = to_vehicle_setpoint(protocol.Setpoint(**fields_))  # type: ignore[arg-type]
            sp.validate()
        except (ValueError, TypeError) as exc:
            log.info("setpoint refused: %s", exc)
            return d.MAV_RESULT_DENIED
        for k in self._shape:
            if k in changes:
                self._shape[k] = changes[k]  # type: ignore[assignment]
        if sp != cur or self.veh.failsafe:
            self.veh.set_setpoint(sp)
            self.counts["setpoints"] += 1
        return d.MAV_RESULT_ACCEPTED

    def _on_command(self, r: Received) -> None:
        m = r.msg
        if not self._for_me(m):
            return
        self.counts["commands"] += 1
        cmd = m.command
        result = d.MAV_RESULT_UNSUPPORTED
        send_after: d.MAVLink_message | None = None
        if cmd == d.MAV_CMD_DO_SET_MODE:
            mode = v.MODE_NAMES.get(int(m.param2)) if math.isfinite(m.param2) else None
            if int(m.param1) & d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and mode in MODES:
                result = self._apply_setpoint(mode=mode)
            else:
                result = d.MAV_RESULT_DENIED
        elif cmd == v.CMD_SET_SHAPE:
            result = self._on_shape(m)
        elif cmd == v.CMD_FAILSAFE:
            if m.param1 >= 0.5:
                self._failsafe("commanded by the ground station")
            result = d.MAV_RESULT_ACCEPTED
        elif cmd == v.CMD_SIM:
            result = self._on_sim_command(m)
        elif cmd == d.MAV_CMD_COMPONENT_ARM_DISARM:
            if m.param1 < 0.5:  # disarm = stop the fins (idle)
                result = self._apply_setpoint(mode="idle")
            else:
                result = d.MAV_RESULT_DENIED  # no arming: choosing a mode starts the fins
        elif cmd == d.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(m.param1, m.param2)
        elif cmd == d.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = int(m.param1) if math.isfinite(m.param1) else -1
            st = self.streams.get(msg_id)
            interval = 0 if st is None else (-1 if st.interval <= 0 else int(st.interval * 1e6))
            send_after = self.mav.message_interval_encode(max(0, msg_id) & 0xFFFF, interval)
            result = d.MAV_RESULT_ACCEPTED if st is not None else d.MAV_RESULT_UNSUPPORTED
        elif cmd == d.MAV_CMD_REQUEST_MESSAGE:
            msg_id = int(m.param1) if math.isfinite(m.param1) else -1
            builder = self._builders.get(msg_id)
            if builder is not None:
                send_after, result = builder(), d.MAV_RESULT_ACCEPTED
            elif msg_id == d.MAVLINK_MSG_ID_PARAM_VALUE:
                result = d.MAV_RESULT_DENIED  # use PARAM_REQUEST_READ
        elif cmd == d.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            send_after, result = self._autopilot_version(), d.MAV_RESULT_ACCEPTED
        self._ack(r, cmd, result)
        if send_after is not None:
            self.link.send(send_after, to=r.addr)

    def _on_shape(self, m: d.MAVLink_message) -> int:
        changes: dict[str, object] = {}
        if math.isfinite(m.param1):
            changes["sine_amp"] = float(m.param1)
        if math.isfinite(m.param2):
            changes["sine_freq"] = float(m.param2)
        changes["sysid_sigma"] = float(m.param3) if math.isfinite(m.param3) else None
        if math.isfinite(m.param4):
            changes["excitation_sigma"] = float(m.param4)
        return self._apply_setpoint(**changes)

    def _set_interval(self, p1: float, p2: float) -> int:
        if not (math.isfinite(p1) and math.isfinite(p2)):
            return d.MAV_RESULT_DENIED
        st = self.streams.get(int(p1))
        if st is None:
            return d.MAV_RESULT_UNSUPPORTED
        us = int(p2)
        if us == -1:
            st.interval = 0.0
        elif us == 0:
            st.interval = st.default
        elif us > 0:
            st.interval = max(self.dt, us * 1e-6)
            st.due = self._snap.t
        else:
            return d.MAV_RESULT_DENIED
        return d.MAV_RESULT_ACCEPTED

    def _on_attitude_target(self, r: Received) -> None:
        m = r.msg
        if not self._for_me(m) or m.type_mask & d.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
            return
        try:
            roll, yaw = v.quat_roll_yaw(m.q)
        except ValueError:
            self.counts["ignored"] += 1
            return
        self._apply_setpoint(roll_ref=roll, yaw_ref=yaw)

    def _on_actuator_target(self, r: Received) -> None:
        m = r.msg
        if not self.ground or not self._for_me(m) or m.group_mlx != 0:
            return
        u, collective = float(m.controls[0]), float(m.controls[1]) or 1.0  # 0: a sender without a collective
        if not (math.isfinite(u) and math.isfinite(collective)):
            self.counts["ignored"] += 1
            return
        self.counts["fin_commands"] += 1
        self._last_fin = r.t
        self._ground_u_active = True
        self.veh.set_external_u(u, collective)

    def _on_ftp(self, r: Received) -> None:
        """No MAVFTP server: NAK every request at once, so clients fall back to the parameter protocol."""
        m = r.msg
        if m.target_system not in (0, self.cfg.system_id):
            return
        p = bytes(m.payload)
        seq = int.from_bytes(p[0:2], "little")
        session, opcode = p[2], p[3]
        err = FTP_ERR_FILE_NOT_FOUND if opcode == FTP_OPEN_RO else FTP_ERR_UNKNOWN_COMMAND
        hdr = ((seq + 1) & 0xFFFF).to_bytes(2, "little") + bytes([session, FTP_NAK, 1, opcode, 0, 0]) + p[8:12]
        payload = list(hdr + bytes([err]))
        payload += [0] * (251 - len(payload))
        self.link.send(self.mav.file_transfer_protocol_encode(0, m.get_srcSystem(), m.get_srcComponent(), payload),
                       to=r.addr)


def run_sitl(cfg: SitlConfig, stop: threading.Event | None = None, duration: float | None = None) -> Sitl:
    sitl = Sitl(cfg)
    log.info("SITL %s control, MAVLink %s%s", cfg.control, sitl.link.endpoint, " (signed)" if cfg.key else "")
    try:
        sitl.run(stop, duration)
    finally:
        sitl.link.close()
    log.info("SITL stopped at t = %.1f s: %s; link %s", sitl.veh.t, sitl.counts, sitl.link.stats())
    return sitl
