"""The simulated robotic boxfish: the plant (sim.dynamics), its IMU (sim.imu) and its flight software
(sim.flight) advanced together at fixed rates: sensors -> estimator -> controller -> fins.

One object serves the headless sim server, the MAVLink SITL, the dashboard's in-process simulator and
batch scenarios, so all of them fly the same software (and the bridge's ground placement flies the same
sim.flight.FlightComputer). Rates: physics 1 kHz RK4, IMU and estimator 200 Hz, roll/yaw control 50 Hz.
The first second is the start-up calibration of Fig. 2 and 14: the estimator learns the gyro bias and the
initial attitude while u = 0.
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
from sim.params import PRESETS, BoxfishParams, neutral

__all__ = ["ParamSpec", "Vehicle", "VehicleConfig", "VehicleSnapshot"]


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
        self._anchor = start
        self._plant = Plant(self._params, fin_mode=c.fin_mode, dt=self._dt_physics,
                            position=start, attitude_wxyz=c.start_attitude, seed=c.seed,
                            holder=start if c.tethered else None)
        self._imu = Imu(self._params.imu, seed=c.seed)
        self._pressure = PressureSensor(self._params.pressure, seed=c.seed, rho=self._params.rho, g=self._params.g)
        ticks = c.imu_hz / self._params.pressure.rate_hz
        self._ticks_per_depth = max(1, int(round(ticks)))
        self._ticks = 0
        self.depth_reading = math.nan  # the depth sensor's last reading (m)
        self.flight.reset()
        self.flight.depth.set_sensor_rate(c.imu_hz / self._ticks_per_depth)
        self._imu_log: list[tuple[float, tuple[float, float, float], tuple[float, float, float]]] = []
        self._kick_until = -1.0
        self._external_u: float | None = None
        self._external_collective = 1.0

    def reset(self) -> None:
        """Back to the start position at rest, re-running the start-up calibration; keeps parameters
        and the setpoint."""
        sp = self.flight.setpoint
        self._build()
        self.flight.set_setpoint(sp, 0.0)

    # -- the loop -------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        return self._plant.t

    def advance(self, seconds: float) -> None:
        """Run the fixed-rate loop for `seconds` of simulated time (whole IMU ticks)."""
        ticks = int(round(seconds * self.config.imu_hz))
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
            self.depth_reading = self._pressure.sample(float(plant.position[2]))
            self.flight.depth_sample(self.depth_reading)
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

    # -- commands ---------------------------------------------------------------------------------
    @property
    def setpoint(self) -> Setpoint:
        return self.flight.setpoint

    def set_setpoint(self, sp: Setpoint) -> None:
        """A fresh setpoint from a ground station; it also ends a failsafe."""
        self.flight.set_setpoint(sp, self._plant.t)

    @property
    def failsafe(self) -> bool:
        return self.flight.failsafe

    @property
    def failsafe_reason(self) -> str:
        return self.flight.failsafe_reason

    def enter_failsafe(self, reason: str = "") -> None:
        """Link lost: hold roll 0 for failsafe_hold_s, then idle; flagged until a fresh setpoint."""
        self.flight.enter_failsafe(reason, self._plant.t)

    def kick(self, roll_rate: float) -> None:
        """Disturbance: a roll torque pulse of 50 ms that adds `roll_rate` rad/s of roll rate."""
        duration = 0.05
        torque = roll_rate * self._params.roll_inertia / duration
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

    def set_noise_scale(self, scale: float) -> None:
        """Scale every sensor noise and bias term (0 = ideal sensors)."""
        if not (math.isfinite(scale) and 0.0 <= scale <= 10.0):
            raise ValueError("noise scale must be a finite number in [0, 10]")
        self._imu.params = replace(self._imu.params, noise_scale=scale)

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

    # -- parameters ----------------------------------------------------------------------------------
    def param_specs(self) -> list[ParamSpec]:
        return self.flight.param_specs()

    def get_param(self, name: str) -> float:
        return self.flight.get_param(name)

    def set_param(self, name: str, value: float) -> float:
        """Validate and apply; on any error nothing changes."""
        return self.flight.set_param(name, value)

    @property
    def params(self) -> BoxfishParams:
        return self._params

    # -- outputs --------------------------------------------------------------------------------------
    def drain_imu(self) -> list[tuple[float, tuple[float, float, float], tuple[float, float, float]]]:
        out, self._imu_log = self._imu_log, []
        return out

    def snapshot(self) -> VehicleSnapshot:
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
            collective=col, depth=float(self.depth_reading),
            est_quat=tuple(float(x) for x in est.quaternion),  # type: ignore[arg-type]
            true_quat=q_true,  # type: ignore[arg-type]
        )
