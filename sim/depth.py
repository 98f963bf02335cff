"""Keeping depth in the steering plane: a banked-turn trim (IMU only) and a depth hold (pressure sensor).

The paper's banked turns (Fig. 13, 15) lose depth: the pectoral fins' lift L is body-vertical and the trim
ballast that balances it is world-vertical (sim/params.py), so banked by phi and pitched by theta the fins
hold up only L cos(phi) cos(theta) of the ballast's weight L, and the fish sinks (~1.6 cm/s at 30 deg of
bank: on the 1 m deep tank the loops of Fig. 15 end on the floor within 40 s). The paper calls its control
"in the steering plane" and does not say how depth was kept. Two physically argued ways, both acting on the
one input the fins have besides u: the collective amplitude c (sim/fins.py: both beat amplitudes times c,
so every fin force times c^2):

- Banked-turn trim (TRIM_BANK, IMU only, what the paper's robot could do): in the modes that bank to turn
  (yaw_hold, loops) the fins beat harder so that the vertical part of their force stays equal to the
  ballast's weight, as a pilot pulls in a banked turn. The fin force is lift L along body -z plus thrust
  T = L cot(aoa) along body x (sim/fins.py), so its upward part is c^2 L (cos phi cos theta + cot(aoa)
  sin theta) for roll phi and pitch theta (nose up > 0): c = 1 / sqrt(cos phi cos theta + cot(aoa) sin
  theta), from the estimated attitude. The thrust term matters: lift raised ahead of the CG pitches the
  nose up, and a trim on lift alone (1 / sqrt(cos phi cos theta)) then feeds its own pitch-up and climbs
  out of the water; with the thrust term a nose-up pitch lowers c (negative feedback). The vertical share
  is floored at cos(TRIM_MAX_BANK_RAD). Open loop: it cancels the sink of the bank, not every small one.
- Depth hold (DEPTH_HOLD, beyond the paper): a pressure sensor (PressureSensor, an MS5837-02BA) and a PID
  on the vertical lift, l = 1 + Kp e + Kd de/dt + Ki int(e), e = depth - depth_ref (m, positive too deep),
  depth_ref the depth where the mode started; then c = sqrt(l / share) with the vertical share of the trim,
  in the same steering-plane modes. The derivative is the filtered difference of the sensor's depth; the
  integral is clamped (anti-windup). On by default in the simulator (DEPTH_HOLD = 1: the loops of Fig. 15
  stay in their plane, which the paper reports); DEPTH_HOLD = 0 flies the IMU-only trim, and with
  TRIM_BANK = 0 as well the vehicle is the paper's (and sinks in its turns).

Both act only in the steering-plane modes (yaw_hold, loops): in the paper's roll experiments (roll_hold,
roll_sine, on the holder or free) c = 1 and the vehicle is exactly the one identified and designed for.

Roll authority grows with c^2 as well (k_f c^2, Eq. 9), so the flight computer divides the roll command by
c^2 (sim/flight.py): the loop keeps the gain it was designed with (Eq. 11, Fig. 4). With both off, c = 1
exactly and the vehicle is the paper's.
"""

from __future__ import annotations

import math

import numpy as np

from sim.layout import Field, scalars
from sim.params import GRAVITY, RHO_WATER, PressureParams

TRIM_MODES = ("yaw_hold", "loops")  # the steering-plane modes, where the fish banks to turn
TRIM_MAX_BANK_RAD = math.radians(65.0)  # cos(65 deg) = 0.42: c <= 1.54 < COLLECTIVE_MAX
COLLECTIVE_MIN, COLLECTIVE_MAX = 0.5, 1.6  # = sim.dynamics.COLLECTIVE_MAX (beat amplitude <= 72 deg)
LIFT_MIN, LIFT_MAX = 0.3, 2.0  # the depth hold's range of vertical lift, in ballast weights
DEPTH_RATE_FILTER_HZ = 1.0  # low-pass of the depth derivative (the sensor's 1.6 Pa noise at 25 Hz)
INTEGRAL_LIMIT = 0.5  # |Ki int(e)| <= 0.5 ballast weights
SHARE_MIN = math.cos(TRIM_MAX_BANK_RAD)  # the floor of the vertical share


# --- scalar helpers: plain Python used by the classes below, and compiled as they are by sim._fastcontrol for
# the compiled vehicle loop (one definition for both; a helper here calls no other helper) ----------------
def pressure_depth(depth_m: float, z: float, atmosphere: float, rho_g: float, offset: float, noise: float,
                   resolution: float) -> float:
    """The depth a pressure sensor reports: Q(p_atm + rho g z + offset + noise N(0, 1)) back to metres."""
    pressure = atmosphere + rho_g * depth_m + offset + noise * z
    reading = math.floor(pressure / resolution + 0.5) * resolution
    return (reading - atmosphere) / rho_g


def vertical_share(roll: float, pitch: float, thrust_per_lift: float) -> float:
    """The upward part of the fin force per unit of its level lift (module docstring), floored."""
    share = math.cos(roll) * math.cos(pitch) + thrust_per_lift * math.sin(pitch)
    return max(share, SHARE_MIN)


def hold_lift(err: float, integral: float, rate: float, kp: float, kd: float) -> float:
    """The depth hold's vertical lift in ballast weights, l = 1 + Kp e + Kd de/dt + Ki int(e), bounded."""
    lift = 1.0 + kp * err + kd * rate + integral
    return max(LIFT_MIN, min(LIFT_MAX, lift))


def collective_of(share: float, lift: float, holding: bool, bank: bool) -> float:
    """c = sqrt(l / share) holding depth, 1 / sqrt(share) trimming a bank, else 1; within the fins' range."""
    if holding:
        c = math.sqrt(lift / share)
    elif bank:
        c = 1.0 / math.sqrt(share)
    else:
        c = 1.0
    return max(COLLECTIVE_MIN, min(COLLECTIVE_MAX, c))


