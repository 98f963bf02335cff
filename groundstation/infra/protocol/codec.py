"""Encode and strictly decode the contract's messages (msgpack via msgspec).

`decode` raises one `ProtocolError` with a readable reason for anything wrong: not msgpack, wrong types,
unknown fields, a wrong or missing schema version, payloads above `MAX_PAYLOAD` bytes, and every rule of
`rules.validate`. `encode` validates too (unless told not to), so nothing invalid is ever sent.
"""

from __future__ import annotations

import re
from functools import cache
from typing import TypeVar

import msgspec

from groundstation.infra.protocol.errors import ProtocolError
from groundstation.infra.protocol.messages import MAX_PAYLOAD, SCHEMA_VERSION, Message
from groundstation.infra.protocol.rules import validate

M = TypeVar("M", bound=msgspec.Struct)

_ENCODER = msgspec.msgpack.Encoder()
_PATH_RE = re.compile(r"\$\[(\d+)\]")


class _Version(msgspec.Struct):
    """The one field every map-encoded payload must carry (a missing ``v`` is not "current")."""

    v: int


@cache
def _decoder(cls: type[M]) -> msgspec.msgpack.Decoder[M]:
    return msgspec.msgpack.Decoder(cls, strict=True)


def encode(msg: Message, *, check: bool = True) -> bytes:
    """msgpack bytes of `msg`; with `check` (default) it is validated first (ProtocolError if not)."""
    if check:
        validate(msg)
    return _ENCODER.encode(msg)


def _peek_version(payload: bytes | bytearray | memoryview) -> object:
    """The schema version of a payload that did not decode as expected, or None if unreadable."""
    try:
        raw = msgspec.msgpack.decode(payload)
    except (msgspec.DecodeError, ValueError, TypeError, RecursionError):
        return None
    if isinstance(raw, dict):
        return raw.get("v")
    if isinstance(raw, list) and raw:
        return raw[0]
    return None


def _readable(cls: type[msgspec.Struct], message: str) -> str:
    """Replace array positions ($[3]) of array-like structs by field names."""
    fields = cls.__struct_fields__

    def sub(m: re.Match[str]) -> str:
        i = int(m.group(1))
        return f"`{fields[i]}`" if i < len(fields) else m.group(0)

    return _PATH_RE.sub(sub, message, count=1) if cls.__struct_config__.array_like else message


def decode(payload: object, cls: type[M]) -> M:
    """Strictly decode and validate a payload as message type `cls`; ProtocolError if anything is off."""
    name = cls.__name__
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise ProtocolError(f"{name}: payload must be bytes, got {type(payload).__name__}")
    if len(payload) > MAX_PAYLOAD:
        raise ProtocolError(f"{name}: payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    if len(payload) == 0:
        raise ProtocolError(f"{name}: empty payload")
    try:
        msg: M = _decoder(cls).decode(payload)
        if not cls.__struct_config__.array_like:  # array-like: v is positional, always present
            _decoder(_Version).decode(payload)
    except msgspec.ValidationError as e:
        version = _peek_version(payload)
        if isinstance(version, int) and not isinstance(version, bool) and version != SCHEMA_VERSION:
            raise ProtocolError(f"{name}: schema version {version}, this build speaks {SCHEMA_VERSION}") from None
        raise ProtocolError(f"{name}: {_readable(cls, str(e))}") from None
    except (msgspec.DecodeError, RecursionError, ValueError, TypeError) as e:
        raise ProtocolError(f"{name}: not valid msgpack ({e})") from None
    validate(msg)  # type: ignore[arg-type]  # cls is one of MESSAGE_TYPES; validate refuses others
    return msg


def error_text(payload: bytes | bytearray | memoryview) -> str:
    """The reason carried by a ``reply_err`` payload (UTF-8 text)."""
    return bytes(payload).decode("utf-8", errors="replace")
