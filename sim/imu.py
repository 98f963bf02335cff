"""The boxfish's inertial sensors (§IV, Fig. 5, 8, 9): two IDG300 gyros and an ADXL330 accelerometer.

Each reading is, per axis (both sensors; the accelerometer has no bias walk unless the parameter set
provides ``acc_bias_walk``)::

    y = Q( sat( x + s * (b0 + b_w(t) + sigma * n) ) )

- ``x``: the ideal quantity, the body rate for the gyro and the specific force for the accelerometer
  ((dv/dt + w x v) - R^T g in body axes: level at rest it is (0, 0, -g), so the ADXL330 reads -1 g on
  z, |a| = 1 g on the vertical axis as in Fig. 8).
- ``b0``: constant zero-rate / zero-g offset, drawn once per reset, N(0, bias_sigma).
- ``b_w``: gyro bias random walk integrated at the sample rate, b_w += bias_walk * sqrt(dt) * N(0, 1).
- ``sigma * n``: white noise. Convention: the datasheet noise density ND (unit/sqrt(Hz)) is taken over
  a band limited at the Nyquist frequency, so the per-sample sigma is ND * sqrt(rate / 2).
- ``s``: ``noise_scale`` of ImuParams multiplies every bias and noise term (0 gives an ideal,
  quantised sensor); it may change live.
- ``sat``: full-scale saturation, at the largest code that fits in +-full_scale.
- ``Q``: mid-tread quantisation to the resolution (§IV: 2.44 deg/s and 6.78 mg per LSB).

Two dual-axis IDG300 gyros cover three axes with one axis measured twice (Fig. 5); the model has three
independent gyro axes and ignores the duplicate (averaging it would only lower one axis's noise).
The sensor frame is the body frame (Fig. 5: x forward, y starboard, z down).

Random numbers come from one seeded numpy Generator, drawn in blocks and converted to Python floats,
so a sample costs a few list look-ups and scalar operations and every run is reproducible.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from sim.layout import Field, scalars
from sim.params import ImuParams

_NORMALS_PER_SAMPLE = 12  # 3 gyro noise, 3 accel noise, 3 gyro bias walk, 3 accel bias walk
_BLOCK_SAMPLES = 2048

Vec3 = tuple[float, float, float]


def noise_sigma(noise_density: float, rate_hz: float) -> float:
    """Per-sample white-noise sigma of a sensor with this noise density, band-limited at Nyquist."""
    return noise_density * math.sqrt(0.5 * rate_hz)


def max_code(full_scale: float, resolution: float) -> int:
    """Largest output code whose value still fits inside +-full_scale."""
    return int(math.floor(full_scale / resolution + 1e-9))


def quantise(x: float, inv: float, res: float, top: float) -> float:
    """Q(sat(x)): mid-tread code of x (inv = 1 / res), saturated at +-top codes, back in units. Plain Python
    for Imu.sample and compiled as it is by the compiled vehicle loop (sim._fastloop)."""
    c = math.floor(x * inv + 0.5)
    return (top if c > top else -top if c < -top else c) * res


# The IMU as the compiled loop holds it (sim._fastloop's W), in these orders: the derived constants
# (`Imu.compiled_constants`: noise scale, per-axis resolution, 1/resolution, largest code, noise sigmas, bias
# walk steps, the constant biases) and the bias walk the loop carries on.
CONSTANT_FIELDS: tuple[Field, ...] = (
    *scalars("noise_scale", "gyro_res", "gyro_inv", "gyro_max", "acc_res", "acc_inv", "acc_max", "gyro_sigma",
             "acc_sigma", "gyro_walk_step", "acc_walk_step"), ("gyro_bias0", 3), ("acc_bias0", 3))
WALK_FIELDS: tuple[Field, ...] = (("gyro_walk", 3), ("acc_walk", 3))


class Imu:
    """Gyro + accelerometer model. Call :meth:`sample` once per sample period (1 / params.rate_hz)."""

    def __init__(self, params: ImuParams | None = None, seed: int | None = 0) -> None:
        self._params = params if params is not None else ImuParams()
        self._seed = seed
        self.reset(seed)

    # -- configuration -------------------------------------------------------------------------
    @property
    def params(self) -> ImuParams:
        return self._params

    @params.setter
    def params(self, params: ImuParams) -> None:
        """Swap parameters live (e.g. noise_scale from the UI); bias draws and walk state are kept."""
        self._params = params
        self._derive()

    @property
    def dt(self) -> float:
        """Sample period (s); the bias walk advances by this much per :meth:`sample`."""
        return 1.0 / self._params.rate_hz

    def _derive(self) -> None:
        p = self._params
        if p.rate_hz <= 0.0 or p.gyro_resolution <= 0.0 or p.acc_resolution <= 0.0:
            raise ValueError("rate_hz and resolutions must be positive")
        s = p.noise_scale
        self._s = s
        self._g_res = p.gyro_resolution
        self._g_inv = 1.0 / p.gyro_resolution
        self._g_max = max_code(p.gyro_full_scale, p.gyro_resolution)
        self._a_res = p.acc_resolution
        self._a_inv = 1.0 / p.acc_resolution
        self._a_max = max_code(p.acc_full_scale, p.acc_resolution)
        self._g_sig = s * noise_sigma(p.gyro_noise_density, p.rate_hz)
        self._a_sig = s * noise_sigma(p.acc_noise_density, p.rate_hz)
        self._walk_step = p.gyro_bias_walk * math.sqrt(1.0 / p.rate_hz)
        self._acc_walk_step = float(getattr(p, "acc_bias_walk", 0.0)) * math.sqrt(1.0 / p.rate_hz)
        n = self._bias_draws
        self._gb0 = [s * p.gyro_bias_sigma * n[i] for i in range(3)]
        self._ab0 = [s * p.acc_bias_sigma * n[3 + i] for i in range(3)]

    def compiled_constants(self) -> list[float]:
        """The derived constants in CONSTANT_FIELDS order, for the compiled loop (sim.loopstate)."""
        return [self._s, self._g_res, self._g_inv, self._g_max, self._a_res, self._a_inv, self._a_max,
                self._g_sig, self._a_sig, self._walk_step, self._acc_walk_step, *self._gb0, *self._ab0]

    @property
    def rng(self) -> np.random.Generator:
        """The noise stream after the six bias draws: the compiled loop draws its blocks of normals from it."""
        return self._rng

    def reset(self, seed: int | None = None) -> None:
        """Restart the sensor: new constant biases, zero bias walk, fresh noise stream.

        ``seed=None`` reuses the seed given at construction (so a reset run repeats exactly); pass a
        new integer for a different but reproducible sensor.
        """
        if seed is not None:
            self._seed = seed
        self._rng = np.random.default_rng(self._seed)
        self._bias_draws = self._rng.standard_normal(6).tolist()
        self._gw = [0.0, 0.0, 0.0]
        self._aw = [0.0, 0.0, 0.0]
        self._z: list[float] = []
        self._i = 0
        self._derive()

    def _refill(self) -> None:
        self._z = self._rng.standard_normal(_NORMALS_PER_SAMPLE * _BLOCK_SAMPLES).tolist()
        self._i = 0

    # -- state for tests and the UI ------------------------------------------------------------
    @property
    def true_gyro_bias(self) -> Vec3:
        """Current total gyro bias s * (b0 + b_w) in rad/s, before quantisation."""
        s, b, w = self._s, self._gb0, self._gw
        return (b[0] + s * w[0], b[1] + s * w[1], b[2] + s * w[2])

    @property
    def true_accel_bias(self) -> Vec3:
        """Current accelerometer offset in m/s^2, before quantisation."""
        s, b, w = self._s, self._ab0, self._aw
        return (b[0] + s * w[0], b[1] + s * w[1], b[2] + s * w[2])

    # -- the hot path --------------------------------------------------------------------------
    def sample(self, omega_body: Sequence[float] | npt.NDArray[np.float64],
               specific_force_body: Sequence[float] | npt.NDArray[np.float64]) -> tuple[Vec3, Vec3]:
        """One sample: (gyro rad/s, accel m/s^2) in the body frame from the ideal rate and specific force."""
        i = self._i
        if i + _NORMALS_PER_SAMPLE > len(self._z):
            self._refill()
            i = 0
        z = self._z
        self._i = i + _NORMALS_PER_SAMPLE
        s = self._s
        gw = self._gw
        ws = self._walk_step
        gw[0] += ws * z[i + 6]
        gw[1] += ws * z[i + 7]
        gw[2] += ws * z[i + 8]
        if self._acc_walk_step:
            aw = self._aw
            aws = self._acc_walk_step
            aw[0] += aws * z[i + 9]
            aw[1] += aws * z[i + 10]
            aw[2] += aws * z[i + 11]
        gb, ab, aw = self._gb0, self._ab0, self._aw
        gsig, asig = self._g_sig, self._a_sig
        q, inv, res, top = quantise, self._g_inv, self._g_res, self._g_max
        gx = q(omega_body[0] + gb[0] + s * gw[0] + gsig * z[i], inv, res, top)
        gy = q(omega_body[1] + gb[1] + s * gw[1] + gsig * z[i + 1], inv, res, top)
        gz = q(omega_body[2] + gb[2] + s * gw[2] + gsig * z[i + 2], inv, res, top)
        inv, res, top = self._a_inv, self._a_res, self._a_max
        ax = q(specific_force_body[0] + ab[0] + s * aw[0] + asig * z[i + 3], inv, res, top)
        ay = q(specific_force_body[1] + ab[1] + s * aw[1] + asig * z[i + 4], inv, res, top)
        az = q(specific_force_body[2] + ab[2] + s * aw[2] + asig * z[i + 5], inv, res, top)
        return (gx, gy, gz), (ax, ay, az)

    def sample_many(
        self, omega_body: npt.ArrayLike, specific_force_body: npt.ArrayLike
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """A whole record, (N, 3) each: the same numbers, and the same state after, as N calls of
        :meth:`sample`, computed with whole-array operations in the same order (the walks as running sums
        that start from the current walk, the normals from the same blocks), ~20x faster."""
        om = np.asarray(omega_body, dtype=float).reshape(-1, 3)
        sf = np.asarray(specific_force_body, dtype=float).reshape(-1, 3)
        if len(om) != len(sf):
            raise ValueError("omega_body and specific_force_body must have the same length")
        n = len(om)
        z = self._normals(n)
        s = self._s
        gw = np.cumsum(np.vstack([self._gw, self._walk_step * z[:, 6:9]]), axis=0)[1:]
        if self._acc_walk_step:
            aw = np.cumsum(np.vstack([self._aw, self._acc_walk_step * z[:, 9:12]]), axis=0)[1:]
        else:
            aw = np.tile(self._aw, (n, 1))
        if n:
            self._gw, self._aw = gw[-1].tolist(), aw[-1].tolist()
        gyr = _quantise_array(om + np.asarray(self._gb0) + s * gw + self._g_sig * z[:, 0:3],
                              self._g_inv, self._g_res, self._g_max)
        acc = _quantise_array(sf + np.asarray(self._ab0) + s * aw + self._a_sig * z[:, 3:6],
                              self._a_inv, self._a_res, self._a_max)
        return gyr, acc

    def _normals(self, n: int) -> npt.NDArray[np.float64]:
        """The (n, 12) normals the next n samples take, drawn block by block as :meth:`sample` draws them."""
        flat: list[float] = []
        want = n * _NORMALS_PER_SAMPLE
        while len(flat) < want:
            if self._i + _NORMALS_PER_SAMPLE > len(self._z):
                self._refill()
            take = min(want - len(flat), (len(self._z) - self._i) // _NORMALS_PER_SAMPLE * _NORMALS_PER_SAMPLE)
            flat.extend(self._z[self._i:self._i + take])
            self._i += take
        return np.array(flat, dtype=float).reshape(n, _NORMALS_PER_SAMPLE)


def _quantise_array(x: npt.NDArray[np.float64], inv: float, res: float, top: float) -> npt.NDArray[np.float64]:
    """:func:`quantise` on every element (the same operations, so the same numbers)."""
    c = np.floor(x * inv + 0.5)
    return np.where(c > top, top, np.where(c < -top, -top, c)) * res
