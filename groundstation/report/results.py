"""What the paper report's experiments return and what its summary holds, as frozen dataclasses.

Why: the experiments (groundstation.report.experiments), the figures (groundstation.report.figures)
and the summary (groundstation.report.summary) meet here and nowhere else, so each side can see what
the other provides by its type instead of by dictionary keys built from f-strings. This module imports
nothing of the report: experiments -> results -> figures / summary, one direction.

`Summary.to_json` is the content of summary.json (the keys the tests and README rely on are
SUMMARY_KEYS); non-finite numbers (a time that never came) are written as null.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, is_dataclass
from typing import TYPE_CHECKING, Generic, TypeVar

import numpy as np

if TYPE_CHECKING:
    from sim.design import PdDesign

Columns = Mapping[str, np.ndarray]  # one run's columns at the control rate, by sim.scenarios' column names
M = TypeVar("M")


@dataclass(frozen=True)
class PaperValues:
    """The numbers the paper gives, that ours are set beside."""

    k: float = 21.001  # Eq. 11
    a: float = 1.923  # Eq. 11
    phase_margin_deg: float = 45.0  # §III, the Bode design
    estimator_convergence_s: float = 0.5  # "within the first half second" (Fig. 7)
    sysid_sigma: float = 0.3  # Fig. 3: white noise u ~ N(0, 0.3)
    sine_amp_rad: float = math.pi / 2  # Eq. 12
    sine_freq_hz: float = 0.2  # Eq. 12
    roll_sat_rad: float = math.pi / 3  # Fig. 13


PAPER = PaperValues()


@dataclass(frozen=True)
class FigureInfo:
    paper_figure: int
    file: str
    caption: str


FIGURES: dict[str, FigureInfo] = {
    "fig01": FigureInfo(1, "fig01_aoa_speed.png", "forward speed vs fin angle of attack"),
    "fig02": FigureInfo(2, "fig02_aoa_roll_step.png", "roll step to pi/2 at four angles of attack"),
    "fig03": FigureInfo(3, "fig03_sysid_validation.png", "identified model vs white-noise and sine records"),
    "fig04": FigureInfo(4, "fig04_bode.png", "Bode plot of controller, open and closed loop"),
    "fig07": FigureInfo(7, "fig07_estimators.png", "complementary filter vs gyro-only and accel-only"),
    "fig10": FigureInfo(10, "fig10_roll_neutral_bottom_heavy.png", "roll control, neutral vs bottom-heavy"),
    "fig11": FigureInfo(11, "fig11_roll_steps.png", "roll stabilisation at 0, pi/4, pi/2: estimate vs truth"),
    "fig12": FigureInfo(12, "fig12_roll_yaw_coupling.png", "held roll angles and the yaw rate they cause"),
    "fig13": FigureInfo(13, "fig13_yaw_steps.png", "yaw control through roll, four setpoints"),
    "fig14": FigureInfo(14, "fig14_roll_sine.png", "sinusoidal roll tracking (Eq. 12), free swimming"),
    "fig15": FigureInfo(15, "fig15_loops.png", "banked-turn loops around the tank"),
}
SUMMARY_KEYS = (
    "identified_k", "identified_a", "paper_k", "paper_a", "fit_percent", "designed_phase_margin_deg",
    "paper_phase_margin_deg", "estimator_convergence_s", "paper_estimator_convergence_s", "roll_step",
    "sine_rms_error_deg_pd", "sine_rms_error_deg_pd_ff", "yaw_rate_per_roll_slope", "loops_completed",
)

AOA_FIG1_DEG = (0, 10, 20, 30, 40, 50, 60, 70, 80, 90)
AOA_FIG2_DEG = (45, 60, 75, 90)
STEP_TARGETS_DEG = (0, 45, 90)
HELD_ROLL_DEG = (10, 20, 30, 40)
YAW_TARGETS_DEG = (45, -45, 90, -90)
PRESETS = ("neutral", "bottom_heavy")  # Fig. 10
CONVERGENCE_TOL_DEG = 2.0
COLD_START_ATTITUDE_DEG = (30.0, -20.0)


@dataclass(frozen=True)
class Durations:
    """Simulated seconds of each experiment (summary.json "durations_s")."""

    aoa_settle: float
    aoa_average: float
    sysid: float
    sysid_validation: float
    estimators: float
    roll_step: float
    held_roll: float
    yaw_try: float
    sine: float
    loops: float


# -- what each experiment returns ---------------------------------------------------------------------
@dataclass(frozen=True)
class AoaResult:
    """Fig. 1: steady forward speed and roll authority at one fin angle of attack."""

    aoa_deg: float
    speed_m_s: float
    k_f: float
    roll_inertia: float


@dataclass(frozen=True)
class SysidResult:
    """Fig. 3: the white-noise identification, the model's outputs and the 0.05 Hz validation sine."""

    k: float
    a: float
    fit_percent: float
    fit_on: str
    fit_estimation_percent: float
    offset: float
    fs: float
    n_samples: int
    u: np.ndarray
    p: np.ndarray
    model_p: np.ndarray
    t_v: np.ndarray
    u_v: np.ndarray
    p_v: np.ndarray
    model_p_v: np.ndarray
    roll_v: np.ndarray
    model_roll_v: np.ndarray
    sine_amp: float
    sine_freq: float
    duration_s: float


