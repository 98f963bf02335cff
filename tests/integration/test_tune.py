"""One-click tuning (groundstation/ground/tune.py) against the simulator on real zenoh (loopback).

The simulated fish sits on the 2-DoF holder of Fig. 6 (tethered: roll and yaw free, no translation), as
the paper's identification did: free-swimming, the neutral fish swims into a wall within ~25 s even at
rest, and with excitation it pitches up past 80 deg (docs/design.md, "Caveat"); the tuner refuses a
vehicle that does not report the holder unless told --free (test_tune_recovery.py). The sim node runs
in-process here (the real SimNode on a real zenoh session, its Vehicle tethered); the tuner runs as the
`boxfish tune` CLI in a child process.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from groundstation.ground.client import GroundClient
from groundstation.ground.tune import TuneAborted, Tuner
from groundstation.infra import protocol
from groundstation.infra.bus import Bus, BusConfig, open_session, wait_for
from groundstation.infra.protocol import Flags
from groundstation.vehicle.sim_node import SimNode
from sim import design
from sim.closed_loop_id import (
    Identification,
    applied_from_amplitudes,
    applied_input,
    fit_record,
    interval_means,
    latch_phase,
)
from sim.control import DEFAULT_DELAY_S, DEFAULT_KD, DEFAULT_KP, Setpoint
from sim.metrics import step_metrics_deg as step_metrics
from sim.params import PAPER_A, PAPER_K, neutral
from sim.vehicle import Vehicle, VehicleConfig
from tests.support.ports import ROOT, free_port

VID = "tunefish"
SPEED = 4.0
GS = "gs-tunetest"


class Rig:
    """A tethered sim node on a listening bus, the test's ground-station presence and a State log."""

    def __init__(self, seed: int = 0) -> None:
        self.port = free_port()
        self.bus: Bus = open_session(BusConfig(listen=(f"tcp/127.0.0.1:{self.port}",)))
        veh = Vehicle(neutral(), VehicleConfig(seed=seed, tethered=True))
        self.node = SimNode(self.bus, VID, veh, speed=SPEED).start()
        self.states: list[protocol.State] = []
        self._lock = threading.Lock()
        self.bus.subscribe(protocol.state_key(VID), protocol.State, self._on_state)
        self.bus.announce_ground_station(GS)
        assert wait_for(lambda: self.last() is not None and not self.last().flags & Flags.CALIBRATING, 20.0)

    def _on_state(self, m: protocol.State, key: str) -> None:
        with self._lock:
            self.states.append(m)

    def last(self) -> protocol.State | None:
        with self._lock:
            return self.states[-1] if self.states else None

    def since(self, t: float) -> list[protocol.State]:
        with self._lock:
            return [m for m in self.states if m.t >= t]

    def param(self, name: str, value: float | None = None) -> float:
        payload = None if value is None else protocol.ParamSet(value=value, gs_id=GS)
        replies = self.bus.get(protocol.param_key(VID, name), payload=payload, timeout=3.0)
        assert len(replies) == 1 and replies[0].ok, replies
        return replies[0].decode(protocol.ParamValue).value

    def setpoint(self, **kw: float | str) -> None:
        self.bus.put(protocol.setpoint_key(VID), protocol.Setpoint(gs_id=GS, **kw))

    def wait_vehicle_time(self, seconds: float) -> None:
        t0 = self.last().t
        assert wait_for(lambda: self.last().t >= t0 + seconds, 3.0 * seconds / SPEED + 5.0)

    def close(self) -> None:
        self.node.stop()
        self.bus.close()


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    try:
        yield r
    finally:
        r.close()


def run_tune(port: int, *extra: str, timeout: float = 120.0) -> dict:
    cmd = [sys.executable, "-m", "groundstation.cli", "tune", "--connect", f"tcp/127.0.0.1:{port}",
           "--vehicle-id", VID, "--json", *extra]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    assert proc.returncode == 0, f"boxfish tune failed ({proc.returncode}):\n{err}"
    return json.loads(out.strip().splitlines()[-1])


# ----------------------------------------------------------------------------------------------------
# The must-show: poor gains -> tune --apply -> identified plant, 45 deg margin, a good roll step


