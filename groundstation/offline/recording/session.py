"""The bus a recorder or a replayer works on: a `Bus`, or a raw zenoh session wrapped in one.

Both accept either, so a script that already holds a zenoh.Session can record without opening a second
session; the wrapped session is not owned here and never closed.
"""

from __future__ import annotations

import zenoh

from groundstation.infra.bus import Bus, BusConfig, BusOrSession


def as_bus(bus_or_session: BusOrSession) -> Bus:
    """A Bus around a raw zenoh.Session (not owned: never closed here), or the Bus itself."""
    if isinstance(bus_or_session, Bus):
        return bus_or_session
    if isinstance(bus_or_session, zenoh.Session):
        return Bus(bus_or_session, BusConfig())
    raise TypeError(f"need a groundstation.infra.bus.Bus or a zenoh.Session, got {type(bus_or_session).__name__}")
