"""The compiled vehicle loop's state: the float64 vector W of sim._fastloop, its blocks of random normals and
its IMU log, packed from the readable objects and written by the commands between advances.

Why packed from the readable objects: sim.dynamics.Plant (constants P of Eq. 1-3 and 7-9, presets, the
holder), sim.imu.Imu (the bias draws and derived noise constants), sim.depth.PressureSensor (its offset draw)
and sim.flight.FlightComputer (parameter table, gains, the estimator's configuration, the depth keeper's) stay
the one definition of what a vehicle is; this module copies their numbers into W (`pack`), and a live change
(a parameter, a preset, the noise scale) is made on them first and copied again (`pack_config`, `pack_plant`,
`pack_imu`), so both loops always fly the same vehicle. The estimator's own arrays become views of W, so
`flight.estimator` reads the compiled loop's filter live.

Random numbers: each stream is drawn from the readable object's own seeded Generator (the IMU's after its six
bias draws, the pressure sensor's after its offset draw, the controller's) in blocks, when the kernel reports
one exhausted: the very sequence the readable loop draws one sample at a time.

Start-up (sim._jit): until the compiled kernels are loaded, `advance` on the main thread of a command that
opted in (`boxfish run`, sim._jit.allow_python_phase; the services wait for the load instead) flies the
same kernels as Python functions on the same arrays, PYTHON_CHUNK ticks per call, holding
`sim._jit.one_tier()` so the loader swaps the kernels between two calls (the next call is compiled), and
pausing between calls so that the loader gets most of the GIL (sim._jit.PYTHON_SHARE). Nothing is handed
over (both tiers work on W, ZI, ZP, ZC, LOG) and the results are the same to the bit
(tests/unit/test_tiered_start.py).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from sim import _fastcontrol as fcl
from sim import _fastestimator as fe
from sim import _fastloop as fl
from sim import _jit
from sim.control import MODES, Setpoint

IMU_BLOCK = 512  # IMU samples per block of normals (12 each): 2.56 s at 200 Hz, 48 kB
PRESSURE_BLOCK = 256
CONTROL_BLOCK = 256
LOG_CAPACITY = 4097  # the readable loop's list: at most 4096 samples, then the oldest 2048 dropped
PYTHON_CHUNK = 5  # IMU ticks per call in the Python phase (~10 ms): how long the switch may wait
_jit.want(fl.run_ticks, fl.outputs, fcl.ctl_setpoint)  # what this module calls

FloatArray = npt.NDArray[np.float64]
ImuSample = tuple[float, tuple[float, float, float], tuple[float, float, float]]


def new_arrays(n: int | None = None, log: bool = True) -> tuple[FloatArray, ...]:
    """(W, ZI, ZP, ZC, LOG) for one vehicle (n None) or stacked for n vehicles."""
    lead = () if n is None else (n,)
    cap = LOG_CAPACITY if log else 1
    return (np.zeros((*lead, fl.N_W)), np.zeros((*lead, 12 * IMU_BLOCK)), np.zeros((*lead, PRESSURE_BLOCK)),
            np.zeros((*lead, CONTROL_BLOCK)), np.zeros((*lead, cap, fl.LOG_COLUMNS)))


class LoopState:
    """One vehicle's compiled state and the commands on it (sim.vehicle.Vehicle drives it)."""

    def __init__(self) -> None:
        self.W, self.ZI, self.ZP, self.ZC, self.LOG = new_arrays()
        self._rngs: tuple[Any, Any, Any] = (None, None, None)
        self._estimator: Any = None
        self._setpoint = Setpoint()
        self.failsafe_reason = ""
        self.python_ticks = 0  # IMU ticks flown on the Python functions (the start-up phase)
        _jit.start_background_load()

    # -- packing --------------------------------------------------------------------------------------------
    def pack(self, *, plant: Any, imu: Any, pressure: Any, flight: Any, steps_per_imu: int, ticks_per_depth: int,
             log: bool = True) -> None:
        """Everything from freshly built readable objects (construction, reset)."""
        W = self.W
        W[:] = 0.0
        W[fl.PHASE], W[fl.U_APP], W[fl.C_APP] = plant.fin_phase, plant.u_applied, plant.collective_applied
        W[fl.U_CMD], W[fl.C_CMD], W[fl.AT_START] = plant.u, plant.collective, float(plant._at_start)
        W[fl.T], W[fl.N_PHYS], W[fl.DT_PHYS] = plant.t, steps_per_imu, plant.dt
        W[fl.KICK_UNTIL], W[fl.EXT_C] = -1.0, 1.0
        W[fl.TICKS_PER_DEPTH], W[fl.DEPTH_READING] = ticks_per_depth, math.nan
        W[fl.F_T], W[fl.F_PER_CONTROL], W[fl.F_COL] = math.nan, flight.imu_hz // flight.control_hz, 1.0
        W[fl.F_CAL_N] = round(flight.calibration_s * flight.imu_hz)
        W[fl.LOG_ON] = 1.0 if log and self.LOG.shape[0] > 1 else 0.0
        W[fl.X:fl.X + plant._x.size] = plant._x
        W[fl.UINT] = plant.u_applied_integral
        self.pack_plant(plant)
        W[fl.EXT:fl.EXT + 6] = plant.external_wrench
        self.pack_imu(imu)
        p = pressure.params
        W[fl.PR_ATM], W[fl.PR_RHOG], W[fl.PR_OFFSET] = p.atmosphere_pa, pressure._rho_g, pressure.offset_pa
        W[fl.PR_NOISE], W[fl.PR_RES] = p.noise_pa, p.resolution_pa
        est = flight.estimator
        W[fl.ES:fl.ES + fe.N_STATE] = est._s
        W[fl.EC:fl.EC + fe.N_CONFIG] = est._cfg
        self._estimator = est
        self._view_estimator()
        cs = W[fl.CS:fl.CS + fcl.N_CS]
        cs[[fcl.T_LAST, fcl.LOOP_PSI, fcl.T_EXC, fcl.T_GOOD]] = math.nan
        ds = W[fl.DS:fl.DS + fcl.N_DS]
        ds[fcl.COLLECTIVE], ds[[fcl.DEPTH_REF, fcl.DEPTH, fcl.DEPTH_PREV]] = 1.0, math.nan
        ctl = flight.controller
        W[fl.CG + fcl.DT] = ctl.dt
        self._setpoint = Setpoint()
        self._write_setpoint(self._setpoint, 0.0)
        self.pack_config(flight)
        self.failsafe_reason = ""
        self._rngs = (imu._rng, pressure._rng, ctl._rng)
        W[fl.IMU_IDX], W[fl.PRESS_IDX], cs[fcl.ZIDX] = self.ZI.size, self.ZP.size, self.ZC.size  # drawn when needed
        self.LOG[:] = 0.0
        with _jit.one_tier():
            fl.outputs(W)

    def pack_plant(self, plant: Any) -> None:
        """The plant's constants P (a preset, FIN_FREQ, FIN_AOA: sim.dynamics.pack_constants)."""
        self.W[fl.P:fl.P + plant._P.size] = plant._P

    def pack_imu(self, imu: Any) -> None:
        """The IMU's derived constants (noise scale, sigmas, constant biases); the bias walk carries on."""
        W = self.W
        W[fl.I_S], W[fl.I_GRES], W[fl.I_GINV], W[fl.I_GMAX] = imu._s, imu._g_res, imu._g_inv, imu._g_max
        W[fl.I_ARES], W[fl.I_AINV], W[fl.I_AMAX] = imu._a_res, imu._a_inv, imu._a_max
        W[fl.I_GSIG], W[fl.I_ASIG], W[fl.I_WALK], W[fl.I_AWALK] = imu._g_sig, imu._a_sig, imu._walk_step, \
            imu._acc_walk_step
        W[fl.I_GB0:fl.I_GB0 + 3], W[fl.I_AB0:fl.I_AB0 + 3] = imu._gb0, imu._ab0

    def pack_config(self, flight: Any) -> None:
        """The controller's gains and the depth keeper's configuration, after a parameter changed."""
        g, d = flight.gains, flight.depth
        cg = self.W[fl.CG:fl.CG + fcl.N_CG]
        for i, name in enumerate(fcl.GAIN_FIELDS):
            cg[i] = getattr(g, name)
        dg = self.W[fl.DG:fl.DG + fcl.N_DG]
        dg[:] = (d.dt, d.thrust_per_lift, float(d.trim_bank), float(d.hold), d.kp, d.kd, d.ki, d._sensor_rate,
                 d._rate_alpha)

    def rebind(self, W: FloatArray, ZI: FloatArray, ZP: FloatArray, ZC: FloatArray, LOG: FloatArray) -> None:
        """Move the state into other arrays (rows of a batch): copied, then used from there."""
        W[:] = self.W
        ZI[:], ZP[:], ZC[:] = self.ZI, self.ZP, self.ZC
        if LOG.shape == self.LOG.shape:
            LOG[:] = self.LOG
        else:
            W[fl.LOG_ON] = 0.0
        self.W, self.ZI, self.ZP, self.ZC, self.LOG = W, ZI, ZP, ZC, LOG
        self._view_estimator()

    def _view_estimator(self) -> None:
        est = self._estimator
        est._s = self.W[fl.ES:fl.ES + fe.N_STATE]
        est._cfg = self.W[fl.EC:fl.EC + fe.N_CONFIG]

    # -- the loop ---------------------------------------------------------------------------------------------
    def advance(self, ticks: int) -> None:
        left = int(ticks)
        while True:
            with _jit.kernel_call() as compiled:  # the Python phase: the loader installs between two calls
                done = fl.run_ticks(self.W, self.ZI, self.ZP, self.ZC, self.LOG,
                                    left if compiled else min(left, PYTHON_CHUNK))
            if not compiled:
                self.python_ticks += done
            left -= done
            if left <= 0:
                return
            self.refill()  # a block of normals ran out (or a Python-phase chunk ended: nothing to draw)

    def refill(self) -> None:
        """Draw the next block of each stream the kernel found exhausted (W[NEED])."""
        need, W = int(self.W[fl.NEED]), self.W
        imu_rng, pressure_rng, ctl_rng = self._rngs
        if need & fl.NEED_IMU:
            imu_rng.standard_normal(out=self.ZI)
            W[fl.IMU_IDX] = 0.0
        if need & fl.NEED_PRESSURE:
            pressure_rng.standard_normal(out=self.ZP)
            W[fl.PRESS_IDX] = 0.0
        if need & fl.NEED_CONTROL:
            ctl_rng.standard_normal(out=self.ZC)
            W[fl.CS + fcl.ZIDX] = 0.0
        W[fl.NEED] = 0.0

    # -- commands ---------------------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        return float(self.W[fl.T])

    @property
    def setpoint(self) -> Setpoint:
        """The flight computer's setpoint (idle once a failsafe's hold is over, as FlightComputer's)."""
        if self.W[fl.CG + fcl.MODE] == fcl.IDLE and self._setpoint.mode != "idle":
            self._setpoint = Setpoint(mode="idle")
        return self._setpoint

    @property
    def failsafe(self) -> bool:
        return bool(self.W[fl.F_FAILSAFE])

    def _write_setpoint(self, sp: Setpoint, t: float) -> None:
        sigma = math.nan if sp.sysid_sigma is None else float(sp.sysid_sigma)
        with _jit.one_tier():
            fcl.ctl_setpoint(self.W[fl.CS:fl.CS + fcl.N_CS], self.W[fl.CG:fl.CG + fcl.N_CG],
                             float(MODES.index(sp.mode)), float(sp.roll_ref), float(sp.yaw_ref), float(sp.sine_amp),
                             float(sp.sine_freq), sigma, float(bool(sp.excitation_on_hold)), float(t))

    def set_setpoint(self, sp: Setpoint) -> None:
        """FlightComputer.set_setpoint: ValueError if invalid (nothing changes); ends a failsafe."""
        sp.validate()
        self._write_setpoint(sp, self.t)
        self._setpoint = sp
        self.W[fl.F_FAILSAFE] = 0.0
        self.failsafe_reason = ""

    def enter_failsafe(self, reason: str, hold_s: float) -> None:
        """FlightComputer.enter_failsafe: hold roll 0 for hold_s, then idle; flagged until a fresh setpoint."""
        if self.failsafe:
            return
        self.W[fl.F_FAILSAFE], self.W[fl.F_UNTIL] = 1.0, self.t + hold_s
        self.failsafe_reason = reason
        self._setpoint = Setpoint(mode="roll_hold", roll_ref=0.0)
        self._write_setpoint(self._setpoint, self.t)

    def kick(self, torque: float, duration: float) -> None:
        ext = self.W[fl.EXT:fl.EXT + 6]
        ext[:] = 0.0
        ext[3] = torque
        self.W[fl.KICK_UNTIL] = self.t + duration

    def set_external(self, u: float | None, collective: float) -> None:
        self.W[fl.EXT_ON], self.W[fl.EXT_U], self.W[fl.EXT_C] = u is not None, u or 0.0, collective

    def fin_command(self) -> tuple[float, float]:
        W = self.W
        if W[fl.EXT_ON] and not W[fl.F_FAILSAFE]:
            return float(W[fl.EXT_U]), float(W[fl.EXT_C])
        return float(W[fl.F_U]), float(W[fl.F_COL])

    # -- outputs ----------------------------------------------------------------------------------------------
    def drain_imu(self) -> list[ImuSample]:
        W, cap = self.W, self.LOG.shape[0]
        head, count = int(W[fl.LOG_HEAD]), int(W[fl.LOG_COUNT])
        rows = self.LOG[(head + np.arange(count)) % cap].tolist()
        W[fl.LOG_HEAD], W[fl.LOG_COUNT] = (head + count) % cap, 0.0
        return [(r[0], (r[1], r[2], r[3]), (r[4], r[5], r[6])) for r in rows]

    def outputs(self) -> list[float]:
        """The output block of sim._fastloop (OUT_NAMES), as Python floats."""
        out: list[float] = self.W[fl.OUT:fl.OUT + len(fl.OUT_NAMES)].tolist()
        return out
