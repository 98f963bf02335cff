"""A fleet over a zenoh router across hosts, hosts being Linux network namespaces (tests/netns.py).

Topology (each host joined to the router host by its own veth pair, its own 10.213.k.0/24):

    sim1  (fish1, fish2) --sim1--+
    sim2  (fish3, fish4) --sim2--+-- hub: `boxfish router --acl examples/acl.json5`
    dash  (ground station) --ops0+        (commands accepted only from interface ops0)
    rogue (unauthorised gs) -rogue0+

Every process connects in zenoh client mode to the router address on its own link, so everything
goes through the router and its access control. The "dashboard" is a headless ground station (the
agent below, run as `python tests/test_fleet_netns.py agent ...`): it announces itself
(boxfish/gs/<id>/alive + heartbeats), follows the fleet with the dashboard's VehicleLink
(groundstation.ground.ui.gateway) and answers JSON commands on stdin, one JSON line per command on stdout.

These tests need root (ip netns); they skip, saying why, only where a namespace cannot be created.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from tests.support import netns

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.netns, pytest.mark.timeout(180)]

PY = sys.executable
PORT = 7447
FLEET = {"sim1": ("fish1", "fish2"), "sim2": ("fish3", "fish4")}
VIDS = [v for vs in FLEET.values() for v in vs]
MIN_RATE_HZ = 45.0
FAILSAFE_S = 1.0
FIGURES: dict[str, Any] = {}  # measured here, written to test-artifacts/fleet_netns.json


# ----------------------------------------------------------------------------------------------------
# The headless ground station (runs inside a namespace)


def agent_main(argv: list[str]) -> int:
    from groundstation.ground.ui.gateway import VehicleLink
    from groundstation.infra import protocol
    from groundstation.infra.bus import BusConfig, open_session

    ap = argparse.ArgumentParser(prog="fleet-agent")
    ap.add_argument("--connect", required=True)
    ap.add_argument("--gs-id", required=True)
    ap.add_argument("--report", default="")
    args = ap.parse_args(argv)

    bus = open_session(BusConfig(mode="client", connect=(args.connect,)))
    link = VehicleLink(bus, args.gs_id)  # the dashboard's bus side: presence, heartbeats, the fleet view
    fleet = link.fleet
    seq = 0
    log: list[dict[str, Any]] = []

    def summary() -> dict[str, Any]:
        out = {}
        for v in fleet.snapshots():
            s = v.state
            out[v.vid] = {
                "present": v.alive, "link": str(v.link), "rate_hz": v.rate_hz, "received": v.received,
                "age_s": v.age_s if math.isfinite(v.age_s) else None, "mode": v.mode, "flags": v.flags,
                "source": v.source, "owners": len(v.owners), "last_cmd_from": v.last_cmd_from,
                "commands": s.commands if s else None, "roll_ref": s.roll_ref if s else None,
                "roll": s.roll if s else None, "true_roll": s.true_roll if s else None,
            }
        return out

    def handle(req: dict[str, Any]) -> dict[str, Any]:
        nonlocal seq
        cmd = req["cmd"]
        if cmd == "snapshot":
            return {"ok": True, "vehicles": summary(), "rejected": sum(v.rejected_here for v in fleet.snapshots())}
        if cmd == "measure":
            before = {v.vid: v.received for v in fleet.snapshots()}
            tracks = {vid: fleet.track(vid) for vid in fleet.vids()}
            for tr in tracks.values():
                tr.reset_stats()
            t0 = time.monotonic()
            time.sleep(float(req["seconds"]))
            dt = time.monotonic() - t0
            rates, lat = {}, {}
            for vid, tr in tracks.items():
                rates[vid] = tr.snapshot().received / dt  # received restarted at reset_stats
                ls = sorted(tr.latencies_ms())
                lat[vid] = ls[min(len(ls) - 1, int(0.99 * len(ls)))] if ls else None
            return {"ok": True, "seconds": dt, "rates": rates, "p99_ms": lat, "before": before}
        if cmd == "setpoint":
            seq += 1
            sp = protocol.Setpoint(seq=seq, gs_id=args.gs_id, mode=req.get("mode", "roll_hold"),
                                   roll_ref=float(req.get("roll_ref", 0.0)), stamp_ns=time.time_ns())
            bus.put(protocol.setpoint_key(req["vid"]), sp)
            return {"ok": True, "seq": seq}
        if cmd == "param_set":
            payload = protocol.ParamSet(value=float(req["value"]), gs_id=args.gs_id)
            replies = bus.get(protocol.param_key(req["vid"], req["name"]), payload=payload, timeout=1.0)
            return {"ok": True, "replies": len(replies), "errors": [r.error for r in replies if not r.ok]}
        if cmd == "param_list":
            replies = bus.get(protocol.param_list_selector(req["vid"]), timeout=1.0)
            return {"ok": True, "replies": len(replies)}
        if cmd == "gs_alive":
            return {"ok": True, "keys": bus.alive(protocol.GS_ALIVE_SELECTOR, timeout=0.5)}
        return {"ok": False, "error": f"unknown command {cmd!r}"}

    print(json.dumps({"ok": True, "ready": args.gs_id}), flush=True)
    try:
        for line in sys.stdin:
            if not line.strip():
                continue
            req = json.loads(line)
            if req.get("cmd") == "quit":
                break
            try:
                rep = handle(req)
            except Exception as exc:  # report, keep serving
                rep = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
            log.append({"req": req, "rep": rep})
            print(json.dumps(rep), flush=True)
    finally:
        if args.report:
            Path(args.report).write_text(json.dumps({"gs_id": args.gs_id, "log": log, "final": summary()},
                                                    indent=1))
        link.close()
        bus.close()
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["agent"]:
        sys.exit(agent_main(sys.argv[2:]))
    sys.exit("usage: test_fleet_netns.py agent --connect ENDPOINT --gs-id ID [--report FILE]")


# ----------------------------------------------------------------------------------------------------
# Test-side helpers

_LOG_TIME = re.compile(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d),(\d{3}) ")


class Proc:
    """A child process inside a namespace whose output lines are collected with their arrival time."""

    def __init__(self, topo: netns.Topology, host: str, argv: list[str], env: dict[str, str],
                 stdin: bool = False) -> None:
        self.argv = argv
        self.lines: list[tuple[float, str]] = []
        self.replies: queue.Queue[str] = queue.Queue()
        self.p = topo.popen(host, argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.PIPE if stdin else subprocess.DEVNULL)
        for stream, is_out in ((self.p.stdout, True), (self.p.stderr, False)):
            threading.Thread(target=self._read, args=(stream, is_out), daemon=True).start()

    def _read(self, stream: Any, is_out: bool) -> None:
        for raw in iter(stream.readline, b""):
            line = raw.decode("utf-8", "replace").rstrip("\n")
            self.lines.append((time.time(), line))
            if is_out and line.startswith("{"):
                self.replies.put(line)

    def text(self) -> str:
        return "\n".join(line for _, line in self.lines)

    def wait_line(self, pattern: str, timeout: float) -> str | None:
        deadline = time.monotonic() + timeout
        rx = re.compile(pattern)
        while time.monotonic() < deadline:
            for _, line in list(self.lines):
                if rx.search(line):
                    return line
            if self.p.poll() is not None:
                time.sleep(0.2)
                return next((line for _, line in self.lines if rx.search(line)), None)
            time.sleep(0.05)
        return None

    def events(self, pattern: str, since: float) -> list[tuple[float, str]]:
        """Lines matching `pattern` that arrived after `since` (wall clock), each with the time its
        log record was written (parsed from the logging prefix) or, failing that, its arrival."""
        rx = re.compile(pattern)
        out = []
        for arrived, line in list(self.lines):
            if arrived < since or not rx.search(line):
                continue
            m = _LOG_TIME.match(line)
            stamp = arrived
            if m:
                stamp = time.mktime(time.strptime(m.group(1), "%Y-%m-%d %H:%M:%S")) + int(m.group(2)) / 1000
            out.append((stamp, line))
        return out


class Agent(Proc):
    def call(self, timeout: float = 10.0, **req: Any) -> dict[str, Any]:
        assert self.p.poll() is None, f"agent exited:\n{self.text()[-3000:]}"
        assert self.p.stdin is not None
        self.p.stdin.write((json.dumps(req) + "\n").encode())
        self.p.stdin.flush()
        try:
            return json.loads(self.replies.get(timeout=timeout))
        except queue.Empty:
            raise AssertionError(f"agent did not answer {req} in {timeout} s:\n{self.text()[-3000:]}") from None

    def wait_vehicles(self, predicate: Any, timeout: float) -> dict[str, Any]:
        """Poll snapshots until predicate(vehicles) holds; the last snapshot either way."""
        deadline = time.monotonic() + timeout
        snap: dict[str, Any] = {}
        while time.monotonic() < deadline:
            snap = self.call(cmd="snapshot")["vehicles"]
            if predicate(snap):
                return snap
            time.sleep(0.2)
        return snap


def _all_flowing(snap: dict[str, Any]) -> bool:
    return all(v in snap and snap[v]["present"] and snap[v]["age_s"] is not None and snap[v]["age_s"] < 0.3
               for v in VIDS)


class Fleet:
    """The running multi-host fleet of this module."""

    def __init__(self, topo: netns.Topology, env: dict[str, str], tmp: Path) -> None:
        self.topo = topo
        self.env = env
        self.tmp = tmp
        self.router: Proc | None = None
        self.sims: dict[str, Proc] = {}
        # `boxfish router` without the rest of the CLI's imports (tests/test_router.py runs the CLI itself):
        # the restart below is timed, and on a loaded machine those imports take seconds
        self.router_argv = [PY, "-m", "groundstation.cli", "router", "--acl", str(ROOT / "examples" / "acl.json5")]
        for h in topo.hosts.values():
            self.router_argv += ["--listen", f"tcp/{h.hub_addr}:{PORT}"]

    def endpoint(self, host: str) -> str:
        return f"tcp/{self.topo.hosts[host].hub_addr}:{PORT}"

    def start_router(self) -> Proc:
        self.router = Proc(self.topo, "hub", self.router_argv, self.env)
        assert self.router.wait_line(r"listening on", 30), f"router did not start:\n{self.router.text()}"
        return self.router

    def sim_argv(self, host: str, vid: str, *extra: str) -> list[str]:
        return [PY, "-m", "groundstation.cli", "sim", "--mode", "client", "--connect", self.endpoint(host),
                "--vehicle-id", vid, "--failsafe-s", str(FAILSAFE_S), *extra]

    def start(self) -> None:
        self.start_router()
        for host, vids in FLEET.items():
            for vid in vids:
                self.sims[vid] = Proc(self.topo, host, self.sim_argv(host, vid), self.env)
        self.dash = Agent(self.topo, "dash", [PY, __file__, "agent", "--connect", self.endpoint("dash"),
                                             "--gs-id", "dash", "--report", str(self.tmp / "dash.json")],
                          self.env, stdin=True)
        self.rogue = Agent(self.topo, "rogue", [PY, __file__, "agent", "--connect", self.endpoint("rogue"),
                                               "--gs-id", "rogue"], self.env, stdin=True)
        for vid, p in self.sims.items():
            assert p.wait_line(r"boxfish sim: vehicle", 60), f"{vid} did not start:\n{p.text()}"
        for a in (self.dash, self.rogue):
            assert json.loads(a.replies.get(timeout=60)).get("ready"), a.text()


# ----------------------------------------------------------------------------------------------------
# The module's fleet


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Any:
    reason = netns.probe()
    if reason is not None:
        pytest.skip(f"network namespaces unavailable: {reason}")
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    topo = netns.Topology({"sim1": "sim1", "sim2": "sim2", "dash": "ops0", "rogue": "rogue0"}, tag="fleet")
    try:
        topo.create()
    except netns.AddressRangeInUse as exc:
        pytest.fail(f"refusing to run: {exc}")
    try:
        f = Fleet(topo, env, tmp_path_factory.mktemp("fleet"))
        f.start()
        snap = f.dash.wait_vehicles(_all_flowing, 30)
        assert _all_flowing(snap), f"not every vehicle reached the dashboard: {snap}"
        yield f
    finally:
        created = list(topo.created)
        topo.destroy()
        (ROOT / "test-artifacts").mkdir(exist_ok=True)
        (ROOT / "test-artifacts" / "fleet_netns.json").write_text(json.dumps(FIGURES, indent=1))
        assert not set(created) & set(netns.list_namespaces()), "namespaces left behind"


def test_addresses_exist_only_inside_the_namespaces(fleet: Fleet) -> None:
    root = subprocess.run(["ip", "-4", "-o", "addr", "show"], capture_output=True, text=True, check=True).stdout
    assert "10.213." not in root
    for host in fleet.topo.hosts.values():
        assert host.addr in fleet.topo.addresses(host.name)
        assert host.hub_addr in fleet.topo.addresses("hub")


def test_every_vehicle_reaches_the_dashboard_host_at_45_hz(fleet: Fleet) -> None:
    m = fleet.dash.call(cmd="measure", seconds=3.0, timeout=15)
    FIGURES["rates_hz"], FIGURES["p99_latency_ms"] = m["rates"], m["p99_ms"]
    assert sorted(m["rates"]) == sorted(VIDS), m
    slow = {v: r for v, r in m["rates"].items() if r < MIN_RATE_HZ}
    assert not slow, f"vehicles under {MIN_RATE_HZ} Hz at the dashboard host: {slow} (all: {m['rates']})"
    snap = fleet.dash.call(cmd="snapshot")["vehicles"]
    assert {snap[v]["source"] for v in VIDS} == {"sim"}
    # the rogue host is connected too (it is only refused commands): it receives the telemetry
    rogue = fleet.rogue.wait_vehicles(_all_flowing, 5)
    assert _all_flowing(rogue), rogue


def test_a_setpoint_to_one_vehicle_changes_that_vehicle_only(fleet: Fleet) -> None:
    before = fleet.dash.call(cmd="snapshot")["vehicles"]
    fleet.dash.call(cmd="setpoint", vid="fish2", mode="roll_hold", roll_ref=0.35)
    snap = fleet.dash.wait_vehicles(
        lambda s: s["fish2"]["mode"] == "roll_hold" and abs(s["fish2"]["roll_ref"] - 0.35) < 1e-9
        and s["fish2"]["true_roll"] > 0.15, 6)
    assert snap["fish2"]["mode"] == "roll_hold" and snap["fish2"]["last_cmd_from"] == "dash", snap["fish2"]
    assert snap["fish2"]["true_roll"] > 0.15, f"fish2 did not roll towards 0.35 rad: {snap['fish2']}"
    assert snap["fish2"]["commands"] == before["fish2"]["commands"] + 1
    for vid in VIDS:
        if vid == "fish2":
            continue
        v, b = snap[vid], before[vid]
        assert (v["mode"], v["roll_ref"], v["commands"]) == (b["mode"], b["roll_ref"], b["commands"]), (vid, v, b)
        assert abs(v["true_roll"]) < 0.1, (vid, v)


def test_an_unauthorised_host_cannot_command_a_vehicle(fleet: Fleet) -> None:
    before = fleet.dash.call(cmd="snapshot")["vehicles"]["fish3"]
    fleet.rogue.call(cmd="setpoint", vid="fish3", mode="roll_hold", roll_ref=-0.4)
    denied = fleet.rogue.call(cmd="param_set", vid="fish3", name="ROLL_KP", value=0.5)
    assert denied["replies"] == 0, denied  # the query never reached the vehicle: nothing answers
    assert fleet.rogue.call(cmd="param_list", vid="fish3")["replies"] == 0
    time.sleep(1.0)
    after = fleet.dash.call(cmd="snapshot")["vehicles"]["fish3"]
    assert after["last_cmd_from"] != "rogue" and after["commands"] == before["commands"], after
    assert after["mode"] == before["mode"] and after["roll_ref"] == before["roll_ref"], after
    # the same commands from the operators' interface do arrive (so the rogue's were really refused)
    assert fleet.dash.call(cmd="param_list", vid="fish3")["replies"] > 5
    fleet.dash.call(cmd="setpoint", vid="fish3", mode="roll_hold", roll_ref=-0.2)
    snap = fleet.dash.wait_vehicles(lambda s: s["fish3"]["last_cmd_from"] == "dash", 5)
    assert snap["fish3"]["commands"] == before["commands"] + 1 and snap["fish3"]["roll_ref"] == -0.2


def test_a_duplicate_vehicle_id_on_another_host_is_refused(fleet: Fleet) -> None:
    # fish1 runs on sim1; a second fish1 on sim2 must refuse to start (bounded by --duration)
    r = fleet.topo.run("sim2", fleet.sim_argv("sim2", "fish1", "--duration", "8"), timeout=60, env=fleet.env)
    out = r.stdout + r.stderr
    assert r.returncode != 0, f"a second fish1 started:\n{out}"
    assert "vehicle id 'fish1' is already on the bus" in out, out
    snap = fleet.dash.call(cmd="snapshot")["vehicles"]
    assert snap["fish1"]["owners"] <= 1 and snap["fish1"]["present"], snap["fish1"]


def test_killing_the_router_fails_safe_and_a_restart_recovers(fleet: Fleet) -> None:
    assert fleet.router is not None
    pids = {v: p.p.pid for v, p in fleet.sims.items()}
    for vid in VIDS:  # every vehicle under command before the loss
        fleet.dash.call(cmd="setpoint", vid=vid, mode="roll_hold", roll_ref=0.1)
    snap = fleet.dash.wait_vehicles(lambda s: all(s[v]["mode"] == "roll_hold" and not s[v]["flags"] & 1
                                                  for v in VIDS), 5)
    assert all(snap[v]["mode"] == "roll_hold" for v in VIDS), snap

    killed_at = time.time()
    fleet.router.p.send_signal(signal.SIGKILL)
    fleet.router.p.wait(timeout=5)
    time.sleep(FAILSAFE_S + 1.5)
    for vid, p in fleet.sims.items():
        ev = p.events(rf"vehicle {vid}: failsafe", killed_at)
        assert ev, f"{vid} logged no failsafe after the router was killed:\n{p.text()[-2000:]}"
        delay = ev[0][0] - killed_at
        FIGURES.setdefault("failsafe_after_router_kill_s", {})[vid] = round(delay, 3)
        assert delay <= 1.5, f"{vid} entered failsafe {delay:.2f} s after the router died: {ev[0][1]}"

    fleet.start_router()  # same endpoints; nobody else restarts
    restarted = time.monotonic()  # the new router listens from here
    snap = fleet.dash.wait_vehicles(_all_flowing, 15)
    assert _all_flowing(snap), f"telemetry did not come back after the router restart: {snap}"
    FIGURES["telemetry_back_after_restart_s"] = round(time.monotonic() - restarted, 2)
    assert all(snap[v]["flags"] & 1 for v in VIDS), f"vehicles should still be in failsafe: {snap}"
    for vid in VIDS:  # a fresh setpoint ends the failsafe
        fleet.dash.call(cmd="setpoint", vid=vid, mode="roll_hold", roll_ref=-0.1)
    snap = fleet.dash.wait_vehicles(lambda s: all(not s[v]["flags"] & 1 and s[v]["roll_ref"] == -0.1
                                                  for v in VIDS), 8)
    assert all(not snap[v]["flags"] & 1 and snap[v]["roll_ref"] == -0.1 for v in VIDS), snap
    FIGURES["flying_again_after_restart_s"] = round(time.monotonic() - restarted, 2)
    m = fleet.dash.call(cmd="measure", seconds=2.0, timeout=15)
    FIGURES["rates_after_restart_hz"] = m["rates"]
    assert all(m["rates"][v] >= MIN_RATE_HZ for v in VIDS), m["rates"]
    assert {v: p.p.pid for v, p in fleet.sims.items()} == pids
    assert all(p.p.poll() is None for p in fleet.sims.values()), "a vehicle process died"
    assert fleet.dash.p.poll() is None
