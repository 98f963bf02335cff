"""Run the simulated boxfish (sim.Vehicle) in real time, or scaled, on the zenoh bus.

One loop thread ticks at the telemetry rate (50 Hz) on absolute deadlines, so the rate does not drift:
each tick it applies the queued commands, checks the link, advances the vehicle by speed x 20 ms of
simulated time and publishes ``tel/state`` and the tick's IMU batch on ``tel/imu``. Commands arrive on
zenoh threads and are queued (a deque) for the loop thread; parameter queries take the vehicle lock
briefly so that a set is answered with the value really applied.

Link-loss failsafe (issue 4). A ground station counts as present while its liveliness token
``boxfish/gs/<gsid>/alive`` exists; if it also sends `GsHeartbeat`s (``Bus.announce_ground_station``) it
counts only while they are fresh, so a *hung* ground station is noticed after `failsafe_s` of silence
instead of the zenoh lease plus `failsafe_s`. When no ground station has been seen for longer than
`failsafe_s` (parameter FAILSAFE_S, default 1 s), the vehicle enters failsafe (hold roll 0, then idle,
flag FAILSAFE); a setpoint whose ``ttl_s`` runs out without a refresh does the same. Only a fresh
setpoint ends it. Choice for the start-up: the watch is armed only once a ground station has been seen
or a setpoint accepted, so a headless sim waiting for its first dashboard is not in failsafe. An accepted
setpoint also counts as a sign of a ground station (a script without a token keeps the link alive by
sending setpoints).
"""

from __future__ import annotations

import argparse
import collections
import copy
import logging
import math
import signal
import sys
import threading
import time
from typing import Any

import zenoh

from groundstation import protocol
from groundstation.bus import (
    Bus,
    Request,
    add_bus_arguments,
    config_from_args,
    loopback_endpoint,
    open_session,
)
from groundstation.protocol import Flags, ProtocolError
from sim.params import PRESETS

log = logging.getLogger(__name__)

TEL_HZ = 50.0
LINK_LOST_AFTER_S = 0.3  # no sign of a ground station for this long raises LINK_LOST
RESYNC_AFTER_S = 1.0  # a loop later than this skips ahead; below it catches up (the rate does not drift)


def to_vehicle_setpoint(sp: protocol.Setpoint) -> Any:
    """The onboard `sim.control.Setpoint` for a wire setpoint (excitation_sigma > 0 turns on the
    closed-loop identification noise of roll_hold at that level)."""
    from sim.control import Setpoint as VehicleSetpoint

    exc = sp.excitation_sigma > 0.0
    sigma = sp.excitation_sigma if exc else sp.sysid_sigma
    return VehicleSetpoint(mode=sp.mode, roll_ref=sp.roll_ref, yaw_ref=sp.yaw_ref, sine_amp=sp.sine_amp,
                           sine_freq=sp.sine_freq, sysid_sigma=sigma, excitation_on_hold=exc)


