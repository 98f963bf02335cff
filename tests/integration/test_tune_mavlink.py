"""`boxfish tune` through the MAVLink SITL + bridge: the same flow, unchanged, over real UDP and zenoh.

The SITL runs the fish on the 2-DoF holder (--tethered, as the paper's identification) at 4x real time;
State times are the vehicle's (ATTITUDE time_boot_ms), so the record is the same as at 1x. MAVLink carries
no "on the holder" message, so the bridge's VehicleInfo cannot say tethered and `boxfish tune` refuses
without --free: the operator, who sees the holder, passes it (the refusal itself: test_tune_recovery.py).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from groundstation.infra import protocol
from groundstation.infra.bus import BusConfig, open_session
from groundstation.infra.protocol import Flags
from sim import design
from sim.control import DEFAULT_DELAY_S, DEFAULT_KP
from sim.params import PAPER_A, PAPER_K
from tests.support.child import Child, wait_until
from tests.support.ports import ROOT, free_port, free_udp_port

VID = "boxfish1"
GS = "gs-tunemav"


def test_tune_apply_through_sitl_and_bridge() -> None:
    zport, mport = free_port(), free_udp_port()
    bus = open_session(BusConfig(listen=(f"tcp/127.0.0.1:{zport}",)))
    states: list[protocol.State] = []
    bus.subscribe(protocol.state_key(VID), protocol.State, lambda m, k: states.append(m))
    bus.announce_ground_station(GS)
    sitl = Child.boxfish("sitl", "--mavlink", f"udpin:127.0.0.1:{mport}", "--tethered", "--speed", "4")
    bridge = Child.boxfish("bridge", "--mavlink", f"udpout:127.0.0.1:{mport}", "--connect", f"tcp/127.0.0.1:{zport}")
    try:
        if not wait_until(lambda: bool(states) and not states[-1].flags & Flags.CALIBRATING, 40.0):
            pytest.fail(f"vehicle never came online\nSITL:\n{sitl.output()}\nbridge:\n{bridge.output()}")

        def param(name: str, value: float | None = None) -> float:
            payload = None if value is None else protocol.ParamSet(value=value, gs_id=GS)
            replies = bus.get(protocol.param_key(VID, name), payload=payload, timeout=5.0)
            assert len(replies) == 1 and replies[0].ok, replies
            return replies[0].decode(protocol.ParamValue).value

        poor = DEFAULT_KP / 3.0
        assert param("ROLL_KP", poor) == pytest.approx(poor, rel=1e-6)
        bus.put(protocol.setpoint_key(VID), protocol.Setpoint(gs_id=GS, mode="roll_hold"))
        n_before = len(states)
        cmd = [sys.executable, "-m", "groundstation.cli", "tune", "--connect", f"tcp/127.0.0.1:{zport}",
               "--vehicle-id", VID, "--apply", "--free", "--json"]
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, f"{proc.stderr}\nSITL:\n{sitl.output()}\nbridge:\n{bridge.output()}"
        res = json.loads(proc.stdout.strip().splitlines()[-1])

        assert abs(res["k"] / PAPER_K - 1.0) < 0.05, res
        assert abs(res["a"] / PAPER_A - 1.0) < 0.10, res
        # the SITL sends ATTITUDE last in each tick, so the bridge's States pair a tick's rate with the
        # same tick's actuators, as the simulator's do: the fit needs no shift
        assert res["input_shift"] == 0, res
        assert res["applied"] is True and res["previous"]["ROLL_KP"] == pytest.approx(poor, rel=1e-6)
        # MAVLink parameters are float32: compare at that precision
        assert param("ROLL_KP") == pytest.approx(res["kp"], rel=1e-6)
        assert param("ROLL_KD") == pytest.approx(res["kd"], rel=1e-6)
        assert res["confirmed"]["ROLL_KP"] == pytest.approx(res["kp"], rel=1e-6)
        pm, _gm, _wc = design.loop_margins(PAPER_K, PAPER_A, res["kp"], res["kd"], DEFAULT_DELAY_S)
        assert abs(pm - 45.0) <= 2.0, (pm, res)
        run = [m for m in states[n_before:] if m.u_exc != 0.0]
        assert len(run) > 300
        assert max(abs(m.true_roll if m.true_roll is not None else m.roll) for m in run) < 0.785
        assert not any(m.flags & (Flags.CONTACT | Flags.FAILSAFE) for m in run)
        assert wait_until(lambda: states[-1].mode == "roll_hold" and states[-1].u_exc == 0.0, 5.0)
    finally:
        for c in (bridge, sitl):
            c.stop()
        bus.close()
    for c in (bridge, sitl):
        assert "Traceback" not in c.output(), c.output()
