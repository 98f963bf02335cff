"""The whole onboard loop (plant 1 kHz + IMU + complementary filter 200 Hz + controller 50 Hz) in process:
simulated seconds per wall second, driven as the sim server and the scenarios drive it (advance 20 ms, then
a snapshot), compiled and readable, free swimming and on the holder; and the same figure of Fossen's
PythonVehicleSimulator (remus100, benchmarks/pvs.py) measured in the same run, as the yardstick
(target: the compiled loop >= 5x it). Medians of 5 runs."""

from __future__ import annotations

import functools
import math
import statistics
import time

from benchmarks import pvs
from sim.control import Setpoint
from sim.params import free_swimming, neutral
from sim.vehicle import Vehicle, VehicleConfig


@functools.cache
def pvs_figures() -> dict[str, float | str]:
    """PythonVehicleSimulator's figures, measured once per benchmark run."""
    return pvs.measure()


def _factor(tethered: bool, backend: str = "numba", sim_s: float = 20.0) -> float:
    veh = Vehicle(neutral() if tethered else free_swimming(), VehicleConfig(tethered=tethered, backend=backend))
    veh.advance(1.0)  # calibration, and the compiled kernels warm
    veh.set_setpoint(Setpoint(mode="roll_sine", sine_amp=math.pi / 4, sine_freq=0.2))
    t0 = time.perf_counter()
    for _ in range(int(sim_s / 0.02)):
        veh.advance(0.02)
        veh.snapshot()
    return sim_s / (time.perf_counter() - t0)


def run() -> dict[str, float | str]:
    loop = statistics.median(_factor(False) for _ in range(5))
    figures = pvs_figures()
    pvs_loop = float(figures["loop_sim_s_per_s"])
    return {
        "vehicle_loop_realtime_factor": loop,
        "vehicle_loop_holder_realtime_factor": statistics.median(_factor(True) for _ in range(5)),
        "vehicle_loop_reference_realtime_factor": statistics.median(_factor(False, "reference", 4.0)
                                                                    for _ in range(3)),
        "pvs_remus100_loop_sim_s_per_s": pvs_loop,
        "pvs_source": str(figures["source"]),
        "vehicle_loop_vs_pvs": loop / pvs_loop,
    }
