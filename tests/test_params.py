"""The parameter set reproduces the paper's identified plant (Eq. 11) and its sources add up."""

import math

from sim.params import PAPER_A, PAPER_K, bottom_heavy, neutral


def test_neutral_preset_reproduces_eq11_linear_plant():
    p = neutral()
    assert math.isclose(p.plant_k, PAPER_K, rel_tol=1e-9)
    assert math.isclose(p.roll_inertia, 2.133e-4, rel_tol=1e-3)
    assert math.isclose(p.volume, 2.772e-4, rel_tol=1e-9)
    assert math.isclose(p.k_f, 4.480e-3, rel_tol=1e-3)
    assert p.z_b == 0.0


def test_linear_plant_pole_when_damping_is_all_linear():
    p = neutral()
    if p.k_p_abs == 0.0:
        assert math.isclose(p.plant_a, PAPER_A, rel_tol=1e-9)
    assert p.k_p < 0.0 and p.k_p_abs <= 0.0


def test_bottom_heavy_natural_frequency_from_design():
    p = bottom_heavy()
    wn = math.sqrt(p.rho * p.volume * p.g * p.z_b / p.roll_inertia)
    assert 3.4 < wn < 3.8
