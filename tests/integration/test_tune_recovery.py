"""A safe auto-tune on a free-swimming fish: the holder check, and the safe state after an abort.

The abort test rolls the free-swimming default fish past 125 deg while the tuner excites it (roll-rate
kicks through the simulator's `cmd/sim`, as an unlucky excitation or a bump would), so the tuner's own roll
limit aborts; then the fish must be idle and upright within a few seconds of vehicle time, and stay idle
(the motion mode it flew before the tune is not restored). Both loops fly it: the compiled loop as a real
`boxfish sim` process, the readable loop (sim.vehicle's "reference" backend, which `boxfish sim` has no
flag for) as the same SimNode in this process on its own listening zenoh session; the tuner talks to
either over real zenoh on loopback.
"""

from __future__ import annotations

import itertools
import math
import re
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pytest

from groundstation.ground.client import GroundClient
from groundstation.ground.tune import UPRIGHT_RAD, NotOnHolder, Recovery, TuneAborted, Tuner
from groundstation.infra import protocol
from groundstation.infra.bus import Bus, BusConfig, open_session, wait_for
from groundstation.infra.protocol import Flags
from groundstation.vehicle.sim_node import SimNode
from sim.params import free_swimming
from sim.vehicle import Vehicle, VehicleConfig
from tests.support.bus import StateLog, client, start_sim
from tests.support.ports import ROOT, free_port

VID = "boxfish1"
GS = "gs-recovery"
ABORT_DEG = 125.0  # the tuner's roll limit in the abort test (45 by default): the fish is past it
KICK_RAD_S = 2.0  # roll-rate impulse per kick
KICK_BELOW_DEG = 100.0  # kick only while the fish is below this: momentum carries it past ABORT_DEG
RECOVER_BOUND_S = 6.0  # vehicle s: "upright and idle within a few seconds"


@dataclass
class Rig:
    bus: Bus  # the test's session (the tuner's and the test's ground station)
    log: StateLog
    loop: str  # "compiled" | "readable"
    seq: itertools.count[int]
    port: int = 0

    def latest(self) -> protocol.State:
        s = self.log.latest()
        assert s is not None
        return s

    def setpoint(self, **kw: Any) -> None:
        self.bus.put(protocol.setpoint_key(VID), protocol.Setpoint(gs_id=GS, seq=next(self.seq), **kw))

    def kick(self, rate: float) -> None:
        self.bus.put(protocol.sim_cmd_key(VID),
                     protocol.SimCommand(action="kick", value=rate, gs_id=GS, seq=next(self.seq)))

    def wait_vehicle_time(self, seconds: float, timeout: float = 60.0) -> None:
        t0 = self.latest().t
        assert wait_for(lambda: self.latest().t >= t0 + seconds, timeout)


def _ready(bus: Bus, loop: str, port: int = 0) -> Rig:
    bus.announce_ground_station(GS)  # the test stays a ground station: no link-loss failsafe after the tuner
    rig = Rig(bus, StateLog(bus, VID), loop, itertools.count(1), port)
    assert wait_for(lambda: (s := rig.log.latest()) is not None and not s.flags & Flags.CALIBRATING, 60.0)
    return rig


@pytest.fixture(params=["compiled", "readable"])
def rig(request: pytest.FixtureRequest) -> Iterator[Rig]:
    port = free_port()
    if request.param == "compiled":
        with start_sim(port, "--preset", "free_swimming", vid=VID):
            bus = client(port)
            try:
                yield _ready(bus, "compiled")
            finally:
                bus.close()
        return
    node_bus = open_session(BusConfig(listen=(f"tcp/127.0.0.1:{port}",)))
    veh = Vehicle(free_swimming(), VehicleConfig(seed=0, backend="reference"))
    assert not veh.compiled
    node = SimNode(node_bus, VID, veh, speed=0.5).start()  # the readable loop is slower than real time here
    bus = client(port)
    try:
        yield _ready(bus, "readable")
    finally:
        bus.close()
        node.stop()
        node_bus.close()


