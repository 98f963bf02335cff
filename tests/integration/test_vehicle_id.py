"""Vehicle-id uniqueness (groundstation.ground.fleet.claim_vehicle_id) and the ground station's fleet view
(groundstation.ground.telemetry: Fleet fed by FleetFeed, what the dashboard uses), on loopback through real zenoh
routers (in-process router sessions, client sessions, real TCP)."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from groundstation.ground.fleet import VehicleIdTaken, claim_vehicle_id, vehicle_holder
from groundstation.ground.telemetry import Fleet, FleetFeed, LinkState
from groundstation.infra import protocol
from groundstation.infra.bus import Bus, BusConfig, open_session, wait_for
from groundstation.infra.protocol import OwnerRecord, parse_owner_key
from groundstation.infra.router import RouterOptions, open_router
from tests.support.ports import PYTHON, ROOT, free_port

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def endpoint() -> Iterator[str]:
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = open_router(RouterOptions(listen=(ep,)))
    try:
        yield ep
    finally:
        router.close()


@pytest.fixture
def client(endpoint: str) -> Iterator[Callable[..., Bus]]:
    buses: list[Bus] = []

    def make(ep: str = endpoint) -> Bus:
        b = open_session(BusConfig(mode="client", connect=(ep,)))
        buses.append(b)
        return b

    try:
        yield make
    finally:
        for b in buses:
            b.close()


def test_owner_keys_round_trip_and_reject_other_keys() -> None:
    rec = OwnerRecord(vid="fish1", nonce="0123456789abcdef", source="sim", host="lab-pc", pid=42, since_ms=1_700_000)
    assert parse_owner_key(rec.key) == rec
    for key in ("boxfish/fish1/alive", "boxfish/gs/owner/0123456789abcdef/sim/h/1/2",
                "boxfish/fish1/owner/XYZ/sim/h/1/2", "boxfish/fish1/owner/0123456789abcdef/sim/h/one/2"):
        assert parse_owner_key(key) is None, key


def test_a_held_id_is_refused_naming_who_holds_it(client: Callable[..., Bus]) -> None:
    a, b = client(), client()
    claim = claim_vehicle_id(a, "fish1", source="sim", host="hostA")
    a.declare_token(protocol.vehicle_alive_key("fish1"))
    with pytest.raises(VehicleIdTaken) as err:
        claim_vehicle_id(b, "fish1", source="sim", host="hostB")
    msg = str(err.value)
    assert "vehicle id 'fish1' is already on the bus" in msg
    assert f"first seen from sim on host hostA, pid {os.getpid()}" in msg
    assert err.value.holder == claim.record
    # a different id is free
    other = claim_vehicle_id(b, "fish2", settle_s=0.05)
    assert other.record.vid == "fish2"


def test_a_holder_that_the_first_look_missed_keeps_its_id(client: Callable[..., Bus]) -> None:
    """The first look can answer "nobody" for a holder (a reply late on a busy network): here the holder's
    token, minted 60 s ago, appears only after that look, during the settle. The newcomer must withdraw
    whatever the nonces say: the tie-break is for claims made at the same time."""
    a, b = client(), client()
    old = OwnerRecord(vid="fish3", nonce="f" * 16, source="sim", host="hostA", pid=4242,
                      since_ms=int(time.time() * 1000) - 60_000)  # the highest nonce: it would lose a tie-break
    later = threading.Timer(0.1, lambda: a.declare_token(old.key))
    later.start()
    try:
        with pytest.raises(VehicleIdTaken) as err:
            claim_vehicle_id(b, "fish3", source="sim", host="hostB", settle_s=0.6)
    finally:
        later.join()
    assert err.value.holder == old and "first seen from sim on host hostA, pid 4242" in str(err.value)


def test_a_vehicle_that_did_not_claim_is_recognised_by_its_token_and_telemetry(client: Callable[..., Bus]) -> None:
    a, b = client(), client()
    a.declare_token(protocol.vehicle_alive_key("fish7"))
    pub = a.publisher(protocol.state_key("fish7"))
    stop = threading.Event()

    def publish() -> None:
        seq = 0
        while not stop.wait(0.02):
            pub.put(protocol.State(vid="fish7", source="mavlink", seq=seq, t=seq * 0.02, stamp_ns=time.time_ns(),
                                   mode="idle"))
            seq += 1

    t = threading.Thread(target=publish, daemon=True)
    t.start()
    try:
        assert wait_for(lambda: b.alive("boxfish/fish7/alive") != [], 3)
        with pytest.raises(VehicleIdTaken, match=r"first seen from mavlink, no owner record"):
            claim_vehicle_id(b, "fish7")
    finally:
        stop.set()
        t.join(2)


def test_a_released_or_crashed_claim_frees_the_id(client: Callable[..., Bus], endpoint: str) -> None:
    a = client()
    claim = claim_vehicle_id(a, "fish3", settle_s=0.05)
    with pytest.raises(VehicleIdTaken):
        claim_vehicle_id(client(), "fish3", settle_s=0.05)
    claim.release()
    assert wait_for(lambda: not vehicle_holder(a, "fish3")[0], 3)
    claim_vehicle_id(client(), "fish3", settle_s=0.05).release()

    # a process that holds the id and is killed: its owner token goes with its session
    code = (f"import sys, time; sys.path.insert(0, {str(ROOT)!r})\n"
            "from groundstation.infra.bus import BusConfig, open_session\n"
            "from groundstation.ground.fleet import claim_vehicle_id\n"
            f"b = open_session(BusConfig(mode='client', connect=({endpoint!r},)))\n"
            "claim_vehicle_id(b, 'fish3', source='crashy'); print('claimed', flush=True); time.sleep(60)\n")
    p = subprocess.Popen([PYTHON, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout is not None and p.stdout.readline().strip() == "claimed"
        taken, holder, _ = vehicle_holder(a, "fish3")
        assert taken and holder is not None and holder.source == "crashy" and holder.pid == p.pid
        p.kill()
        p.wait(5)
        assert wait_for(lambda: not vehicle_holder(a, "fish3")[0], 5), "a killed holder kept the id"
        claim_vehicle_id(a, "fish3", settle_s=0.05)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(5)


@pytest.mark.parametrize("round_", range(3))
def test_simultaneous_claims_grant_the_id_exactly_once(client: Callable[..., Bus], round_: int) -> None:
    buses = [client() for _ in range(4)]
    vid = f"race{round_}"
    barrier = threading.Barrier(len(buses))
    won: list[str] = []
    lost: list[str] = []

    def contend(i: int, bus: Bus) -> None:
        barrier.wait(5)
        try:
            claim_vehicle_id(bus, vid, host=f"h{i}")
            won.append(f"h{i}")
        except VehicleIdTaken as exc:
            lost.append(str(exc))

    threads = [threading.Thread(target=contend, args=(i, b)) for i, b in enumerate(buses)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert len(won) == 1 and len(lost) == 3, (won, lost)
    assert all(f"vehicle id '{vid}' is already on the bus" in m for m in lost)
    # the winner is the only owner left
    def owner_hosts() -> list[str]:
        return sorted({r.host for r in map(parse_owner_key, buses[0].alive(f"boxfish/{vid}/owner/**")) if r})

    assert wait_for(lambda: owner_hosts() == won, 3), (owner_hosts(), won)  # the losers withdrew


def test_a_late_conflict_between_joined_networks_is_reported_and_flagged(client: Callable[..., Bus]) -> None:
    # two routers that do not know each other: each grants fish5
    ep1, ep2 = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    r1 = open_router(RouterOptions(listen=(ep1,)))
    r2 = open_router(RouterOptions(listen=(ep2,)))
    r3 = None
    try:
        a, b, watcher = client(ep1), client(ep2), client(ep1)
        seen: list[OwnerRecord] = []
        claim_a = claim_vehicle_id(a, "fish5", host="left", settle_s=0.1, on_conflict=seen.append)
        claim_b = claim_vehicle_id(b, "fish5", host="right", settle_s=0.1)
        feed = FleetFeed(watcher)
        fleet = feed.fleet
        assert wait_for(lambda: _owners(fleet, "fish5") != (), 3)
        assert not _info(fleet, "fish5").duplicate
        # a third router joins the two networks
        r3 = open_router(RouterOptions(listen=(f"tcp/127.0.0.1:{free_port()}",), connect=(ep1, ep2)))
        assert wait_for(lambda: claim_a.conflicts != [], 10), "the conflict was not noticed"
        assert seen == [claim_b.record] and claim_a.conflicts == [claim_b.record]
        assert wait_for(lambda: _info(fleet, "fish5").duplicate, 5)
        assert {o.host for o in _info(fleet, "fish5").owners} == {"left", "right"}
        feed.close()
    finally:
        for r in (r3, r2, r1):
            if r is not None:
                r.close()


def _info(fleet: Fleet, vid: str, now: float | None = None):  # noqa: ANN202 - TelemetrySnapshot
    track = fleet.get(vid)
    assert track is not None, f"{vid} never seen"
    return track.snapshot(now)


def _owners(fleet: Fleet, vid: str) -> tuple[OwnerRecord, ...]:
    track = fleet.get(vid)
    return () if track is None else track.snapshot().owners


def test_fleet_view_follows_presence_rate_and_link_state(client: Callable[..., Bus]) -> None:
    from groundstation.vehicle.sim_node import SimNode

    vbus, gbus = client(), client()
    feed = FleetFeed(gbus)
    fleet = feed.fleet
    try:
        claim = claim_vehicle_id(vbus, "fish4", source="sim", host="simhost", settle_s=0.05)
        node = SimNode(vbus, "fish4", failsafe_s=0.5).start()
        try:
            assert wait_for(lambda: (i := fleet.get("fish4")) is not None and i.alive, 5)
            assert wait_for(lambda: _info(fleet, "fish4").received > 120, 15)  # > the 2 s rate window
            info = _info(fleet, "fish4")
            assert info is not None and info.source == "sim" and info.host == "simhost"
            assert 40.0 <= info.rate_hz <= 60.0, info.rate_hz
            assert info.link == LinkState.OK and not info.duplicate and info.received > 80
            # a ground station comes and goes: the vehicle reports link loss, then failsafe
            presence = gbus.announce_ground_station("gs-t")
            time.sleep(0.5)
            assert _info(fleet, "fish4").link == LinkState.OK
            presence.close()
            assert wait_for(lambda: _info(fleet, "fish4").link == LinkState.FAILSAFE, 5), _info(fleet, "fish4")
        finally:
            node.stop()
            claim.release()
        assert wait_for(lambda: _info(fleet, "fish4").link == LinkState.GONE, 5)
        assert wait_for(lambda: _info(fleet, "fish4").owners == (), 3)
        fleet.forget("fish4")
        assert fleet.vids() == []
    finally:
        feed.close()


def test_boxfish_sim_refuses_to_start_with_a_taken_id(endpoint: str, client: Callable[..., Bus]) -> None:
    holder = client()
    claim_vehicle_id(holder, "fish6", source="sim", host="first")
    holder.declare_token(protocol.vehicle_alive_key("fish6"))
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-m", "groundstation.cli", "sim", "--mode", "client", "--connect", endpoint,
                        "--vehicle-id", "fish6", "--duration", "5"], capture_output=True, text=True, timeout=90,
                       env=env, cwd=str(Path(ROOT)))
    out = r.stdout + r.stderr
    assert r.returncode != 0, f"a second fish6 started:\n{out}"
    assert "vehicle id 'fish6' is already on the bus (first seen from sim on host first" in out, out


def test_fleet_accounting_from_fed_states() -> None:
    fleet = Fleet()
    changes: list[list[str]] = []
    fleet.on_change(lambda: changes.append(fleet.vids()))
    t0, ns0 = 1000.0, 1_700_000_000_000_000_000

    def state(seq: int, flags: int = 0) -> protocol.State:
        return protocol.State(vid="fishA", source="mavlink", seq=seq, t=seq * 0.02, stamp_ns=ns0 + seq * 20_000_000,
                              mode="roll_hold", flags=flags, last_cmd_from="gs-1")

    track = fleet.track("fishA")
    track.set_alive(True)
    for seq in range(100):  # 2 s at 50 Hz, 3 ms after publication each
        if seq in (40, 41):  # two lost
            continue
        track.on_state(state(seq), now_mono=t0 + seq * 0.02, now_ns=ns0 + seq * 20_000_000 + 3_000_000)
    assert not track.on_state(state(99), now_mono=t0 + 1.99)  # a duplicate is ignored
    info = track.snapshot(t0 + 2.0)
    assert info.received == 98 and info.dropped == 2
    assert 47.0 <= info.rate_hz <= 50.0, info.rate_hz
    assert info.latency_ms == pytest.approx(3.0)
    assert (info.link, info.source, info.mode, info.last_cmd_from) == (LinkState.OK, "mavlink", "roll_hold", "gs-1")
    assert track.snapshot(t0 + 3.1).link == LinkState.STALE  # > 1 s without a state
    assert track.snapshot(t0 + 3.1).lost
    track.on_state(state(100, flags=int(protocol.Flags.FAILSAFE)), now_mono=t0 + 3.2)
    assert track.snapshot(t0 + 3.2).link == LinkState.FAILSAFE
    track.on_state(state(101, flags=int(protocol.Flags.LINK_LOST)), now_mono=t0 + 3.22)
    assert track.snapshot(t0 + 3.22).link == LinkState.NO_GS
    track.on_state(state(0), now_mono=t0 + 3.5)  # a restarted vehicle (big step back) counts anew
    assert track.snapshot(t0 + 3.5).received == 101
    track.set_alive(False)
    assert track.snapshot(t0 + 3.5).link == LinkState.GONE
    rec = OwnerRecord(vid="fishA", nonce="00000000000000aa", source="mavlink", host="bridge-pc", pid=7, since_ms=1)
    track.set_owner(rec, True)
    track.set_owner(OwnerRecord(**{**rec.__dict__, "nonce": "00000000000000bb", "host": "other", "since_ms": 2}), True)
    info = track.snapshot()
    assert info.duplicate and info.host == "bridge-pc" and len(info.owners) == 2
    fleet.track("fishB")
    fleet.forget("fishA")
    assert changes == [["fishA"], ["fishA", "fishB"], ["fishB"]]  # membership changes only, each once
