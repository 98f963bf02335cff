"""Attitude estimation from the gyros and the accelerometer (§IV, Fig. 7, 11, 14).

The paper fuses its IMU with the complementary filter of its reference [19] (Campolo et al., a
geometric filter on SO(3)). We implement the member of that family that is fully specified in the
literature: the explicit complementary filter (ECF) of Mahony, Hamel and Pflimlin (IEEE TAC 2008), on
unit quaternions, with gyro-bias estimation:

    v      = -a / |a|                    measured down direction (body), the ADXL330 reads -g at rest
    v_hat  = R_hat^T e3                  predicted down direction (world z is down)
    e      = w_a (v x v_hat)             innovation, w_a in [0, 1] the accelerometer weight
    omega  = gyr - b_hat + kp e          corrected rate
    b_hat' = -ki e                       bias estimate
    q_hat' = 1/2 q_hat (x) (0, omega)    integrated by the exact exponential map per sample

Discretely, each update predicts with the gyro, q- = q (x) exp((gyr - b) dt / 2), takes e against
this sample's accelerometer at q-, then corrects q = q- (x) exp(kp e dt / 2): the innovation then
compares gravity and prediction at the same instant, so exact sensors give an exact estimate.

- Accelerometer weight: w_a = max(0, 1 - (||a| - g| / (acc_gate g))^2), so the correction fades
  smoothly to nothing when the specific force is far from 1 g (kicks, collisions, fast manoeuvres).
- Start-up calibration (Fig. 2 and 14: "between t = 0 and 1 s sensors calibration is performed"): for
  ``calibration_s`` the body is assumed at rest; the output is the attitude from the mean
  accelerometer (roll, pitch; yaw 0) and the gyro average becomes the initial bias.
- Gain scheduling: for ``boost_s`` after fusion starts, kp is raised to ``kp_boost`` and the bias
  integrator is frozen, so a wrong initial attitude converges within the paper's "first half second";
  then the nominal (kp, ki) take over.
- Yaw comes from the integrated gyro only (no magnetometer): it is not corrected and drifts with the
  residual bias about the vertical.

The Fig. 7 baselines: :class:`GyroOnly` integrates the calibrated gyro (fast, drifts), and
:class:`AccelOnly` is the same filter with the gyros removed (its attitude follows the
accelerometer through a first-order lag of time constant 1 / kp).

Hot-path classes use plain floats and ``math``; whole records go through :func:`estimate`,
:func:`gyro_only` and :func:`accel_only`, which run the same streaming code.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from sim.frames import GRAVITY, quat_to_euler

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

# Nominal gains (rad/s and rad/s^2). kp = 1.5 rad/s puts the crossover between the gyro and the
# accelerometer at ~0.24 Hz: the roll sine of Eq. 12 (0.2 Hz) is carried mostly by the gyro, the 3 Hz
# finbeat accelerations are filtered out. ki = 0.15 gives error poles at ~-1.39 and ~-0.11 rad/s
# (bias learned over ~10-20 s of motion). kp_boost = 12 rad/s during the first 0.5 s shrinks a 30 deg
# error by exp(-6) within the paper's first half second.
KP = 1.5
KI = 0.15
KP_BOOST = 12.0
BOOST_S = 0.5
ACC_GATE = 0.25  # in g: no accelerometer correction when ||a| - g| >= 0.25 g
BIAS_LIMIT = math.radians(30.0)  # rad/s, clamp of the learned bias (anti wind-up)


def tilt_quaternion(ax: float, ay: float, az: float) -> Quat:
    """Body->world quaternion with yaw 0 whose gravity matches the accelerometer reading (ADXL330 sign).

    At rest the accelerometer reads f = R^T (0, 0, -g): roll = atan2(-fy, -fz),
    pitch = atan2(fx, sqrt(fy^2 + fz^2)).
    """
    roll = math.atan2(-ay, -az)
    pitch = math.atan2(ax, math.sqrt(ay * ay + az * az))
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    return (cr * cp, sr * cp, cr * sp, -sr * sp)


def _integrate(w: float, x: float, y: float, z: float, ox: float, oy: float, oz: float, dt: float) -> Quat:
    """q (x) exp(omega dt / 2), renormalised: exact for a rate held constant over the sample."""
    n = math.sqrt(ox * ox + oy * oy + oz * oz)
    half = 0.5 * n * dt
    if half > 1e-9:
        c = math.cos(half)
        s = math.sin(half) / n
    else:
        c = 1.0 - 0.125 * (n * dt) ** 2
        s = 0.5 * dt
    dx, dy, dz = ox * s, oy * s, oz * s
    qw = w * c - x * dx - y * dy - z * dz
    qx = w * dx + x * c + y * dz - z * dy
    qy = w * dy - x * dz + y * c + z * dx
    qz = w * dz + x * dy - y * dx + z * c
    inv = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    return qw * inv, qx * inv, qy * inv, qz * inv


class _Calibrated:
    """Shared start-up calibration and outputs of the three estimators."""

    def __init__(self, fs: float, calibration_s: float, initial_quaternion: Sequence[float] | None,
                 g: float) -> None:
        if fs <= 0.0:
            raise ValueError("fs must be positive")
        self.fs = float(fs)
        self.dt = 1.0 / self.fs
        self.g = float(g)
        self.calibration_s = float(calibration_s)
        self._q0 = None if initial_quaternion is None else tuple(float(c) for c in initial_quaternion)
        if self._q0 is not None and len(self._q0) != 4:
            raise ValueError("initial_quaternion must be (w, x, y, z)")
        self.reset()

    def reset(self) -> None:
        """Back to the start: calibration restarts (if calibration_s > 0), bias and time cleared."""
        self._n_cal_target = int(round(self.calibration_s * self.fs))
        self._n = 0
        self._n_run = 0
        self._sg = [0.0, 0.0, 0.0]
        self._sa = [0.0, 0.0, 0.0]
        self._b = [0.0, 0.0, 0.0]
        self._rate: Vec3 = (0.0, 0.0, 0.0)
        self._initialised = self._q0 is not None
        q = self._q0 if self._q0 is not None else (1.0, 0.0, 0.0, 0.0)
        n = math.sqrt(sum(c * c for c in q))
        self._q: Quat = (q[0] / n, q[1] / n, q[2] / n, q[3] / n)

    @property
    def calibrating(self) -> bool:
        """True during the start-up calibration (the body must be at rest)."""
        return self._n < self._n_cal_target

    @property
    def time(self) -> float:
        """Seconds of data processed since the last reset."""
        return self._n * self.dt

    @property
    def quaternion(self) -> Quat:
        """Estimated attitude (w, x, y, z), sensor(body) -> world."""
        return self._q

    @property
    def euler(self) -> Vec3:
        """(roll, pitch, yaw) in rad, Z-Y-X."""
        return quat_to_euler(*self._q)

    @property
    def rate(self) -> Vec3:
        """Bias-corrected gyro (p, q, r) in rad/s."""
        return self._rate

    @property
    def gyro_bias(self) -> Vec3:
        """Current gyro-bias estimate in rad/s."""
        b = self._b
        return (b[0], b[1], b[2])

    def _calibrate(self, gyr: Sequence[float], acc: Sequence[float]) -> bool:
        """Consume one sample if calibrating (returns True then), or initialise from it if needed."""
        if self._n < self._n_cal_target:
            sg, sa = self._sg, self._sa
            sg[0] += gyr[0]
            sg[1] += gyr[1]
            sg[2] += gyr[2]
            sa[0] += acc[0]
            sa[1] += acc[1]
            sa[2] += acc[2]
            self._n += 1
            k = 1.0 / self._n
            b = self._b
            b[0], b[1], b[2] = sg[0] * k, sg[1] * k, sg[2] * k
            self._rate = (gyr[0] - b[0], gyr[1] - b[1], gyr[2] - b[2])
            self._q = tilt_quaternion(sa[0], sa[1], sa[2])
            self._initialised = True
            return True
        if not self._initialised:  # no calibration and no initial attitude: take it from gravity
            self._q = tilt_quaternion(acc[0], acc[1], acc[2])
            self._initialised = True
        return False


class ComplementaryFilter(_Calibrated):
    """Mahony explicit complementary filter on SO(3) with bias estimation, accel gating and calibration.

    Parameters
    ----------
    fs : sample rate (Hz); one :meth:`update` per sample.
    kp, ki : nominal proportional (rad/s) and integral (rad/s^2) gains; plain attributes, settable live.
    calibration_s : length of the start-up calibration at rest (0 disables it).
    acc_gate : accelerometer gate in g (weight 0 when ||a| - g| >= acc_gate * g); ``inf`` disables.
    kp_boost, boost_s : raised kp (and frozen bias) for the first ``boost_s`` seconds of fusion.
    initial_quaternion : start attitude when ``calibration_s == 0`` (default: from the first
        accelerometer sample).
    bias_limit : clamp of each bias component (rad/s).
    """

    def __init__(
        self,
        fs: float = 200.0,
        kp: float = KP,
        ki: float = KI,
        calibration_s: float = 1.0,
        acc_gate: float = ACC_GATE,
        kp_boost: float = KP_BOOST,
        boost_s: float = BOOST_S,
        initial_quaternion: Sequence[float] | None = None,
        bias_limit: float = BIAS_LIMIT,
        g: float = GRAVITY,
    ) -> None:
        self.kp = float(kp)
        self.ki = float(ki)
        self.acc_gate = float(acc_gate)
        self.kp_boost = float(kp_boost)
        self.boost_s = float(boost_s)
        self.bias_limit = float(bias_limit)
        self._err = 1.0
        super().__init__(fs, calibration_s, initial_quaternion, g)

    def reset(self) -> None:
        super().reset()
        self._err = 1.0
        self._acc_weight = 0.0

    @property
    def acc_weight(self) -> float:
        """Weight given to the accelerometer in the last update (0 = gated out)."""
        return self._acc_weight

    @property
    def boosting(self) -> bool:
        """True while the raised start-up gain is in force."""
        return not self.calibrating and self._n_run * self.dt < self.boost_s

    @property
    def converged(self) -> bool:
        """Calibrated, past the boost, and the filtered gravity misalignment is below ~2 deg."""
        return not self.calibrating and not self.boosting and self._err < 0.035

    def update(self, gyr: Sequence[float], acc: Sequence[float]) -> None:
        """Fuse one gyro (rad/s) and accelerometer (m/s^2) sample, both in the body frame."""
        if self._calibrate(gyr, acc):
            return
        self._n += 1
        boosting = self._n_run * self.dt < self.boost_s
        self._n_run += 1
        dt = self.dt
        b = self._b
        # Predict with the gyro over the sample period, then compare with this sample's gravity.
        px, py, pz = gyr[0] - b[0], gyr[1] - b[1], gyr[2] - b[2]
        self._rate = (px, py, pz)
        w, x, y, z = _integrate(*self._q, px, py, pz, dt)
        ax, ay, az = acc[0], acc[1], acc[2]
        na = math.sqrt(ax * ax + ay * ay + az * az)
        g = self.g
        dev = (na - g) / (self.acc_gate * g) if self.acc_gate > 0.0 else math.inf
        wa = 1.0 - dev * dev
        if wa <= 0.0 or na < 1e-9:
            self._acc_weight = 0.0
            self._q = (w, x, y, z)
            return
        self._acc_weight = wa
        k = -1.0 / na  # v = -a / |a|, the measured down direction
        vx, vy, vz = ax * k, ay * k, az * k
        hx = 2.0 * (x * z - w * y)  # v_hat = R^T e3 (third row of R), the predicted down direction
        hy = 2.0 * (y * z + w * x)
        hz = w * w - x * x - y * y + z * z
        ex = wa * (vy * hz - vz * hy)  # e = w_a (v x v_hat)
        ey = wa * (vz * hx - vx * hz)
        ez = wa * (vx * hy - vy * hx)
        self._err += 0.05 * (math.sqrt(ex * ex + ey * ey + ez * ez) / wa - self._err)
        if boosting:
            kp = self.kp_boost if self.kp_boost > self.kp else self.kp
        else:
            kp = self.kp
            ki_dt = self.ki * dt
            if ki_dt:  # b_hat' = -ki e, clamped
                lim = self.bias_limit
                b0 = b[0] - ki_dt * ex
                b1 = b[1] - ki_dt * ey
                b2 = b[2] - ki_dt * ez
                b[0] = lim if b0 > lim else -lim if b0 < -lim else b0
                b[1] = lim if b1 > lim else -lim if b1 < -lim else b1
                b[2] = lim if b2 > lim else -lim if b2 < -lim else b2
        self._q = _integrate(w, x, y, z, kp * ex, kp * ey, kp * ez, dt)  # correct: rotate by kp e dt


class GyroOnly(_Calibrated):
    """Fig. 7 baseline: the calibrated gyro integrated alone (responds fast, drifts with residual bias)."""

    def __init__(self, fs: float = 200.0, calibration_s: float = 1.0,
                 initial_quaternion: Sequence[float] | None = None, g: float = GRAVITY) -> None:
        super().__init__(fs, calibration_s, initial_quaternion, g)

    def update(self, gyr: Sequence[float], acc: Sequence[float]) -> None:
        if self._calibrate(gyr, acc):
            return
        self._n += 1
        b = self._b
        px, py, pz = gyr[0] - b[0], gyr[1] - b[1], gyr[2] - b[2]
        self._rate = (px, py, pz)
        self._q = _integrate(*self._q, px, py, pz, self.dt)


class AccelOnly(ComplementaryFilter):
    """Fig. 7 baseline: the filter with the gyros removed, a first-order lag (1 / kp) on the tilt.

    ``rate`` stays zero and yaw stays at its initial value (gravity says nothing about heading).
    """

    def __init__(self, fs: float = 200.0, kp: float = KP, calibration_s: float = 1.0,
                 acc_gate: float = ACC_GATE, kp_boost: float = KP_BOOST, boost_s: float = BOOST_S,
                 initial_quaternion: Sequence[float] | None = None, g: float = GRAVITY) -> None:
        super().__init__(fs, kp=kp, ki=0.0, calibration_s=calibration_s, acc_gate=acc_gate,
                         kp_boost=kp_boost, boost_s=boost_s, initial_quaternion=initial_quaternion,
                         bias_limit=0.0, g=g)

    def update(self, gyr: Sequence[float], acc: Sequence[float]) -> None:
        super().update((0.0, 0.0, 0.0), acc)
        self._rate = (0.0, 0.0, 0.0)


def _run(est: _Calibrated, gyr: npt.ArrayLike, acc: npt.ArrayLike) -> npt.NDArray[np.float64]:
    g = np.asarray(gyr, dtype=float)
    a = np.asarray(acc, dtype=float)
    if g.ndim != 2 or g.shape[1] != 3 or a.shape != g.shape:
        raise ValueError(f"gyr and acc must both be (N, 3); got {g.shape} and {a.shape}")
    out: list[Quat] = []
    append = out.append
    update = est.update
    for gk, ak in zip(g.tolist(), a.tolist(), strict=True):
        update(gk, ak)
        append(est._q)
    return np.array(out, dtype=float).reshape(-1, 4)


def estimate(gyr: npt.ArrayLike, acc: npt.ArrayLike, fs: float, **gains: float) -> npt.NDArray[np.float64]:
    """Complementary-filter attitude of a whole record: (N, 4) quaternions (w, x, y, z), sensor->world.

    ``gains`` are :class:`ComplementaryFilter` keyword arguments (kp, ki, calibration_s, acc_gate, ...).
    Row k is the estimate after sample k.
    """
    return _run(ComplementaryFilter(fs, **gains), gyr, acc)


def gyro_only(gyr: npt.ArrayLike, acc: npt.ArrayLike, fs: float, **kw: float) -> npt.NDArray[np.float64]:
    """Fig. 7 gyro-only baseline over a record: (N, 4) quaternions."""
    return _run(GyroOnly(fs, **kw), gyr, acc)


def accel_only(gyr: npt.ArrayLike, acc: npt.ArrayLike, fs: float, **kw: float) -> npt.NDArray[np.float64]:
    """Fig. 7 accelerometer-only baseline over a record: (N, 4) quaternions."""
    return _run(AccelOnly(fs, **kw), gyr, acc)