def test_tune_apply_from_poor_gains(rig: Rig) -> None:
    poor = DEFAULT_KP / 3.0
    assert rig.param("ROLL_KP", poor) == pytest.approx(poor)
    rig.setpoint(mode="roll_hold", roll_ref=0.0)
    rig.wait_vehicle_time(1.0)
    t_before = rig.last().t

    res = run_tune(rig.port, "--apply")

    # identified plant vs the sim's calibrated plant (Eq. 11, docs/design.md)
    assert abs(res["k"] / PAPER_K - 1.0) < 0.05, res
    assert abs(res["a"] / PAPER_A - 1.0) < 0.10, res
    assert res["method"] == "oe" and res["n_samples"] > 300 and res["input_shift"] == 0
    assert res["fit_percent"] > 60.0, res
    assert res["applied"] is True
    assert res["previous"]["ROLL_KP"] == pytest.approx(poor)
    assert res["confirmed"] == {"ROLL_KP": pytest.approx(res["kp"]), "ROLL_KD": pytest.approx(res["kd"])}
    # what the vehicle now holds, read back over the bus
    assert rig.param("ROLL_KP") == pytest.approx(res["kp"])
    assert rig.param("ROLL_KD") == pytest.approx(res["kd"])
    # the applied gains on the sim's plant, with the fins' quarter-beat mean delay
    pm, _gm, _wc = design.loop_margins(PAPER_K, PAPER_A, res["kp"], res["kd"], DEFAULT_DELAY_S)
    assert abs(pm - 45.0) <= 2.0, (pm, res)

    # during the excitation: upright and inside the tank, never in contact or failsafe
    run = [m for m in rig.since(t_before) if m.u_exc != 0.0]
    assert len(run) > 300
    assert max(abs(m.true_roll) for m in run) < math.radians(45.0)
    fish = neutral()
    tank, half = fish.tank, 0.5 * fish.length  # contact sphere of radius L/2 (docs/design.md, "Tank")
    for m in run:
        assert half <= m.x <= tank.length - half and half <= m.y <= tank.width - half and 0.0 <= m.z <= tank.depth
        assert not m.flags & (Flags.CONTACT | Flags.FAILSAFE)
    # afterwards the vehicle is back in its previous mode, excitation off
    after = rig.last()
    assert after.mode == "roll_hold" and after.u_exc == 0.0 and abs(after.roll_ref) < 1e-9

    # roll step to pi/2 with the applied gains (flight-software bounds)
    rig.setpoint(mode="roll_hold", roll_ref=math.pi / 2)
    t0 = rig.last().t
    rig.wait_vehicle_time(8.0)
    step = [m for m in rig.since(t0) if m.mode == "roll_hold" and abs(m.roll_ref - math.pi / 2) < 1e-6]
    t = np.array([m.t for m in step])
    roll = np.array([m.true_roll for m in step])
    metrics = step_metrics(t, roll, math.pi / 2, float(t[0]))
    assert metrics["overshoot_percent"] <= 30.0, metrics
    assert metrics["settling_s"] <= 4.0, metrics
    tail = roll[t >= t[0] + 5.0]
    assert tail.size > 10 and np.max(np.abs(tail - math.pi / 2)) < math.radians(3.0), metrics


# ----------------------------------------------------------------------------------------------------
# Abort and safety: the vehicle returns to its previous mode and gains


def test_abort_mid_run_leaves_the_vehicle_idle_and_restores_gains(rig: Rig) -> None:
    """An operator abort: the roll hold the vehicle flew before is not restored (an abort never commands
    motion); the vehicle is idle and upright, and the tuner says so; the gains are the ones before."""
    rig.param("ROLL_KD", 0.12)
    rig.setpoint(mode="roll_hold", roll_ref=0.2)
    rig.wait_vehicle_time(0.5)
    gains = {"ROLL_KP": rig.param("ROLL_KP"), "ROLL_KD": rig.param("ROLL_KD")}
    with GroundClient(rig.bus, prefix="tune") as gs, Tuner(gs, VID) as tuner:
        done: dict[str, object] = {}
        progress: list[tuple[float, str]] = []

        def work() -> None:
            try:
                done["result"] = tuner.identify(sigma=0.15, duration=60.0,
                                                progress=lambda f, msg: progress.append((f, msg)))
            except TuneAborted as e:
                done["aborted"] = e

        th = threading.Thread(target=work)
        th.start()
        assert wait_for(lambda: any(m.u_exc != 0.0 for m in rig.since(rig.last().t - 0.2)), 10.0)
        assert tuner.running
        rig.wait_vehicle_time(2.0)
        tuner.abort()
        th.join(10.0)
        assert not th.is_alive()
    err = done.get("aborted")
    assert isinstance(err, TuneAborted) and "operator" in err.reason, done
    assert err.recovery is not None and err.recovery.ok and err.recovery.mode == "idle", err.recovery
    assert err.recovery.held  # on the holder: roll hold at 0 first (a neutral fish has no righting moment)
    assert progress and progress[-1][1].startswith("aborted") and "idle and upright" in progress[-1][1]
    last = rig.last()
    assert last.mode == "idle" and last.u_exc == 0.0 and last.u == 0.0, last
    assert {"ROLL_KP": rig.param("ROLL_KP"), "ROLL_KD": rig.param("ROLL_KD")} == gains


