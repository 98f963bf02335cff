"""`boxfish sim`: the headless simulator server on the bus."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from groundstation.cli.common import DEFAULT_PORT, Subparsers, add_bus_arguments, bus_config, number_in
from groundstation.cli.errors import CliError, UsageError
from groundstation.cli.signals import StopOnSignals
from groundstation.infra.protocol import DEFAULT_VID, PRESET_NAMES, is_valid_vid

if TYPE_CHECKING:
    from groundstation.infra.bus import BusConfig

# Where a vehicle server (`boxfish sim`, `boxfish bridge`) listens unless told --listen or --connect: one
# known loopback endpoint, so `boxfish ui --connect tcp/127.0.0.1:7447` finds it without reading any log.
SERVER_LISTEN = f"tcp/127.0.0.1:{DEFAULT_PORT}"


def bus_summary(cfg: BusConfig) -> str:
    """How a vehicle server is reachable, for its start-up line: the endpoints to give `--connect`.
    One wording for every vehicle server, so a user (and a script) reads `sim` and `bridge` alike."""
    where = ", ".join(cfg.listen_endpoints()) or "(no listener)"
    conn = ", ".join(cfg.connect)
    return f"on zenoh {cfg.mode}, listening on {where}" + (f", connected to {conn}" if conn else "")


def vehicle_id(text: str) -> str:
    """An argparse type: a vehicle id of the wire contract."""
    if not is_valid_vid(text):
        raise argparse.ArgumentTypeError(f"{text!r} is not a vehicle id: 1-16 of [A-Za-z0-9_-], not starting "
                                         "with _ or -, and not the reserved 'gs'")
    return text


def register(sub: Subparsers) -> None:
    p = sub.add_parser("sim", help="headless simulator server on the zenoh bus",
                       description="Run the simulated boxfish in real time on the zenoh bus: tel/state at 50 Hz, "
                                   "tel/imu, cmd/setpoint, cmd/sim, param/*, info.")
    add_bus_arguments(p, default_listen=SERVER_LISTEN)
    p.add_argument("--vehicle-id", default=DEFAULT_VID, type=vehicle_id, help="vehicle id (default boxfish1)")
    p.add_argument("--speed", type=number_in(0.1, 10.0, what="--speed"), default=1.0,
                   help="real-time factor, 0.1-10 (default 1)")
    p.add_argument("--failsafe-s", type=number_in(0.2, 30.0, what="--failsafe-s"), default=1.0,
                   help="ground-station loss timeout before failsafe, s (default 1)")
    p.add_argument("--preset", default="free_swimming", choices=PRESET_NAMES,
                   help="buoyancy preset (default free_swimming: CG 0.1 mm below CB, see sim/params.py)")
    p.add_argument("--tethered", action="store_true",
                   help="the 2-DoF holder of Fig. 6: roll and yaw free, no translation, pitch held")
    p.add_argument("--seed", type=int, default=0, help="random seed of the simulation")
    p.add_argument("--duration", type=number_in(0.0, 1e9, what="--duration"), default=0.0,
                   help="stop after this many seconds (0: run until ^C)")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    with StopOnSignals() as stop:
        from groundstation.ground.fleet import VehicleIdTaken, claim_vehicle_id
        from groundstation.infra.bus import open_session
        from groundstation.vehicle.runner import wait_until_stopped
        from groundstation.vehicle.sim_node import SimNode

        cfg = bus_config(args)
        with open_session(cfg) as bus:
            try:  # one vehicle per id on the network (groundstation.ground.fleet)
                claim = claim_vehicle_id(bus, args.vehicle_id, source="sim")
            except VehicleIdTaken as e:
                raise CliError(str(e)) from None
            try:
                node = SimNode(bus, args.vehicle_id, speed=args.speed, failsafe_s=args.failsafe_s,
                               preset=args.preset, seed=args.seed, tethered=args.tethered)
            except ValueError as e:
                raise UsageError(str(e)) from None
            with claim, node:
                print(f"boxfish sim: vehicle {args.vehicle_id} {bus_summary(cfg)}", flush=True)
                wait_until_stopped(stop, args.duration if args.duration > 0 else None)
            s = node.stats()
    print(f"boxfish sim: stopped after {s['ticks']} ticks, {s['rejected']} rejected, "
          f"{s['commands']} commands, {s['overruns']} overruns", file=sys.stderr, flush=True)
    return 0
