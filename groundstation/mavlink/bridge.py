"""MAVLink vehicle <-> zenoh bus: the dashboard drives the real robot exactly as it drives the simulator.

Vehicle -> bus: `protocol.State` (source "mavlink") on ``boxfish/<vid>/tel/state``, one per ATTITUDE
(onboard control) or per control tick (ground control), built from the latest ATTITUDE,
ATTITUDE_TARGET, ACTUATOR_OUTPUT_STATUS, NAMED_VALUE_INT BF_FLAGS, LOCAL_POSITION_NED and, from a
simulator, SIM_STATE (vocab.py has the layout); raw HIGHRES_IMU samples as `protocol.Imu` batches.
``boxfish/<vid>/alive`` is declared only while the vehicle is heard: no accepted frame from it for
`link_timeout` (its HEARTBEAT alone comes every second; any authenticated frame proves it is there)
and the token is dropped, which dashboards show as LINK LOST; it returns by itself when the vehicle
does (reconnect without restarting anything).

Bus -> vehicle: ``cmd/setpoint`` becomes CMD_SET_SHAPE + MAV_CMD_DO_SET_MODE (custom mode
vocab.MODE_IDS) + SET_ATTITUDE_TARGET, sent together in one datagram; commands are retried until
their COMMAND_ACK. ``param/<NAME>`` get/set become PARAM_REQUEST_READ / PARAM_SET and are answered
with the value the vehicle echoes (units and ranges come from the vehicle's parameter table,
sim.vehicle's ParamSpec, as the wire names are shared); ``param/*`` lists the vehicle's table.

Ground-station watch (as in sim_node): a ground station is present while its liveliness token exists,
and if it sends GsHeartbeats only while they are fresh. With none present the State carries LINK_LOST;
after FAILSAFE_S (the vehicle's own parameter) the bridge commands the vehicle's failsafe
(CMD_FAILSAFE), as it does when a setpoint's ttl runs out. The watch is armed once a ground station
was seen or a setpoint accepted. The bridge keeps sending its GCS HEARTBEAT while it runs, so the
vehicle's own heartbeat failsafe covers a dead bridge.

--control ground: the vehicle streams every IMU sample; the bridge runs sim's ComplementaryFilter and
Controller (the same classes, gains mirrored from the vehicle's parameters) and sends the fin command
u as SET_ACTUATOR_CONTROL_TARGET each control tick: the paper's tethered set-up with the loop on shore.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import zenoh

from groundstation import protocol
from groundstation.bus import Bus, BusConfig, Request, open_session
from groundstation.mavlink import dialect as d
from groundstation.mavlink import vocab as v
from groundstation.mavlink.link import MavLink, Received
from groundstation.protocol import Flags, ProtocolError

log = logging.getLogger(__name__)

LINK_LOST_AFTER_S = 0.3  # no sign of a ground station this long: LINK_LOST flag (as sim_node)
COMMAND_RETRY_S = 0.3
COMMAND_TRIES = 4
PARAM_RETRY_S = 0.3
PARAM_TRIES = 4
FLOAT32_MAX = 3.4028234663852886e38
SIM_STATE_FRESH_S = 0.5  # truth older than this is not reported
STOPPING = "bridge stopping"


@dataclass
class BridgeConfig:
    mavlink: str = "udpin:127.0.0.1:14550"
    vehicle_id: str = protocol.DEFAULT_VID
    control: str = "onboard"  # "onboard" | "ground"
    key: bytes | None = None
    target_system: int = 0  # 0: lock onto the first vehicle heard
    system_id: int = 245  # the bridge's own MAVLink identity (a GCS)
    component_id: int = d.MAV_COMP_ID_MISSIONPLANNER
    link_timeout: float = 1.2
    bus: BusConfig = field(default_factory=BusConfig)


@dataclass
class _Pending:
    msg: d.MAVLink_message
    due: float
    tries: int = 1


@dataclass
class _ParamWait:
    name: str
    want: float | None  # for a set: the value asked for
    event: threading.Event = field(default_factory=threading.Event)
    value: float | None = None


def _param_specs() -> dict[str, Any]:
    """The vehicle firmware's parameter table (names, units, ranges): sim.vehicle's ParamSpec."""
    from sim.vehicle import Vehicle

    return {s.name: s for s in Vehicle().param_specs()}


class _GroundLoop:
    """Estimator + controller run on the ground (--control ground), mirrored from vehicle parameters."""

    def __init__(self, imu_hz: float = 200.0, control_hz: float = 50.0) -> None:
        from sim.control import ControlGains, Controller
        from sim.estimator import ComplementaryFilter
        from sim.params import PAPER_A, PAPER_K

        self.imu_hz, self.control_hz = imu_hz, control_hz
        self.per_control = int(round(imu_hz / control_hz))
        self.est = ComplementaryFilter(fs=imu_hz)
        self.gains = ControlGains(plant_k=PAPER_K, plant_a=PAPER_A)
        self.ctl = Controller(self.gains, dt=1.0 / control_hz, seed=0)
        self._est_cls = ComplementaryFilter
        self.count = 0
        self.last_t: float | None = None
        self.u = 0.0
        self.appliers = {
            "ROLL_KP": lambda x: setattr(self.gains, "kp", x), "ROLL_KD": lambda x: setattr(self.gains, "kd", x),
            "ROLL_KI": lambda x: setattr(self.gains, "ki", x), "ROLL_FF": lambda x: setattr(self.gains, "ff", x),
            "YAW_KP": lambda x: setattr(self.gains, "yaw_kp", x),
            "ROLL_SAT": lambda x: setattr(self.gains, "roll_sat", x),
            "LOOP_RATE": lambda x: setattr(self.gains, "loop_rate", x),
            "SYSID_SIGMA": lambda x: setattr(self.gains, "sysid_sigma", x),
            "CF_KP": lambda x: setattr(self.est, "kp", x), "CF_KI": lambda x: setattr(self.est, "ki", x),
        }

    def restart(self) -> None:
        """A (re)connected vehicle: calibrate again, forget the controller's dynamic state."""
        kp, ki = self.est.kp, self.est.ki
        self.est = self._est_cls(fs=self.imu_hz, kp=kp, ki=ki)
        self.ctl.reset()
        self.count = 0
        self.last_t = None
        self.u = 0.0

    def sample(self, t: float, gyro: tuple[float, float, float], acc: tuple[float, float, float]) -> bool:
        """Feed one IMU sample; True when a control step ran (u updated)."""
        if self.last_t is not None and t <= self.last_t:
            return False  # duplicate or out of order
        self.last_t = t
        self.est.update(gyro, acc)
        self.count += 1
        if self.count % self.per_control:
            return False
        if self.est.calibrating:
            self.u = 0.0  # Fig. 2/14: still while the sensors calibrate
        else:
            roll, pitch, yaw = self.est.euler
            p, _q, r = self.est.rate
            self.u = self.ctl.update(t, roll, pitch, yaw, p, r)
        return True