def test_an_error_in_the_tuner_still_leaves_the_vehicle_idle(rig: Rig) -> None:
    """The progress callback (a display) fails mid-run: the error reaches the caller, and the vehicle is
    idle and upright first, not left exciting until its ttl runs out."""
    rig.setpoint(mode="roll_hold", roll_ref=0.2)
    rig.wait_vehicle_time(0.5)

    def progress(f: float, msg: str) -> None:
        if msg.startswith("exciting") and f > 0.05:
            raise RuntimeError("the display went away")

    with (GroundClient(rig.bus, prefix="tune") as gs, Tuner(gs, VID) as tuner,
          pytest.raises(RuntimeError, match="display")):
        tuner.identify(sigma=0.15, duration=30.0, progress=progress)
    last = rig.last()
    assert last.mode == "idle" and last.u_exc == 0.0 and abs(last.true_roll) < math.radians(20.0), last


def test_the_excitation_backs_off_before_the_roll_limit(rig: Rig) -> None:
    """sigma 0.2 on a Kp/3 fish rolls it past 45 deg in about a third of 38 s runs (simulated, 40 seeds): the
    tuner halves the excitation when |roll|, or where the roll rate takes it in 0.5 s of vehicle time, passes
    60 % of the limit (27 deg), and still identifies. Judged by |roll| alone the back-off comes too late in about
    one run in seven beside a CPU-bound process: a swing covers 27 -> 45 deg in ~0.25 s of vehicle time, about
    the State's and the setpoint's way through the bus at this 4x simulator."""
    rig.param("ROLL_KP", DEFAULT_KP / 3.0)
    rig.setpoint(mode="roll_hold", roll_ref=0.0)
    rig.wait_vehicle_time(1.0)
    t_before = rig.last().t
    res = run_tune(rig.port, "--sigma", "0.2")
    assert res["sigma"] < 0.2, res  # it did back off
    assert abs(res["k"] / PAPER_K - 1.0) < 0.05 and abs(res["a"] / PAPER_A - 1.0) < 0.15, res
    run = [m for m in rig.since(t_before) if m.u_exc != 0.0]
    assert run and max(abs(m.true_roll) for m in run) < math.radians(45.0)


def test_roll_limit_aborts_automatically(rig: Rig) -> None:
    """Weak gains and strong noise: the roll limit (10 deg here, 45 by default) stops the excitation."""
    rig.param("ROLL_KP", 0.05)
    rig.param("ROLL_KD", 0.0)
    rig.setpoint(mode="idle")
    rig.wait_vehicle_time(0.5)
    limit = math.radians(10.0)
    with (GroundClient(rig.bus, prefix="tune") as gs, Tuner(gs, VID) as tuner,
          pytest.raises(TuneAborted, match="roll")):
        tuner.identify(sigma=0.4, duration=60.0, max_roll=limit)
    assert wait_for(lambda: rig.last().mode == "idle" and rig.last().u_exc == 0.0, 5.0)
    assert rig.param("ROLL_KP") == pytest.approx(0.05)


def test_apply_undo_history(rig: Rig) -> None:
    ident = Identification(k=PAPER_K, a=PAPER_A, fit_percent=90.0, fit_estimation_percent=90.0, method="oe",
                           n_samples=0, fs=50.0, offset=0.0, sigma=0.15, duration_s=0.0, max_roll_deg=0.0)
    rig.param("ROLL_KP", 0.3)
    rig.param("ROLL_KD", 0.05)
    with GroundClient(rig.bus, prefix="tune") as gs, Tuner(gs, VID) as tuner:
        prop = tuner.propose(ident, pm_deg=50.0, wc=3.0)
        assert prop.current_kp == pytest.approx(0.3) and prop.current_kd == pytest.approx(0.05)
        assert prop.phase_margin_deg == pytest.approx(50.0, abs=0.1)
        assert len(prop.t) == len(prop.step_proposed) == len(prop.step_current)
        confirmed = tuner.apply(prop)
        assert confirmed == {"ROLL_KP": pytest.approx(prop.kp), "ROLL_KD": pytest.approx(prop.kd)}
        assert rig.param("ROLL_KP") == pytest.approx(prop.kp)
        restored = tuner.undo()
        assert restored == {"ROLL_KP": pytest.approx(0.3), "ROLL_KD": pytest.approx(0.05)}
        assert rig.param("ROLL_KP") == pytest.approx(0.3) and rig.param("ROLL_KD") == pytest.approx(0.05)
        hist = tuner.history_dicts()
        assert [h["action"] for h in hist] == ["apply", "undo"]
        assert hist[0]["k"] == PAPER_K and hist[0]["previous"]["ROLL_KP"] == pytest.approx(0.3)
        json.dumps(hist)
        with pytest.raises(ValueError, match="undo"):
            tuner.undo()
        # a refused set (out of the vehicle's range) leaves the old gains in place
        bad = type(prop)(**{**prop.to_dict(), "kp": 99.0})
        with pytest.raises(ValueError, match="ROLL_KP"):
            tuner.apply(bad)
        assert rig.param("ROLL_KP") == pytest.approx(0.3)


