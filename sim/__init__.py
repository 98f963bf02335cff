"""The simulated boxfish: the paper's model, sensors, estimator and controller. Pure computation, no I/O.

The public API, what a script needs to fly the simulator without reading the modules (examples/ use it);
everything else in sim/ is internal and may move:

- `Vehicle`, `VehicleConfig`, `VehicleSnapshot`: the fish with its flight software at fixed rates
  (advance, set_setpoint, snapshot, set_param, kick, reset).
- `Setpoint`: what the flight software is asked to do (idle, roll_hold, roll_sine, yaw_hold, loops, sysid).
- `BoxfishParams`, `PRESETS` (neutral, free_swimming, bottom_heavy): the physical fish.
- `SCENARIOS` (name -> run), `roll_step` ... `estimator_compare`, `ScenarioResult`, `CALIBRATION_S`: the paper's
  experiments as runs (sim.experiments.scenarios).
- `step_metrics`, `StepMetrics`: overshoot, rise, settling and final error of a step (sim.metrics).

The names load on first use, so importing one module of sim does not import them all (a report worker, the
CLI's start-up stay light).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from sim.control import Setpoint
    from sim.experiments.scenarios import (
        CALIBRATION_S,
        SCENARIOS,
        ScenarioResult,
        estimator_compare,
        loops,
        roll_sine,
        roll_step,
        sysid_noise,
        yaw_steps,
    )
    from sim.metrics import StepMetrics, step_metrics
    from sim.params import PRESETS, BoxfishParams
    from sim.snapshot import VehicleSnapshot
    from sim.vehicle import Vehicle, VehicleConfig

_HOME = {
    "Vehicle": "sim.vehicle", "VehicleConfig": "sim.vehicle", "VehicleSnapshot": "sim.snapshot",
    "Setpoint": "sim.control", "BoxfishParams": "sim.params", "PRESETS": "sim.params",
    "SCENARIOS": "sim.experiments.scenarios", "ScenarioResult": "sim.experiments.scenarios",
    "CALIBRATION_S": "sim.experiments.scenarios", "roll_step": "sim.experiments.scenarios",
    "roll_sine": "sim.experiments.scenarios", "yaw_steps": "sim.experiments.scenarios",
    "loops": "sim.experiments.scenarios", "sysid_noise": "sim.experiments.scenarios",
    "estimator_compare": "sim.experiments.scenarios",
    "step_metrics": "sim.metrics", "StepMetrics": "sim.metrics",
}
__all__ = ["BoxfishParams", "CALIBRATION_S", "PRESETS", "SCENARIOS", "ScenarioResult", "Setpoint", "StepMetrics",
    "Vehicle", "VehicleConfig", "VehicleSnapshot", "estimator_compare", "loops", "roll_sine", "roll_step",
    "step_metrics", "sysid_noise", "yaw_steps"]


def __getattr__(name: str) -> object:
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module 'sim' has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value
    return value
