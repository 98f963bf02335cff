"""Many vehicles per call: Monte Carlo over sensor noise, grids over gains, robustness to parameter errors, on
one core.

`VehicleBatch` stacks the compiled states (sim.loopstate) of N vehicles, each with its own seed, parameters
and setpoints, into one array per kind and advances them all with one compiled call (sim._fastloop.run_batch:
the full loop of Eq. 1-12 for every vehicle, no Python per vehicle per tick). Each vehicle stays a whole
`sim.vehicle.Vehicle` on its row: set_setpoint, set_param, kick, snapshot ... work on it between advances.

`run_plans` flies scenario plans (sim.experiments.scenarios.Plan: a vehicle, its setpoints over time, its metrics) side
by side: every control period it gives each vehicle the setpoint its plan asks for, advances the batch and keeps
the output block (sim._fastloop.OUT_NAMES, VehicleSnapshot's numbers) in one array; at the end each plan's
columns (sim.recorded.RecordedColumns: lists made only when read) and metrics are made from its rows. A vehicle is
advanced only while its plan runs.

Results: the same, to the bit, as the same plans run one by one (tests/unit/test_batch.py): every vehicle
draws from its own Generators and nothing is shared between rows.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from sim import _fastloop as fl
from sim import _jit
from sim.experiments.scenarios import Plan, ScenarioResult, run_plan
from sim.loopstate import CompiledLoop, new_arrays
from sim.recorded import RecordedColumns
from sim.vehicle import Vehicle


class VehicleBatch:
    """N compiled vehicles advanced together (module docstring). The vehicles must use the compiled loop
    (VehicleConfig.backend "numba", estimator "cf") and one IMU rate."""

    def __init__(self, vehicles: Sequence[Vehicle], *, imu_log: bool = False) -> None:
        self.vehicles = list(vehicles)
        if not self.vehicles:
            raise ValueError("a batch needs at least one vehicle")
        if any(not v.compiled for v in self.vehicles):
            raise ValueError("every vehicle of a batch must fly the compiled loop (backend 'numba', estimator 'cf')")
        rates = {v.config.imu_hz for v in self.vehicles}
        if len(rates) != 1:
            raise ValueError(f"the vehicles of a batch share one IMU rate, got {sorted(rates)}")
        self.imu_hz = rates.pop()
        self.W, self.ZI, self.ZP, self.ZC, self.LOG = new_arrays(len(self.vehicles), log=imu_log)
        self._states: list[CompiledLoop] = [v.compiled_loop for v in self.vehicles if v.compiled_loop is not None]
        for i, st in enumerate(self._states):
            st.rebind(self.W[i], self.ZI[i], self.ZP[i], self.ZC[i], self.LOG[i])
        self._todo = np.zeros(len(self.vehicles), dtype=np.int64)

    def __len__(self) -> int:
        return len(self.vehicles)

    def advance(self, seconds: float, active: npt.NDArray[np.bool_] | None = None) -> None:
        """Advance every vehicle (or those where `active`) by `seconds` of simulated time (whole IMU ticks)."""
        ticks = int(round(seconds * self.imu_hz))
        todo = self._todo
        if active is None:
            todo.fill(ticks)
        else:
            np.multiply(active, ticks, out=todo)
        _jit.load()  # compiled only, never the Python phase: waits for the kernels (sim._jit)
        # run_batch returns how many vehicles stopped short: a stream of normals ran out (rare: per block)
        while fl.run_batch(self.W, self.ZI, self.ZP, self.ZC, self.LOG, todo):
            for i in np.flatnonzero(todo).tolist():  # its next block, from that vehicle's own Generator
                self._states[i].refill()

    @property
    def t(self) -> npt.NDArray[np.float64]:
        return self.W[:, fl.T].copy()

    def outputs(self) -> npt.NDArray[np.float64]:
        """(N, len(OUT_NAMES)) copy of every vehicle's output block (sim._fastloop.OUT_NAMES)."""
        return self.output_view().copy()

    def output_view(self) -> npt.NDArray[np.float64]:
        """(N, len(OUT_NAMES)) view of every vehicle's output block: live, rewritten by each advance."""
        return self.W[:, fl.OUT:fl.OUT + len(fl.OUT_NAMES)]


def run_plans(plans: Sequence[Plan], progress: Callable[[float], None] | None = None) -> list[ScenarioResult]:
    """Every plan's ScenarioResult, the compiled ones flown side by side in one batch (module docstring)."""
    results: list[ScenarioResult | None] = [None] * len(plans)
    batched = [i for i, p in enumerate(plans) if p.vehicle.compiled]
    for i, p in enumerate(plans):
        if not p.vehicle.compiled:  # VQF: the readable loop, on its own
            results[i] = run_plan(p)
    if batched:
        group = [plans[i] for i in batched]
        for i, res in zip(batched, _fly_together(group, progress), strict=True):
            results[i] = res
    return [r for r in results if r is not None]


def _fly_together(plans: Sequence[Plan], progress: Callable[[float], None] | None) -> list[ScenarioResult]:
    rates = {p.vehicle.config.control_hz for p in plans}
    if len(rates) != 1:
        raise ValueError(f"plans flown together share one control rate, got {sorted(rates)}")
    dt = 1.0 / rates.pop()
    batch = VehicleBatch([p.vehicle for p in plans], imu_log=any(p.keep_imu for p in plans))
    steps = np.array([p.steps for p in plans])
    n = int(steps.max(initial=0))
    rec = np.empty((n, len(plans), len(fl.OUT_NAMES)))  # step-major: each step's block is one contiguous copy
    results = [ScenarioResult(p.name) for p in plans]
    report_every = max(1, n // 100)
    out, t_now = batch.output_view(), batch.W[:, fl.T]
    # per running vehicle: its index, its plan's sp_at and its set_setpoint (no attribute look-ups per step)
    every = [(i, p.sp_at, p.vehicle.set_setpoint) for i, p in enumerate(plans)]
    running, active = every, None  # None: all of them (no mask to build)
    keeping = [(i, res.imu, p.vehicle) for i, (p, res) in enumerate(zip(plans, results, strict=True)) if p.keep_imu]
    ends = set(steps.tolist())
    for k in range(n):
        if k in ends:  # a plan is over: from now on its vehicle rests
            active = k < steps
            running = [r for r in every if active[r[0]]]
            keeping = [r for r in keeping if active[r[0]]]
        ts = t_now.tolist()  # each vehicle's t (Vehicle.t), read at once
        for i, sp_at, set_setpoint in running:
            sp = sp_at(ts[i])
            if sp is not None:
                set_setpoint(sp)
        batch.advance(dt, active)
        rec[k] = out
        for _, imu, vehicle in keeping:
            imu.extend(vehicle.drain_imu())
        if progress is not None and k % report_every == 0:
            progress(k / n)
    rec = rec.transpose(1, 0, 2)
    for row, p, res in zip(rec, plans, results, strict=True):
        res.columns = RecordedColumns(row[:p.steps])
        res.metrics = p.metrics(res, p.vehicle)
    if progress is not None:
        progress(1.0)
    return results