class SimNode:
    """sim.Vehicle on the bus as vehicle `vid` (see module docstring). start() / stop()."""

    def __init__(self, bus: Bus, vid: str = protocol.DEFAULT_VID, vehicle: Any = None, *,
                 speed: float = 1.0, failsafe_s: float | None = None, preset: str = "free_swimming",
                 seed: int | None = 0, tel_hz: float = TEL_HZ, tethered: bool = False) -> None:
        if not protocol.is_valid_vid(vid):
            raise ValueError(f"invalid vehicle id {vid!r}")
        if not 0.1 <= speed <= 10.0:
            raise ValueError("speed must be in [0.1, 10]")
        if vehicle is None:
            from sim.params import PRESETS
            from sim.vehicle import Vehicle, VehicleConfig

            if preset not in PRESETS:
                raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
            vehicle = Vehicle(params=PRESETS[preset](), config=VehicleConfig(seed=seed, tethered=tethered))
        self.bus = bus
        self.vid = vid
        self.vehicle = vehicle
        self.tel_hz = float(tel_hz)
        self._imu_hz = float(vehicle.config.imu_hz)
        self._speed = float(speed)
        if failsafe_s is not None:
            vehicle.set_param("FAILSAFE_S", float(failsafe_s))  # validated by the vehicle's range
        self._lock = threading.Lock()  # guards the vehicle and the counters
        self._queue: collections.deque[tuple[str, Any]] = collections.deque(maxlen=1024)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._entities: list[Any] = []
        self._paused = False
        self._credit = 0.0
        # counters
        self.seq = 0
        self.imu_seq = 0
        self.rejected = 0
        self.commands = 0
        self.ticks = 0
        self.overruns = 0
        self.tel_errors = 0
        self.last_cmd_from = ""
        # link watch (monotonic seconds)
        self._gs_tokens: set[str] = set()
        self._gs_hb: set[str] = set()  # ground stations that send heartbeats
        self._link_seen = -math.inf
        self._armed = False
        self._ttl_deadline: float | None = None
        self._ttl_expired = False
        self.failsafe_reason = ""

    # -- properties ---------------------------------------------------------------------------------
    @property
    def failsafe_s(self) -> float:
        return float(self.vehicle.get_param("FAILSAFE_S"))

    @property
    def speed(self) -> float:
        return self._speed

    @property
    def paused(self) -> bool:
        return self._paused

    def stats(self) -> dict[str, float]:
        with self._lock:
            return {"seq": self.seq, "ticks": self.ticks, "overruns": self.overruns, "rejected": self.rejected,
                    "commands": self.commands, "tel_errors": self.tel_errors, "t": self.vehicle.t}

    # -- lifetime -------------------------------------------------------------------------------------
    def start(self) -> SimNode:
        if self._thread is not None:
            raise RuntimeError("SimNode already started")
        b, vid = self.bus, self.vid
        self._state_pub = b.publisher(protocol.state_key(vid))
        self._imu_pub = b.publisher(protocol.imu_key(vid))
        self._entities += [self._state_pub, self._imu_pub]
        self._entities.append(b.subscribe(protocol.setpoint_key(vid), protocol.Setpoint, self._on_setpoint,
                                          on_reject=self._on_reject))
        self._entities.append(b.subscribe(protocol.sim_cmd_key(vid), protocol.SimCommand, self._on_sim_cmd,
                                          on_reject=self._on_reject))
        self._entities.append(b.subscribe(protocol.GS_HB_SELECTOR, protocol.GsHeartbeat, self._on_heartbeat))
        self._entities.append(b.queryable(protocol.param_list_selector(vid), self._on_param_query))
        self._entities.append(b.watch_liveliness(protocol.GS_ALIVE_SELECTOR, self._on_gs_liveliness))
        self._entities.append(b.declare_token(protocol.vehicle_alive_key(vid)))
        self._thread = threading.Thread(target=self._run, name=f"sim-{vid}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        for e in reversed(self._entities):
            self.bus.undeclare(e)
        self._entities.clear()

    def __enter__(self) -> SimNode:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- inbound (zenoh threads) -------------------------------------------------------------------------
    def _on_reject(self, key: str, err: ProtocolError) -> None:
        with self._lock:
            self.rejected += 1

    def _on_setpoint(self, sp: protocol.Setpoint, key: str) -> None:
        self._queue.append(("setpoint", sp))

    def _on_sim_cmd(self, cmd: protocol.SimCommand, key: str) -> None:
        self._queue.append(("sim", cmd))

    def _on_heartbeat(self, hb: protocol.GsHeartbeat, key: str) -> None:
        if protocol.parse_gsid(key) != hb.gs_id:
            return  # a heartbeat must come on its own ground station's key
        with self._lock:
            self._gs_hb.add(hb.gs_id)
            self._link_seen = max(self._link_seen, time.monotonic())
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
                self._link_seen = max(self._link_seen, now)
            else:
                self._gs_tokens.discard(gsid)
                if gsid not in self._gs_hb:  # a token-only ground station was there until now
                    self._link_seen = max(self._link_seen, now)
                self._gs_hb.discard(gsid)

    def _on_param_query(self, req: Request) -> None:
        name = protocol.parse_param_name(req.key)
        if req.payload is None:  # get, or list with a wildcard
            self._param_get(req, name)
            return
        try:
            if name is None:
                raise ProtocolError(f"a parameter set needs one concrete name, not {req.key!r}")
            ps = protocol.decode(req.payload, protocol.ParamSet)
            with self._lock:
                self.vehicle.set_param(name, ps.value)  # ValueError / KeyError: nothing changed
                self.commands += 1
                value = self._param_value(name)
        except (ProtocolError, ValueError, KeyError):
            with self._lock:
                self.rejected += 1
            raise  # the bus answers reply_err with the reason
        log.info("param %s set to %g by %s", name, value.value, ps.gs_id or "?")
        req.reply(protocol.param_key(self.vid, name), value)

    def _param_get(self, req: Request, name: str | None) -> None:
        with self._lock:
            if name is not None:
                values = [self._param_value(name)]  # KeyError for unknown names
            else:
                sel = zenoh.KeyExpr(req.key)
                values = [self._param_value(s.name) for s in self.vehicle.param_specs()
                          if sel.intersects(protocol.param_key(self.vid, s.name))]
        if not values:
            raise KeyError(f"no parameter matches {req.key!r}")
        for v in values:
            req.reply(protocol.param_key(self.vid, v.name), v)

    def _param_value(self, name: str) -> protocol.ParamValue:
        spec = next((s for s in self.vehicle.param_specs() if s.name == name), None)
        if spec is None:
            raise KeyError(f"unknown parameter {name!r}")
        return protocol.ParamValue(name=spec.name, value=float(self.vehicle.get_param(name)), unit=spec.unit,
                                   minimum=float(spec.minimum), maximum=float(spec.maximum),
                                   default=float(spec.default), description=spec.description[:protocol.MAX_TEXT])

    # -- the loop thread ------------------------------------------------------------------------------------
    def _warm_up(self) -> None:
        """Advance a throw-away copy once, so that compiling (or loading) the compiled plant kernels
        happens before the first deadline rather than as a stall in the middle of the telemetry."""
        try:
            with self._lock:
                scratch = copy.deepcopy(self.vehicle)
            scratch.advance(1.0 / self._imu_hz)
        except Exception:
            log.debug("warm-up skipped", exc_info=True)

    def _run(self) -> None:
        self._warm_up()
        period = 1.0 / self.tel_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                self._tick(period)
            except Exception:
                self.tel_errors += 1
                self.bus.rlog.log(logging.ERROR, "sim-tick", "sim tick failed", exc_info=True)
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -RESYNC_AFTER_S:
                self.overruns += 1
                next_t = time.monotonic()
            elif delay > 0:
                self._stop.wait(delay)

    def _tick(self, period: float) -> None:
        now = time.monotonic()
        self._apply_commands(now)
        self._watch_link(now)
        with self._lock:
            if not self._paused:
                self._credit += self._speed * self._imu_hz * period
                n = int(self._credit)
                self._credit -= n
                if n:
                    self.vehicle.advance(n / self._imu_hz)
            snap = self.vehicle.snapshot()
            samples = self.vehicle.drain_imu()
            self.ticks += 1
            link_lost = self._armed and now - self._link_seen > LINK_LOST_AFTER_S
            counters = (self.rejected, self.commands, self.last_cmd_from)
        self._publish_state(snap, link_lost, counters)
        self._publish_imu(samples, snap.gyro_bias)

    def _apply_commands(self, now: float) -> None:
        while self._queue:
            kind, msg = self._queue.popleft()
            try:
                with self._lock:
                    if kind == "setpoint":
                        self.vehicle.set_setpoint(to_vehicle_setpoint(msg))
                        self._ttl_deadline = now + msg.ttl_s if msg.ttl_s > 0 else None
                        self._ttl_expired = False
                        self._armed = True
                        self._link_seen = max(self._link_seen, now)
                        self.last_cmd_from = msg.gs_id
                        self.failsafe_reason = ""
                    else:
                        self._apply_sim(msg)
                    self.commands += 1
            except (ValueError, KeyError) as e:
                with self._lock:
                    self.rejected += 1
                self.bus.rlog.log(logging.WARNING, f"cmd:{kind}", f"{kind} command refused: {e}")

    def _apply_sim(self, cmd: protocol.SimCommand) -> None:
        veh, a = self.vehicle, cmd.action
        if a == "reset":
            veh.reset()
        elif a == "pause":
            self._paused = True
        elif a == "resume":
            self._paused = False
        elif a == "speed":
            self._speed = float(cmd.value)
        elif a == "preset":
            veh.set_preset(cmd.preset)
        elif a == "kick":
            veh.kick(float(cmd.value))
        elif a == "noise":
            veh.set_noise_scale(float(cmd.value))
        elif a == "aoa":
            veh.set_param("FIN_AOA", float(cmd.value))
        else:  # protocol.validate knows the actions; this is a bug
            raise ValueError(f"unhandled sim action {a!r}")

    def _watch_link(self, now: float) -> None:
        with self._lock:
            hb_less = self._gs_tokens - self._gs_hb
            if hb_less:  # token-only ground stations: present while the token exists
                self._link_seen = now
            veh = self.vehicle
            if veh.failsafe:
                return
            timeout = self.failsafe_s
            reason = ""
            if self._armed and now - self._link_seen > timeout:
                reason = f"no ground station for {now - self._link_seen:.2f} s (> {timeout:g} s)"
            elif self._ttl_deadline is not None and now > self._ttl_deadline:
                reason = "setpoint ttl expired"
                self._ttl_expired = True
            if reason:
                self._ttl_deadline = None
                self.failsafe_reason = reason
                veh.enter_failsafe(reason)
        if reason:
            log.warning("vehicle %s: failsafe: %s", self.vid, reason)

    def _publish_state(self, snap: Any, link_lost: bool, counters: tuple[int, int, str]) -> None:
        flags = Flags(0)
        if snap.failsafe:
            flags |= Flags.FAILSAFE
        if snap.calibrating:
            flags |= Flags.CALIBRATING
        if snap.in_contact:
            flags |= Flags.CONTACT
        if self._paused:
            flags |= Flags.PAUSED
        if snap.saturated:
            flags |= Flags.SATURATED
        if link_lost:
            flags |= Flags.LINK_LOST
        if self._ttl_expired:
            flags |= Flags.TTL_EXPIRED
        rejected, commands, last_from = counters
        msg = protocol.State(
            vid=self.vid, source="sim", seq=self.seq, t=float(snap.t), stamp_ns=time.time_ns(), mode=snap.mode,
            flags=int(flags), roll=snap.est_roll, pitch=snap.est_pitch, yaw=snap.est_yaw,
            p=snap.est_p, q=snap.est_q, r=snap.est_r, roll_ref=snap.roll_ref, yaw_ref=snap.yaw_ref,
            u=snap.u, u_exc=snap.u_exc, beta_l=snap.beta_l, beta_r=snap.beta_r, amp_l=snap.amp_l,
            amp_r=snap.amp_r, speed=snap.speed, rejected=rejected, commands=commands, last_cmd_from=last_from,
            true_roll=snap.true_roll, true_pitch=snap.true_pitch, true_yaw=snap.true_yaw,
            true_p=snap.true_p, true_q=snap.true_q, true_r=snap.true_r, x=snap.x, y=snap.y, z=snap.z,
        )
        try:
            self._state_pub.put(msg)
        except ProtocolError as e:  # a diverged simulation: say so, keep the loop alive
            self.tel_errors += 1
            self.bus.rlog.log(logging.ERROR, "state", f"state not published: {e}")
            return
        self.seq += 1

    def _publish_imu(self, samples: list[Any], bias: tuple[float, float, float]) -> None:
        dt = 1.0 / self._imu_hz
        for i in range(0, len(samples), protocol.MAX_IMU_SAMPLES):
            chunk = samples[i:i + protocol.MAX_IMU_SAMPLES]
            msg = protocol.Imu(vid=self.vid, seq=self.imu_seq, t0=float(chunk[0][0]), dt=dt,
                               gyro=[tuple(map(float, s[1])) for s in chunk],  # type: ignore[misc]
                               accel=[tuple(map(float, s[2])) for s in chunk],  # type: ignore[misc]
                               gyro_bias=tuple(map(float, bias)))  # type: ignore[arg-type]
            try:
                self._imu_pub.put(msg)
            except ProtocolError as e:
                self.tel_errors += 1
                self.bus.rlog.log(logging.ERROR, "imu", f"imu batch not published: {e}")
                continue
            self.imu_seq += 1


# ----------------------------------------------------------------------------------------------------
# `boxfish sim`


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("sim", help="headless simulator server on the zenoh bus",
                              description="Run the simulated boxfish in real time on the zenoh bus.")
    add_bus_arguments(p, default_listen=loopback_endpoint())
    p.add_argument("--vehicle-id", default=protocol.DEFAULT_VID, help="vehicle id (default boxfish1)")
    p.add_argument("--speed", type=float, default=1.0, help="real-time factor, 0.1-10 (default 1)")
    p.add_argument("--failsafe-s", type=float, default=1.0,
                   help="ground-station loss timeout before failsafe, s (default 1)")
    p.add_argument("--preset", default="free_swimming", choices=sorted(PRESETS),
                   help="buoyancy preset (default free_swimming: CG 0.1 mm below CB, see sim/params.py)")
    p.add_argument("--tethered", action="store_true",
                   help="the 2-DoF holder of Fig. 6: roll and yaw free, no translation, pitch held")
    p.add_argument("--seed", type=int, default=0, help="random seed of the simulation")
    p.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0: run until ^C)")
    p.set_defaults(func=run_cli)


