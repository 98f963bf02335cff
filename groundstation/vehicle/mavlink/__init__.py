"""MAVLink side of the ground station: the vehicle bridge and a simulated vehicle (SITL).

pymavlink picks its wire version and dialect from the environment at import time, so this package
sets MAVLINK20=1 and MAVLINK_DIALECT=ardupilotmega before anything imports pymavlink. Import
`groundstation.vehicle.mavlink` (or any of its modules) before pymavlink itself.

Modules: signing (MAVLink 2 signing with verify-then-commit state), framing (per-datagram frame
splitting), transport (UDP and serial endpoints), link (one authenticated MAVLink endpoint),
vocabulary (modes, message ids, the project's use of MAVLink fields), sitl, bridge, cli.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
os.environ["MAVLINK_DIALECT"] = "ardupilotmega"

from pymavlink.dialects.v20 import ardupilotmega as dialect  # noqa: E402

__all__ = ["dialect"]