@dataclass(frozen=True)
class DesignResult:
    """Fig. 4: the PD designed on the identified plant, its Bode data (sim.design.bode_data) and the
    same PD's margin on the paper's plant."""

    design: PdDesign
    bode: Mapping[str, list[float]]
    pm_on_paper_plant_deg: float
    vehicle_default_kp: float
    vehicle_default_kd: float


@dataclass(frozen=True)
class Convergence:
    """Fig. 7 and the "first half second": the filter's error on a fish held still at a tilt, from a
    cold (level) start and with the start-up calibration; t is the time of the estimate after sample k."""

    true_roll_deg: float
    true_pitch_deg: float
    tol_deg: float
    fs: float
    t: np.ndarray
    cold_error_deg: np.ndarray
    cold_convergence_s: float
    calibrated_error_deg: np.ndarray
    calibrated_convergence_s: float


@dataclass(frozen=True)
class EstimatorsResult:
    """Fig. 7: one IMU record through the complementary filter, gyro-only and accel-only."""

    cols: Columns
    metrics: Mapping[str, float]  # sim.scenarios.estimator_compare's: {estimator}_{roll|pitch}_rms_deg, ...
    convergence: Convergence

    def rms_deg(self, estimator: str, angle: str) -> float:
        return self.metrics[f"{estimator}_{angle}_rms_deg"]

    def rms_table(self) -> dict[str, float]:
        return {k: v for k, v in self.metrics.items() if k.endswith("_rms_deg")}


@dataclass(frozen=True)
class RollStepMetrics:
    """sim.scenarios.roll_step's metrics (sim.metrics.step_metrics in degrees, plus the estimate's)."""

    final_error_deg: float
    overshoot_percent: float
    settling_s: float
    rise_s: float
    target_rad: float
    est_rms_error_deg: float
    max_deviation_deg: float | None = None  # a zero step (phi_ref = 0) only


@dataclass(frozen=True)
class RollRun:
    """Fig. 2, 10, 11, 12: one roll-hold run (sim.scenarios.roll_step) and the fins' k_f in it."""

    cols: Columns
    metrics: RollStepMetrics
    preset: str
    aoa_rad: float
    k_f: float


@dataclass(frozen=True)
class YawTryMetrics:
    target_deg: float
    final_error_deg: float  # on the IMU yaw the controller flies by
    true_final_error_deg: float  # on the true heading: adds the gyro's yaw drift
    within_5deg_after_s: float  # from the end of the calibration; inf if never for good
    max_abs_roll_deg: float
    max_abs_pitch_deg: float
    roll_sat_deg: float


@dataclass(frozen=True)
class SineMetrics:
    """sim.scenarios.roll_sine's metrics."""

    rms_error_deg: float
    max_error_deg: float
    amp_rad: float
    freq_hz: float
    ff: float


@dataclass(frozen=True)
class Run(Generic[M]):
    """One closed-loop run: its columns and what was measured on them."""

    cols: Columns
    metrics: M


YawTry = Run[YawTryMetrics]  # Fig. 13: one yaw setpoint from heading 0, reached by banking
SineRun = Run[SineMetrics]  # Fig. 14: tracking Eq. 12 while swimming freely


@dataclass(frozen=True)
class LoopsMetrics:
    """sim.scenarios.loops' metrics (judged on the truth, all three axes)."""

    loops_completed_free: float
    loops_completed: float
    contact_fraction: float
    depth_band_m: float
    depth_range_m: list[float]
    stayed_inside: bool
    min_clearance_m: float
    mean_speed_m_s: float
    depth_hold: bool
    trim_bank: bool
    tank_m: list[float]


