"""The parameter set reproduces the paper's identified plant (Eq. 11) and its sources add up."""

import math
from dataclasses import replace

from sim.params import (
    CAL_K_F,
    PAPER_A,
    PAPER_K,
    TankParams,
    bottom_heavy,
    linear_roll,
    neutral,
    trim_ballast,
)


def test_neutral_preset_is_near_the_eq11_plant_and_its_linear_twin_is_exact():
    p = neutral()
    assert math.isclose(p.roll_inertia, 2.133e-4, rel_tol=1e-3)
    assert math.isclose(p.volume, 2.772e-4, rel_tol=1e-9)
    assert p.z_b == 0.0
    # the fish's finbeat-averaged k_f / J is calibrated (roll_damping_split): a few % above 21.001,
    # because identifying the flapping fish returns ~3 % less
    assert math.isclose(p.k_f, CAL_K_F, rel_tol=1e-9)
    assert 1.0 < p.plant_k / PAPER_K < 1.06
    lin = linear_roll(p)
    assert math.isclose(lin.plant_k, PAPER_K, rel_tol=1e-9) and math.isclose(lin.plant_a, PAPER_A, rel_tol=1e-12)
    assert math.isclose(lin.k_f, 4.480e-3, rel_tol=1e-3)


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
    from sim.params import PRESETS, roll_damping_split

    k_p, k_abs = roll_damping_split()
    assert k_p < 0.0 and k_abs < 0.0  # both dissipative, same sign (Eq. 4)
    for make in PRESETS.values():
        p = make()
        assert (p.k_p, p.k_p_abs) == (k_p, k_abs)
        assert p.k_f == neutral().k_f
        lin = linear_roll(p)
        assert lin.k_p_abs == 0.0 and math.isclose(lin.plant_a, PAPER_A, rel_tol=1e-12)
    # the quadratic share takes over part of the damping: the linear pole alone is below the identified one
    assert -k_p / neutral().roll_inertia < PAPER_A


def test_trim_ballast_is_stored_hardware_sized_at_the_nominal_fins():
    p = neutral()
    assert p.ballast_mass > 0.0
    assert math.isclose(p.ballast_mass * p.g, p.mean_fin_lift, rel_tol=1e-12)
    assert math.isclose(p.mass, p.rho * p.volume + p.ballast_mass, rel_tol=1e-15)
    assert 0.0 < p.mean_fin_lift / (p.rho * p.volume * p.g) < 0.02  # a small trim, under 2 % of weight
    assert p.ballast_x == p.fins.x_cp > 0.0  # under the pectoral fins, ahead of the CG
    # changing the fins does not change the mass (it did when the ballast was derived from the fins)
    for change in ({"aoa": math.pi / 4}, {"freq_hz": 4.5}, {"aoa": math.pi / 2}):
        q = replace(p, fins=replace(p.fins, **change))
        assert q.mass == p.mass and not math.isclose(q.mean_fin_lift, p.mean_fin_lift, rel_tol=1e-3)
        assert math.isclose(trim_ballast(q).ballast_mass * q.g, q.mean_fin_lift, rel_tol=1e-12)


def test_default_tank_is_two_by_one_by_one_metre():
    t = TankParams()
    assert (t.length, t.width, t.depth) == (2.0, 1.0, 1.0)
    assert neutral().tank == t


def test_tail_surfaces_beat_the_munk_moments():
    """Straight swimming is stable only if the passive surfaces out-moment the Munk terms."""
    p = neutral()
    f = p.fins
    caudal = 0.5 * p.rho * f.caudal_area * f.caudal_lift_slope * abs(f.caudal_x)
    keel = 0.5 * p.rho * p.keel_area * p.keel_lift_slope * abs(p.keel_x)
    assert caudal > p.m22 - p.m11 > 0.0
    assert keel > 1.1 * (p.m33 - p.m11) > 0.0