def test_abort_past_125_deg_leaves_the_fish_idle_and_upright(rig: Rig) -> None:
    rig.setpoint(mode="loops")  # the dashboard's default: a mode that moves the fish
    assert wait_for(lambda: rig.latest().mode == "loops", 10.0)
    rig.wait_vehicle_time(2.0)
    gains_before: dict[str, float] = {}
    done: dict[str, Any] = {}
    with GroundClient(rig.bus, prefix="tune") as gs, Tuner(gs, VID) as tuner:
        gains_before = tuner.gains()

        def work() -> None:
            try:
                done["ident"] = tuner.identify(sigma=0.15, duration=60.0, free=True, max_roll=math.radians(ABORT_DEG))
            except TuneAborted as e:
                done["aborted"] = e

        th = threading.Thread(target=work, name="tune")
        th.start()
        assert wait_for(lambda: rig.latest().u_exc != 0.0, 20.0)  # exciting
        t_kicks = time.monotonic()
        while "aborted" not in done and time.monotonic() - t_kicks < 60.0:
            s = rig.latest()
            if s.mode == "roll_hold" and abs(math.degrees(s.true_roll or 0.0)) < KICK_BELOW_DEG:
                rig.kick(KICK_RAD_S if (s.true_roll or 0.0) >= 0.0 else -KICK_RAD_S)
            time.sleep(0.05)
        th.join(60.0)
        assert not th.is_alive()
        assert tuner.gains() == gains_before  # gains restored (unchanged)
    err = done.get("aborted")
    assert isinstance(err, TuneAborted), done
    m = re.fullmatch(r"roll (\d+) deg beyond (\d+) deg", err.reason)
    assert m and int(m.group(1)) >= ABORT_DEG, err.reason
    rec = err.recovery
    assert isinstance(rec, Recovery) and rec.ok, rec
    assert rec.seconds < RECOVER_BOUND_S and rec.mode == "idle", rec
    print(f"\n{rig.loop} loop: aborted at {m.group(1)} deg, idle and upright {rec.seconds:.2f} s (vehicle) later")

    # the test's own view of the bus: idle, no excitation, upright, and it stays so (nothing restores "loops")
    s = rig.latest()
    assert s.mode == "idle" and s.u_exc == 0.0 and s.u == 0.0, s
    t_ok = s.t
    rig.wait_vehicle_time(2.0)
    after = [m for _, m in rig.log.snapshot() if m.t >= t_ok]
    assert after and all(m.mode == "idle" and m.u == 0.0 for m in after)
    for m in after:
        assert abs(m.roll) <= UPRIGHT_RAD and abs(m.pitch) <= UPRIGHT_RAD, m
        assert abs(m.true_roll or 0.0) <= UPRIGHT_RAD and abs(m.true_pitch or 0.0) <= UPRIGHT_RAD, m


@pytest.fixture
def free_sim() -> Iterator[Rig]:
    port = free_port()
    with start_sim(port, vid=VID) as child:
        bus = client(port)
        try:
            yield _ready(bus, "compiled", port)
        finally:
            bus.close()
        assert child.alive


def test_identify_refuses_a_free_swimming_vehicle(free_sim: Rig) -> None:
    """No --free: nothing is sent, the vehicle goes on as it was; the CLI says so in one line naming --free."""
    free_sim.setpoint(mode="roll_hold", roll_ref=0.1)
    assert wait_for(lambda: free_sim.latest().mode == "roll_hold", 10.0)
    with GroundClient(free_sim.bus, prefix="tune") as gs, Tuner(gs, VID) as tuner:
        assert tuner.holder() == (False, "its info says tethered: no")
        t0 = free_sim.latest().t
        with pytest.raises(NotOnHolder, match="not on the holder"):
            tuner.identify(duration=5.0)
    free_sim.wait_vehicle_time(1.0)
    states = [m for _, m in free_sim.log.snapshot() if m.t >= t0]
    assert states and all(m.mode == "roll_hold" and m.u_exc == 0.0 and abs(m.roll_ref - 0.1) < 1e-9 for m in states)

    proc = subprocess.run([sys.executable, "-m", "groundstation.cli", "tune", "--connect",
                           f"tcp/127.0.0.1:{free_sim.port}",
                           "--vehicle-id", VID, "--duration", "5"], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 1, proc
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("boxfish tune: error: boxfish1 is not on the holder"), proc.stderr
    assert "--free" in lines[0] and "Traceback" not in proc.stderr


def test_a_tethered_sim_reports_the_holder() -> None:
    port = free_port()
    with start_sim(port, "--tethered", vid=VID):
        bus = client(port)
        try:
            with GroundClient(bus, prefix="tune", announce=False) as gs, Tuner(gs, VID) as tuner:
                tuner.wait_state(30.0)  # TimeoutError if no telemetry
                assert tuner.holder() == (True, "its info says tethered")
                tuner.check_holder()  # no NotOnHolder
        finally:
            bus.close()