# The pressure sensor's constants as the compiled loop holds them (PressureSensor.compiled_constants)
SENSOR_FIELDS: tuple[Field, ...] = scalars("atmosphere", "rho_g", "offset", "noise", "resolution")


class PressureSensor:
    """An MS5837-02BA on the fish (sim.params.PressureParams): depth from pressure, quantised and noisy.

    Reading = Q(p_atm + rho g z + offset + noise) -> depth = (reading - p_atm) / (rho g); sampled at
    rate_hz by the vehicle. Seeded like the IMU: the same seed gives the same readings.
    """

    def __init__(self, params: PressureParams | None = None, seed: int | None = 0, rho: float = RHO_WATER,
                 g: float = GRAVITY) -> None:
        self.params = params or PressureParams()
        self._rho_g = rho * g
        self._rng = np.random.default_rng(None if seed is None else seed + 7919)
        self.offset_pa = float(self._rng.normal(0.0, self.params.offset_sigma_pa))

    @property
    def period(self) -> float:
        return 1.0 / self.params.rate_hz

    def compiled_constants(self) -> tuple[float, float, float, float, float]:
        """(atmosphere, rho g, offset, noise, resolution) in Pa: SENSOR_FIELDS, for the compiled loop."""
        p = self.params
        return p.atmosphere_pa, self._rho_g, self.offset_pa, p.noise_pa, p.resolution_pa

    @property
    def rng(self) -> np.random.Generator:
        """The noise stream after the offset draw: the compiled loop draws its blocks of normals from it."""
        return self._rng

    def sample(self, depth_m: float) -> float:
        """The depth (m, positive down) the sensor reports for the true depth of its port."""
        p = self.params
        return pressure_depth(depth_m, self._rng.standard_normal(), p.atmosphere_pa, self._rho_g, self.offset_pa,
                              p.noise_pa, p.resolution_pa)


# --- the depth keeper as the compiled loop holds it (sim._fastcontrol's DG and DS, in these orders) ---------
CONFIG_FIELDS: tuple[Field, ...] = scalars("dt", "thrust_per_lift", "trim_bank", "hold", "kp", "kd", "ki",
                                           "sensor_rate", "rate_alpha")
# the optional depths are NaN when None; mode as its index in sim.control.MODES
STATE_FIELDS: tuple[Field, ...] = scalars("collective", "depth_ref", "depth", "depth_prev", "rate", "integral",
                                          "mode")


class DepthKeeper:
    """The collective amplitude c for the current mode, attitude and depth reading (module docstring)."""

    def __init__(self, dt: float) -> None:
        self.dt = float(dt)
        self.thrust_per_lift = 1.0 / math.tan(math.pi / 3)  # cot(aoa); the flight computer sets it from FIN_AOA
        self.trim_bank = True
        self.hold = False
        self.kp, self.kd, self.ki = 6.0, 15.0, 0.4  # per m, s per m, per (m s): see sim/flight.py DEPTH_*
        self.set_sensor_rate(PressureParams().rate_hz)
        self.reset()

    def reset(self) -> None:
        self.collective = 1.0
        self.depth_ref: float | None = None
        self.depth: float | None = None  # the last reading
        self._depth_prev: float | None = None
        self.rate = 0.0  # filtered d(depth)/dt
        self.integral = 0.0
        self._mode = "idle"

    def measure(self, depth_m: float) -> None:
        """A new reading of the depth sensor (at its own rate)."""
        if not math.isfinite(depth_m):
            return
        if self._depth_prev is not None:
            raw = (depth_m - self._depth_prev) * self._sensor_rate
            self.rate += self._rate_alpha * (raw - self.rate)
        self._depth_prev = depth_m
        self.depth = depth_m

    def set_sensor_rate(self, rate_hz: float) -> None:
        self._sensor_rate = float(rate_hz)
        self._rate_alpha = 1.0 - math.exp(-2.0 * math.pi * DEPTH_RATE_FILTER_HZ / rate_hz)

    def compiled_config(self) -> tuple[float, ...]:
        """The configuration in CONFIG_FIELDS order, for the compiled loop (sim.loopstate)."""
        return (self.dt, self.thrust_per_lift, float(self.trim_bank), float(self.hold), self.kp, self.kd, self.ki,
                self._sensor_rate, self._rate_alpha)

    def vertical_share(self, roll: float, pitch: float) -> float:
        """The upward part of the fin force per unit of its level lift (module docstring), floored."""
        return vertical_share(roll, pitch, self.thrust_per_lift)

    def update(self, mode: str, roll: float, pitch: float) -> float:
        """One control step (the controller's rate): the collective for `mode` and the estimated attitude."""
        if mode != self._mode:  # a new mode holds the depth where it started
            self._mode = mode
            self.depth_ref = self.depth
            self.integral = 0.0
        tilt = vertical_share(roll, pitch, self.thrust_per_lift)
        bank = self.trim_bank and mode in TRIM_MODES
        holding = self.hold and mode in TRIM_MODES and self.depth is not None and self.depth_ref is not None
        lift = 1.0
        if holding:
            assert self.depth is not None and self.depth_ref is not None
            err = self.depth - self.depth_ref
            if self.ki > 0.0:
                self.integral = max(-INTEGRAL_LIMIT, min(INTEGRAL_LIMIT, self.integral + self.ki * err * self.dt))
            lift = hold_lift(err, self.integral, self.rate, self.kp, self.kd)
        self.collective = collective_of(tilt, lift, holding, bank)
        return self.collective
