"""The paper report's numbers: ours beside the paper's, as summary.json, the table and summary.md.

Why apart from the experiments: the same Summary feeds summary.json, summary.md and the dashboard's
Analysis tab (the table rows), and it is computed from the typed results alone. The paper's values
are those of Eq. 11 (k, a), §III (45 deg of phase margin) and Fig. 7 (the "first half second"); the
rest of the paper gives plots (Fig. 10-15), which the table says.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict

import numpy as np

from groundstation.report.results import (
    COLD_START_ATTITUDE_DEG,
    CONVERGENCE_TOL_DEG,
    FIGURES,
    PAPER,
    Columns,
    ExperimentResults,
    StepSummary,
    Summary,
    YawRateFit,
)


def _finite(x: float | None) -> float | None:
    return float(x) if x is not None and math.isfinite(float(x)) else None


def yaw_rate_fit(held: Sequence[Columns], t_from: float = 5.0) -> YawRateFit:
    """Fig. 12: yaw rate of each held-roll run (line fitted to unwrapped yaw after t_from) and the slope
    through the origin of yaw rate against roll (deg/s per deg)."""
    rolls, rates = [], []
    for c in held:
        sel = c["t"] >= t_from
        rates.append(float(np.polyfit(c["t"][sel], np.degrees(np.unwrap(c["true_yaw"][sel])), 1)[0]))
        rolls.append(math.degrees(float(np.mean(c["true_roll"][sel]))))
    r, w = np.asarray(rolls), np.asarray(rates)
    return YawRateFit(roll_deg=rolls, yaw_rate_deg_s=rates, slope=float(r @ w / (r @ r)), t_from_s=t_from)


def summarise(results: ExperimentResults, quick: bool) -> Summary:
    """The numbers of summary.json: ours beside the paper's."""
    sy, de, des = results.sysid, results.design, results.design.design
    conv = results.estimators.convergence
    held = yaw_rate_fit([run.cols for run in results.held.values()])
    steps = {t: StepSummary(overshoot_percent=run.metrics.overshoot_percent, settling_s=run.metrics.settling_s,
                            rise_s=run.metrics.rise_s, final_error_deg=run.metrics.final_error_deg,
                            estimate_rms_error_deg=run.metrics.est_rms_error_deg)
             for t, run in results.steps.items()}
    loops_m = results.loops.metrics
    return Summary(
        identified_k=sy.k, identified_a=sy.a, paper_k=PAPER.k, paper_a=PAPER.a,
        fit_percent=sy.fit_percent, fit_on=sy.fit_on, fit_estimation_percent=sy.fit_estimation_percent,
        designed_kp=des.kp, designed_kd=des.kd, designed_phase_margin_deg=des.phase_margin_deg,
        designed_crossover_rad_s=des.crossover_rad_s, designed_gain_margin_db=des.gain_margin_db,
        phase_margin_on_paper_plant_deg=de.pm_on_paper_plant_deg,
        vehicle_default_kp=de.vehicle_default_kp, vehicle_default_kd=de.vehicle_default_kd,
        paper_phase_margin_deg=PAPER.phase_margin_deg,
        estimator_convergence_s=conv.cold_convergence_s,
        estimator_convergence_calibrated_s=conv.calibrated_convergence_s,
        paper_estimator_convergence_s=PAPER.estimator_convergence_s,
        estimator_rms_deg=results.estimators.rms_table(),
        roll_step=steps,
        roll_step_neutral_45deg=results.presets["neutral"].metrics,
        roll_step_bottom_heavy_45deg=results.presets["bottom_heavy"].metrics,
        aoa_roll_step_settling_s={a: run.metrics.settling_s for a, run in results.aoa_steps.items()},
        aoa_speed_m_s={a: r.speed_m_s for a, r in results.aoa.items()},
        sine_rms_error_deg_pd=results.sine_pd.metrics.rms_error_deg,
        sine_rms_error_deg_pd_ff=results.sine_ff.metrics.rms_error_deg,
        sine_max_error_deg_pd=results.sine_pd.metrics.max_error_deg,
        sine_max_error_deg_pd_ff=results.sine_ff.metrics.max_error_deg,
        yaw_rate_per_roll_slope=held.slope,
        yaw_rate_per_roll=held,
        yaw_steps={t: run.metrics for t, run in results.yaw.items()},
        loops_completed=loops_m.loops_completed,
        loops_stayed_inside=bool(loops_m.stayed_inside),
        loops_min_wall_clearance_m=loops_m.min_clearance_m,
        loops_mean_speed_m_s=loops_m.mean_speed_m_s,
        loops_duration_s=float(results.loops.cols["t"][-1]),
        quick=quick,
        durations_s=results.durations,
        experiment_wall_s={k: round(v, 3) for k, v in results.wall_s.items()},
        figures=dict(FIGURES),
    )


def _fmt(x: object, nd: int = 3, unit: str = "") -> str:
    """A number for the table; None (a time that never came, e.g. never settled) reads "never"."""
    if x is None:
        return "never"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.{nd}g}{unit}"
    return f"{x}{unit}"