@dataclass(frozen=True)
class LoopsRun:
    """Fig. 15: banked-turn loops around the tank."""

    cols: Columns
    metrics: LoopsMetrics
    tank: tuple[float, float]  # length, width (m)
    body_length: float


@dataclass(frozen=True)
class ExperimentResults:
    """Every experiment of the report, by figure; the dicts are keyed by the varied parameter (deg, or
    the preset's name) in the order of the constants above."""

    sysid: SysidResult
    design: DesignResult
    estimators: EstimatorsResult
    aoa: dict[int, AoaResult]  # Fig. 1, by fin angle of attack
    aoa_steps: dict[int, RollRun]  # Fig. 2, by fin angle of attack
    presets: dict[str, RollRun]  # Fig. 10, roll step to pi/4 by preset
    steps: dict[int, RollRun]  # Fig. 11, by roll target
    held: dict[int, RollRun]  # Fig. 12, by held roll
    yaw: dict[int, YawTry]  # Fig. 13, by yaw target
    sine_pd: SineRun  # Fig. 14
    sine_ff: SineRun
    loops: LoopsRun  # Fig. 15
    durations: Durations  # the simulated seconds they ran
    wall_s: dict[str, float]  # each job's wall time, by job name, as they finished


# -- the summary ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class YawRateFit:
    """Fig. 12: yaw rate of each held-roll run and the slope through the origin (deg/s per deg)."""

    roll_deg: list[float]
    yaw_rate_deg_s: list[float]
    slope: float
    t_from_s: float


@dataclass(frozen=True)
class StepSummary:
    """One roll step of Fig. 11 in summary.json "roll_step"."""

    overshoot_percent: float
    settling_s: float
    rise_s: float
    final_error_deg: float
    estimate_rms_error_deg: float


@dataclass(frozen=True)
class Summary:
    """The numbers of summary.json, ours beside the paper's. Dicts keyed by an int (deg) are written
    with the keys "<n>deg" ("phi_ref_<n>deg" for roll_step)."""

    identified_k: float
    identified_a: float
    paper_k: float
    paper_a: float
    fit_percent: float
    fit_on: str
    fit_estimation_percent: float
    designed_kp: float
    designed_kd: float
    designed_phase_margin_deg: float
    designed_crossover_rad_s: float
    designed_gain_margin_db: float
    phase_margin_on_paper_plant_deg: float
    vehicle_default_kp: float
    vehicle_default_kd: float
    paper_phase_margin_deg: float
    estimator_convergence_s: float
    estimator_convergence_calibrated_s: float
    paper_estimator_convergence_s: float
    estimator_rms_deg: dict[str, float]
    roll_step: dict[int, StepSummary]
    roll_step_neutral_45deg: RollStepMetrics
    roll_step_bottom_heavy_45deg: RollStepMetrics
    aoa_roll_step_settling_s: dict[int, float]
    aoa_speed_m_s: dict[int, float]
    sine_rms_error_deg_pd: float
    sine_rms_error_deg_pd_ff: float
    sine_max_error_deg_pd: float
    sine_max_error_deg_pd_ff: float
    yaw_rate_per_roll_slope: float
    yaw_rate_per_roll: YawRateFit
    yaw_steps: dict[int, YawTryMetrics]
    loops_completed: float
    loops_stayed_inside: bool
    loops_min_wall_clearance_m: float
    loops_mean_speed_m_s: float
    loops_duration_s: float
    quick: bool
    durations_s: Durations
    experiment_wall_s: dict[str, float]
    figures: dict[str, FigureInfo]

    def to_json(self) -> dict[str, object]:
        """summary.json's content (before build_report adds the figure paths, the table and wall_s)."""
        out = {f.name: _plain(getattr(self, f.name)) for f in fields(self)}
        out["roll_step"] = {f"phi_ref_{t}deg": _plain(m) for t, m in self.roll_step.items()}
        return out


def _plain(o: object) -> object:
    """JSON-ready: dataclasses as dicts (a field that is None, i.e. not measured, is left out), int keys
    as "<n>deg", tuples as lists, numpy numbers as Python's, non-finite floats as None."""
    if is_dataclass(o) and not isinstance(o, type):
        return {f.name: _plain(v) for f in fields(o) if (v := getattr(o, f.name)) is not None}
    if isinstance(o, Mapping):
        return {(f"{k}deg" if isinstance(k, int) else k): _plain(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_plain(v) for v in o]
    if isinstance(o, bool):
        return o
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, float | np.floating):
        return float(o) if math.isfinite(o) else None
    return o
