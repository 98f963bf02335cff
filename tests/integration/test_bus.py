"""The zenoh helpers: safe defaults checked on real sockets, guarded callbacks, queries,
liveliness, heartbeats and the client/router modes."""

from __future__ import annotations

import json
import logging
import os
import sys
import threading
import time

import pytest

from groundstation.infra import protocol as P
from groundstation.infra.bus import BusConfig, Request, is_loopback, new_gs_id, open_session, wait_for
from tests.support.child import Child
from tests.support.ports import free_port

LOOPBACK_V4 = "0100007F"
LOOPBACK_V6 = ("00000000000000000000000001000000", "0000000000000000FFFF00000100007F")


def process_sockets(pid: int) -> list[tuple[str, str, str]]:
    """(protocol, local hex address, tcp state) of every inet socket the process holds (/proc)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    out = []
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        with open(f"/proc/net/{proto}") as f:
            next(f)
            for line in f:
                parts = line.split()
                if parts[9] in inodes:
                    out.append((proto, parts[1], parts[3]))
    return out


def exposed(socks: list[tuple[str, str, str]]) -> list[tuple[str, str, str]]:
    """Listening TCP sockets not bound to loopback, and any UDP socket (multicast scouting)."""
    bad = []
    for proto, local, state in socks:
        host = local.split(":")[0]
        if proto.startswith("udp"):
            bad.append((proto, local, state))
        elif state == "0A" and host != LOOPBACK_V4 and host not in LOOPBACK_V6:
            bad.append((proto, local, state))
    return bad


def sockets_of_child(code: str) -> list[tuple[str, str, str]]:
    child = Child([sys.executable, "-c", code], "sockets")
    try:
        child.wait_line("ready", timeout=30)
        time.sleep(0.5)  # let scouting start, if it would
        return process_sockets(child.proc.pid)
    finally:
        child.close()


def test_default_session_listens_on_loopback_only_without_multicast() -> None:
    socks = sockets_of_child("import time\nfrom groundstation.infra.bus import open_session\n"
                             "b = open_session()\nprint('ready', flush=True)\ntime.sleep(30)\n")
    assert any(s[2] == "0A" for s in socks), socks  # it does listen (so the check below means something)
    assert exposed(socks) == [], socks


def test_the_socket_check_catches_zenohs_own_defaults() -> None:
    """Negative control: zenoh's default peer config listens on every interface."""
    socks = sockets_of_child("import time, zenoh\nc = zenoh.Config()\n"
                             "c.insert_json5('scouting/multicast/enabled', 'false')\n"
                             "s = zenoh.open(c)\nprint('ready', flush=True)\ntime.sleep(30)\n")
    assert exposed(socks), socks


