"""The simulated robotic boxfish: the plant (sim.dynamics), its IMU (sim.imu) and its flight software
(sim.flight) advanced together at fixed rates: sensors -> estimator -> controller -> fins.

One object serves the headless sim server, the MAVLink SITL, the dashboard's in-process simulator and
batch scenarios, so all of them fly the same software (and the bridge's ground placement flies the same
sim.flight.FlightComputer). Rates: physics 1 kHz RK4, IMU and estimator 200 Hz, roll/yaw control 50 Hz.
The first second is the start-up calibration of Fig. 2 and 14: the estimator learns the gyro bias and the
initial attitude while u = 0.

Two loops fly the same vehicle (VehicleConfig.backend):
- "numba" (the default): the whole loop of `advance` in one compiled call (sim._fastloop, state in
  sim.loopstate), no Python per tick. Until numba is loaded (sim._jit, in a background thread that the first
  vehicle starts; ~1.3 s) the main thread of a command that opted in (`boxfish run`:
  sim._jit.allow_python_phase) flies the same kernels as Python functions, so it starts at once, with the
  same numbers to the bit; everyone else (the services, threads) waits for the load (sim._jit says why).
  The next advance after the load is compiled.
  Importing this module does not import numba. The readable objects (Plant, Imu, PressureSensor,
  FlightComputer) still define the vehicle (parameters, presets, noise, the estimator's filter) and are packed
  into it; every live change (set_setpoint, set_param, set_preset, kick, set_noise_scale, reset,
  set_external_u, enter_failsafe) works between advances as on the readable loop. `flight` then holds the
  parameter table and the configuration (its estimator's arrays are the compiled loop's, read live); the
  loop's dynamic state (u, failsafe, the controller's state) lives in sim.loopstate. With estimator="vqf" (a
  C++ library the compiled code cannot call) the vehicle falls back to the readable loop.
- "reference": the readable per-tick Python loop below (`_tick`). tests/unit/test_fastloop.py runs both on
  the same seed: the same trajectories to the bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from sim.control import Setpoint
from sim.depth import PressureSensor
from sim.dynamics import Plant
from sim.flight import FlightComputer, ParamSpec
from sim.frames import quat_to_euler
from sim.imu import Imu
from sim.loopstate import LoopState
from sim.params import PRESETS, BoxfishParams, neutral

__all__ = ["BACKENDS", "ParamSpec", "Vehicle", "VehicleConfig", "VehicleSnapshot"]

BACKENDS = ("numba", "reference")


@dataclass(frozen=True)
class VehicleConfig:
    """Loop rates and start conditions; every rate divides the physics rate."""

    physics_hz: int = 1000
    imu_hz: int = 200
    control_hz: int = 50
    fin_mode: str = "flapping"
    estimator: str = "cf"  # the onboard attitude estimator: "cf" (the paper's, made robust) or "vqf"
    seed: int | None = 0
    calibration_s: float = 1.0
    failsafe_hold_s: float = 3.0  # hold roll 0 this long after a failsafe, then idle
    start_position: tuple[float, float, float] | None = None  # None: tank centre, mid depth
    start_attitude: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    # The 2-DoF holder of Fig. 6 (tethered experiments): roll and yaw free, no translation, pitch held.
    tethered: bool = False
    backend: str = "numba"  # the compiled loop, or "reference": the readable one (module docstring)


@dataclass(frozen=True)
class VehicleSnapshot:
    """What the vehicle knows (estimate) and, in simulation, what is true, at one instant."""

    t: float
    mode: str
    est_roll: float
    est_pitch: float
    est_yaw: float
    est_p: float
    est_q: float
    est_r: float
    true_roll: float
    true_pitch: float
    true_yaw: float
    true_p: float
    true_q: float
    true_r: float
    x: float
    y: float
    z: float
    speed: float
    roll_ref: float
    yaw_ref: float
    u: float  # commanded by the controller (50 Hz)
    u_applied: float  # what the fins execute (latched at each half-beat in flapping mode, Eq. 8)
    u_exc: float
    beta_l: float
    beta_r: float
    amp_l: float
    amp_r: float
    gyro_bias: tuple[float, float, float]
    failsafe: bool
    calibrating: bool
    in_contact: bool
    saturated: bool
    collective: float  # the collective fin amplitude factor the fins execute (sim/depth.py; 1 = Eq. 8)
    depth: float  # m, the depth sensor's last reading (NaN before the first)
    est_quat: tuple[float, float, float, float]
    true_quat: tuple[float, float, float, float]


class Vehicle:
    """The boxfish with its onboard software, advanced in fixed-rate ticks."""

    def __init__(self, params: BoxfishParams | None = None, config: VehicleConfig | None = None) -> None:
        self.config = config or VehicleConfig()
        c = self.config
        if c.physics_hz % c.imu_hz or c.imu_hz % c.control_hz:
            raise ValueError("rates must divide: physics_hz % imu_hz == 0 and imu_hz % control_hz == 0")
        if c.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {c.backend!r}")
        # the compiled loop calls the complementary filter's kernel; VQF (C++) runs in the readable loop
        self._fast: LoopState | None = LoopState() if c.backend == "numba" and c.estimator == "cf" else None
        self._params = params or neutral()
        self._steps_per_imu = c.physics_hz // c.imu_hz
        self._dt_physics = 1.0 / c.physics_hz
        self.flight = FlightComputer(c.imu_hz, c.control_hz, calibration_s=c.calibration_s, seed=c.seed,
                                     failsafe_hold_s=c.failsafe_hold_s, fins=self._params.fins,
                                     on_fins=self._on_fins, estimator=c.estimator)
        self._build()

    # -- construction -------------------------------------------------------------------------
    def _build(self) -> None:
        c = self.config
        tank = self._params.tank
        start = c.start_position or (0.5 * tank.length, 0.5 * tank.width, 0.5 * tank.depth)
        self._plant = Plant(self._params, fin_mode=c.fin_mode, dt=self._dt_physics,
                            position=start, attitude_wxyz=c.start_attitude, seed=c.seed,
                            holder=start if c.tethered else None)
        self._imu = Imu(self._params.imu, seed=c.seed)
        self._pressure = PressureSensor(self._params.pressure, seed=c.seed, rho=self._params.rho, g=self._params.g)
        ticks = c.imu_hz / self._params.pressure.rate_hz
        self._ticks_per_depth = max(1, int(round(ticks)))
        self._ticks = 0
        self._depth_reading = math.nan  # the depth sensor's last reading (m)
        self.flight.reset()
        self.flight.depth.set_sensor_rate(c.imu_hz / self._ticks_per_depth)
        self._imu_log: list[tuple[float, tuple[float, float, float], tuple[float, float, float]]] = []
        self._kick_until = -1.0
        self._external_u: float | None = None
        self._external_collective = 1.0
        if self._fast is not None:
            self._fast.pack(plant=self._plant, imu=self._imu, pressure=self._pressure, flight=self.flight,
                            steps_per_imu=self._steps_per_imu, ticks_per_depth=self._ticks_per_depth)

    @property
    def compiled(self) -> bool:
        """True when the compiled loop flies this vehicle (module docstring)."""
        return self._fast is not None

    def reset(self) -> None:
        """Back to the start position at rest, re-running the start-up calibration; keeps parameters
        and the setpoint."""
        sp = self.setpoint
        self._build()
        if self._fast is not None:
            self._fast.set_setpoint(sp)
        else:
            self.flight.set_setpoint(sp, 0.0)

    # -- the loop -------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        return self._fast.t if self._fast is not None else self._plant.t

    def advance(self, seconds: float) -> None:
        """Run the fixed-rate loop for `seconds` of simulated time (whole IMU ticks)."""
        ticks = int(round(seconds * self.config.imu_hz))
        if self._fast is not None:
            self._fast.advance(ticks)
            return
        for _ in range(ticks):
            self._tick()

    def _tick(self) -> None:
        plant = self._plant
        u, collective = self._fin_command()
        plant.step(u, self._steps_per_imu, collective)
        if self._kick_until >= 0.0 and plant.t >= self._kick_until:
            plant.external_wrench[:] = 0.0
            self._kick_until = -1.0
        gyr, acc = self._imu.sample(plant.omega_body, plant.specific_force_body)
        self._imu_log.append((plant.t, gyr, acc))
        if len(self._imu_log) > 4096:  # nobody drains (batch runs): keep memory bounded
            del self._imu_log[:2048]
        self._ticks += 1
        if self._ticks % self._ticks_per_depth == 0:  # the pressure sensor, at its own rate
            self._depth_reading = self._pressure.sample(float(plant.position[2]))
            self.flight.depth_sample(self._depth_reading)
        self.flight.imu_sample(plant.t, gyr, acc)

    def _fin_command(self) -> tuple[float, float]:
        """(u, collective): the onboard flight computer's, unless ground-side control commands the fins (not
        in failsafe)."""
        if self._external_u is not None and not self.flight.failsafe:
            return self._external_u, self._external_collective
        return self.flight.u, self.flight.collective

    def set_external_u(self, u: float | None, collective: float = 1.0) -> None:
        """Fin command from outside (ground-side control, the paper's tethered set-up): while set and
        not in failsafe it replaces the onboard controller's u (and collective); None hands control back."""
        if u is not None and not (math.isfinite(u) and math.isfinite(collective)):
            raise ValueError("external u and collective must be finite")
        self._external_u = None if u is None else max(-0.5, min(0.5, float(u)))
        self._external_collective = max(0.0, min(1.6, float(collective)))
        if self._fast is not None:
            self._fast.set_external(self._external_u, self._external_collective)

    # -- commands ---------------------------------------------------------------------------------
    @property
    def setpoint(self) -> Setpoint:
        return self._fast.setpoint if self._fast is not None else self.flight.setpoint

    def set_setpoint(self, sp: Setpoint) -> None:
        """A fresh setpoint from a ground station; it also ends a failsafe."""
        if self._fast is not None:
            self._fast.set_setpoint(sp)
        else:
            self.flight.set_setpoint(sp, self._plant.t)

    @property
    def failsafe(self) -> bool:
        return self._fast.failsafe if self._fast is not None else self.flight.failsafe

    @property
    def failsafe_reason(self) -> str:
        return self._fast.failsafe_reason if self._fast is not None else self.flight.failsafe_reason

    def enter_failsafe(self, reason: str = "") -> None:
        """Link lost: hold roll 0 for failsafe_hold_s, then idle; flagged until a fresh setpoint."""
        if self._fast is not None:
            self._fast.enter_failsafe(reason, self.flight.failsafe_hold_s)
        else:
            self.flight.enter_failsafe(reason, self._plant.t)

    def kick(self, roll_rate: float) -> None:
        """Disturbance: a roll torque pulse of 50 ms that adds `roll_rate` rad/s of roll rate."""
        duration = 0.05
        torque = roll_rate * self._params.roll_inertia / duration
        if self._fast is not None:
            self._fast.kick(torque, duration)
            return
        self._plant.external_wrench[:] = 0.0
        self._plant.external_wrench[3] = torque
        self._kick_until = self._plant.t + duration

    def set_preset(self, name: str) -> None:
        """Switch buoyancy preset (neutral / bottom_heavy) live, keeping fin parameters."""
        if name not in PRESETS:
            raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
        fins = self._params.fins
        self._params = replace(PRESETS[name](), fins=fins)
        self._plant.set_params(self._params)
        if self._fast is not None:
            self._fast.pack_plant(self._plant)

    def set_noise_scale(self, scale: float) -> None:
        """Scale every sensor noise and bias term (0 = ideal sensors)."""
        if not (math.isfinite(scale) and 0.0 <= scale <= 10.0):
            raise ValueError("noise scale must be a finite number in [0, 10]")
        self._imu.params = replace(self._imu.params, noise_scale=scale)
        if self._fast is not None:
            self._fast.pack_imu(self._imu)

    SIM_ACTIONS = ("reset", "preset", "kick", "noise", "aoa")  # what the vehicle does itself

    def apply_sim_action(self, action: str, value: float = 0.0, preset: str = "") -> None:
        """A simulator command that changes the simulated fish (the runner handles pause, resume and
        speed): reset, preset, kick (roll rate, rad/s), noise (scale), aoa (fin angle of attack, rad).
        ValueError for an unknown action or a value out of range (nothing changes)."""
        if action == "reset":
            self.reset()
        elif action == "preset":
            self.set_preset(preset)
        elif action == "kick":
            self.kick(float(value))
        elif action == "noise":
            self.set_noise_scale(float(value))
        elif action == "aoa":
            self.set_param("FIN_AOA", float(value))
        else:
            raise ValueError(f"{action!r} is not a vehicle action; one of {self.SIM_ACTIONS}")

    def _on_fins(self, name: str, value: float) -> None:
        """FIN_FREQ / FIN_AOA set on the flight computer: the fin driver takes them up."""
        change = {"FIN_FREQ": "freq_hz", "FIN_AOA": "aoa"}[name]
        self._params = replace(self._params, fins=replace(self._params.fins, **{change: value}))
        if hasattr(self, "_plant"):
            self._plant.set_params(self._params)
            if self._fast is not None:
                self._fast.pack_plant(self._plant)

    # -- parameters ----------------------------------------------------------------------------------
    def param_specs(self) -> list[ParamSpec]:
        return self.flight.param_specs()

    def get_param(self, name: str) -> float:
        return self.flight.get_param(name)

    def set_param(self, name: str, value: float) -> float:
        """Validate and apply; on any error nothing changes."""
        value = self.flight.set_param(name, value)
        if self._fast is not None:
            self._fast.pack_config(self.flight)
        return value

    @property
    def params(self) -> BoxfishParams:
        return self._params

    # -- outputs --------------------------------------------------------------------------------------
    def drain_imu(self) -> list[tuple[float, tuple[float, float, float], tuple[float, float, float]]]:
        """The IMU samples since the last drain (bounded: at most 4096, then the oldest 2048 are dropped)."""
        if self._fast is not None:
            return self._fast.drain_imu()
        out, self._imu_log = self._imu_log, []
        return out

    def snapshot(self) -> VehicleSnapshot:
        if self._fast is not None:
            return self._compiled_snapshot(self._fast)
        plant, est, ctl = self._plant, self.flight.estimator, self.flight.controller
        q_true = tuple(float(x) for x in plant.quaternion)
        tr, tp, ty = quat_to_euler(*q_true)
        er, ep, ey = est.euler
        p, q, r = est.rate
        om = plant.omega_body
        pos = plant.position
        beta_l, beta_r = plant.fin_angles
        amp = self._params.fins.amplitude
        u = self._fin_command()[0]
        u_fins = float(getattr(plant, "u_applied", u))
        col = float(plant.collective_applied)
        calibrating = self.flight.calibrating
        return VehicleSnapshot(
            t=plant.t, mode=self.flight.setpoint.mode,
            est_roll=er, est_pitch=ep, est_yaw=ey, est_p=p, est_q=q, est_r=r,
            true_roll=tr, true_pitch=tp, true_yaw=ty,
            true_p=float(om[0]), true_q=float(om[1]), true_r=float(om[2]),
            x=float(pos[0]), y=float(pos[1]), z=float(pos[2]),
            speed=float(plant.velocity_body[0]),
            roll_ref=float(getattr(ctl, "roll_ref_eff", 0.0)),
            yaw_ref=float(getattr(ctl, "yaw_ref_eff", 0.0)),
            u=u, u_applied=u_fins,
            u_exc=0.0 if calibrating else float(getattr(ctl, "u_exc", 0.0)),
            beta_l=float(beta_l), beta_r=float(beta_r),
            amp_l=amp * col * (0.5 + u_fins), amp_r=amp * col * (0.5 - u_fins),
            gyro_bias=tuple(float(b) for b in est.gyro_bias),  # type: ignore[arg-type]
            failsafe=self.flight.failsafe, calibrating=calibrating,
            in_contact=bool(plant.in_contact), saturated=bool(getattr(ctl, "saturated", False)),
            collective=col, depth=float(self._depth_reading),
            est_quat=tuple(float(x) for x in est.quaternion),  # type: ignore[arg-type]
            true_quat=q_true,  # type: ignore[arg-type]
        )

    def _compiled_snapshot(self, fast: LoopState) -> VehicleSnapshot:
        """The snapshot of the compiled loop, from its output block (sim._fastloop.OUT_NAMES)."""
        o = fast.outputs()
        return VehicleSnapshot(
            t=o[0], mode=fast.setpoint.mode, est_roll=o[2], est_pitch=o[3], est_yaw=o[4], est_p=o[5],
            est_q=o[6], est_r=o[7], true_roll=o[8], true_pitch=o[9], true_yaw=o[10], true_p=o[11], true_q=o[12],
            true_r=o[13], x=o[14], y=o[15], z=o[16], speed=o[17], roll_ref=o[18], yaw_ref=o[19],
            u=fast.fin_command()[0], u_applied=o[21], u_exc=o[22], beta_l=o[23], beta_r=o[24], amp_l=o[25],
            amp_r=o[26], gyro_bias=(o[33], o[34], o[35]), failsafe=fast.failsafe, calibrating=o[28] != 0.0,
            in_contact=o[29] != 0.0, saturated=o[30] != 0.0, collective=o[31], depth=o[32],
            est_quat=(o[36], o[37], o[38], o[39]), true_quat=(o[40], o[41], o[42], o[43]))
