"""The paper report writes what its run shows: numbers to the digits their interval supports, no interval
from fewer than three seeds, the durations the run flew, labels that say what was varied."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.offline.report import text
from groundstation.offline.report.results import LoopsMetrics, LoopsRun
from groundstation.offline.report.robustness import change_label, change_text, span_text
from groundstation.offline.report.stats import t_interval
from groundstation.offline.report.summary import sine_lag_deg
from groundstation.offline.report.trials import choices, durations


def test_a_mean_has_the_digits_its_interval_supports() -> None:
    assert text.mean_pm(21.027, 0.12) == "21.03 ± 0.12"
    assert text.mean_pm(95.01, 0.48) == "95.0 ± 0.5"  # 0.48: leading digits >= 355, one digit
    assert text.mean_pm(0.61049, 0.0007) == "0.6105 ± 0.0007"
    assert text.mean_pm(2.064, 0.13, unit=" s") == "2.06 ± 0.13 s"
    assert text.mean_pm(1.0, 0.96) == "1.0 ± 1.0"  # 0.96 rounds up a decade: two digits
    assert text.mean_pm(123.4, 230.0) == "120 ± 230"
    assert text.mean_pm(-0.0004, 0.02) == "0.000 ± 0.020"  # no "-0.000"
    assert text.mean_pm(4.0, math.nan, 3, " s") == "4 s"


def test_a_plain_number_is_never_in_scientific_notation() -> None:
    assert text.plain(4.39e-06) == "0.00000439" and "e" not in text.plain(2.06e-3)
    assert text.plain(15.49) == "15.5" and text.plain(2.0) == "2" and text.plain(math.inf) == "never"


def test_no_interval_from_two_seeds_says_n_too_small_and_how_many_gave_a_value() -> None:
    """A t-interval from two seeds ("8.71 +- 67 (3 of 5 never)") would mislead: the text says n is too small."""
    two = t_interval([3.44, 13.98, math.inf, math.inf, math.inf])
    assert text.stat(two, unit=" s") == "8.71 s (n too small: 2 of 5 seeds gave a value)"
    assert "±" not in text.stat(two)
    assert text.stat(t_interval([21.02, 21.03]), 5) == "21.025 (n = 2 too small)"  # --seeds 2: every seed gave one
    assert text.stat(t_interval([0.255, 0.295, 0.315, math.inf, 0.24])) == "0.28 ± 0.06 (1 of 5 never)"
    assert text.stat(t_interval([math.inf] * 5)) == "never (all 5 seeds)"
    assert text.stat(t_interval([0.0] * 5), 2, " %", 100.0) == "0 % (all 5 seeds)"  # not "0 ± 0 %"
    assert text.stat(t_interval([0.0] * 10), 2, " %", 100.0, "run") == "0 % (all 10 runs)"  # pooled PD + FF


def test_a_range_of_two_means_reads_as_a_range_with_one_half_width() -> None:
    """Two means read as one range with one half-width, never as "depth 0.3 +- 0.0012-0.3 +- 0.001 m"."""
    lo = t_interval([0.2962, 0.2950, 0.2975, 0.2960, 0.2965])
    hi = t_interval([0.3016, 0.3010, 0.3020, 0.3015, 0.3019])
    assert text.value_range(lo, hi, unit=" m") == "0.2962-0.3016 m (± 0.0011)"
    assert text.value_range(lo, hi, unit=" cm", scale=100.0) == "29.62-30.16 cm (± 0.11)"
    neg = t_interval([-2.0, -2.1, -1.9])
    assert text.value_range(neg, hi, unit=" m").startswith("-2.00 to 0.30 m")


def test_robustness_labels_say_what_was_varied() -> None:
    """z_b is moved by an absolute offset (+-0.3 mm), the other options by a factor."""
    assert change_text("zb", 0.7) == "-0.3 mm" and change_text("zb", 1.3) == "+0.3 mm"
    assert change_label("zb", 1.3) == "z_b +0.3 mm"
    assert change_label("kf_scale", 0.7) == "k_f ×0.7" and change_text("delay_scale", 1.3) == "×1.3"
    assert change_text("nominal", 1.0) == "nominal"
    assert span_text("zb") == "± 0.3 mm" and span_text("kp_scale") == "± 30 %"


def test_the_methods_text_gives_the_durations_the_run_flew() -> None:
    """A quick run's methods give the 20 s and 45 s it flew, not the full run's 60 s and 240 s."""
    quick = "\n".join(choices(durations(True), 5, True))
    assert "for 20 s on the holder" in quick and "the loops mode for 45 s" in quick
    assert "60 s" not in quick and "240 s" not in quick and "over 5 seeds (quick run" in quick
    full = "\n".join(choices(durations(False), 20, False))
    assert "for 60 s on the holder" in full and "the loops mode for 240 s" in full and "full run" in full
    assert "{" not in quick + full  # every placeholder filled


def test_the_most_loops_a_run_allows_is_its_ramp_over_the_time_flown() -> None:
    m = LoopsMetrics(loops_completed_free=2.0, loops_completed=2.0, contact_fraction=0.0, depth_band_m=0.01,
                     depth_range_m=[0.29, 0.30], stayed_inside=True, min_clearance_m=0.1, mean_speed_m_s=0.08,
                     depth_hold=True, trim_bank=True, tank_m=[2.0, 1.0, 1.0])
    run = LoopsRun(cols={}, metrics=m, tank=(2.0, 1.0, 1.0), body_length=0.2, loop_rate_rad_s=-0.3, flying_s=44.0)
    assert run.max_loops == pytest.approx(0.3 * 44.0 / (2 * math.pi))  # 2.10, either way round


def test_the_sine_lag_is_the_fitted_phase_of_the_roll_behind_the_reference() -> None:
    t = np.arange(0.0, 20.0, 0.02)
    w = 2 * math.pi * 0.2
    cols = {"t": t, "roll_ref": np.sin(w * t), "true_roll": 0.7 * np.sin(w * t - math.radians(23.0)) + 0.01}
    assert sine_lag_deg(cols, 0.2, 6.0) == pytest.approx(23.0, abs=1e-6)
