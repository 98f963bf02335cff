"""MAVLink 2 signing end to end: a signed SITL (separate process) refuses every forged command, and no
forged frame changes link state (reply address, signing clock, GCS heartbeat)."""

from __future__ import annotations

import os
import socket
import time

import pytest

from groundstation.infra import protocol
from groundstation.infra.bus import BusConfig, open_session
from groundstation.vehicle.mavlink import dialect as d
from groundstation.vehicle.mavlink import vocab as v
from groundstation.vehicle.mavlink.signing import parse_key
from tests.support.bus import Watch
from tests.support.child import Child, wait_until
from tests.support.mavlink import Client
from tests.support.ports import free_port, free_udp_port

PASSPHRASE = "boxfish test key"


@pytest.fixture(scope="module")
def key_file(tmp_path_factory) -> str:
    p = tmp_path_factory.mktemp("signing") / "key.txt"
    p.write_text(PASSPHRASE + "\n")
    return str(p)


@pytest.fixture(scope="module")
def signed_sitl(key_file):
    port = free_udp_port()
    sitl = Child.boxfish("sitl", "--mavlink", f"udpin:127.0.0.1:{port}", "--signing-key", key_file)
    key = parse_key(PASSPHRASE.encode())
    good = Client(f"udpout:127.0.0.1:{port}", key=key)
    ok = False
    end = time.monotonic() + 40.0
    while not ok and time.monotonic() < end:
        good.heartbeat()
        ok = good.wait("HEARTBEAT", timeout=0.5) is not None
    if not ok:
        sitl.stop()
        pytest.fail(f"signed SITL never answered a signed GCS:\n{sitl.output()}")
    yield port, good, key
    good.close()
    sitl.stop()
    assert "Traceback" not in sitl.output(), sitl.output()


def _mode_cmd(mav: d.MAVLink, mode: str, target: int = 1) -> d.MAVLink_message:
    return mav.command_long_encode(target, 1, d.MAV_CMD_DO_SET_MODE, 0, d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                   v.MODE_IDS[mode], 0, 0, 0, 0, 0)


def _vehicle_mode(good: Client) -> str | None:
    t0 = time.monotonic()
    m = good.wait("NAMED_VALUE_INT", timeout=2.0, after=t0)
    return None if m is None else v.unpack_flags(m.value)[0]


def _raw_sender(port: int) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.connect(("127.0.0.1", port))
    return s


def _silent(sock: socket.socket, seconds: float = 0.5) -> bool:
    """True if nothing at all arrives on sock for `seconds` (the vehicle does not reply to it)."""
    sock.settimeout(seconds)
    try:
        sock.recv(65535)
    except TimeoutError:
        return True
    return False


def test_signed_commands_work_and_forged_ones_are_refused(signed_sitl) -> None:
    port, good, key = signed_sitl
    # Signed: works.
    t0 = time.monotonic()
    good.send(_mode_cmd(good.mav, "roll_hold"))
    ack = good.wait("COMMAND_ACK", after=t0)
    assert ack is not None and ack.result == d.MAV_RESULT_ACCEPTED
    assert _vehicle_mode(good) == "roll_hold"
    captured = _mode_cmd(good.mav, "roll_sine").pack(good.mav)  # a signed frame an eavesdropper records
    good.link.send_raw(captured)
    assert good.wait("COMMAND_ACK", after=time.monotonic() - 0.01) is not None
    assert wait_until(lambda: _vehicle_mode(good) == "roll_sine", 3.0)
    t1 = time.monotonic()
    good.send(_mode_cmd(good.mav, "idle"))
    assert good.wait("COMMAND_ACK", after=t1).result == d.MAV_RESULT_ACCEPTED
    assert wait_until(lambda: _vehicle_mode(good) == "idle", 3.0)

    # Forgeries, each from its own socket, each must change nothing and get no answer.
    unsigned = Client(f"udpout:127.0.0.1:{port}")
    wrong = Client(f"udpout:127.0.0.1:{port}", key=os.urandom(32))
    replay = _raw_sender(port)
    tamper = _raw_sender(port)
    try:
        for c in (unsigned, wrong):
            c.send(_mode_cmd(c.mav, "roll_hold"))
        replay.send(captured)  # replayed: valid signature, old timestamp
        t = bytearray(_mode_cmd(good.mav, "roll_hold").pack(good.mav))
        t[10 + 4] ^= 0x01  # flip a bit of param2 (the mode) ...
        crc = d.x25crc(bytes(t[1 : 10 + t[1]]))
        crc.accumulate(bytes([d.MAVLink_command_long_message.crc_extra]))
        t[10 + t[1] : 12 + t[1]] = crc.crc.to_bytes(2, "little")  # ... and fix the CRC: only the signature is wrong
        tamper.send(bytes(t))
        time.sleep(0.5)
        for c in (unsigned, wrong):
            assert c.wait("COMMAND_ACK", timeout=0.3) is None
            assert c.link.poll(0.05) == []  # not even telemetry: no reply address was learned
        assert _silent(replay) and _silent(tamper, 0.1)
        assert _vehicle_mode(good) == "idle"
    finally:
        unsigned.close()
        wrong.close()
        replay.close()
        tamper.close()
    # Still in charge.
    t2 = time.monotonic()
    good.send(_mode_cmd(good.mav, "roll_hold"))
    assert good.wait("COMMAND_ACK", after=t2).result == d.MAV_RESULT_ACCEPTED
    assert wait_until(lambda: _vehicle_mode(good) == "roll_hold", 3.0)
    good.send(_mode_cmd(good.mav, "idle"))


