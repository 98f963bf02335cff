"""README's "The robot path", walked end to end as a new user meets it, on a fresh copy of the checkout.

The commands are not written here: they are parsed from README's section itself (the ```console blocks after a
``<!-- robot-path: KIND -->`` mark; ``$ `` lines are commands, the lines under them what the command prints,
``...`` standing for anything). Each command runs as its own process, verbatim, from a copy of the checkout
holding what git would check out (tracked and new files, nothing ignored, no .pyc) plus this checkout's compiled
kernels (numba's cache files in sim/__pycache__, which numba checks against the source's own hash), so that the
one set-up step, the one README's Quickstart says a first `make` does (`python -m sim.warmup`), finds them
compiled instead of spending minutes compiling them again on a loaded machine. The test
waits for every line README says you should see, in order, then checks what README promises: the dashboard's
page answers, the link card says LINK OK and MAVLINK (when Chromium is installed), and a vehicle's State
without simulator truth reaches the bus through the bridge at the endpoint README's `ui --connect` names (a
zenoh session of the test). Then every process gets SIGTERM and must exit 0.

README's commands use the fixed default ports (zenoh 7447, the dashboard 8080, MAVLink UDP 14550); the test
takes them from the section's text and skips (saying which) if one is held by another process, since the
commands must run as written. A wrong command, flag, endpoint or printed line in README fails the test.
"""

from __future__ import annotations

import math
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from groundstation.infra import protocol
from groundstation.infra.bus import BusConfig, open_session
from tests.support.bus import StateLog
from tests.support.child import Child, wait_until
from tests.support.ports import PYTHON, ROOT, port_is_free

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

SECTION = "## The robot path"
BLOCK_RE = re.compile(r"<!-- robot-path: (?P<kind>[\w-]+) -->\s*```console\n(?P<body>.*?)```", re.S)
ADDR_RE = re.compile(r"127\.0\.0\.1:(\d+)")
WARMUP_S = 600.0  # compiling every numba kernel on a loaded 2-core machine
LINE_S = 240.0  # a printed line (the sitl's first heartbeat waits for its kernels to load)
CHROMIUM = "/usr/bin/chromium"
BOTH = (socket.SOCK_STREAM, socket.SOCK_DGRAM)  # README's ports: zenoh and the dashboard TCP, MAVLink UDP


@dataclass
class Step:
    """One README command and the lines README says it prints (patterns, in order)."""

    command: str
    expect: list[re.Pattern[str]] = field(default_factory=list)

    @property
    def argv(self) -> list[str]:
        return shlex.split(self.command)


def line_pattern(shown: str) -> re.Pattern[str]:
    """A printed line as README shows it: literal, `...` for anything; the whole output line must match."""
    return re.compile(".*".join(re.escape(part) for part in shown.strip().split("...")))


def robot_path(readme: str) -> dict[str, list[Step]]:
    """README's robot-path section, parsed: kind -> its commands in order."""
    assert SECTION in readme, f"README has no {SECTION!r} section"
    section = readme.split(SECTION, 1)[1].split("\n## ", 1)[0]
    out: dict[str, list[Step]] = {}
    for m in BLOCK_RE.finditer(section):
        steps = out.setdefault(m["kind"], [])
        for line in m["body"].splitlines():
            if line.startswith("$ "):
                steps.append(Step(line[2:].strip()))
            elif line.strip():
                assert steps, f"README robot path: output line before any command: {line!r}"
                steps[-1].expect.append(line_pattern(line))
    return out


def fresh_checkout(dest: Path) -> Path:
    """What a clone of this tree holds (git's tracked and new files, nothing ignored) and its compiled kernels,
    copied to `dest`."""
    try:
        listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                                capture_output=True, check=True, timeout=60).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        pytest.skip(f"no git checkout to copy ({e})")
    for name in filter(None, listed.decode().split("\0")):
        src = ROOT / name
        if src.is_file():  # listed but deleted in the working tree: not in the checkout either
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    kernels = ROOT / "sim" / "__pycache__"
    (dest / "sim" / "__pycache__").mkdir(parents=True, exist_ok=True)
    for pattern in ("*.nbi", "*.nbc", "*.sources"):  # a stale one is dropped by sim._jitcache as anywhere
        for cached in kernels.glob(pattern):
            shutil.copy2(cached, dest / "sim" / "__pycache__" / cached.name)
    return dest


