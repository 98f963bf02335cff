"""`boxfish router` on loopback: the CLI, chained routers, and access control (examples/acl.json5)."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from groundstation.infra import protocol
from groundstation.infra.bus import Bus, BusConfig, open_session, wait_for
from groundstation.infra.router import (
    DEFAULT_LISTEN,
    AclError,
    RouterOptions,
    load_acl,
    open_router,
    router_config,
    run_router,
)
from groundstation.vehicle.sim_node import SimNode
from tests.support.ports import PYTHON, ROOT, free_port

pytestmark = pytest.mark.timeout(120)
EXAMPLE_ACL = ROOT / "examples" / "acl.json5"


class RouterProc:
    """`boxfish router ...` as a child process; its output is read line by line."""

    def __init__(self, *args: str, env: dict[str, str]) -> None:
        self.p = subprocess.Popen([PYTHON, "-m", "groundstation.cli", "router", *args], stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True, env=env, cwd=str(ROOT))
        self.out: list[str] = []

    def wait_ready(self, timeout: float = 60.0) -> str:
        deadline = time.monotonic() + timeout
        assert self.p.stdout is not None
        while time.monotonic() < deadline:
            line = self.p.stdout.readline()
            if not line:
                break
            self.out.append(line)
            if "listening on" in line:
                return line
        raise AssertionError(f"router did not start: {''.join(self.out)}")

    def stop(self, sig: int = signal.SIGTERM) -> tuple[int, str]:
        if self.p.poll() is None:
            self.p.send_signal(sig)
        try:
            rest, _ = self.p.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            self.p.kill()
            rest, _ = self.p.communicate(timeout=5)
        return self.p.returncode, "".join(self.out) + (rest or "")


@pytest.fixture
def routers(subprocess_env: dict[str, str]) -> Iterator[Callable[..., RouterProc]]:
    started: list[RouterProc] = []

    def start(*args: str) -> RouterProc:
        r = RouterProc(*args, env=subprocess_env)
        started.append(r)
        return r

    try:
        yield start
    finally:
        for r in started:
            r.stop(signal.SIGKILL)


@pytest.fixture
def clients() -> Iterator[Callable[[str], Bus]]:
    buses: list[Bus] = []

    def make(ep: str) -> Bus:
        b = open_session(BusConfig(mode="client", connect=(ep,)))
        buses.append(b)
        return b

    try:
        yield make
    finally:
        for b in reversed(buses):
            b.close()


def _states(bus: Bus, vid: str) -> list[protocol.State]:
    got: list[protocol.State] = []
    bus.subscribe(protocol.state_key(vid), protocol.State, lambda m, k: got.append(m))
    return got


def test_router_config_has_the_safe_defaults() -> None:
    conf = router_config(RouterOptions())
    get = lambda k: json.loads(conf.get_json(k))  # noqa: E731
    assert DEFAULT_LISTEN == "tcp/127.0.0.1:7447" and get("mode") == "router"
    assert get("listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert get("scouting/multicast/enabled") is False and get("scouting/delay") == 0
    assert get("transport/link/tx/lease") == 1000
    assert get("connect/exit_on_failure") is False and get("connect/timeout_ms") == -1
    assert get("access_control/enabled") is False


def test_boxfish_router_routes_vehicles_and_stops_cleanly(routers: Callable[..., RouterProc],
                                                           clients: Callable[[str], Bus]) -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = routers("--listen", ep)
    assert ep in router.wait_ready()
    vbus, gbus = clients(ep), clients(ep)
    got = _states(gbus, "fish1")
    with SimNode(vbus, "fish1"):
        assert wait_for(lambda: len(got) >= 10, 20), "no state through the router"
        assert gbus.alive(protocol.VEHICLE_ALIVE_SELECTOR) == ["boxfish/fish1/alive"]
        code, out = router.stop(signal.SIGTERM)
        assert code == 0 and "boxfish router stopped" in out, out
        time.sleep(0.3)
        n = len(got)
        time.sleep(0.5)
        assert len(got) == n, "states still flow with the router gone: the clients were not using it"


def test_chained_routers_carry_telemetry_liveliness_and_commands(routers: Callable[..., RouterProc],
                                                                  clients: Callable[[str], Bus]) -> None:
    ep_a, ep_b = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    b = routers("--listen", ep_b, "--connect", ep_a)  # started first: it keeps retrying A
    assert f"connecting to {ep_a}" in b.wait_ready()
    a = open_router(RouterOptions(listen=(ep_a,)))  # the same router, in-process
    try:
        vbus, gbus = clients(ep_a), clients(ep_b)  # the vehicle on A, the ground station on B
        got = _states(gbus, "fish2")
        with SimNode(vbus, "fish2"):
            assert wait_for(lambda: len(got) >= 10, 20), "no state across the router chain"
            assert wait_for(lambda: gbus.alive(protocol.VEHICLE_ALIVE_SELECTOR) == ["boxfish/fish2/alive"], 5)
            gbus.put(protocol.setpoint_key("fish2"), protocol.Setpoint(gs_id="gsb", mode="roll_hold", roll_ref=0.2))
            assert wait_for(lambda: got[-1].last_cmd_from == "gsb" and got[-1].roll_ref == 0.2, 5), got[-1]
            replies = gbus.get(protocol.param_list_selector("fish2"), timeout=2.0)
            assert len(replies) > 5 and all(r.ok for r in replies)
    finally:
        a.close()
    code, out = b.stop(signal.SIGINT)
    assert code == 0 and "stopped" in out, out


def _allow_lo(tmp_path: Path) -> Path:
    text = EXAMPLE_ACL.read_text()
    assert 'interfaces: ["ops0"]' in text
    path = tmp_path / "acl-lo.json5"
    path.write_text(text.replace('interfaces: ["ops0"]', 'interfaces: ["lo"]'))
    return path


@pytest.mark.parametrize("operators_on_lo", [False, True])
def test_access_control_limits_commands_to_the_operators_interface(
        clients: Callable[[str], Bus], tmp_path: Path, operators_on_lo: bool) -> None:
    acl = _allow_lo(tmp_path) if operators_on_lo else EXAMPLE_ACL
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = open_router(RouterOptions(listen=(ep,), acl_file=acl))
    try:
        _fly_through_acl(clients(ep), clients(ep), operators_on_lo)
    finally:
        router.close()


def _fly_through_acl(vbus: Bus, gbus: Bus, operators_on_lo: bool) -> None:
    got = _states(gbus, "fish3")
    with SimNode(vbus, "fish3") as node:
        presence = gbus.announce_ground_station("ops")  # liveliness and heartbeats pass either way
        assert wait_for(lambda: len(got) >= 10, 20), "telemetry must pass the ACL"
        assert wait_for(lambda: vbus.alive(protocol.GS_ALIVE_SELECTOR) == ["boxfish/gs/ops/alive"], 5)
        gbus.put(protocol.setpoint_key("fish3"), protocol.Setpoint(gs_id="ops", mode="roll_hold", roll_ref=0.3))
        params = gbus.get(protocol.param_list_selector("fish3"), timeout=1.0)
        if operators_on_lo:
            assert wait_for(lambda: got[-1].last_cmd_from == "ops", 5), got[-1]
            assert node.commands == 1 and len(params) > 5
        else:
            time.sleep(1.0)
            assert node.commands == 0 and got[-1].last_cmd_from == "" and got[-1].mode == "idle"
            assert params == [], "a parameter query passed the ACL"
        presence.close()


def test_a_bad_acl_file_stops_the_router_with_a_clear_reason(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json5"
    bad.write_text(EXAMPLE_ACL.read_text().replace("default_permission", "default_permision"))
    with pytest.raises(AclError, match="not a valid zenoh config"):
        load_acl(bad)
    off = tmp_path / "off.json5"
    off.write_text(EXAMPLE_ACL.read_text().replace("enabled: true", "enabled: false"))
    with pytest.raises(AclError, match="not enabled"):
        load_acl(off)
    assert load_acl(EXAMPLE_ACL)["default_permission"] == "deny"
    with pytest.raises(AclError, match="not a valid zenoh config") as err:
        run_router(RouterOptions(listen=(f"tcp/127.0.0.1:{free_port()}",), acl_file=bad))
    assert str(bad) in str(err.value)


def test_a_taken_endpoint_is_reported(clients: Callable[[str], Bus]) -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    first = open_router(RouterOptions(listen=(ep,)))
    try:
        with pytest.raises(Exception, match="in use"):
            run_router(RouterOptions(listen=(ep,)))
    finally:
        first.close()
