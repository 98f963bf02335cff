"""The one exception of the wire contract."""

from __future__ import annotations


class ProtocolError(ValueError):
    """A payload, message or key that does not follow the wire contract."""