def test_a_forged_frame_cannot_lock_the_ground_station_out(signed_sitl) -> None:
    """pymavlink would store the forged far-future timestamp for the GCS's stream before checking the
    signature and then refuse every genuine frame as a replay."""
    port, good, _ = signed_sitl
    attacker = Client(f"udpout:127.0.0.1:{port}", sysid=255, compid=190, key=os.urandom(32))
    try:
        attacker.mav.signing.timestamp = 2**48 - 10
        attacker.mav.signing.link_id = good.mav.signing.link_id
        for _ in range(3):
            attacker.send(_mode_cmd(attacker.mav, "roll_sine"))
            attacker.heartbeat()
        time.sleep(0.3)
        t0 = time.monotonic()
        good.send(_mode_cmd(good.mav, "roll_hold"))
        ack = good.wait("COMMAND_ACK", after=t0)
        assert ack is not None and ack.result == d.MAV_RESULT_ACCEPTED
        assert wait_until(lambda: _vehicle_mode(good) == "roll_hold", 3.0)
    finally:
        attacker.close()


def test_forged_heartbeats_do_not_keep_the_link_alive(signed_sitl) -> None:
    port, good, _ = signed_sitl
    forger = Client(f"udpout:127.0.0.1:{port}", key=os.urandom(32))
    unsigned = Client(f"udpout:127.0.0.1:{port}")
    try:
        good.heartbeat()
        t0 = time.monotonic()
        good.send(_mode_cmd(good.mav, "roll_hold"))
        assert good.wait("COMMAND_ACK", after=t0) is not None
        good.heartbeat()
        t_last = time.monotonic()
        # The genuine GCS goes silent (but keeps listening); forgers keep "heartbeating".
        deadline = t_last + 5.0
        fs = None
        while fs is None and time.monotonic() < deadline:
            forger.heartbeat()
            unsigned.heartbeat()
            fs = good.wait("NAMED_VALUE_INT", lambda m: v.unpack_flags(m.value)[1], timeout=0.2, after=t_last)
        assert fs is not None, "forged heartbeats kept the failsafe away"
    finally:
        forger.close()
        unsigned.close()
        good.heartbeat()
        good.send(_mode_cmd(good.mav, "idle"))


def test_signed_bridge_end_to_end(signed_sitl, key_file) -> None:
    """The bridge with the key drives the signed vehicle from the bus (a wrong key gets nothing at all:
    see the first test)."""
    port, _, _ = signed_sitl
    zport = free_port()
    bus = open_session(BusConfig(listen=(f"tcp/127.0.0.1:{zport}",)))
    watch = Watch(bus)
    bridge = Child.boxfish("bridge", "--mavlink", f"udpout:127.0.0.1:{port}", "--connect", f"tcp/127.0.0.1:{zport}",
                   "--signing-key", key_file)
    try:
        assert wait_until(lambda: watch.is_alive() and watch.last() is not None, 40.0), bridge.output()
        pres = bus.announce_ground_station("gs-test")
        t0 = time.monotonic()
        bus.put(protocol.setpoint_key("boxfish1"), protocol.Setpoint(mode="roll_hold", roll_ref=0.25, gs_id="gs-test"))
        assert watch.wait_state(lambda m: m.mode == "roll_hold" and abs(m.roll_ref - 0.25) < 1e-3, 4.0, t0)
        pv = bus.get(protocol.param_key("boxfish1", "ROLL_KI"), timeout=5.0)[0].decode(protocol.ParamValue)
        assert pv.name == "ROLL_KI" and pv.unit
        pres.close()
    finally:
        bridge.stop()
        bus.close()
    out = bridge.output()
    assert "Traceback" not in out and "'bad_signature': 0," in out and "'unsigned': 0," in out, out