class Walk:
    """README's commands as processes, run in the fresh checkout (cwd and import path)."""

    def __init__(self, checkout: Path) -> None:
        self.checkout = checkout
        script = Path(sys.executable).parent / "boxfish"  # the console script a user's `boxfish` is
        self.boxfish = [str(script)] if script.exists() else [PYTHON, "-m", "groundstation.cli"]
        self.children: list[Child] = []

    def argv(self, argv: list[str]) -> list[str]:
        # `env -C DIR PYTHONPATH=DIR`: the checkout's code, not the project the test runner imports.
        return ["env", "-C", str(self.checkout), f"PYTHONPATH={self.checkout}", *argv]

    def run(self, step: Step) -> Child:
        argv = step.argv
        assert argv and argv[0] == "boxfish", f"README robot path: not a boxfish command: {step.command!r}"
        child = Child(self.argv([*self.boxfish, *argv[1:]]), step.command)
        self.children.append(child)
        return child

    def close(self) -> None:
        for child in reversed(self.children):
            child.close()


def _find(child: Child, rx: re.Pattern[str], start: int) -> tuple[int, str] | None:
    """The first output line from index `start` on that matches `rx` as a whole, with its index."""
    lines = child.output().splitlines()
    return next(((i, ln) for i, ln in enumerate(lines) if i >= start and rx.fullmatch(ln)), None)


def expect_lines(child: Child, step: Step, timeout: float = LINE_S) -> list[str]:
    """Every line README shows for `step`, in order, in the process's output (AssertionError otherwise)."""
    found: list[str] = []
    start = 0
    for rx in step.expect:
        hit = wait_until(lambda rx=rx, start=start: _find(child, rx, start), timeout, interval=0.2)
        assert hit, (f"`{step.command}` never printed a line like README's {rx.pattern!r} "
                     f"(rc={child.proc.poll()}):\n{child.output()}")
        start = hit[0] + 1
        found.append(hit[1])
    return found


def option(argv: list[str], name: str) -> str:
    assert name in argv, f"README command {' '.join(argv)!r} has no {name}"
    return argv[argv.index(name) + 1]


@pytest.fixture(scope="module")
def readme_path() -> dict[str, list[Step]]:
    return robot_path((ROOT / "README.md").read_text(encoding="utf-8"))


def test_readme_section_has_the_commands(readme_path: dict[str, list[Step]]) -> None:
    """The section names the three commands of the simulated robot and the serial robot's bridge."""
    sim = [s.argv[:2] for s in readme_path.get("sim", [])]
    assert sim == [["boxfish", "sitl"], ["boxfish", "bridge"], ["boxfish", "ui"]], sim
    assert "--no-truth" in readme_path["sim"][0].argv
    serial = readme_path.get("serial", [])
    assert [s.argv[:2] for s in serial] == [["boxfish", "bridge"], ["boxfish", "ui"]], serial
    assert option(serial[0].argv, "--mavlink").startswith("serial:")
    assert all(s.expect for s in (*readme_path["sim"], *serial)), "every command shows what it prints"