def test_config_defaults() -> None:
    c = BusConfig().zenoh_config()
    assert json.loads(c.get_json("mode")) == "peer"
    assert json.loads(c.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False
    assert json.loads(c.get_json("transport/link/tx/lease")) == 1000
    router = BusConfig(mode="router").zenoh_config()
    assert json.loads(router.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(BusConfig(mode="client").zenoh_config().get_json("listen/endpoints")) == []
    with pytest.raises(ValueError):
        BusConfig(mode="broker")
    assert is_loopback("tcp/127.0.0.1:7447") and is_loopback("tcp/[::1]:7447")
    assert not is_loopback("tcp/0.0.0.0:7447") and not is_loopback("tcp/192.168.1.4:7447")


def test_sim_cli_defaults_to_loopback() -> None:
    from groundstation.cli.common import bus_config
    from groundstation.cli.parser import build_parser

    args = build_parser().parse_args(["sim"])
    cfg = bus_config(args)
    assert cfg.listen_endpoints() == ["tcp/127.0.0.1:7447"]
    assert cfg.scouting_multicast is False and cfg.mode == "peer" and cfg.lease_ms == 1000
    args = build_parser().parse_args(["sim", "--listen", "tcp/127.0.0.1:9999", "--connect", "tcp/127.0.0.1:1"])
    assert bus_config(args).listen_endpoints() == ["tcp/127.0.0.1:9999"]
    # --connect without --listen: never the fixed default port, so several vehicles run on one host
    args = build_parser().parse_args(["sim", "--connect", "tcp/127.0.0.1:1"])
    assert bus_config(args).listen_endpoints() == ["tcp/127.0.0.1:0"]
    args = build_parser().parse_args(["sim", "--mode", "client", "--connect", "tcp/127.0.0.1:1"])
    assert bus_config(args).listen_endpoints() == []


@pytest.fixture
def pair():
    port = free_port()
    a = open_session(BusConfig(listen=(f"tcp/127.0.0.1:{port}",)))
    b = open_session(BusConfig(listen=(), connect=(f"tcp/127.0.0.1:{port}",)))
    try:
        yield a, b
    finally:
        b.close()
        a.close()


def test_typed_subscribe_drops_bad_payloads_and_survives_callback_errors(pair, caplog) -> None:
    a, b = pair
    got: list[P.Setpoint] = []
    calls = []

    def boom(msg: P.Setpoint, key: str) -> None:
        calls.append(msg.seq)
        raise RuntimeError("consumer bug")

    b.subscribe("t/sp", P.Setpoint, lambda m, k: got.append(m))
    b.subscribe("t/sp", P.Setpoint, boom)
    pub = a.publisher("t/sp")
    assert wait_for(lambda: (pub.put(P.Setpoint(seq=0)) and False) or bool(got), 10.0)
    c0 = b.counts().get("callback_errors", 0)
    with caplog.at_level(logging.WARNING, logger="groundstation.infra.bus"):
        pub.put_raw(b"\x00garbage")
        pub.put_raw(P.encode(P.Imu(vid="b1", seq=0, t0=0.0, dt=0.01, gyro=[], accel=[])))
        pub.put(P.Setpoint(seq=7, mode="roll_hold"))
        assert wait_for(lambda: any(m.seq == 7 for m in got), 5.0)
    assert [m.seq for m in got if m.seq != 0] == [7]  # seq 0: the route probes
    counts = b.counts()
    assert counts["rejected:Setpoint"] == 4  # 2 bad payloads x 2 subscriptions
    assert counts["callback_errors"] >= c0 + 1 and 7 in calls
    assert "rejected payload" in caplog.text and "consumer bug" in caplog.text


def test_queryable_errors_become_reply_err_without_timeout(pair) -> None:
    a, b = pair

    def handler(req: Request) -> None:
        if req.key.endswith("crash"):
            raise ZeroDivisionError("division by zero")
        if req.payload is not None:
            raise ValueError("read-only")
        req.reply(req.key, P.ParamValue(name="X", value=1.0, unit="-", minimum=0.0, maximum=2.0, default=1.0))

    a.queryable("t/q/*", handler)
    assert wait_for(lambda: bool(b.get("t/q/x", timeout=1.0)), 10.0)
    ok = b.get("t/q/x")
    assert len(ok) == 1 and ok[0].ok and ok[0].decode(P.ParamValue).value == 1.0
    t0 = time.monotonic()
    crash = b.get("t/q/crash", timeout=5.0)
    refused = b.get("t/q/x", payload=P.ParamSet(value=1.0), timeout=5.0)
    assert time.monotonic() - t0 < 4.0  # answered, not timed out
    assert [r.error for r in crash] == ["internal error: ZeroDivisionError: division by zero"]
    assert [r.error for r in refused] == ["read-only"]
    assert a.counts()["query_errors"] == 2
    with pytest.raises(P.ProtocolError, match="read-only"):
        refused[0].decode(P.ParamValue)


def test_liveliness_watch_reports_history_and_changes(pair) -> None:
    a, b = pair
    tok = a.declare_token(P.vehicle_alive_key("v1"))
    a.declare_token(P.gs_alive_key("gs-x"))
    assert wait_for(lambda: b.alive(P.VEHICLE_ALIVE_SELECTOR) == ["boxfish/v1/alive"], 10.0)
    events: list[tuple[str, bool]] = []
    lock = threading.Lock()

    def on_change(key: str, alive: bool) -> None:
        with lock:
            events.append((key, alive))

    b.watch_liveliness(P.VEHICLE_ALIVE_SELECTOR, on_change, history=True)
    assert wait_for(lambda: ("boxfish/v1/alive", True) in events, 5.0)  # present before the watch
    a.undeclare(tok)
    assert wait_for(lambda: ("boxfish/v1/alive", False) in events, 5.0)
    assert all("/gs/" not in k for k, _ in events)


def test_ground_station_presence_token_and_heartbeats(pair) -> None:
    a, b = pair
    gid = new_gs_id()
    assert P.is_valid_id(gid)
    beats: list[P.GsHeartbeat] = []
    b.subscribe(P.GS_HB_SELECTOR, P.GsHeartbeat, lambda m, k: beats.append(m))
    time.sleep(0.3)
    presence = a.announce_ground_station(gid)
    assert wait_for(lambda: b.alive(P.GS_ALIVE_SELECTOR) == [P.gs_alive_key(gid)], 10.0)
    assert wait_for(lambda: len(beats) >= 5, 5.0)
    seqs = [m.seq for m in beats]
    assert seqs == sorted(seqs) and all(m.gs_id == gid for m in beats)
    presence.close()
    assert wait_for(lambda: b.alive(P.GS_ALIVE_SELECTOR) == [], 5.0)
    n = len(beats)
    time.sleep(0.3)
    assert len(beats) == n  # heartbeats stopped


def test_client_and_router_modes() -> None:
    port = free_port()
    router = open_session(BusConfig(mode="router", listen=(f"tcp/127.0.0.1:{port}",)))
    c1 = open_session(BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",)))
    c2 = open_session(BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",)))
    try:
        got: list[P.GsHeartbeat] = []
        c2.subscribe("t/hb", P.GsHeartbeat, lambda m, k: got.append(m))
        pub = c1.publisher("t/hb")
        assert wait_for(lambda: (pub.put(P.GsHeartbeat(gs_id="c1", seq=1, stamp_ns=1)) and False) or bool(got),
                        10.0)
        assert got[0].gs_id == "c1"  # client -> router -> client
    finally:
        c2.close()
        c1.close()
        router.close()
