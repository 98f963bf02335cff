"""The paper report's Monte Carlo statistics: the 95 % t-interval of the mean, the envelope band, and how a
Stat is flattened into summary.json's <name>_mean / <name>_ci95 keys."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
import pytest
from scipy import stats as sps

from groundstation.offline.report.stats import MIN_INTERVAL_N, Stat, band, ci95_keys, flatten_stat, fraction, t_interval
from groundstation.offline.report.summary_types import plain


def test_t_interval_is_students_interval_of_the_mean() -> None:
    x = np.array([1.2, 0.7, 2.9, 1.8, 1.1, 2.2])
    s = t_interval(x)
    lo, hi = sps.t.interval(0.95, len(x) - 1, loc=np.mean(x), scale=sps.sem(x))
    assert (s.mean, s.lo, s.hi) == pytest.approx((np.mean(x), lo, hi), rel=1e-12)
    assert s.sd == pytest.approx(np.std(x, ddof=1), rel=1e-12)
    assert s.half_width == pytest.approx(hi - np.mean(x), rel=1e-12)
    assert (s.n, s.n_finite, s.never) == (6, 6, 0)
    assert s.values == tuple(x)


def test_the_interval_covers_the_true_mean_95_percent_of_the_time_with_five_seeds() -> None:
    """With N = 5 a normal-quantile interval (1.96 s / sqrt(N)) would cover only ~88 %: t is needed."""
    rng = np.random.default_rng(1)
    trials = 4000
    hits = sum(1 for _ in range(trials) if (s := t_interval(rng.normal(3.0, 2.0, 5))).lo <= 3.0 <= s.hi)
    assert 0.935 <= hits / trials <= 0.965


def test_non_finite_values_are_left_out_and_counted() -> None:
    s = t_interval([1.0, math.inf, 3.0, math.nan, 2.0])
    assert (s.mean, s.n, s.n_finite, s.never) == (2.0, 5, 3, 2)
    assert s.lo == pytest.approx(2.0 - sps.t.ppf(0.975, 2) * 1.0 / math.sqrt(3.0))
    none = t_interval([math.inf, math.inf])
    assert math.isnan(none.mean) and none.n_finite == 0
    one = t_interval([4.0])
    assert one.mean == 4.0 and math.isnan(one.lo) and math.isnan(one.hi)


def test_no_interval_from_fewer_than_three_values() -> None:
    """Two seeds would give mean +- 12.7 standard errors (t_{0.975, 1}): a number that says nothing."""
    assert MIN_INTERVAL_N == 3
    two = t_interval([8.0, 9.4, math.inf, math.inf, math.inf])
    assert two.mean == pytest.approx(8.7) and (two.n, two.n_finite) == (5, 2)
    assert math.isnan(two.lo) and math.isnan(two.hi) and not two.has_interval
    assert two.sd == pytest.approx(np.std([8.0, 9.4], ddof=1))  # the spread is still known
    assert flatten_stat("x", two)["x_ci95"] == [None, None]
    assert t_interval([1.0, 2.0, 4.0]).has_interval


def test_fraction_is_the_share_of_seeds_with_yes() -> None:
    s = fraction([True, False, True, True])
    assert s.mean == 0.75 and s.n == 4


def test_a_stat_is_flattened_into_mean_ci95_sd_n_and_per_seed() -> None:
    s = t_interval([1.0, 2.0, 1.5, math.inf])
    flat = flatten_stat("settling_s", s)
    assert set(flat) == {"settling_s_mean", "settling_s_ci95", "settling_s_sd", "settling_s_n",
                         "settling_s_per_seed"}
    assert flat["settling_s_mean"] == 1.5
    assert flat["settling_s_ci95"] == [s.lo, s.hi]
    assert flat["settling_s_per_seed"] == [1.0, 2.0, 1.5, None]  # inf is null in JSON
    assert flat["settling_s_n"] == 4
    json.dumps(flat, allow_nan=False)


@dataclass(frozen=True)
class _Inner:
    overshoot_percent: Stat
    note: str
    skipped: Stat | None = None


@dataclass(frozen=True)
class _Outer:
    k: Stat
    steps: dict[int, _Inner]
    by_name: dict[str, Stat]
    plain_number: float


def test_plain_flattens_stats_wherever_they_sit_and_names_int_keys_in_degrees() -> None:
    a, b = t_interval([1.0, 3.0, 2.0]), t_interval([10.0, 20.0, 30.0])
    doc = plain(_Outer(k=a, steps={45: _Inner(b, "x")}, by_name={"vqf_roll_rms_deg": a}, plain_number=math.inf))
    assert isinstance(doc, dict)
    assert doc["k_mean"] == 2.0 and doc["k_ci95"] == [a.lo, a.hi]
    assert doc["steps"]["45deg"]["overshoot_percent_mean"] == 20.0
    assert "skipped_mean" not in doc["steps"]["45deg"] and doc["steps"]["45deg"]["note"] == "x"
    assert doc["by_name"]["vqf_roll_rms_deg_ci95"] == [a.lo, a.hi]
    assert doc["plain_number"] is None
    assert sorted(ci95_keys(doc)) == ["by_name.vqf_roll_rms_deg_ci95", "k_ci95", "steps.45deg.overshoot_percent_ci95"]
    json.dumps(doc, allow_nan=False)


def test_band_is_the_mean_and_the_5_95_percentile_envelope_of_the_runs() -> None:
    rng = np.random.default_rng(2)
    t = np.linspace(0.0, 1.0, 50)
    runs = [np.sin(t) + rng.normal(0.0, 0.1, t.size) for _ in range(20)]
    runs[3] = runs[3][:40]  # a shorter run: every run is cut to it
    b = band(t, runs)
    stack = np.vstack([r[:40] for r in runs])
    assert b.n == 20 and b.t.size == 40
    np.testing.assert_allclose(b.mean, stack.mean(axis=0))
    np.testing.assert_allclose(b.lo, np.percentile(stack, 5.0, axis=0))
    np.testing.assert_allclose(b.hi, np.percentile(stack, 95.0, axis=0))
    assert np.all(b.lo <= b.mean) and np.all(b.mean <= b.hi)
    with pytest.raises(ValueError):
        band(t, [])
