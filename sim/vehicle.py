"""The onboard loop of the robotic boxfish at fixed rates: sensors -> estimator -> controller -> fins.

One object serves the headless sim server, the MAVLink SITL, the dashboard's in-process simulator and
batch scenarios, so all of them fly the same software. Rates (DESIGN.md): physics 1 kHz RK4, IMU and
complementary filter 200 Hz, roll/yaw control 50 Hz. The first second is the start-up calibration of
Fig. 2 and 14: the estimator learns the gyro bias and the initial attitude while u = 0.

The parameters the ground station may read and write are the vehicle's own table (PARAM_SPECS); the
wire names (ROLL_KP, ...) are shared with the MAVLink SITL and bridge.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

from sim.control import DEFAULT_KD, DEFAULT_KP, ControlGains, Controller, Setpoint
from sim.dynamics import Plant
from sim.estimator import ComplementaryFilter
from sim.frames import quat_to_euler
from sim.imu import Imu
from sim.params import PAPER_A, PAPER_K, PRESETS, BoxfishParams, neutral


@dataclass(frozen=True)
class ParamSpec:
    """One onboard parameter: wire name, unit, inclusive range, default and meaning."""

    name: str
    unit: str
    minimum: float
    maximum: float
    default: float
    description: str


@dataclass(frozen=True)
class VehicleConfig:
    """Loop rates and start conditions; every rate divides the physics rate."""

    physics_hz: int = 1000
    imu_hz: int = 200
    control_hz: int = 50
    fin_mode: str = "flapping"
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
    est_quat: tuple[float, float, float, float]
    true_quat: tuple[float, float, float, float]


def default_gains() -> tuple[float, float]:
    """(Kp, Kd) of the paper's Bode design (45 deg phase margin on the Eq. 11 plant, Fig. 4); the
    constants in sim.control are checked against sim.design.design_pd by the tests, so that starting a
    vehicle does not import python-control."""
    return DEFAULT_KP, DEFAULT_KD


def _param_specs(kp: float, kd: float, cf_kp: float, cf_ki: float, p: BoxfishParams) -> tuple[ParamSpec, ...]:
    return (
        ParamSpec("ROLL_KP", "1/rad", 0.0, 5.0, kp, "roll PD proportional gain (u per rad of roll error)"),
        ParamSpec("ROLL_KD", "s/rad", 0.0, 2.0, kd, "roll PD derivative gain on the measured roll rate"),
        ParamSpec("ROLL_KI", "1/(rad s)", 0.0, 5.0, 0.0, "roll integral gain (anti-windup), for bottom-heavy"),
        ParamSpec("ROLL_FF", "-", 0.0, 1.0, 0.0, "feedforward weight from the identified model (0 off, 1 full)"),
        ParamSpec("YAW_KP", "rad/rad", 0.0, 5.0, 2.0, "yaw-through-roll gain: roll_ref = YAW_KP * yaw error"),
        ParamSpec("ROLL_SAT", "rad", 0.0, math.pi / 2, math.pi / 3, "bank limit of the yaw loop (Fig. 13)"),
        ParamSpec("CF_KP", "1/s", 0.0, 50.0, cf_kp, "complementary filter accelerometer correction gain"),
        ParamSpec("CF_KI", "1/s^2", 0.0, 10.0, cf_ki, "complementary filter gyro-bias learning gain"),
        ParamSpec("FIN_FREQ", "Hz", 0.5, 6.0, p.fins.freq_hz, "pectoral fin beat frequency (Eq. 8)"),
        ParamSpec("FIN_AOA", "rad", 0.0, math.pi / 2, p.fins.aoa, "fin angle of attack: thrust vs roll authority"),
        ParamSpec("LOOP_RATE", "rad/s", -1.0, 1.0, 0.3, "yaw-reference ramp rate of the loops mode (Fig. 15)"),
        ParamSpec("SYSID_SIGMA", "-", 0.0, 0.5, 0.3, "white-noise excitation level of the sysid mode (Fig. 3)"),
        ParamSpec("FAILSAFE_S", "s", 0.2, 30.0, 1.0, "ground-station loss timeout before failsafe"),
    )


class Vehicle:
    """The boxfish with its onboard software, advanced in fixed-rate ticks."""

    def __init__(self, params: BoxfishParams | None = None, config: VehicleConfig | None = None) -> None:
        self.config = config or VehicleConfig()
        c = self.config
        if c.physics_hz % c.imu_hz or c.imu_hz % c.control_hz:
            raise ValueError("rates must divide: physics_hz % imu_hz == 0 and imu_hz % control_hz == 0")
        self._params = params or neutral()
        self._steps_per_imu = c.physics_hz // c.imu_hz
        self._imu_per_control = c.imu_hz // c.control_hz
        self._dt_physics = 1.0 / c.physics_hz
        kp, kd = default_gains()
        probe = ComplementaryFilter(fs=float(c.imu_hz))
        self._specs = _param_specs(kp, kd, probe.kp, probe.ki, self._params)
        self._spec_by_name = {s.name: s for s in self._specs}
        self._values = {s.name: s.default for s in self._specs}
        self._appliers: dict[str, Callable[[float], None]] = {
            "ROLL_KP": lambda v: setattr(self._gains, "kp", v),
            "ROLL_KD": lambda v: setattr(self._gains, "kd", v),
            "ROLL_KI": lambda v: setattr(self._gains, "ki", v),
            "ROLL_FF": lambda v: setattr(self._gains, "ff", v),
            "YAW_KP": lambda v: setattr(self._gains, "yaw_kp", v),
            "ROLL_SAT": lambda v: setattr(self._gains, "roll_sat", v),
            "CF_KP": lambda v: setattr(self._estimator, "kp", v),
            "CF_KI": lambda v: setattr(self._estimator, "ki", v),
            "FIN_FREQ": lambda v: self._set_fins(freq_hz=v),
            "FIN_AOA": lambda v: self._set_fins(aoa=v),
            "LOOP_RATE": lambda v: setattr(self._gains, "loop_rate", v),
            "SYSID_SIGMA": lambda v: setattr(self._gains, "sysid_sigma", v),
            "FAILSAFE_S": lambda v: None,  # read by the node that watches the ground stations
        }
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
        v = self._values
        self._estimator = ComplementaryFilter(fs=float(c.imu_hz), kp=v["CF_KP"], ki=v["CF_KI"],
                                              calibration_s=c.calibration_s)
        self._gains = ControlGains(kp=v["ROLL_KP"], kd=v["ROLL_KD"], ki=v["ROLL_KI"], ff=v["ROLL_FF"],
                                   yaw_kp=v["YAW_KP"], roll_sat=v["ROLL_SAT"], loop_rate=v["LOOP_RATE"],
                                   sysid_sigma=v["SYSID_SIGMA"], plant_k=PAPER_K, plant_a=PAPER_A)
        self._controller = Controller(self._gains, dt=1.0 / c.control_hz, seed=c.seed)
        self._setpoint = Setpoint()
        self._u = 0.0
        self._imu_count = 0
        self._imu_log: list[tuple[float, tuple[float, float, float], tuple[float, float, float]]] = []
        self._failsafe = False
        self._failsafe_until = 0.0
        self._kick_until = -1.0
        self._external_u: float | None = None
        for name in ("FIN_FREQ", "FIN_AOA"):
            self._appliers[name](v[name])

    def reset(self) -> None:
        """Back to the start position at rest, re-running the start-up calibration; keeps parameters."""
        sp = self._setpoint
        self._build()
        self._setpoint = sp
        self._controller.set_setpoint(sp, 0.0)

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
        plant.step(self._u, self._steps_per_imu)
        if self._kick_until >= 0.0 and plant.t >= self._kick_until:
            plant.external_wrench[:] = 0.0
            self._kick_until = -1.0
        gyr, acc = self._imu.sample(plant.omega_body, plant.specific_force_body)
        self._imu_log.append((plant.t, gyr, acc))
        if len(self._imu_log) > 4096:  # nobody drains (batch runs): keep memory bounded
            del self._imu_log[:2048]
        est = self._estimator
        est.update(gyr, acc)
        self._imu_count += 1
        if self._imu_count % self._imu_per_control == 0:
            self._control_step()

    def _control_step(self) -> None:
        t = self._plant.t
        if self._failsafe and self._setpoint.mode != "idle" and t >= self._failsafe_until:
            self._setpoint = Setpoint(mode="idle")
            self._controller.set_setpoint(self._setpoint, t)
        if self._estimator.calibrating:
            self._u = 0.0  # Fig. 2/14: the fish is kept still while the sensors calibrate
            return
        roll, pitch, yaw = self._estimator.euler
        p, q, r = self._estimator.rate
        self._u = self._controller.update(t, roll, pitch, yaw, p, r)
        if self._external_u is not None and not self._failsafe:
            self._u = self._external_u

    def set_external_u(self, u: float | None) -> None:
        """Fin command from outside (ground-side control, the paper's tethered set-up): while set and
        not in failsafe it replaces the onboard controller's u; None hands control back."""
        if u is not None and not math.isfinite(u):
            raise ValueError("external u must be finite")
        self._external_u = None if u is None else max(-0.5, min(0.5, float(u)))

    # -- commands ---------------------------------------------------------------------------------
    @property
    def setpoint(self) -> Setpoint:
        return self._setpoint

    def set_setpoint(self, sp: Setpoint) -> None:
        """A fresh setpoint from a ground station; it also ends a failsafe."""
        self._failsafe = False
        self._setpoint = sp
        self._controller.set_setpoint(sp, self._plant.t)

    @property
    def failsafe(self) -> bool:
        return self._failsafe

    def enter_failsafe(self, reason: str = "") -> None:
        """Link lost: hold roll 0 for failsafe_hold_s, then idle; flagged until a fresh setpoint."""
        if self._failsafe:
            return
        self._failsafe = True
        self.failsafe_reason = reason
        self._failsafe_until = self._plant.t + self.config.failsafe_hold_s
        self._setpoint = Setpoint(mode="roll_hold", roll_ref=0.0)
        self._controller.set_setpoint(self._setpoint, self._plant.t)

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

    def _set_fins(self, **changes: float) -> None:
        self._params = replace(self._params, fins=replace(self._params.fins, **changes))
        self._plant.set_params(self._params)

    # -- parameters ----------------------------------------------------------------------------------
    def param_specs(self) -> list[ParamSpec]:
        return list(self._specs)

    def get_param(self, name: str) -> float:
        if name not in self._values:
            raise KeyError(f"unknown parameter {name!r}")
        return self._values[name]

    def set_param(self, name: str, value: float) -> float:
        """Validate and apply; on any error nothing changes."""
        spec = self._spec_by_name.get(name)
        if spec is None:
            raise KeyError(f"unknown parameter {name!r}")
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name}: value must be a number, got {value!r}") from None
        if not math.isfinite(value):
            raise ValueError(f"{name}: value must be finite, got {value}")
        if not spec.minimum <= value <= spec.maximum:
            raise ValueError(f"{name}: {value} outside [{spec.minimum}, {spec.maximum}] {spec.unit}")
        self._appliers[name](value)
        self._values[name] = value
        return value

    @property
    def params(self) -> BoxfishParams:
        return self._params

    # -- outputs --------------------------------------------------------------------------------------
    def drain_imu(self) -> list[tuple[float, tuple[float, float, float], tuple[float, float, float]]]:
        out, self._imu_log = self._imu_log, []
        return out

    def snapshot(self) -> VehicleSnapshot:
        plant, est, ctl = self._plant, self._estimator, self._controller
        q_true = tuple(float(x) for x in plant.quaternion)
        tr, tp, ty = quat_to_euler(*q_true)
        er, ep, ey = est.euler
        p, q, r = est.rate
        om = plant.omega_body
        pos = plant.position
        beta_l, beta_r = plant.fin_angles
        amp = self._params.fins.amplitude
        u = self._u
        u_fins = float(getattr(plant, "u_applied", u))
        calibrating = bool(est.calibrating)
        return VehicleSnapshot(
            t=plant.t, mode=self._setpoint.mode,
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
            amp_l=amp * (0.5 + u_fins), amp_r=amp * (0.5 - u_fins),
            gyro_bias=tuple(float(b) for b in est.gyro_bias),  # type: ignore[arg-type]
            failsafe=self._failsafe, calibrating=calibrating,
            in_contact=bool(plant.in_contact), saturated=bool(getattr(ctl, "saturated", False)),
            est_quat=tuple(float(x) for x in est.quaternion),  # type: ignore[arg-type]
            true_quat=q_true,  # type: ignore[arg-type]
        )
