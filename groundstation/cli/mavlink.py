"""`boxfish sitl` (the simulated vehicle on MAVLink 2) and `boxfish bridge` (MAVLink <-> bus)."""

from __future__ import annotations

import argparse
import ipaddress
import re
import socket
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING

from groundstation.cli.common import Subparsers, add_bus_arguments, bus_config, input_file, number_in
from groundstation.cli.errors import CliError, UsageError
from groundstation.cli.signals import StopOnSignals
from groundstation.cli.sim import SERVER_LISTEN, bus_summary, vehicle_id
from groundstation.infra.protocol import DEFAULT_VID, PRESET_NAMES

if TYPE_CHECKING:
    from groundstation.vehicle.mavlink.bridge import Bridge

ENDPOINT_HELP = "udpin:HOST:PORT, udpout:HOST:PORT or serial:DEVICE[:BAUD]"
KEY_HELP = ("MAVLink 2 signing key file: 32 raw bytes, 64 hex digits, or a passphrase (sha256 of it, as "
            "MAVProxy's `signing setup`); when set, unsigned or badly signed frames are refused")


def mavlink_endpoint(text: str) -> str:
    """An argparse type: a MAVLink endpoint whose host is an address (or a name that resolves)."""
    from groundstation.vehicle.mavlink.transport import parse_endpoint

    try:
        ep = parse_endpoint(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    if ep.kind in ("udpin", "udpout"):
        host = ep.host or ""
        if re.fullmatch(r"[0-9.]+", host) or ":" in host:
            try:
                ipaddress.ip_address(host)
            except ValueError:
                raise argparse.ArgumentTypeError(f"{text!r}: {host} is not an IP address") from None
        else:
            try:
                socket.getaddrinfo(host, ep.port, socket.AF_INET, socket.SOCK_DGRAM)
            except socket.gaierror:
                raise argparse.ArgumentTypeError(f"{text!r}: unknown host {host!r}") from None
    return text


def _key(path: str | None) -> bytes | None:
    if not path:
        return None
    from groundstation.vehicle.mavlink.signing import load_key

    try:
        return load_key(input_file(path, "--signing-key file"))
    except ValueError as e:
        raise UsageError(f"--signing-key {path}: {e}") from None


def _open_link_error(e: OSError, endpoint: str) -> CliError:
    """An endpoint that cannot be opened, in the operator's terms."""
    return CliError(f"cannot open MAVLink endpoint {endpoint}: {e.strerror or e}"
                    + (" (the host part must be an address of this machine for udpin)"
                       if endpoint.startswith("udpin") else ""))


def _serve(args: argparse.Namespace, start: Callable[[threading.Event], object]) -> int:
    """Run `start(stop_event)` until a signal; the link's and the bus's failures in the operator's terms."""
    from groundstation.ground.fleet import VehicleIdTaken

    with StopOnSignals() as stop:
        try:
            start(stop)
        except VehicleIdTaken as e:
            raise CliError(str(e)) from None
        except OSError as e:
            raise _open_link_error(e, args.mavlink) from None
    return 0


def run_sitl(args: argparse.Namespace) -> int:
    from groundstation.vehicle.mavlink.sitl import SitlConfig, run_sitl

    cfg = SitlConfig(mavlink=args.mavlink, system_id=args.sysid, control=args.control, key=_key(args.signing_key),
                     preset=args.preset, seed=args.seed, speed=args.speed, truth=not args.no_truth,
                     tethered=args.tethered)
    return _serve(args, lambda stop: run_sitl(cfg, stop, args.duration))


def run_bridge(args: argparse.Namespace) -> int:
    from groundstation.vehicle.mavlink.bridge import BridgeConfig, run_bridge

    if args.estimator != "cf" and args.control != "ground":
        raise UsageError(f"--estimator {args.estimator} runs only with --control ground (onboard, the vehicle "
                         "runs its own estimator)")
    cfg = BridgeConfig(mavlink=args.mavlink, vehicle_id=args.vehicle_id, control=args.control,
                       key=_key(args.signing_key), target_system=args.target_system,
                       link_timeout=args.link_timeout, bus=bus_config(args), estimator=args.estimator)
    return _serve(args, lambda stop: run_bridge(cfg, stop, args.duration, on_ready=_announce_bridge))


def _announce_bridge(bridge: Bridge) -> None:
    """The bridge's start-up line, printed once its bus is open and its keys are declared: where a
    dashboard connects (the same wording as `boxfish sim`'s) and which MAVLink endpoint it waits on."""
    cfg = bridge.cfg
    print(f"boxfish bridge: vehicle {cfg.vehicle_id} {bus_summary(cfg.bus)}; MAVLink {cfg.mavlink}, "
          f"{cfg.control} control{' (signed)' if cfg.key else ''}, waiting for the vehicle's heartbeat", flush=True)


def _link_arguments(p: argparse.ArgumentParser, endpoint: str, control_help: str) -> None:
    """The MAVLink endpoint, control placement, signing key and run time of both ends of the link."""
    p.add_argument("--mavlink", default=endpoint, type=mavlink_endpoint, help=ENDPOINT_HELP)
    p.add_argument("--control", choices=("onboard", "ground"), default="onboard", help=control_help)
    p.add_argument("--signing-key", metavar="FILE", help=KEY_HELP)
    p.add_argument("--duration", type=number_in(0.0, 1e9, what="--duration"), default=None,
                   help="stop after this many seconds")


def register(sub: Subparsers) -> None:
    p = sub.add_parser("sitl", help="simulated boxfish speaking MAVLink 2 (for the bridge and other GCS)")
    _link_arguments(p, "udpout:127.0.0.1:14550",
                    "onboard: the vehicle runs estimator+controller; ground: it streams raw IMU at 200 Hz and "
                    "takes fin commands (SET_ACTUATOR_CONTROL_TARGET)")
    p.add_argument("--sysid", type=number_in(1, 255, integer=True, what="--sysid"), default=1,
                   help="MAVLink system id of the vehicle")
    p.add_argument("--preset", default="neutral", choices=PRESET_NAMES, help="buoyancy preset")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--speed", type=number_in(0.1, 10.0, what="--speed"), default=1.0,
                   help="simulated seconds per wall second")
    p.add_argument("--tethered", action="store_true", help="the 2-DoF holder of Fig. 6: rotate, never translate")
    p.add_argument("--no-truth", action="store_true",
                   help="behave like the robot: stream no simulator truth (SIM_STATE), so the State on the bus "
                        "carries the vehicle's own estimate and no true_* attitude")
    p.set_defaults(handler=run_sitl)

    b = sub.add_parser("bridge", help="MAVLink vehicle <-> zenoh bus (the dashboard on the real robot)")
    _link_arguments(b, "udpin:127.0.0.1:14550",
                    "onboard: forward setpoints and parameters; ground: run the flight software here on the "
                    "vehicle's raw IMU and send fin commands")
    b.add_argument("--vehicle-id", default=DEFAULT_VID, type=vehicle_id,
                   help="vehicle id on the bus (boxfish/<vid>/...)")
    b.add_argument("--estimator", choices=("cf", "vqf"), default="cf",
                   help="with --control ground: the attitude estimator run here (cf: the paper's complementary "
                        "filter, made robust; vqf: Laidig & Seel's VQF)")
    b.add_argument("--target-system", type=number_in(0, 255, integer=True, what="--target-system"), default=0,
                   help="vehicle system id (0: the first one heard)")
    b.add_argument("--link-timeout", type=number_in(0.1, 60.0, what="--link-timeout"), default=1.2,
                   help="s of vehicle silence before LINK LOST")
    add_bus_arguments(b, default_listen=SERVER_LISTEN)
    b.set_defaults(handler=run_bridge)
