"""`boxfish bridge` says where a dashboard connects: the same default listener as `boxfish sim`, printed
once its bus is open, in the same words; the printed endpoint is where the vehicle really is.

Real processes: the bridge as a child (`boxfish bridge`), a test zenoh session that connects to the endpoint
the bridge printed and finds the bridge's vehicle-id claim there (its owner token exists from the moment the
bus is open, before any MAVLink vehicle is heard: so the endpoint is proven without a vehicle).
"""

from __future__ import annotations

import re
import signal
import socket

import pytest

from groundstation.cli.common import bus_config
from groundstation.cli.parser import build_parser
from groundstation.infra import protocol
from groundstation.infra.bus import BusConfig, open_session, wait_for
from tests.support.child import Child, wait_until
from tests.support.ports import free_port, free_udp_port, port_is_free

LINE_RE = re.compile(r"^boxfish bridge: vehicle (\S+) on zenoh (\w+), listening on (\S+); MAVLink (\S+), "
                     r"(\w+) control, waiting for the vehicle's heartbeat$")
SIM_LINE_RE = re.compile(r"^boxfish sim: vehicle (\S+) on zenoh (\w+), listening on (\S+)$")


def _default_listen(command: list[str]) -> list[str]:
    return bus_config(build_parser().parse_args(command)).listen_endpoints()


def _owner_at(endpoint: str, vid: str) -> bool:
    """Whether the vehicle-id claim of `vid` is visible from a session that connects to `endpoint` only."""
    bus = open_session(BusConfig(listen=(), connect=(endpoint,)))
    try:
        return wait_for(lambda: bool(bus.alive(protocol.owner_selector(vid))), 20.0, interval=0.2)
    finally:
        bus.close()


def _stop(child: Child) -> None:
    child.signal(signal.SIGTERM)
    assert wait_until(lambda: not child.alive(), 10.0), child.output()
    assert "Traceback" not in child.output(), child.output()


def test_bridge_and_sim_take_the_same_default_listener() -> None:
    """What the parser gives both commands without --listen/--connect (and with --connect: no fixed port)."""
    bridge, sim = _default_listen(["bridge"]), _default_listen(["sim"])
    assert bridge == sim == ["tcp/127.0.0.1:7447"]
    assert _default_listen(["bridge", "--connect", "tcp/127.0.0.1:7000"]) == ["tcp/127.0.0.1:0"]


def test_bridge_prints_its_default_endpoint_and_a_dashboard_finds_it_there() -> None:
    endpoint = _default_listen(["bridge"])[0]
    port = int(endpoint.rsplit(":", 1)[1])
    if not wait_until(lambda: port_is_free(port), 20.0, interval=0.5):
        pytest.skip(f"the default zenoh port {port} is held by another process on this machine")
    mavlink = f"udpin:127.0.0.1:{free_udp_port()}"
    bridge = Child.boxfish("bridge", "--mavlink", mavlink, name="bridge")
    try:
        m = bridge.wait_match(LINE_RE)
        assert m.groups() == (protocol.DEFAULT_VID, "peer", endpoint, mavlink, "onboard"), m.string
        assert _owner_at(m.group(3), protocol.DEFAULT_VID), bridge.output()
        _stop(bridge)
    finally:
        bridge.close()


def test_bridge_prints_the_listen_endpoint_it_was_given_in_sims_words() -> None:
    """--listen: printed as given, usable as printed; the wording is the sim's (one helper prints both)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bridge = Child.boxfish("bridge", "--mavlink", f"udpin:127.0.0.1:{free_udp_port()}", "--listen", endpoint,
                           "--vehicle-id", "bridged1", name="bridge")
    sim_endpoint = f"tcp/127.0.0.1:{free_port()}"
    sim = Child.boxfish("sim", "--listen", sim_endpoint, "--vehicle-id", "simmed1", name="sim")
    try:
        m = bridge.wait_match(LINE_RE)
        assert m.group(1, 2, 3) == ("bridged1", "peer", endpoint), m.string
        s = sim.wait_match(SIM_LINE_RE)
        assert s.group(1, 2, 3) == ("simmed1", "peer", sim_endpoint), s.string
        assert _owner_at(m.group(3), "bridged1"), bridge.output()
        for child in (bridge, sim):
            _stop(child)
    finally:
        bridge.close()
        sim.close()


def test_bridge_on_a_taken_listen_port_is_one_line() -> None:
    with socket.socket() as blocker:
        blocker.bind(("127.0.0.1", 0))
        blocker.listen()
        port = blocker.getsockname()[1]
        bridge = Child.boxfish("bridge", "--mavlink", f"udpin:127.0.0.1:{free_udp_port()}", "--listen",
                               f"tcp/127.0.0.1:{port}", name="bridge")
        try:
            assert wait_until(lambda: not bridge.alive(), 90.0), bridge.output()
            out = [ln for ln in bridge.output().splitlines() if " INFO " not in ln]
            assert bridge.proc.returncode == 1, bridge.output()
            assert out == [f"boxfish bridge: error: 127.0.0.1:{port} is already in use (another boxfish process?): "
                           "pick another port with --listen tcp/127.0.0.1:PORT, or --connect to the process that "
                           "has it"], bridge.output()
        finally:
            bridge.close()
