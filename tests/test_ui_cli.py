"""`boxfish ui` and bare `boxfish` as a user starts them: a real child process serving the page."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import urllib.request

from conftest import ROOT, free_port

URL_RE = re.compile(r"boxfish dashboard: (http://127\.0\.0\.1:(\d+))")


def start(argv: list[str], env: dict[str, str]) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "groundstation.cli", *argv], cwd=str(ROOT), env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True,
                            start_new_session=True)


def wait_url(proc: subprocess.Popen[str], timeout: float = 90.0) -> tuple[str, list[str]]:
    lines: list[str] = []
    deadline = time.monotonic() + timeout
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line.rstrip())
        m = URL_RE.search(line)
        if m:
            return m.group(1), lines
    raise AssertionError("no dashboard URL printed:\n" + "\n".join(lines))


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


def test_busy_port_is_replaced_and_the_real_url_printed(subprocess_env):
    import socket

    with socket.socket() as blocker:
        blocker.bind(("127.0.0.1", 0))
        blocker.listen()
        busy = blocker.getsockname()[1]
        proc = start(["ui", "--port", str(busy), "--no-sim", "--duration", "30"], subprocess_env)
        try:
            url, lines = wait_url(proc)
            assert url != f"http://127.0.0.1:{busy}"
            with urllib.request.urlopen(url, timeout=10) as r:
                assert r.status == 200
        finally:
            stop(proc)