class Bridge:
    """One MAVLink vehicle on the bus as vehicle `vid`. `run(stop)` in the calling thread."""

    def __init__(self, cfg: BridgeConfig, bus: Bus, link: MavLink | None = None) -> None:
        if cfg.control not in ("onboard", "ground"):
            raise ValueError("control must be 'onboard' or 'ground'")
        if not protocol.is_valid_vid(cfg.vehicle_id):
            raise ValueError(f"invalid vehicle id {cfg.vehicle_id!r}")
        self.cfg = cfg
        self.bus = bus
        self.vid = cfg.vehicle_id
        self.ground = cfg.control == "ground"
        self.link = link or MavLink(cfg.mavlink, system_id=cfg.system_id, component_id=cfg.component_id,
                                    key=cfg.key)
        self.mav = self.link.mav
        # The parameter table needs a Vehicle() (which imports python-control, seconds of CPU): built on
        # the first parameter query, not on the start-up path.
        self._specs: dict[str, Any] | None = None
        self._specs_lock = threading.Lock()
        self.loop = _GroundLoop() if self.ground else None
        self._lock = threading.RLock()
        # vehicle link
        self.target_system = cfg.target_system
        self.target_component = 0
        self.link_up = False
        self._last_frame = -math.inf
        self._token: Any = None
        # latest telemetry pieces
        self._att: Any = None
        self._target: tuple[float, float] = (0.0, 0.0)
        self._act: list[float] = [0.0] * v.ACT_COUNT
        self._flags = (None, False, False, False, False)  # mode, failsafe, calibrating, in_contact, saturated
        self._hb_mode: str = "idle"
        self._pos: Any = None
        self._sim: Any = None
        self._sim_t = -math.inf
        self._imu: list[tuple[float, tuple[float, float, float], tuple[float, float, float]]] = []
        self._imu_dt = 0.02
        # parameters: name -> (value, index, count)
        self.params: dict[str, tuple[float, int, int]] = {}
        self._param_count = 0
        self._param_waits: list[_ParamWait] = []
        self._param_list_due = -math.inf
        # commands awaiting COMMAND_ACK, by command id
        self._pending: dict[int, _Pending] = {}
        self._acks: dict[int, int] = {}
        # ground-station watch (as sim_node)
        self._gs_tokens: set[str] = set()
        self._gs_hb: dict[str, float] = {}
        self._gs_seen = -math.inf
        self._armed = False
        self._ttl_deadline: float | None = None
        self._ttl_expired = False
        self._ttl_pending = False
        self._failsafe_sent = -math.inf
        self.failsafe_commands = 0
        # counters
        self.seq = 0
        self.imu_seq = 0
        self.commands = 0
        self.rejected = 0
        self.last_cmd_from = ""
        self.tel_errors = 0
        self._entities: list[Any] = []
        self._last_hb_sent = -math.inf

    @property
    def specs(self) -> dict[str, Any]:
        with self._specs_lock:
            if self._specs is None:
                try:
                    self._specs = _param_specs()
                except Exception:
                    log.exception("parameter table unavailable: parameters are served without units and ranges")
                    self._specs = {}
            return self._specs

    # -- lifetime -----------------------------------------------------------------------------------
    def start_bus(self) -> None:
        b, vid = self.bus, self.vid
        self._state_pub = b.publisher(protocol.state_key(vid))
        self._imu_pub = b.publisher(protocol.imu_key(vid))
        self._entities += [self._state_pub, self._imu_pub]
        self._entities.append(b.subscribe(protocol.setpoint_key(vid), protocol.Setpoint, self._on_setpoint,
                                          on_reject=self._on_reject))
        self._entities.append(b.subscribe(protocol.GS_HB_SELECTOR, protocol.GsHeartbeat, self._on_gs_heartbeat))
        self._entities.append(b.watch_liveliness(protocol.GS_ALIVE_SELECTOR, self._on_gs_liveliness))
        self._entities.append(b.queryable(protocol.param_list_selector(vid), self._on_param_query))

    def close(self) -> None:
        for e in reversed(self._entities):
            self.bus.undeclare(e)
        self._entities.clear()
        self._set_link(False, STOPPING)
        self.link.close()

    def run(self, stop: threading.Event | None = None, duration: float | None = None) -> None:
        stop = stop or threading.Event()
        self.start_bus()
        end = math.inf if duration is None else time.monotonic() + duration
        try:
            while not stop.is_set() and time.monotonic() < end:
                for r in self.link.poll(0.01):
                    try:
                        self._on_mavlink(r)
                    except Exception:  # one odd message must not stop the bridge
                        self.tel_errors += 1
                        self.bus.rlog.log(logging.ERROR, "mav", f"handling {r.msg.get_type()} failed", exc_info=True)
                self._periodic(time.monotonic())
        finally:
            self.close()

    # -- the vehicle link ------------------------------------------------------------------------------
    def _set_link(self, up: bool, why: str) -> None:
        with self._lock:
            if up == self.link_up:
                return
            self.link_up = up
            if up:
                self._token = self.bus.declare_token(protocol.vehicle_alive_key(self.vid))
                self._param_list_due = time.monotonic()
                if self.loop is not None:
                    self.loop.restart()
            elif self._token is not None:
                self.bus.undeclare(self._token)
                self._token = None
        if up:
            log.info("vehicle %s (MAVLink %d/%d) online", self.vid, self.target_system, self.target_component)
        else:
            log.log(logging.INFO if why == STOPPING else logging.WARNING, "vehicle %s: LINK LOST (%s)", self.vid, why)
            for w in list(self._param_waits):
                w.event.set()

    def _on_mavlink(self, r: Received) -> None:
        m = r.msg
        t = m.get_type()
        src = m.get_srcSystem()
        if self.target_system == 0:
            if t != "HEARTBEAT" or m.type == d.MAV_TYPE_GCS:
                return
            self.target_system, self.target_component = src, m.get_srcComponent()
        if src != self.target_system:
            return
        self._last_frame = r.t
        if t == "HEARTBEAT":
            if m.type == d.MAV_TYPE_GCS:
                return  # another ground station on the same system id, not the vehicle
            if self.target_component and m.get_srcComponent() != self.target_component:
                return
            self.target_component = m.get_srcComponent()
            self._hb_mode = v.MODE_NAMES.get(m.custom_mode, self._hb_mode)
            self._set_link(True, "")
            return
        if not self.link_up:
            return  # identity first: frames before the first HEARTBEAT are not telemetry yet
        handler = _HANDLERS.get(t)
        if handler is not None:
            handler(self, m, r.t)

    def _h_attitude(self, m: Any, now: float) -> None:
        self._att = m
        if not self.ground:
            self._publish_state(m.time_boot_ms * 1e-3, (m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed,
                                                        m.yawspeed))
            self._publish_imu(None)

    def _h_target(self, m: Any, now: float) -> None:
        if not m.type_mask & d.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
            try:
                self._target = v.quat_roll_yaw(m.q)
            except ValueError:
                self.rejected += 1

    def _h_actuators(self, m: Any, now: float) -> None:
        self._act = [float(x) for x in m.actuator[: v.ACT_COUNT]]

    def _h_named_int(self, m: Any, now: float) -> None:
        if m.name == v.FLAGS_NAME:
            self._flags = v.unpack_flags(m.value)

    def _h_position(self, m: Any, now: float) -> None:
        self._pos = m

    def _h_sim_state(self, m: Any, now: float) -> None:
        self._sim, self._sim_t = m, now

    def _h_imu(self, m: Any, now: float) -> None:
        t = m.time_usec * 1e-6
        sample = (t, (m.xgyro, m.ygyro, m.zgyro), (m.xacc, m.yacc, m.zacc))
        if self._imu and t > self._imu[-1][0]:
            self._imu_dt = t - self._imu[-1][0]
        self._imu.append(sample)
        if len(self._imu) > protocol.MAX_IMU_SAMPLES:
            del self._imu[0]
        loop = self.loop
        if loop is None:
            return
        with self._lock:
            stepped = loop.sample(*sample)
            u = loop.u
            est = loop.est
            state = (*est.euler, *est.rate)
        if stepped:
            self.link.send(self.mav.set_actuator_control_target_encode(
                m.time_usec, 0, self.target_system, self.target_component, [u] + [0.0] * 7))
            self._publish_state(t, state)
            self._publish_imu(tuple(float(b) for b in est.gyro_bias))

    def _h_param_value(self, m: Any, now: float) -> None:
        name = v.param_name(m.param_id)
        value = float(m.param_value)
        with self._lock:
            self.params[name] = (value, int(m.param_index), int(m.param_count))
            self._param_count = int(m.param_count)
            if self.loop is not None and name in self.loop.appliers and math.isfinite(value):
                self.loop.appliers[name](value)
            for w in self._param_waits:
                if w.name == name:
                    w.value = value
                    if w.want is None or _same_float32(value, w.want):
                        w.event.set()

    def _h_ack(self, m: Any, now: float) -> None:
        if m.target_system not in (0, self.cfg.system_id):
            return
        with self._lock:
            self._pending.pop(m.command, None)
            self._acks[m.command] = m.result
        if m.result != d.MAV_RESULT_ACCEPTED:
            log.warning("vehicle refused command %d (result %d)", m.command, m.result)

    # -- publishing ------------------------------------------------------------------------------------------
    def _publish_state(self, t: float, est: tuple[float, ...]) -> None:
        now = time.monotonic()
        mode_f, failsafe, calibrating, contact, saturated = self._flags
        mode = mode_f or self._hb_mode
        roll_ref, yaw_ref = self._target
        act = self._act
        u, u_exc = act[v.ACT_U], act[v.ACT_U_EXC]
        loop = self.loop
        if loop is not None and not failsafe:  # the loop on the ground decides mode, references and u
            with self._lock:
                mode = loop.ctl.setpoint.mode
                roll_ref, yaw_ref = loop.ctl.roll_ref_eff, loop.ctl.yaw_ref_eff
                u, u_exc = loop.u, loop.ctl.u_exc
                calibrating, saturated = bool(loop.est.calibrating), bool(loop.ctl.saturated)
        flags = Flags(0)
        for on, bit in ((failsafe, Flags.FAILSAFE), (calibrating, Flags.CALIBRATING), (contact, Flags.CONTACT),
                        (saturated, Flags.SATURATED), (self._ttl_expired, Flags.TTL_EXPIRED),
                        (self._armed and now - self._gs_seen > LINK_LOST_AFTER_S, Flags.LINK_LOST)):
            if on:
                flags |= bit
        roll, pitch, yaw, p, q, r = est
        kw: dict[str, Any] = {}
        if self._sim is not None and now - self._sim_t < SIM_STATE_FRESH_S:
            s = self._sim
            kw.update(true_roll=s.roll, true_pitch=s.pitch, true_yaw=s.yaw, true_p=s.xgyro, true_q=s.ygyro,
                      true_r=s.zgyro)
        speed = 0.0
        if self._pos is not None:
            pos = self._pos
            kw.update(x=pos.x, y=pos.y, z=pos.z)
            cp = math.cos(pitch)
            speed = pos.vx * math.cos(yaw) * cp + pos.vy * math.sin(yaw) * cp - pos.vz * math.sin(pitch)
        msg = protocol.State(
            vid=self.vid, source="mavlink", seq=self.seq, t=float(t), stamp_ns=time.time_ns(), mode=mode,
            flags=int(flags), roll=roll, pitch=pitch, yaw=yaw, p=p, q=q, r=r, roll_ref=roll_ref, yaw_ref=yaw_ref,
            u=u, u_exc=u_exc, beta_l=act[v.ACT_BETA_L], beta_r=act[v.ACT_BETA_R], amp_l=act[v.ACT_AMP_L],
            amp_r=act[v.ACT_AMP_R], speed=speed, rejected=self.rejected + self.bus.counts().get("rejected", 0),
            commands=self.commands, last_cmd_from=self.last_cmd_from, **kw)
        try:
            self._state_pub.put(msg)
        except ProtocolError as e:  # e.g. a NaN from the vehicle: never published
            self.tel_errors += 1
            self.bus.rlog.log(logging.WARNING, "state", f"state not published: {e}")
            return
        self.seq += 1

    def _publish_imu(self, bias: tuple[float, ...] | None) -> None:
        samples, self._imu = self._imu, []
        if not samples:
            return
        msg = protocol.Imu(vid=self.vid, seq=self.imu_seq, t0=samples[0][0], dt=min(1.0, max(1e-5, self._imu_dt)),
                           gyro=[s[1] for s in samples], accel=[s[2] for s in samples],
                           gyro_bias=bias)  # type: ignore[arg-type]
        try:
            self._imu_pub.put(msg)
        except ProtocolError as e:
            self.tel_errors += 1
            self.bus.rlog.log(logging.WARNING, "imu", f"imu batch not published: {e}")
            return
        self.imu_seq += 1

    # -- periodic ------------------------------------------------------------------------------------------
    def _periodic(self, now: float) -> None:
        if now - self._last_hb_sent >= 1.0:
            self._last_hb_sent = now
            self.link.send(self.mav.heartbeat_encode(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0,
                                                     d.MAV_STATE_ACTIVE))
        if self.link_up and now - self._last_frame > self.cfg.link_timeout:
            self._set_link(False, f"no frame from the vehicle for {now - self._last_frame:.2f} s")
        if not self.link_up:
            return
        with self._lock:
            resend = []
            for cmd, p in list(self._pending.items()):
                if now >= p.due:
                    if p.tries >= COMMAND_TRIES:
                        del self._pending[cmd]
                        log.warning("vehicle did not acknowledge command %d", cmd)
                        continue
                    p.tries += 1
                    p.due = now + COMMAND_RETRY_S
                    p.msg.confirmation = min(255, p.tries - 1)
                    resend.append(p.msg)
        if resend:
            self.link.send(*resend)
        if now >= self._param_list_due:
            self._param_list_due = math.inf
            self.link.send(self.mav.param_request_list_encode(self.target_system, self.target_component))
        self._watch_ground_stations(now)

    def _watch_ground_stations(self, now: float) -> None:
        with self._lock:
            hb_timeout = self._failsafe_s()
            present = [g for g in self._gs_tokens if g not in self._gs_hb or now - self._gs_hb[g] <= hb_timeout]
            if present:
                self._gs_seen = now
            failsafe = self._flags[1]
            if self._ttl_deadline is not None and now > self._ttl_deadline:
                self._ttl_expired = True  # flagged until the next setpoint
                self._ttl_deadline = None
                self._ttl_pending = True
            if failsafe:
                self._ttl_pending = False  # the vehicle is in failsafe: done
            reason = ""
            if self._armed and now - self._gs_seen > hb_timeout:
                reason = f"no ground station for {now - self._gs_seen:.2f} s"
            elif self._ttl_pending:
                reason = "setpoint ttl expired"
            if not reason or failsafe or now - self._failsafe_sent < 1.0:
                return
            self._failsafe_sent = now
        log.warning("vehicle %s: commanding failsafe: %s", self.vid, reason)
        self.failsafe_commands += 1
        self._command(v.CMD_FAILSAFE, 1.0)

    def _failsafe_s(self) -> float:
        entry = self.params.get("FAILSAFE_S")
        return entry[0] if entry and math.isfinite(entry[0]) and entry[0] > 0 else 1.0

    def _command(self, command: int, *params: float, send: bool = True) -> d.MAVLink_message:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        msg = self.mav.command_long_encode(self.target_system, self.target_component, command, 0, *p)
        with self._lock:
            self._pending[command] = _Pending(msg, time.monotonic() + COMMAND_RETRY_S)
            self._acks.pop(command, None)
        if send:
            self.link.send(msg)
        return msg

    # -- bus inbound (zenoh threads) ---------------------------------------------------------------------
    def _on_reject(self, key: str, err: ProtocolError) -> None:
        with self._lock:
            self.rejected += 1

    def _on_gs_heartbeat(self, hb: protocol.GsHeartbeat, key: str) -> None:
        if protocol.parse_gsid(key) != hb.gs_id:
            return
        with self._lock:
            self._gs_hb[hb.gs_id] = time.monotonic()
            self._armed = True

    def _on_gs_liveliness(self, key: str, alive: bool) -> None:
        gsid = protocol.parse_gsid(key)
        if gsid is None:
            return
        now = time.monotonic()
        with self._lock:
            if alive:
                self._gs_tokens.add(gsid)
                self._armed = True
            else:
                self._gs_tokens.discard(gsid)
                self._gs_hb.pop(gsid, None)
            self._gs_seen = max(self._gs_seen, now)

    def _on_setpoint(self, sp: protocol.Setpoint, key: str) -> None:
        if not self.link_up:
            with self._lock:
                self.rejected += 1
            self.bus.rlog.log(logging.WARNING, "sp-nolink", "setpoint dropped: vehicle link lost")
            return
        now = time.monotonic()
        shape = self._command(v.CMD_SET_SHAPE, sp.sine_amp, sp.sine_freq,
                              math.nan if sp.sysid_sigma is None else sp.sysid_sigma, sp.excitation_sigma,
                              send=False)
        mode = self._command(d.MAV_CMD_DO_SET_MODE, float(d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                             float(v.MODE_IDS[sp.mode]), send=False)
        target = self.mav.set_attitude_target_encode(
            0, self.target_system, self.target_component, v.ATTITUDE_TYPE_MASK,
            v.setpoint_quat(sp.roll_ref, sp.yaw_ref), 0.0, 0.0, 0.0, 0.0)
        with self._lock:
            if self.loop is not None:
                from groundstation.sim_node import to_vehicle_setpoint

                t = self.loop.last_t if self.loop.last_t is not None else 0.0
                self.loop.ctl.set_setpoint(to_vehicle_setpoint(sp), t)
            self.commands += 1
            self.last_cmd_from = sp.gs_id
            self._armed = True
            self._gs_seen = max(self._gs_seen, now)
            self._ttl_deadline = now + sp.ttl_s if sp.ttl_s > 0 else None
            self._ttl_expired = self._ttl_pending = False
            self._failsafe_sent = -math.inf  # a fresh setpoint ends a failsafe; the next one is sent at once
        self.link.send(shape, mode, target)

    def _on_param_query(self, req: Request) -> None:
        name = protocol.parse_param_name(req.key)
        if not self.link_up:
            raise ValueError(f"vehicle {self.vid}: MAVLink link lost")
        if req.payload is None:
            if name is not None:
                value = self._param_read(name)
                req.reply(protocol.param_key(self.vid, name), self._param_value(name, value))
                return
            sel = zenoh.KeyExpr(req.key)
            values = self._param_list()
            hits = [(n, x) for n, x in values if sel.intersects(protocol.param_key(self.vid, n))]
            if not hits:
                raise KeyError(f"no parameter matches {req.key!r}")
            for n, x in hits:
                req.reply(protocol.param_key(self.vid, n), self._param_value(n, x))
            return
        if name is None:
            raise ProtocolError(f"a parameter set needs one concrete name, not {req.key!r}")
        try:
            ps = protocol.decode(req.payload, protocol.ParamSet)
            value = self._param_set(name, ps.value)
        except (ProtocolError, ValueError, KeyError):
            with self._lock:
                self.rejected += 1
            raise
        with self._lock:
            self.commands += 1
        log.info("param %s set to %g by %s", name, value, ps.gs_id or "?")
        req.reply(protocol.param_key(self.vid, name), self._param_value(name, value))

    # -- parameter protocol (blocking; called from zenoh query threads) ------------------------------------
    def _param_value(self, name: str, value: float) -> protocol.ParamValue:
        spec = self.specs.get(name)
        if spec is None:  # a parameter the vehicle has and our table does not know
            return protocol.ParamValue(name=name, value=value, unit="", minimum=-FLOAT32_MAX,
                                       maximum=FLOAT32_MAX, default=value)
        return protocol.ParamValue(name=name, value=value, unit=spec.unit, minimum=float(spec.minimum),
                                   maximum=float(spec.maximum), default=float(spec.default),
                                   description=spec.description[: protocol.MAX_TEXT])

    def _await_param(self, name: str, want: float | None, request: d.MAVLink_message) -> _ParamWait:
        w = _ParamWait(name, want)
        with self._lock:
            self._param_waits.append(w)
        try:
            for _ in range(PARAM_TRIES):
                self.link.send(request)
                if w.event.wait(PARAM_RETRY_S) or not self.link_up:
                    break
        finally:
            with self._lock:
                self._param_waits.remove(w)
        return w

    def _param_read(self, name: str) -> float:
        req = self.mav.param_request_read_encode(self.target_system, self.target_component, v.param_id(name), -1)
        w = self._await_param(name, None, req)
        if w.value is None:
            raise KeyError(f"vehicle {self.vid} did not answer for parameter {name!r}")
        return w.value

    def _param_set(self, name: str, value: float) -> float:
        spec = self.specs.get(name)
        if spec is not None and not (spec.minimum <= value <= spec.maximum):
            raise ValueError(f"{name}: {value} outside [{spec.minimum}, {spec.maximum}] {spec.unit}")
        req = self.mav.param_set_encode(self.target_system, self.target_component, v.param_id(name), value,
                                        v.PARAM_TYPE)
        w = self._await_param(name, value, req)
        if w.value is None:
            raise ValueError(f"vehicle {self.vid} did not answer the set of {name}")
        if not _same_float32(w.value, value):
            raise ValueError(f"vehicle {self.vid} refused {name} = {value:g}; it stays {w.value:g}")
        return w.value

    def _param_list(self) -> list[tuple[str, float]]:
        deadline = time.monotonic() + 2.0
        asked = False
        while time.monotonic() < deadline:
            with self._lock:
                count = self._param_count
                have = sorted(self.params.items(), key=lambda kv: kv[1][1])
            if count and len(have) >= count:
                return [(n, e[0]) for n, e in have]
            if not asked:
                asked = True
                self.link.send(self.mav.param_request_list_encode(self.target_system, self.target_component))
            time.sleep(0.02)
        raise ValueError(f"vehicle {self.vid}: parameter list incomplete")


def _same_float32(a: float, b: float) -> bool:
    """Equal after a round trip through MAVLink's float32."""
    return abs(a - b) <= 1e-6 * max(1.0, abs(b))


_HANDLERS = {
    "ATTITUDE": Bridge._h_attitude,
    "ATTITUDE_TARGET": Bridge._h_target,
    "ACTUATOR_OUTPUT_STATUS": Bridge._h_actuators,
    "NAMED_VALUE_INT": Bridge._h_named_int,
    "LOCAL_POSITION_NED": Bridge._h_position,
    "SIM_STATE": Bridge._h_sim_state,
    "HIGHRES_IMU": Bridge._h_imu,
    "PARAM_VALUE": Bridge._h_param_value,
    "COMMAND_ACK": Bridge._h_ack,
}


def run_bridge(cfg: BridgeConfig, stop: threading.Event | None = None, duration: float | None = None) -> None:
    """Run until stopped; raises groundstation.fleet.VehicleIdTaken if the id is already on the bus."""
    from groundstation.fleet import claim_vehicle_id

    with open_session(cfg.bus) as bus, claim_vehicle_id(bus, cfg.vehicle_id, source="mavlink"):
        bridge = Bridge(cfg, bus)
        log.info("bridge: vehicle %s, MAVLink %s, %s control%s", cfg.vehicle_id, bridge.link.endpoint,
                 cfg.control, " (signed)" if cfg.key else "")
        bridge.run(stop, duration)
    log.info("bridge stopped: %d states, %d failsafe commands, link %s", bridge.seq, bridge.failsafe_commands,
             bridge.link.stats())
