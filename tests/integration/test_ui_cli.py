"""`boxfish ui` and bare `boxfish` as a user starts them: a real child process serving the page."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import urllib.request

import pytest

from tests.support.ports import ROOT, free_port

URL_RE = re.compile(r"boxfish dashboard: (http://127\.0\.0\.1:(\d+))")


def start(argv: list[str], env: dict[str, str]) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "groundstation.cli", *argv], cwd=str(ROOT), env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True,
                            start_new_session=True)


def wait_line(proc: subprocess.Popen[str], pattern: re.Pattern[str], timeout: float = 90.0
              ) -> tuple[re.Match[str], list[str]]:
    """The first output line matching `pattern` (AssertionError with the output on EOF/timeout)."""
    lines: list[str] = []
    deadline = time.monotonic() + timeout
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line.rstrip())
        m = pattern.search(line)
        if m:
            return m, lines
    raise AssertionError(f"no line matching {pattern.pattern!r}:\n" + "\n".join(lines))


def wait_url(proc: subprocess.Popen[str]) -> tuple[str, list[str]]:
    m, lines = wait_line(proc, URL_RE)
    return m.group(1), lines


def listening_addresses(port: int) -> set[str]:
    """Hex local addresses of the TCP sockets listening on `port` (/proc/net/tcp and tcp6)."""
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for row in f.read().splitlines()[1:]:
                local, state = row.split()[1], row.split()[3]
                addr, hex_port = local.split(":")
                if state == "0A" and int(hex_port, 16) == port:
                    out.add(addr)
    return out


def stop(proc: subprocess.Popen[str]) -> int:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            return proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)
            return -9
    return proc.returncode


def test_bare_boxfish_serves_the_dashboard_with_the_simulator_on_loopback(subprocess_env):
    port = free_port()
    env = dict(subprocess_env, _VISER_PORT_OVERRIDE=str(port))  # viser's own port override
    proc = start([], env)
    try:
        url, lines = wait_url(proc)
        assert url == f"http://127.0.0.1:{port}"
        assert "in-process simulator (boxfish1)" in lines[-1]
        with urllib.request.urlopen(url, timeout=10) as r:
            assert r.status == 200 and b"<html" in r.read(2000).lower()
        # Bound to loopback only (the kernel's table of listening sockets says where).
        assert listening_addresses(port) == {"0100007F"}
    finally:
        assert stop(proc) == 0


@pytest.mark.parametrize("listening", [True, False], ids=["listening socket", "bound socket"])
def test_busy_port_is_refused_with_one_line_naming_port_and_flag(subprocess_env, listening):
    """A --port another process holds is refused (viser alone would serve on the next free port, and the
    operator would open someone else's page): one line, exit 2, nothing served, no traceback."""
    import socket

    with socket.socket() as blocker:
        blocker.bind(("127.0.0.1", 0))
        if listening:
            blocker.listen()
        busy = blocker.getsockname()[1]
        proc = subprocess.run([sys.executable, "-m", "groundstation.cli", "ui", "--port", str(busy), "--duration",
                               "30"], cwd=str(ROOT), env=subprocess_env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert proc.stderr.splitlines() == [f"boxfish ui: error: --port {busy}: port {busy} on 127.0.0.1 is in use "
                                        "(another dashboard or server?); stop it or choose another --port"], proc.stderr
    assert "boxfish dashboard:" not in proc.stdout and "Traceback" not in proc.stdout + proc.stderr


def test_ui_connect_joins_a_headless_sim_as_a_ground_station(subprocess_env):
    """`boxfish ui --connect`: no simulator of its own; it announces itself to the vehicle's network."""
    from groundstation.infra import protocol
    from groundstation.infra.bus import BusConfig, open_session, wait_for

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    sim = start(["sim", "--listen", endpoint, "--vehicle-id", "remote1"], subprocess_env)
    ui = None
    bus = None
    try:
        wait_line(sim, re.compile(r"boxfish sim: vehicle remote1"))
        ui = start(["ui", "--connect", endpoint, "--port", str(free_port()), "--gs-id", "gs-cli"], subprocess_env)
        url, lines = wait_url(ui)
        assert f"zenoh {endpoint}" in lines[-1] and "in-process" not in lines[-1]
        bus = open_session(BusConfig(connect=(endpoint,)))
        assert wait_for(lambda: protocol.gs_alive_key("gs-cli") in bus.alive(protocol.GS_ALIVE_SELECTOR), 20.0)
        assert bus.alive(protocol.VEHICLE_ALIVE_SELECTOR) == [protocol.vehicle_alive_key("remote1")]
    finally:
        if bus is not None:
            bus.close()
        if ui is not None:
            stop(ui)
        stop(sim)