def test_robot_path_from_a_fresh_checkout(readme_path: dict[str, list[Step]], tmp_path: Path) -> None:
    steps = readme_path["sim"]
    ports = sorted({int(p) for s in steps for p in ADDR_RE.findall(s.command + " ".join(r.pattern for r in s.expect))})
    assert ports, "README's robot path names no loopback port"
    if not wait_until(lambda: all(port_is_free(p, BOTH) for p in ports), 30.0, interval=1.0):
        pytest.skip(f"README's commands need 127.0.0.1 ports {ports} free; held: "
                    f"{[p for p in ports if not port_is_free(p, BOTH)]}")
    checkout = fresh_checkout(tmp_path / "checkout")
    walk = Walk(checkout)
    probe = subprocess.run(walk.argv([PYTHON, "-c", "import groundstation; print(groundstation.__file__)"]),
                           capture_output=True, text=True, timeout=60)
    assert probe.stdout.strip().startswith(str(checkout)), f"imports from {probe.stdout!r}, not the checkout"
    warm = subprocess.run(walk.argv([PYTHON, "-m", "sim.warmup"]), capture_output=True, text=True, timeout=WARMUP_S)
    assert warm.returncode == 0, warm.stdout + warm.stderr  # README Quickstart: the first `make` does this
    try:
        children = []
        for step in steps:
            child = walk.run(step)
            expect_lines(child, step)
            children.append(child)
        ui_step = steps[2]
        url_m = re.search(r"http://127\.0\.0\.1:\d+", expect_lines(children[2], ui_step)[0])
        assert url_m, "the dashboard's line names no URL"
        _dashboard_answers(url_m.group(0))
        _state_reaches_the_bus(option(ui_step.argv, "--connect"))
        if Path(CHROMIUM).exists():
            _link_card_says_mavlink(url_m.group(0))
        _serial_bridge_as_written(walk, readme_path["serial"], steps)
        for child in reversed(children):  # the dashboard first, the vehicle last, as a user would
            child.signal(signal.SIGTERM)
            gone = wait_until(lambda c=child: not c.alive(), 10.0)
            code = child.proc.poll()
            # 0: a clean stop; 128 + SIGTERM: the watchdog of groundstation.cli.signals ended a slow teardown
            assert gone and code in (0, 128 + signal.SIGTERM), f"`{child.name}`: {code} after SIGTERM:\n" \
                + child.output()
            assert "Traceback" not in child.output(), child.output()
    finally:
        walk.close()


def _dashboard_answers(url: str) -> None:
    with urllib.request.urlopen(url, timeout=30) as r:
        body = r.read().decode("utf-8", "replace")
        assert r.status == 200 and "<html" in body.lower(), body[:300]


def _state_reaches_the_bus(endpoint: str) -> None:
    """A State of a vehicle without simulator truth arrives at README's endpoint, through the bridge."""
    bus = open_session(BusConfig(listen=(), connect=(endpoint,)))
    try:
        log = StateLog(bus)
        got = log.wait(lambda s: s.source == "mavlink", 30.0)
        assert got is not None, f"no State from the bridge at {endpoint}"
        s = got[1]
        assert s.vid == protocol.DEFAULT_VID and math.isfinite(s.roll) and math.isfinite(s.yaw)
        assert s.true_roll is None and s.true_yaw is None, "--no-truth: no simulator truth in the State"
        assert bus.alive(protocol.VEHICLE_ALIVE_SELECTOR) == [protocol.vehicle_alive_key(protocol.DEFAULT_VID)]
    finally:
        bus.close()


def _link_card_says_mavlink(url: str) -> None:
    """What README says the page shows: LINK OK, source MAVLINK (real robot)."""
    from playwright.sync_api import sync_playwright

    from tests.integration.browser.conftest import CHROMIUM_ARGS, VIEWPORT

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(url + "/?fixedDpr=0.5")
            card = page.locator('[data-link="ok"]')
            card.wait_for(timeout=60_000)
            text = card.inner_text()
            assert "LINK OK" in text and "MAVLINK (real robot)" in text, text
        finally:
            browser.close()


def _serial_bridge_as_written(walk: Walk, serial: list[Step], sim: list[Step]) -> None:
    """The serial robot's commands: the dashboard's is the simulated robot's; the bridge's, run verbatim
    on a machine without that device, gets past the command line and names the device it cannot open."""
    assert serial[1].command == sim[2].command, "the same dashboard command for both robots"
    device = option(serial[0].argv, "--mavlink").split(":")[1]
    if os.path.exists(device):
        return  # a robot may be plugged in here: never open its link from a test
    child = walk.run(serial[0])
    wait_until(lambda: not child.alive(), 120.0, interval=0.2)
    code, out = child.proc.poll(), child.output()
    want = f"boxfish bridge: error: cannot open MAVLink endpoint {option(serial[0].argv, '--mavlink')}: "
    assert code == 1 and want in out and "Traceback" not in out, f"rc={code}:\n{out}"
