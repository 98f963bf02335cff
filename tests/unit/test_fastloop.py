"""The compiled vehicle loop (sim._fastloop) against the readable one (VehicleConfig(backend="reference")):
the same seed and the same live commands give the same trajectory, estimate, control and IMU record, to the
bit, in every mode and through every command a ground station or the simulator's panel sends."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict

import numpy as np
import pytest

from sim.control import GAIN_FIELDS, ControlGains, Controller, Setpoint
from sim.params import free_swimming, neutral
from sim.vehicle import Vehicle, VehicleConfig

Command = Callable[[Vehicle], object]


def _pair(params_fn: Callable[[], object] = neutral, **cfg: object) -> tuple[Vehicle, Vehicle]:
    fast = Vehicle(params_fn(), VehicleConfig(**cfg))  # type: ignore[arg-type]
    ref = Vehicle(params_fn(), VehicleConfig(backend="reference", **cfg))  # type: ignore[arg-type]
    assert fast.compiled and not ref.compiled
    return fast, ref


def _same(a: Vehicle, b: Vehicle, where: str) -> None:
    sa, sb = asdict(a.snapshot()), asdict(b.snapshot())
    diff = {k: (sa[k], sb[k]) for k in sa if sa[k] != sb[k] and not (sa[k] != sa[k] and sb[k] != sb[k])}
    assert not diff, f"{where}: {diff}"


def _fly(a: Vehicle, b: Vehicle, script: dict[float, Command], duration: float, drain_every: int = 0) -> None:
    """Both vehicles, the same commands at the same times, compared at every control period."""
    steps = int(round(duration * 50))
    at = {int(round(t * 50)): cmd for t, cmd in script.items()}
    for k in range(steps):
        if k in at:
            for v in (a, b):
                at[k](v)
        for v in (a, b):
            v.advance(0.02)
        _same(a, b, f"t = {a.t:.2f}")
        if drain_every and k % drain_every == 0:
            assert a.drain_imu() == b.drain_imu()


def test_roll_step_on_the_holder_with_live_gains_kick_noise_and_imu_drain() -> None:
    a, b = _pair(seed=3, tethered=True)
    script: dict[float, Command] = {
        1.0: lambda v: v.set_setpoint(Setpoint(mode="roll_hold", roll_ref=1.0)),
        2.0: lambda v: v.set_param("ROLL_KP", 0.9),
        2.5: lambda v: v.kick(2.0),
        3.0: lambda v: v.set_param("CF_KP", 2.0),
        3.5: lambda v: v.set_noise_scale(3.0),
        4.0: lambda v: v.set_param("ROLL_KI", 0.5),
        4.5: lambda v: v.set_setpoint(Setpoint(mode="roll_sine", sine_amp=0.8, sine_freq=0.3)),
        5.0: lambda v: v.set_param("ROLL_FF", 1.0),
    }
    _fly(a, b, script, 7.0, drain_every=7)


def test_free_swimming_yaw_loops_depth_hold_fin_changes_and_preset() -> None:
    a, b = _pair(free_swimming, seed=11)
    script: dict[float, Command] = {
        1.0: lambda v: v.set_setpoint(Setpoint(mode="yaw_hold", yaw_ref=0.8)),
        3.0: lambda v: v.set_param("FIN_AOA", 1.2),
        4.0: lambda v: v.set_setpoint(Setpoint(mode="loops")),
        5.0: lambda v: v.set_param("FIN_FREQ", 4.0),
        6.0: lambda v: v.set_param("DEPTH_KP", 9.0),
        7.0: lambda v: v.set_preset("bottom_heavy"),
        8.0: lambda v: v.set_param("TRIM_BANK", 0.0),
    }
    _fly(a, b, script, 10.0)
    assert a.snapshot().collective != 1.0  # the depth hold was flying


def test_sysid_excitation_failsafe_external_control_and_reset() -> None:
    a, b = _pair(seed=5, tethered=True)
    script: dict[float, Command] = {
        1.0: lambda v: v.set_setpoint(Setpoint(mode="sysid")),
        2.0: lambda v: v.set_setpoint(Setpoint(mode="roll_hold", roll_ref=0.3, excitation_on_hold=True,
                                               sysid_sigma=0.1)),
        3.0: lambda v: v.enter_failsafe("link lost"),
        6.5: lambda v: v.set_external_u(0.2, 1.1),  # ignored in failsafe: the failsafe flies
        7.0: lambda v: v.set_setpoint(Setpoint(mode="roll_hold", roll_ref=-0.4)),
        8.0: lambda v: v.set_external_u(None),
        8.5: lambda v: v.reset(),
    }
    _fly(a, b, script, 11.0, drain_every=50)
    assert a.setpoint.mode == "roll_hold" and not a.failsafe


def test_the_failsafe_goes_idle_after_its_hold_in_both_loops() -> None:
    a, b = _pair(seed=1, tethered=True)
    _fly(a, b, {1.0: lambda v: v.set_setpoint(Setpoint(mode="roll_hold", roll_ref=0.5)),
                1.5: lambda v: v.enter_failsafe("gone")}, 5.0)
    for v in (a, b):
        assert v.failsafe and v.failsafe_reason == "gone" and v.setpoint.mode == "idle"


def test_averaged_fins_and_long_advances_across_blocks_of_normals() -> None:
    a, b = _pair(seed=8, fin_mode="averaged", tethered=True)
    for v in (a, b):
        v.advance(1.0)
        v.set_setpoint(Setpoint(mode="sysid"))
        v.advance(23.0)  # several blocks of IMU, pressure and excitation normals in one call
    _same(a, b, "after 24 s")
    assert a.drain_imu() == b.drain_imu()  # the bounded log: both keep the same 2049..4096 samples


def test_vqf_flies_the_readable_loop() -> None:
    v = Vehicle(neutral(), VehicleConfig(estimator="vqf"))
    assert not v.compiled
    v.advance(0.1)
    assert math.isfinite(v.snapshot().est_roll)


def test_compiled_controller_step_by_step_against_the_readable_class() -> None:
    """The controller kernel alone on made-up estimates, NaN faults included, in every mode."""
    from sim import _fastcontrol as fcl

    gains = ControlGains(ki=0.4, ff=0.7, yaw_kd=0.1, sysid_hold=0.1)
    ref = Controller(gains, dt=0.02, seed=4)
    CG, CS = np.zeros(fcl.N_CG), np.zeros(fcl.N_CS)
    for i, name in enumerate(GAIN_FIELDS):
        CG[i] = getattr(gains, name)
    CG[fcl.DT] = 0.02
    CS[[fcl.T_LAST, fcl.LOOP_PSI, fcl.T_EXC, fcl.T_GOOD]] = math.nan
    Z = np.random.default_rng(4).standard_normal(1000)
    rng = np.random.default_rng(0)
    for k in range(1500):
        t = 0.02 * k
        if k % 250 == 0:
            mode = ("roll_hold", "roll_sine", "yaw_hold", "loops", "sysid", "idle")[(k // 250) % 6]
            sp = Setpoint(mode=mode, roll_ref=0.4, yaw_ref=1.0, excitation_on_hold=True)
            ref.set_setpoint(sp, t)
            fcl.ctl_setpoint(CS, CG, float(fcl.MODES.index(mode)), 0.4, 0.0 + 1.0, sp.sine_amp, sp.sine_freq,
                             math.nan, 1.0, t)
        est = rng.normal(size=5) * (0.5, 0.1, 2.0, 0.5, 0.3)
        if k % 97 == 13:
            est[k % 5] = math.nan
        u = fcl.ctl_update(CS, CG, Z, t, *est)
        assert u == ref.update(t, *est), k
        for name, idx in (("u_pd", fcl.U_PD), ("u_ff", fcl.U_FF), ("u_exc", fcl.U_EXC), ("u_i", fcl.U_I),
                          ("roll_ref_eff", fcl.ROLL_REF_EFF), ("yaw_ref_eff", fcl.YAW_REF_EFF)):
            assert getattr(ref, name) == CS[idx], (k, name)
        assert ref.saturated == bool(CS[fcl.SATURATED]) and ref.input_fault == bool(CS[fcl.INPUT_FAULT])


@pytest.mark.parametrize("bad", [{"backend": "fast"}])
def test_an_unknown_backend_is_refused(bad: dict[str, str]) -> None:
    with pytest.raises(ValueError, match="backend"):
        Vehicle(neutral(), VehicleConfig(**bad))  # type: ignore[arg-type]


def test_the_output_block_is_the_snapshot_in_its_order() -> None:
    from sim import _fastloop as fl
    from sim.snapshot import VehicleSnapshot

    scalar = [n for n, f in VehicleSnapshot.__dataclass_fields__.items() if "tuple" not in str(f.type)]
    assert list(fl.OUT_NAMES[:len(scalar)]) == scalar


def test_a_changed_source_drops_the_numba_cache_of_the_kernels_built_from_it(tmp_path) -> None:  # noqa: ANN001
    from sim._jitcache import drop_stale_caches

    mod, dep = tmp_path / "kern.py", tmp_path / "helper.py"
    mod.write_text("x = 1\n")
    dep.write_text("y = 1\n")
    cache = tmp_path / "__pycache__"
    assert drop_stale_caches(str(mod), ("kern.py", "helper.py"))  # no fingerprint yet
    (cache / "kern.run-12.py311.nbi").write_text("index")
    (cache / "other.run-3.py311.nbi").write_text("index")
    assert not drop_stale_caches(str(mod), ("kern.py", "helper.py"))
    assert (cache / "kern.run-12.py311.nbi").exists()
    dep.write_text("y = 2\n")
    assert drop_stale_caches(str(mod), ("kern.py", "helper.py"))
    assert not (cache / "kern.run-12.py311.nbi").exists() and (cache / "other.run-3.py311.nbi").exists()
