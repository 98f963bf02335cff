"""The paper report's one-line verdicts follow their rules (groundstation.report.verdicts), from the numbers."""

from __future__ import annotations

import math

from groundstation.report import verdicts as v
from groundstation.report.results import LoopsSummary, RobustRow, YawStepSummary
from groundstation.report.stats import fraction, t_interval


def test_a_paper_value_inside_our_interval_or_close_agrees() -> None:
    assert v.close_to(t_interval([20.9, 21.1, 21.0]), 21.001).startswith("agrees")
    assert v.close_to(t_interval([24.0, 24.1, 23.9]), 21.001).startswith("differs by +14")


def test_a_limit_is_judged_on_the_intervals_upper_end_and_nevers_are_said() -> None:
    assert v.below(t_interval([0.2, 0.3, 0.25]), 0.5, "within") == "within"
    assert v.below(t_interval([0.2, 0.9, 0.25]), 0.5, "within").startswith("not within")
    assert "1 never" in v.below(t_interval([0.2, math.inf, 0.25]), 0.5, "within")


def _loops(free: list[float], contact: list[float], zmin: list[float], zmax: list[float]) -> LoopsSummary:
    return LoopsSummary(loops_completed_free=t_interval(free), loops_completed=t_interval(free),
                        contact_fraction=t_interval(contact),
                        depth_band_m=t_interval(b - a for a, b in zip(zmin, zmax, strict=True)),
                        depth_min_m=t_interval(zmin), depth_max_m=t_interval(zmax),
                        stayed_inside=fraction(c == 0.0 for c in contact), min_clearance_m=t_interval([0.1] * 3),
                        mean_speed_m_s=t_interval([0.08] * 3), depth_hold=True, trim_bank=True)


def test_loops_are_several_and_in_the_plane_only_on_the_truths_terms() -> None:
    good = _loops([11.5, 11.4, 11.6], [0.0, 0.0, 0.0], [0.29, 0.29, 0.29], [0.30, 0.30, 0.31])
    assert v.loops(good).startswith("several loops flown free, in the plane")
    surfaced = _loops([9.0, 9.3, 9.1], [0.14, 0.15, 0.13], [0.06, 0.06, 0.06], [0.30, 0.30, 0.30])
    assert "not in the plane" in v.loops(surfaced)
    assert v.loops(_loops([2.0, 2.1, 2.0], [0.0] * 3, [0.3] * 3, [0.3] * 3)).startswith("only 2.0 loops")


def test_a_heading_is_judged_on_the_truth() -> None:
    y = YawStepSummary(true_final_error_deg=t_interval([14.0, 28.0, 6.0]), final_error_deg=t_interval([0.1, 0.2, 0.1]),
                       true_within_5deg_after_s=t_interval([math.inf] * 3), within_5deg_after_s=t_interval([3.0] * 3),
                       max_abs_roll_deg=t_interval([60.0] * 3), roll_sat_deg=60.0)
    text = v.heading(y)
    assert text.startswith("reaches its IMU heading; the true heading ends 16 deg off") and "up to 28" in text


def test_proportional_coupling_is_checked_against_the_line() -> None:
    slope = t_interval([0.61, 0.61])
    assert "proportional" in v.coupling(slope, {10: t_interval([6.0, 6.2]), 40: t_interval([24.3, 24.5])})
    assert "not in proportion" in v.coupling(slope, {10: t_interval([8.0, 8.0]), 40: t_interval([24.4, 24.4])})


def _robust(relative: float, overshoot: list[float], predicted_overshoot: float, pm: float) -> RobustRow:
    return RobustRow(option="opt", value=relative, relative=relative, step_overshoot_percent=t_interval(overshoot),
                     step_settling_s=t_interval([2.0, 2.1, 2.2]), step_final_error_deg=t_interval([0.5, 0.4, 0.6]),
                     sine_rms_error_deg=t_interval([25.0] * 3), sine_contact_fraction=t_interval([0.0] * 3),
                     predicted_phase_margin_deg=pm, predicted_overshoot_percent=predicted_overshoot,
                     predicted_settling_s=2.0, predicted_final_error_deg=0.0, predicted_sine_rms_error_deg=25.0)


def test_robustness_says_whether_the_linear_model_saw_the_trend_or_there_is_none() -> None:
    nominal = _robust(1.0, [19.0, 20.0, 21.0], 15.0, 45.0)
    follows = [_robust(0.7, [11.0, 12.0, 13.0], 7.0, 50.0), _robust(1.3, [24.0, 25.0, 26.0], 22.0, 41.0)]
    assert v.robust(nominal, follows) == ("stable and settles; PM 41-50 deg; the linear model predicts the "
                                          "overshoot trend")
    opposite = [_robust(0.7, [11.0, 12.0, 13.0], 22.0, 50.0), _robust(1.3, [24.0, 25.0, 26.0], 7.0, 41.0)]
    assert v.robust(nominal, opposite).endswith("the linear model misses the overshoot trend")
    flat = [_robust(0.7, [19.0, 20.0, 21.0], 15.0, 45.0), _robust(1.3, [19.1, 20.1, 21.1], 15.0, 45.0)]
    assert v.robust(nominal, flat).endswith("the roll loop does not depend on it (flown and linear)")
