"""MAVLink link layer: per-datagram framing, signing with verify-then-commit, transports, peers."""

from __future__ import annotations

import hashlib
import os
import random

import pytest

from groundstation.vehicle.mavlink import dialect as d
from groundstation.vehicle.mavlink.framing import DatagramParser, StreamParser
from groundstation.vehicle.mavlink.signing import Verdict, Verifier, parse_key, wall_timestamp
from groundstation.vehicle.mavlink.transport import parse_endpoint
from tests.support.mavlink import encoder as _encoder
from tests.support.mavlink import frames as _frames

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


