"""The link-loss failsafe, with the sim and each ground station in their own processes.

A ground station (tests/procs/gs_proc.py) connects, announces itself and sends a roll setpoint; the
test kills or freezes it and times, from this process's subscription to tel/state, when the vehicle
flags FAILSAFE. Lease and timeout are the defaults: 1 s each.
"""

from __future__ import annotations

import math
import signal
import time

import pytest

from groundstation.infra import protocol as P
from groundstation.infra.bus import new_gs_id
from groundstation.infra.protocol import Flags
from tests.support.bus import StateLog, client, has, start_gs, start_sim
from tests.support.ports import free_port

VID = "fish-f"
LEASE_S = 1.0
FAILSAFE_S = 1.0


@pytest.fixture(scope="module")
def sim():
    port = free_port()
    child = start_sim(port, vid=VID)
    bus = client(port)
    log = StateLog(bus, VID)
    try:
        assert log.wait(lambda s: not s.flags & Flags.CALIBRATING, 30.0) is not None, child.output()
        yield port, bus, log
    finally:
        bus.close()
        child.close()


def commanded_by(gid: str):
    return lambda s: s.last_cmd_from == gid and not s.flags & Flags.FAILSAFE and s.mode == "roll_hold"


def ground_station(port: int, log: StateLog, *extra: str):
    """A fresh ground-station process in command of the vehicle (which thereby leaves any failsafe)."""
    gid = new_gs_id()
    gs = start_gs(port, gid, "--vid", VID, "--roll-deg", "10", *extra)
    try:
        assert log.wait(commanded_by(gid), 10.0) is not None, gs.output()
        time.sleep(0.3)  # a few heartbeats in
        latest = log.latest()
        assert latest is not None and not latest.flags & (Flags.FAILSAFE | Flags.LINK_LOST)
    except BaseException:
        gs.close()
        raise
    return gs, gid


def test_killed_ground_station_triggers_failsafe_within_1_5_s(sim) -> None:
    port, bus, log = sim
    gs, gid = ground_station(port, log)
    try:
        t_kill = time.monotonic()
        gs.signal(signal.SIGKILL)
        hit = log.wait(has(Flags.FAILSAFE), 5.0)
    finally:
        gs.close()
    assert hit is not None, "no failsafe after the ground station was killed"
    elapsed = hit[0] - t_kill
    print(f"failsafe {elapsed:.3f} s after SIGKILL")
    assert elapsed <= 1.5, elapsed
    assert elapsed >= 0.7, f"failsafe after {elapsed:.2f} s: the {FAILSAFE_S} s timeout was not waited for"
    s = hit[1]
    assert s.flags & Flags.LINK_LOST
    assert s.mode == "roll_hold" and s.roll_ref == 0.0  # failsafe: hold roll 0


def test_hung_ground_station_triggers_failsafe_within_lease_plus_half_a_second(sim) -> None:
    port, bus, log = sim
    gs, gid = ground_station(port, log)
    try:
        t_stop = time.monotonic()
        gs.signal(signal.SIGSTOP)
        hit = log.wait(has(Flags.FAILSAFE), 5.0)
    finally:
        gs.close()  # SIGCONT + terminate
    assert hit is not None, "no failsafe after the ground station hung"
    print(f"failsafe {hit[0] - t_stop:.3f} s after SIGSTOP (heartbeats)")
    assert hit[0] - t_stop <= LEASE_S + 0.5, hit[0] - t_stop


def test_hung_token_only_ground_station_is_caught_by_the_lease(sim) -> None:
    """Without heartbeats only the zenoh lease reveals a hung peer: lease + timeout (+ margin)."""
    port, bus, log = sim
    gs, gid = ground_station(port, log, "--no-heartbeat")
    try:
        t_stop = time.monotonic()
        gs.signal(signal.SIGSTOP)
        hit = log.wait(has(Flags.FAILSAFE), 6.0)
    finally:
        gs.close()
    assert hit is not None
    elapsed = hit[0] - t_stop
    print(f"failsafe {elapsed:.3f} s after SIGSTOP (token only)")
    assert LEASE_S * 0.5 <= elapsed <= LEASE_S + FAILSAFE_S + 0.5, elapsed


def test_failsafe_holds_level_then_idles_and_only_a_fresh_setpoint_ends_it(sim) -> None:
    port, bus, log = sim
    gs, gid = ground_station(port, log)
    gs.close()  # the token goes at once
    hit = log.wait(has(Flags.FAILSAFE), 5.0)
    assert hit is not None
    # a ground station comes back at once: the vehicle stays in failsafe (hold level, then idle)
    me = new_gs_id()
    presence = bus.announce_ground_station(me)
    try:
        assert log.wait(lambda s: not s.flags & Flags.LINK_LOST, 5.0) is not None
        assert log.wait(lambda s: abs(math.degrees(s.roll)) < 3.0, 5.0) is not None  # levels out
        idle = log.wait(lambda s: s.mode == "idle", 6.0)
        assert idle is not None
        since = [s for t, s in log.snapshot() if t >= hit[0]]
        assert all(s.flags & Flags.FAILSAFE for s in since)
        assert all(s.mode == "roll_hold" and s.roll_ref == 0.0 for s in since if s.mode != "idle")
        bus.put(P.setpoint_key(VID), P.Setpoint(gs_id=me, seq=1, mode="roll_hold", roll_ref=0.2))
        assert log.wait(commanded_by(me), 5.0) is not None
    finally:
        presence.close()


def test_setpoint_ttl_expiry_triggers_failsafe_and_refreshes_prevent_it(sim) -> None:
    port, bus, log = sim
    me = new_gs_id()
    presence = bus.announce_ground_station(me)
    try:
        pub = bus.publisher(P.setpoint_key(VID))
        t_end = time.monotonic() + 2.0
        seq = 0
        while time.monotonic() < t_end:  # refreshed every 0.1 s with a 0.5 s ttl
            seq += 1
            pub.put(P.Setpoint(gs_id=me, seq=seq, mode="roll_hold", roll_ref=0.1, ttl_s=0.5))
            time.sleep(0.1)
        recent = [s for t, s in log.snapshot() if t > t_end - 1.5]
        assert recent and not any(s.flags & Flags.FAILSAFE for s in recent)
        t_last = time.monotonic()
        hit = log.wait(has(Flags.FAILSAFE), 3.0)
        assert hit is not None, "ttl expiry did not trigger the failsafe"
        assert hit[1].flags & Flags.TTL_EXPIRED and not hit[1].flags & Flags.LINK_LOST
        print(f"failsafe {hit[0] - t_last:.3f} s after the last 0.5 s-ttl setpoint")
        assert 0.3 <= hit[0] - t_last <= 1.5, hit[0] - t_last
        pub.put(P.Setpoint(gs_id=me, seq=seq + 1, mode="roll_hold", roll_ref=0.0))
        assert log.wait(lambda s: not s.flags & (Flags.FAILSAFE | Flags.TTL_EXPIRED), 3.0) is not None
    finally:
        presence.close()