def _never(x: float, nd: int = 3, unit: str = "") -> str:
    """_fmt of a number that reads "never" when it is not finite (settling, convergence, reach times)."""
    return _fmt(_finite(x), nd, unit)


def summary_table(s: Summary) -> list[tuple[str, str, str, str]]:
    """Rows (quantity, paper, ours, note) of summary.md; the dashboard shows the same table."""
    rows = [
        ("G(s) gain k (Eq. 11)", _fmt(s.paper_k, 5), _fmt(s.identified_k, 5),
         f"output-error fit on {s.durations_s.sysid:.0f} s of white noise u ~ N(0, 0.3), holder (Fig. 3)"),
        ("G(s) pole a (Eq. 11)", _fmt(s.paper_a, 4), _fmt(s.identified_a, 4), "same identification"),
        ("model fit (%)", "\"good agreement\"", _fmt(s.fit_percent, 3),
         f"NRMSE fit on the {s.fit_on} record (0.05 Hz sine)"),
        ("designed phase margin (deg)", _fmt(s.paper_phase_margin_deg), _fmt(s.designed_phase_margin_deg, 4),
         f"PD on our identified plant: Kp {s.designed_kp:.3f}, Kd {s.designed_kd:.4f}, "
         f"crossover {s.designed_crossover_rad_s:.2f} rad/s (Fig. 4)"),
        ("same PD on the paper's plant: phase margin (deg)", "45",
         _fmt(s.phase_margin_on_paper_plant_deg, 4), ""),
        ("estimator convergence (s)", "within \"the first half second\"", _never(s.estimator_convergence_s),
         f"cold start, fish held at roll {COLD_START_ATTITUDE_DEG[0]:g} / pitch {COLD_START_ATTITUDE_DEG[1]:g} "
         f"deg, error < {CONVERGENCE_TOL_DEG:g} deg; "
         f"with the start-up calibration {_never(s.estimator_convergence_calibrated_s, unit=' s')}"),
    ]
    for deg, m in s.roll_step.items():
        rows.append((f"roll step to {deg} deg: overshoot / settling (2 %) / final error", "plot (Fig. 11)",
                     f"{_never(m.overshoot_percent, unit=' %')} / {_never(m.settling_s, unit=' s')} / "
                     f"{_never(m.final_error_deg, unit=' deg')}",
                     "holder, PD with the designed gains"))
    rows += [
        ("bottom-heavy roll step to 45 deg: final error (deg)", "plot (Fig. 10)",
         _never(s.roll_step_bottom_heavy_45deg.final_error_deg),
         "PD only: the restoring torque leaves a steady error"),
        ("sine tracking RMS error, PD (deg)", "plot (Fig. 14)", _fmt(s.sine_rms_error_deg_pd),
         "Eq. 12, pi/2 sin(2 pi 0.2 t), free swimming, after the first period"),
        ("sine tracking RMS error, PD + feedforward (deg)", "-", _fmt(s.sine_rms_error_deg_pd_ff),
         "ROLL_FF = 1"),
        ("yaw rate per degree of roll (deg/s per deg)", "linear (Fig. 12)", _fmt(s.yaw_rate_per_roll_slope),
         "held roll " + ", ".join(f"{r:.0f}" for r in s.yaw_rate_per_roll.roll_deg) + " deg, on the holder"),
    ]
    for deg, y in s.yaw_steps.items():
        rows.append((f"yaw step to {deg} deg: final error (deg) / within 5 deg after (s)",
                     "plot (Fig. 13)", f"{_never(y.final_error_deg)} / {_never(y.within_5deg_after_s)}",
                     f"holder, roll saturated at {_never(y.roll_sat_deg)} deg; IMU yaw (true heading "
                     f"{_never(y.true_final_error_deg)} deg off: gyro drift)"))
    rows.append(("loops completed", "\"several loops\" (Fig. 15)", _fmt(s.loops_completed),
                 f"{s.loops_duration_s:.0f} s in the 2 m x 1 m tank; stayed clear of the walls: "
                 f"{_fmt(s.loops_stayed_inside)} "
                 f"(min clearance {s.loops_min_wall_clearance_m * 100:.1f} cm)"))
    return rows


def summary_markdown(s: Summary, table: Sequence[Sequence[str]], choices: Sequence[str]) -> str:
    """summary.md: the table, then how the experiments were run (`choices`, from the experiments)."""
    lines = ["# Paper report: Barbera, Pi, Deng, attitude control of a pectoral-fin robotic fish", "",
             f"Simulated ({'quick run' if s.quick else 'full run'}). Figures: "
             + ", ".join(f"[Fig. {v.paper_figure}]({v.file})" for v in s.figures.values()), "",
             "| quantity | paper | ours | note |", "|---|---|---|---|"]
    for row in table:
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in row) + " |")
    lines += ["", "## How the experiments were run", ""]
    lines += list(choices)
    runs = ", ".join(f"{k} {v:g}" for k, v in asdict(s.durations_s).items())
    lines += ["", f"Simulated durations (s): {runs}", ""]
    return "\n".join(lines)
