"""`boxfish sitl` (simulated vehicle on MAVLink) and `boxfish bridge` (MAVLink <-> bus)."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

log = logging.getLogger(__name__)

ENDPOINT_HELP = "udpin:HOST:PORT, udpout:HOST:PORT or serial:DEVICE[:BAUD]"
KEY_HELP = ("MAVLink 2 signing key file: 32 raw bytes, 64 hex digits, or a passphrase (sha256 of it, as "
            "MAVProxy's `signing setup`); when set, unsigned or badly signed frames are refused")


def _stop_on_signals() -> threading.Event:
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def _key(path: str | None) -> bytes | None:
    if not path:
        return None
    from groundstation.mavlink.signing import load_key

    return load_key(path)


def _run_sitl(args: argparse.Namespace) -> int:
    from groundstation.mavlink.sitl import SitlConfig, run_sitl

    cfg = SitlConfig(mavlink=args.mavlink, system_id=args.sysid, control=args.control, key=_key(args.signing_key),
                     preset=args.preset, seed=args.seed, speed=args.speed, truth=not args.no_truth,
                     tethered=args.tethered)
    run_sitl(cfg, _stop_on_signals(), args.duration)
    return 0


def _run_bridge(args: argparse.Namespace) -> int:
    from groundstation.bus import config_from_args
    from groundstation.mavlink.bridge import BridgeConfig, run_bridge

    cfg = BridgeConfig(mavlink=args.mavlink, vehicle_id=args.vehicle_id, control=args.control,
                       key=_key(args.signing_key), target_system=args.target_system,
                       link_timeout=args.link_timeout, bus=config_from_args(args))
    from groundstation.fleet import VehicleIdTaken

    try:
        run_bridge(cfg, _stop_on_signals(), args.duration)
    except VehicleIdTaken as e:
        print(f"boxfish bridge: {e}", file=sys.stderr, flush=True)
        return 1
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    from groundstation.bus import add_bus_arguments

    p = subparsers.add_parser("sitl", help="simulated boxfish speaking MAVLink 2 (for the bridge and other GCS)")
    p.add_argument("--mavlink", default="udpout:127.0.0.1:14550", help=ENDPOINT_HELP)
    p.add_argument("--control", choices=("onboard", "ground"), default="onboard",
                   help="onboard: the vehicle runs estimator+controller; ground: it streams raw IMU at 200 Hz "
                        "and takes fin commands (SET_ACTUATOR_CONTROL_TARGET)")
    p.add_argument("--signing-key", metavar="FILE", help=KEY_HELP)
    p.add_argument("--sysid", type=int, default=1, help="MAVLink system id of the vehicle")
    p.add_argument("--preset", default="neutral", help="buoyancy preset (neutral, bottom_heavy)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second")
    p.add_argument("--tethered", action="store_true", help="the 2-DoF holder of Fig. 6: rotate, never translate")
    p.add_argument("--no-truth", action="store_true", help="do not stream SIM_STATE (behave like the robot)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.set_defaults(func=_run_sitl)

    b = subparsers.add_parser("bridge", help="MAVLink vehicle <-> zenoh bus (the dashboard on the real robot)")
    b.add_argument("--mavlink", default="udpin:127.0.0.1:14550", help=ENDPOINT_HELP)
    b.add_argument("--vehicle-id", default="boxfish1", help="vehicle id on the bus (boxfish/<vid>/...)")
    b.add_argument("--control", choices=("onboard", "ground"), default="onboard",
                   help="onboard: forward setpoints and parameters; ground: run sim's estimator and controller "
                        "here on the vehicle's raw IMU and send fin commands")
    b.add_argument("--signing-key", metavar="FILE", help=KEY_HELP)
    b.add_argument("--target-system", type=int, default=0, help="vehicle system id (0: the first one heard)")
    b.add_argument("--link-timeout", type=float, default=1.2, help="s of vehicle silence before LINK LOST")
    add_bus_arguments(b)
    b.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    b.set_defaults(func=_run_bridge)
