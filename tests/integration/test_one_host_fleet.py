"""Several vehicles on one host behind one router: `boxfish router` plus three `boxfish sim --connect` on
this machine (no --listen: none of them takes the fixed port), every vehicle at >= 45 Hz through the
router to a client, and a duplicate vehicle id still refused."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import pytest

from groundstation.infra import protocol
from groundstation.infra.bus import BusConfig, open_session, wait_for
from tests.support.child import Child, child_env
from tests.support.ports import ROOT, free_port

pytestmark = pytest.mark.timeout(240)
VIDS = ("fishA", "fishB", "fishC")


def test_three_sims_on_one_host_behind_one_router() -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = Child.boxfish("router", "--listen", ep, name="router")
    sims: list[Child] = []
    bus = None
    try:
        router.wait_line("listening on", 60.0)
        sims = [Child.boxfish("sim", "--connect", ep, "--vehicle-id", vid, name=vid) for vid in VIDS]
        for s in sims:
            s.wait_line("boxfish sim: vehicle", 90.0)
        bus = open_session(BusConfig(mode="client", connect=(ep,)))
        lock = threading.Lock()
        arrivals: dict[str, list[float]] = {v: [] for v in VIDS}

        def on_state(m: protocol.State, key: str) -> None:
            with lock:
                arrivals[m.vid].append(time.monotonic())

        bus.subscribe(protocol.STATE_SELECTOR, protocol.State, on_state)
        assert wait_for(lambda: all(arrivals[v] for v in VIDS), 30.0), {v: len(a) for v, a in arrivals.items()}
        time.sleep(2.0)  # past the sims' start-up
        t0 = time.monotonic()
        time.sleep(4.0)
        t1 = time.monotonic()
        with lock:
            rates = {v: sum(1 for a in arrivals[v] if t0 <= a < t1) / (t1 - t0) for v in VIDS}
        print("rates through the router:", {v: round(r, 1) for v, r in rates.items()})
        assert all(r >= 45.0 for r in rates.values()), rates
        for s in sims:
            assert s.alive() and "Traceback" not in s.output(), s.output()
            assert "Address already in use" not in s.output()

        dup = subprocess.run([sys.executable, "-m", "groundstation.cli", "sim", "--connect", ep, "--vehicle-id",
                              "fishB", "--duration", "5"], capture_output=True, text=True, timeout=90, cwd=ROOT,
                             env=child_env())
        assert dup.returncode == 1, dup.stderr
        assert "boxfish sim: error: vehicle id 'fishB' is already on the bus" in dup.stderr, dup.stderr
        assert "Traceback" not in dup.stderr
    finally:
        if bus is not None:
            bus.close()
        for s in sims:
            s.stop()
        router.stop()
