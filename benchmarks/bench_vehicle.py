"""The whole onboard loop (plant 1 kHz + IMU + complementary filter 200 Hz + controller 50 Hz):
simulated seconds per wall second, free swimming and on the holder, median of 5 runs."""

from __future__ import annotations

import math
import statistics
import time

from sim.control import Setpoint
from sim.params import free_swimming, neutral
from sim.vehicle import Vehicle, VehicleConfig


def _factor(tethered: bool, sim_s: float = 20.0) -> float:
    veh = Vehicle(neutral() if tethered else free_swimming(), VehicleConfig(tethered=tethered))
    veh.advance(1.0)  # calibration, and the compiled kernels warm
    veh.set_setpoint(Setpoint(mode="roll_sine", sine_amp=math.pi / 4, sine_freq=0.2))
    t0 = time.perf_counter()
    for _ in range(int(sim_s / 0.02)):
        veh.advance(0.02)
        veh.snapshot()
    return sim_s / (time.perf_counter() - t0)


def run() -> dict[str, float]:
    return {
        "vehicle_loop_realtime_factor": statistics.median(_factor(False) for _ in range(5)),
        "vehicle_loop_holder_realtime_factor": statistics.median(_factor(True) for _ in range(5)),
    }
