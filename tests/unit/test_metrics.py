"""sim/metrics.py: the one step-metrics implementation (design, scenarios and the paper report use it),
against closed-form first- and second-order responses, and its edge cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.design import step_metrics as design_step_metrics
from sim.metrics import settling_time, step_metrics, step_metrics_deg


def _second_order(t: np.ndarray, zeta: float, wn: float) -> np.ndarray:
    wd = wn * math.sqrt(1 - zeta**2)
    return 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))


def test_step_metrics_on_first_order() -> None:
    t = np.linspace(0.0, 20.0, 200001)
    y = 2.0 * (1.0 - np.exp(-t / 0.5))
    m = step_metrics(t, y, 2.0)
    assert m.overshoot_percent == 0.0
    assert m.settling_s == pytest.approx(0.5 * math.log(50.0), abs=1e-3)
    assert m.rise_s == pytest.approx(0.5 * math.log(9.0), abs=1e-3)
    assert math.isinf(step_metrics(t[:100], y[:100], 2.0).settling_s)  # still outside the band at the end


def test_step_metrics_on_a_known_second_order_response() -> None:
    t = np.linspace(0.0, 10.0, 5001)
    zeta, wn = 0.5, 4.0
    m = step_metrics(t, _second_order(t, zeta, wn), 1.0, 0.0)
    assert m.overshoot_percent == pytest.approx(100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)), rel=1e-2)
    assert 1.5 < m.settling_s < 2.2
    assert not m.zero_step and m.final_error < 1e-3


def test_a_late_step_is_measured_from_t0_and_from_the_value_there() -> None:
    t = np.linspace(0.0, 12.0, 6001)
    y0 = 0.3
    y = np.where(t < 2.0, y0, y0 + (1.0 - y0) * _second_order(np.maximum(t - 2.0, 0.0), 0.5, 4.0))
    late = step_metrics(t, y, 1.0, 2.0)
    sel = t >= 2.0
    assert late == step_metrics(t[sel] - 2.0, y[sel], 1.0, initial=float(y[sel][0]))
    assert late.overshoot_percent == pytest.approx(100 * math.exp(-0.5 * math.pi / math.sqrt(0.75)), rel=1e-2)
    assert 1.5 < late.settling_s < 2.2


def test_a_zero_step_reports_how_far_the_record_strayed() -> None:
    t = np.linspace(0.0, 5.0, 251)
    y = 0.1 * np.exp(-t) * np.sin(3 * t)
    m = step_metrics(t, y, 0.0)
    assert m.zero_step and (m.overshoot_percent, m.settling_s, m.rise_s) == (0.0, 0.0, 0.0)
    assert m.max_deviation == pytest.approx(float(np.max(np.abs(y))))
    d = step_metrics_deg(t, y, 0.0, 0.0)
    assert list(d) == ["final_error_deg", "overshoot_percent", "settling_s", "rise_s", "max_deviation_deg"]
    assert d["max_deviation_deg"] == pytest.approx(math.degrees(m.max_deviation))


def test_the_roll_step_dict_is_in_degrees() -> None:
    t = np.linspace(0.0, 8.0, 401)
    target = math.pi / 2
    y = target * _second_order(t, 0.6, 3.0) + 0.01
    d = step_metrics_deg(t, y, target, 0.0)
    m = step_metrics(t, y, target, 0.0)
    assert list(d) == ["final_error_deg", "overshoot_percent", "settling_s", "rise_s"]
    assert d["final_error_deg"] == pytest.approx(math.degrees(m.final_error))
    assert (d["overshoot_percent"], d["settling_s"], d["rise_s"]) == (m.overshoot_percent, m.settling_s, m.rise_s)


def test_the_design_tuple_is_the_same_measurement() -> None:
    t = np.linspace(0.0, 10.0, 2001)
    y = _second_order(t, 0.4, 2.0)
    m = step_metrics(t, y)
    assert design_step_metrics(t, y) == (m.overshoot_percent, m.settling_s, m.rise_s)
    with pytest.raises(ValueError):
        design_step_metrics(t, y, final=0.0)


def test_settling_time_is_the_first_sample_after_the_last_one_outside() -> None:
    t = np.arange(6) * 0.5
    assert settling_time(t, [True, True, False, True, False, False]) == 2.0
    assert math.isinf(settling_time(t, [False] * 5 + [True]))
    assert settling_time(t, [False] * 6) == 0.0
    assert settling_time(t, [False] * 6, never=-1.0) == -1.0
