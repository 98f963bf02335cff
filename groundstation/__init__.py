"""Everything that talks: the zenoh bus, the vehicle side (sim node, MAVLink bridge), the ground side (client,
dashboard, tuner), the offline tools (runs, report, recordings).

The public API, what a script needs to command a vehicle or read a recording without reading the modules
(examples/ use it); everything else is internal and may move:

- `open_session`, `BusConfig`, `Bus`: join the bus (loopback by default, docs/design.md "Safe by default").
- `GroundClient`, `ParamResult`: be a ground station: find vehicles, send setpoints (seq-stamped, validated),
  STOP, read and set onboard parameters with the vehicle's confirmation.
- `protocol`: the wire contract (State, Setpoint, keys, validate, ProtocolError).
- `read_messages`, `RecordingError`, `Unfinished`: read a `boxfish record` MCAP file.
- `StopOnSignals`: end a script cleanly on SIGINT/SIGTERM; `zenoh_endpoint`, `number_in`: the CLI's argparse
  checks (a zenoh endpoint; a finite number in a range), one clear error each.

The names load on first use, so `boxfish --help` does not import zenoh.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from groundstation.cli.common import endpoint as zenoh_endpoint
    from groundstation.cli.common import number_in
    from groundstation.cli.signals import StopOnSignals
    from groundstation.ground.client import GroundClient, ParamResult
    from groundstation.infra import protocol
    from groundstation.infra.bus import Bus, BusConfig, open_session
    from groundstation.offline.recording import RecordingError, Unfinished, read_messages

_HOME = {  # public name -> (module, its name there; "" for the module itself)
    "open_session": ("groundstation.infra.bus", "open_session"),
    "BusConfig": ("groundstation.infra.bus", "BusConfig"),
    "Bus": ("groundstation.infra.bus", "Bus"),
    "GroundClient": ("groundstation.ground.client", "GroundClient"),
    "ParamResult": ("groundstation.ground.client", "ParamResult"),
    "protocol": ("groundstation.infra.protocol", ""),  # the module itself
    "read_messages": ("groundstation.offline.recording", "read_messages"),
    "RecordingError": ("groundstation.offline.recording", "RecordingError"),
    "Unfinished": ("groundstation.offline.recording", "Unfinished"),
    "StopOnSignals": ("groundstation.cli.signals", "StopOnSignals"),
    "zenoh_endpoint": ("groundstation.cli.common", "endpoint"),
    "number_in": ("groundstation.cli.common", "number_in"),
}
__all__ = ["Bus", "BusConfig", "GroundClient", "ParamResult", "RecordingError", "StopOnSignals", "Unfinished",
    "number_in", "open_session", "protocol", "read_messages", "zenoh_endpoint"]


def __getattr__(name: str) -> object:
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module 'groundstation' has no attribute {name!r}")
    module, attr = home
    value = importlib.import_module(module)
    value = getattr(value, attr) if attr else value
    globals()[name] = value
    return value