# ----------------------------------------------------------------------------------------------------
# The fit on its own (the vehicle's onboard loop, no bus)


def _tethered_record(seed: int, seconds: float = 36.0) -> np.ndarray:
    veh = Vehicle(neutral(), VehicleConfig(seed=seed, tethered=True))
    veh.set_param("ROLL_KP", DEFAULT_KP / 3)
    veh.set_param("ROLL_KD", DEFAULT_KD)
    veh.advance(1.2)
    veh.set_setpoint(Setpoint(mode="roll_hold", sysid_sigma=0.15, excitation_on_hold=True))
    veh.advance(2.0)
    rows = []
    for _ in range(int(seconds * 50)):
        veh.advance(0.02)
        s = veh.snapshot()
        rows.append((s.t, s.est_p, s.u, s.u_exc, s.amp_l, s.amp_r, s.u_applied))
    return np.array(rows)


def test_applied_input_reconstruction_matches_the_fins() -> None:
    rec = _tethered_record(3, seconds=10.0)
    t, u_cmd, amp_l, amp_r, u_app = rec[:, 0], rec[:, 2], rec[:, 4], rec[:, 5], rec[:, 6]
    u_obs = applied_from_amplitudes(u_cmd, amp_l, amp_r)
    assert np.allclose(u_obs, u_app, atol=1e-12)
    assert not np.allclose(u_obs, u_cmd, atol=1e-3)  # the latch is real: command != applied
    t0 = latch_phase(t, u_obs, 1.0 / 6.0)
    assert t0 is not None
    phase_err = (t0 % (1 / 6) + 1 / 12) % (1 / 6) - 1 / 12  # the fins latch at n/6 s (phase 0 at t = 0)
    assert abs(phase_err) < 0.02
    b, v = applied_input(t, u_obs, 1.0 / 6.0)
    values = v[np.searchsorted(b, t, side="right") - 1]
    assert np.allclose(values, u_obs)
    means = interval_means(b, v, np.append(t, t[-1] + 0.02))
    assert means.shape == t.shape and np.all(np.abs(means) <= 0.5)


@pytest.mark.parametrize("decimate", [1, 4])
def test_fit_record_identifies_the_plant(decimate: int) -> None:
    rec = _tethered_record(1)[::decimate]
    ident = fit_record(*rec[:, :6].T, sigma=0.15)
    assert abs(ident.k / PAPER_K - 1.0) < 0.05, ident.to_dict(samples=False)
    assert abs(ident.a / PAPER_A - 1.0) < 0.10, ident.to_dict(samples=False)
    assert ident.fs == pytest.approx(50.0 / decimate, rel=1e-6)
    assert ident.input_shift == 0  # the vehicle's own record is aligned: the delay search must see it
    assert len(ident.t) == len(ident.p) == len(ident.p_model) == len(ident.u) > 50
    json.dumps(ident.to_dict())
    with pytest.raises(ValueError, match="too few"):
        fit_record(*rec[:10, :6].T)


def test_cli_reports_a_missing_vehicle() -> None:
    port = free_port()
    bus = open_session(BusConfig(listen=(f"tcp/127.0.0.1:{port}",)))
    try:
        start = time.monotonic()
        proc = subprocess.run([sys.executable, "-m", "groundstation.cli", "tune", "--connect",
                               f"tcp/127.0.0.1:{port}", "--vehicle-id", "nobody", "--connect-timeout", "1",
                               "--json"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    finally:
        bus.close()
    assert proc.returncode == 1 and "no telemetry" in proc.stderr, proc.stderr
    assert time.monotonic() - start < 60
