"""MAVLink 2 message signing with verify-then-commit link state.

pymavlink's own `MAVLink.check_signature` stores a frame's timestamp for its stream *before* it
compares the signature, so a single forged frame with a huge timestamp locks the legitimate sender's
stream out for good. Here a frame is checked completely (signature first, then the timestamp rules)
and only a frame that passes everything may move the stream's timestamp or the local clock.

Rules (MAVLink 2 signing spec): the signature is the first 6 bytes of
sha256(secret_key + header + payload + crc + link_id + timestamp); timestamps count 10 us since
2015-01-01 UTC; per stream (link_id, system id, component id) a timestamp must be strictly greater
than the last accepted one (replay protection); a stream not seen before is accepted when its
timestamp is no more than one minute behind the local timestamp.

Key files (`--signing-key FILE`), first rule that matches wins:
1. text of exactly 64 hex digits (surrounding whitespace ignored): the 32-byte key in hex;
2. exactly 32 bytes that are not printable text: the raw key;
3. anything else: a passphrase (whitespace-stripped, UTF-8) hashed with sha256, the same derivation
   as MAVProxy's `signing setup PASSPHRASE`, so a MAVProxy user types the file's text.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import string
import time
from dataclasses import dataclass, field
from pathlib import Path

EPOCH_2015 = 1420070400.0  # 2015-01-01T00:00:00Z, the signing timestamp origin
TICKS_PER_S = 100_000  # timestamps count 10 us
NEW_STREAM_WINDOW = 60 * TICKS_PER_S  # a new stream may lag the local clock by at most one minute
SIGNATURE_LEN = 13  # link_id (1) + timestamp (6) + signature (6)
IFLAG_SIGNED = 0x01
MAGIC_V2 = 0xFD
_PRINTABLE = set(string.printable.encode())


def wall_timestamp(now: float | None = None) -> int:
    """The signing clock: 10 us ticks since 2015-01-01 UTC."""
    return int(((time.time() if now is None else now) - EPOCH_2015) * TICKS_PER_S)


def key_from_passphrase(passphrase: str) -> bytes:
    """sha256 of the passphrase: MAVProxy's `signing setup` key derivation."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def parse_key(raw: bytes) -> bytes:
    """The 32-byte secret from a key file's bytes (see the module docstring for the rules)."""
    text = raw.strip()
    if len(text) == 64 and all(c in b"0123456789abcdefABCDEF" for c in text):
        return bytes.fromhex(text.decode("ascii"))
    if len(raw) == 32 and not all(b in _PRINTABLE for b in raw):
        return bytes(raw)
    try:
        phrase = text.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError("signing key file is neither 32 raw bytes, 64 hex digits nor a text passphrase") from None
    if not phrase:
        raise ValueError("signing key file is empty")
    return key_from_passphrase(phrase)


def load_key(path: str | Path) -> bytes:
    """Read a `--signing-key` file."""
    return parse_key(Path(path).read_bytes())


def signature_of(key: bytes, frame_without_sig: bytes) -> bytes:
    """The 6-byte signature of a frame's bytes up to and including its timestamp."""
    return hashlib.sha256(key + frame_without_sig).digest()[:6]


class Verdict(enum.Enum):
    OK = "ok"
    UNSIGNED = "unsigned"  # MAVLink 1, or MAVLink 2 without the signed flag
    BAD_SIGNATURE = "bad_signature"  # wrong key or tampered bytes
    REPLAY = "replay"  # timestamp not newer than the stream's last accepted one
    STALE = "stale"  # a new stream whose timestamp is more than a minute old


@dataclass
class Verifier:
    """Checks incoming signed frames; its state changes only on frames that pass every check."""

    key: bytes
    accepted_timestamp: int = 0  # newest timestamp accepted from anyone
    streams: dict[tuple[int, int, int], int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if len(self.key) != 32:
            raise ValueError("a MAVLink 2 signing key is 32 bytes")

    def local_timestamp(self) -> int:
        return max(self.accepted_timestamp, wall_timestamp())

    def check(self, frame: bytes) -> Verdict:
        """Verdict on one whole frame (CRC already checked by the decoder); commits only on OK."""
        if len(frame) < 10 + 2 + SIGNATURE_LEN or frame[0] != MAGIC_V2 or not frame[2] & IFLAG_SIGNED:
            return Verdict.UNSIGNED
        if not hmac.compare_digest(signature_of(self.key, bytes(frame[:-6])), bytes(frame[-6:])):
            return Verdict.BAD_SIGNATURE
        link_id = frame[-13]
        timestamp = int.from_bytes(frame[-12:-6], "little")
        stream = (link_id, frame[5], frame[6])
        last = self.streams.get(stream)
        if last is not None:
            if timestamp <= last:
                return Verdict.REPLAY
        elif timestamp + NEW_STREAM_WINDOW < self.local_timestamp():
            return Verdict.STALE
        self.streams[stream] = timestamp  # commit: the frame is authentic and fresh
        self.accepted_timestamp = max(self.accepted_timestamp, timestamp)
        return Verdict.OK
