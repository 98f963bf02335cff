"""MAVLink link layer: per-datagram framing, signing with verify-then-commit, transports, peers."""

from __future__ import annotations

import hashlib
import os
import random
import socket
import time

import pytest

from groundstation.mavlink import dialect as d
from groundstation.mavlink.framing import DatagramParser, StreamParser
from groundstation.mavlink.link import MavLink
from groundstation.mavlink.signing import Verdict, Verifier, parse_key, wall_timestamp
from groundstation.mavlink.transport import parse_endpoint


def _encoder(key: bytes | None = None, sysid: int = 1, compid: int = 1, link_id: int = 0) -> d.MAVLink:
    mav = d.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = link_id
        mav.signing.timestamp = wall_timestamp()
    return mav


def _frames(mav: d.MAVLink, n: int) -> list[bytes]:
    out = []
    for i in range(n):
        msg = mav.attitude_encode(i, 0.001 * i, 0.0, 0.0, 0.0, 0.0, 0.0) if i % 2 else mav.heartbeat_encode(
            d.MAV_TYPE_SUBMARINE, d.MAV_AUTOPILOT_GENERIC, 0, i % 6, 0)
        out.append(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
    return out


def _ids(frames) -> list[tuple[str, int]]:
    return [(f.msg.get_type(), f.msg.get_seq()) for f in frames]


# -- framing -------------------------------------------------------------------------------------------

def test_garbage_datagrams_never_cost_the_valid_frames_of_the_next() -> None:
    rng = random.Random(1)
    frames = _frames(_encoder(), 400)
    parser = DatagramParser()
    got = []
    for f in frames:
        # A garbage datagram that starts a plausible frame header claiming a long payload: a byte-stream
        # parser would wait for the rest and swallow the next datagram's frame.
        parser.parse(bytes([0xFD, 200, 0]) + rng.randbytes(rng.randrange(0, 60)))
        parser.parse(rng.randbytes(rng.randrange(1, 300)))
        got += parser.parse(f)
    assert len(got) == len(frames)
    assert [g.raw for g in got] == frames
    assert parser.stats.malformed > 0 and parser.stats.garbage_bytes > 0


def test_garbage_inside_one_datagram_around_valid_frames() -> None:
    frames = _frames(_encoder(), 3)
    blob = b"\x00\x01junk" + frames[0] + b"\xfd\x09" + frames[1] + b"\xfe" + frames[2] + b"\xfd"
    parser = DatagramParser()
    assert [g.raw for g in parser.parse(blob)] == frames
    truncated = frames[0][:-3]
    assert parser.parse(truncated + frames[1])[0].raw == frames[1]


def test_unknown_message_is_counted_and_the_next_frame_kept() -> None:
    mav = _encoder()
    good = _frames(mav, 1)[0]
    # A well-formed MAVLink 2 frame with a message id nobody defines (0xFFFFFF).
    payload = b"\x01\x02\x03"
    unknown = bytes([0xFD, len(payload), 0, 0, 7, 1, 1, 0xFF, 0xFF, 0xFF]) + payload + b"\x00\x00"
    parser = DatagramParser()
    out = parser.parse(unknown + good)
    assert [g.raw for g in out] == [good]
    assert parser.stats.unknown == 1


def test_corrupted_frame_is_malformed_and_ignored() -> None:
    good = _frames(_encoder(), 2)
    bad = bytearray(good[0])
    bad[12] ^= 0x40  # payload bit flip: CRC no longer matches
    parser = DatagramParser()
    assert [g.raw for g in parser.parse(bytes(bad) + good[1])] == [good[1]]
    assert parser.stats.malformed >= 1


def test_stream_parser_resynchronises_at_any_split() -> None:
    rng = random.Random(7)
    frames = _frames(_encoder(), 300)
    blob = bytearray()
    for f in frames:
        if rng.random() < 0.5:
            blob += bytes([0xFD, rng.randrange(256), 0]) + rng.randbytes(rng.randrange(0, 40))
        blob += f
    parser = StreamParser()
    got = []
    i = 0
    while i < len(blob):
        n = rng.randrange(1, 64)
        got += parser.feed(bytes(blob[i : i + n]))
        i += n
    assert [g.raw for g in got] == frames


# -- signing -------------------------------------------------------------------------------------------

def test_key_file_forms(tmp_path) -> None:
    raw = bytes(range(200, 232))
    assert parse_key(raw) == raw
    assert parse_key((raw.hex() + "\n").encode()) == raw
    # Passphrase: the same derivation as MAVProxy's `signing setup PASSPHRASE`.
    from MAVProxy.modules.mavproxy_signing import SigningModule

    mavproxy_key = bytes(SigningModule.passphrase_to_key(None, "boxfish secret"))
    assert parse_key(b"boxfish secret\n") == mavproxy_key == hashlib.sha256(b"boxfish secret").digest()
    with pytest.raises(ValueError):
        parse_key(b"   \n")


def _signed(key: bytes, ts: int, sysid: int = 255, compid: int = 190, link_id: int = 0) -> bytes:
    mav = _encoder(key, sysid, compid, link_id)
    mav.signing.timestamp = ts
    return mav.command_long_encode(1, 1, d.MAV_CMD_DO_SET_MODE, 0, 1, 1, 0, 0, 0, 0, 0).pack(mav)


def test_verifier_refuses_unsigned_wrong_key_tampered_replayed_and_stale() -> None:
    key, other = os.urandom(32), os.urandom(32)
    v = Verifier(key)
    now = wall_timestamp()
    assert v.check(_frames(_encoder(), 1)[0]) is Verdict.UNSIGNED
    assert v.check(_signed(other, now)) is Verdict.BAD_SIGNATURE
    good = _signed(key, now)
    tampered = bytearray(good)
    tampered[14] ^= 1  # inside the payload; the signature covers it
    assert v.check(bytes(tampered)) is Verdict.BAD_SIGNATURE
    assert v.check(good) is Verdict.OK
    assert v.check(good) is Verdict.REPLAY
    assert v.check(_signed(key, now - 5)) is Verdict.REPLAY  # older than the stream's last
    assert v.check(_signed(key, now + 1)) is Verdict.OK
    # A stream not seen before, more than a minute old.
    assert v.check(_signed(key, now - 120 * 100_000, sysid=7)) is Verdict.STALE


def test_forged_frames_change_no_signing_state() -> None:
    """pymavlink stores a frame's timestamp before checking its signature; we must not."""
    key = os.urandom(32)
    v = Verifier(key)
    now = wall_timestamp()
    assert v.check(_signed(key, now)) is Verdict.OK
    before = (dict(v.streams), v.accepted_timestamp)
    forged = bytearray(_signed(os.urandom(32), 2**48 - 1))  # far-future timestamp, wrong key
    assert v.check(bytes(forged)) is Verdict.BAD_SIGNATURE
    assert (dict(v.streams), v.accepted_timestamp) == before
    assert v.check(_signed(key, now + 10)) is Verdict.OK  # the legitimate sender is not locked out

    # Control: pymavlink's own check would have locked the legitimate stream out.
    pm = d.MAVLink(None)
    pm.signing.secret_key = key
    pm.signing.timestamp = now
    with pytest.raises(d.MAVError):
        pm.decode(bytearray(forged))
    with pytest.raises(d.MAVError):
        pm.decode(bytearray(_signed(key, now + 20)))


# -- transports and peers --------------------------------------------------------------------------

def test_parse_endpoint_forms() -> None:
    assert parse_endpoint("udpin:127.0.0.1:14550").kind == "udpin"
    assert parse_endpoint("udpout:localhost:14550").port == 14550
    assert parse_endpoint("udp:0.0.0.0:1").kind == "udpin"
    s = parse_endpoint("serial:/dev/ttyUSB0:115200")
    assert (s.kind, s.device, s.baud) == ("serial", "/dev/ttyUSB0", 115200)
    assert parse_endpoint("/dev/ttyACM0,57600").device == "/dev/ttyACM0"
    for bad in ("tcp:1.2.3.4:5", "udpin:host", "udpout:1.2.3.4:0", "nonsense"):
        with pytest.raises(ValueError):
            parse_endpoint(bad)


def _wait(link: MavLink, seconds: float, want: str | None = None) -> list:
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        out += link.poll(0.02)
        if want and any(r.msg.get_type() == want for r in out):
            break
    return out


def test_udpin_replies_only_to_authenticated_peers() -> None:
    key = os.urandom(32)
    server = MavLink("udpin:127.0.0.1:0", system_id=1, component_id=1, key=key)
    port = server.transport.local_address[1]
    good = MavLink(f"udpout:127.0.0.1:{port}", system_id=255, component_id=190, key=key)
    forger = MavLink(f"udpout:127.0.0.1:{port}", system_id=255, component_id=190, key=os.urandom(32))
    junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    junk.bind(("127.0.0.1", 0))
    try:
        forger.send(forger.mav.heartbeat_encode(d.MAV_TYPE_GCS, 0, 0, 0, 0))
        junk.sendto(os.urandom(100), ("127.0.0.1", port))
        assert _wait(server, 0.3) == []
        assert server.peers() == []
        good.send(good.mav.heartbeat_encode(d.MAV_TYPE_GCS, 0, 0, 0, 0))
        got = _wait(server, 2.0, "HEARTBEAT")
        assert [r.msg.get_type() for r in got] == ["HEARTBEAT"] and got[0].signed
        assert server.peers() == [good.transport.local_address]
        server.send(server.mav.heartbeat_encode(d.MAV_TYPE_SUBMARINE, 0, 0, 0, 0))
        assert any(r.msg.get_type() == "HEARTBEAT" for r in _wait(good, 2.0, "HEARTBEAT"))
        assert _wait(forger, 0.3) == []  # nothing was sent to the forger
        st = server.stats()
        assert st["bad_signature"] >= 1 and st["accepted"] == 1
    finally:
        for x in (server, good, forger):
            x.close()
        junk.close()


def test_udpout_drops_datagrams_from_other_addresses() -> None:
    server = MavLink("udpin:127.0.0.1:0", system_id=1, component_id=1)
    port = server.transport.local_address[1]
    client = MavLink(f"udpout:127.0.0.1:{port}", system_id=255, component_id=190)
    stranger = MavLink(f"udpout:127.0.0.1:{client.transport.local_address[1]}", system_id=9, component_id=9)
    try:
        stranger.send(stranger.mav.heartbeat_encode(d.MAV_TYPE_GCS, 0, 0, 0, 0))
        client.send(client.mav.heartbeat_encode(d.MAV_TYPE_GCS, 0, 0, 0, 0))
        assert _wait(server, 2.0, "HEARTBEAT")
        server.send(server.mav.heartbeat_encode(d.MAV_TYPE_SUBMARINE, 0, 0, 0, 0))
        got = _wait(client, 2.0, "HEARTBEAT")
        assert {r.msg.get_srcSystem() for r in got} == {1}
        assert client.transport.foreign_dropped == 1
    finally:
        for x in (server, client, stranger):
            x.close()


def test_serial_link_over_a_pty() -> None:
    master, slave = os.openpty()
    link = MavLink(f"serial:{os.ttyname(slave)}:115200", system_id=1, component_id=1)
    try:
        frames = _frames(_encoder(sysid=255), 20)
        blob = b"".join(os.urandom(5) + f for f in frames)
        for i in range(0, len(blob), 50):
            os.write(master, blob[i : i + 50])
        got = []
        end = time.monotonic() + 3.0
        while time.monotonic() < end and len(got) < len(frames):
            got += link.poll(0.05)
        assert [(r.msg.get_type(), r.msg.get_seq()) for r in got] == [
            ("HEARTBEAT" if i % 2 == 0 else "ATTITUDE", i) for i in range(20)]
        link.send(link.mav.heartbeat_encode(d.MAV_TYPE_SUBMARINE, 0, 0, 0, 0))
        time.sleep(0.1)
        out = DatagramParser().parse(os.read(master, 1000))
        assert [f.msg.get_type() for f in out] == ["HEARTBEAT"]
    finally:
        link.close()
        os.close(master)
        os.close(slave)