def run_cli(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    from groundstation.fleet import VehicleIdTaken, claim_vehicle_id

    with open_session(cfg) as bus:
        try:  # one vehicle per id on the network (groundstation.fleet)
            claim = claim_vehicle_id(bus, args.vehicle_id, source="sim")
        except VehicleIdTaken as e:
            print(f"boxfish sim: {e}", file=sys.stderr, flush=True)
            return 1
        node = SimNode(bus, args.vehicle_id, speed=args.speed, failsafe_s=args.failsafe_s,
                       preset=args.preset, seed=args.seed, tethered=args.tethered)
        with claim, node:
            where = ", ".join(cfg.listen_endpoints()) or "(no listener)"
            conn = ", ".join(cfg.connect)
            print(f"boxfish sim: vehicle {args.vehicle_id} on zenoh {cfg.mode}, listening on {where}"
                  + (f", connected to {conn}" if conn else ""), flush=True)
            end = time.monotonic() + args.duration if args.duration > 0 else math.inf
            while not stop.is_set() and time.monotonic() < end:
                stop.wait(min(0.5, max(0.0, end - time.monotonic())))
        s = node.stats()
    print(f"boxfish sim: stopped after {s['ticks']} ticks, {s['rejected']} rejected, "
          f"{s['commands']} commands, {s['overruns']} overruns", file=sys.stderr, flush=True)
    return 0
