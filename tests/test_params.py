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


def test_presets_use_the_calibrated_roll_damping_split():
    from sim.params import PRESETS, linear_roll, roll_damping_split

    k_p, k_abs = roll_damping_split()
    assert k_p < 0.0 and k_abs < 0.0  # both dissipative, same sign (Eq. 4)
    for make in PRESETS.values():
        p = make()
        assert (p.k_p, p.k_p_abs) == (k_p, k_abs)
        lin = linear_roll(p)
        assert lin.k_p_abs == 0.0 and math.isclose(lin.plant_a, PAPER_A, rel_tol=1e-12)
    # the quadratic share takes over part of the damping the all-linear model puts in k_p
    assert -k_p < PAPER_A * neutral().roll_inertia


def test_trim_ballast_balances_the_mean_fin_lift():
    p = neutral()
    assert math.isclose((p.mass - p.rho * p.volume) * p.g, p.mean_fin_lift, rel_tol=1e-12)
    assert 0.0 < p.mean_fin_lift / (p.rho * p.volume * p.g) < 0.02  # a small trim, under 2 % of weight


def test_tail_surfaces_beat_the_munk_moments():
    """Straight swimming is stable only if the passive surfaces out-moment the Munk terms."""
    p = neutral()
    f = p.fins
    caudal = 0.5 * p.rho * f.caudal_area * f.caudal_lift_slope * abs(f.caudal_x)
    keel = 0.5 * p.rho * p.keel_area * p.keel_lift_slope * abs(p.keel_x)
    assert caudal > p.m22 - p.m11 > 0.0
    assert keel > p.m33 - p.m11 > 0.0
