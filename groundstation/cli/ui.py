"""`boxfish ui` (and bare `boxfish`): the dashboard, with the in-process simulator unless --connect.

Without --connect: a zenoh peer session on loopback, a SimNode publishing vehicle `--vehicle-id` on it,
and the dashboard subscribing to that same bus like any remote client would (the UI only ever sees the
bus). With --connect ENDPOINT: attach to a headless `boxfish sim`, a vehicle bridge or a router;
vehicles are discovered by liveliness and picked in the Vehicle list. Web server: 127.0.0.1:8080 by
default; --host opens it to a network on purpose.

The in-process simulator starts circling the tank centre (`--start loops`, the default: the fish of an
untouched dashboard stays clear of the walls; docs/design.md "The first minute"); `--start idle` starts
it as a headless `boxfish sim` does, idle in the middle of the tank (fins beating: it swims straight).
"""

from __future__ import annotations

import argparse
import errno
import ipaddress
import math
import os
import socket
import sys
import threading
import time
from typing import TYPE_CHECKING

from groundstation.cli.common import Subparsers, add_bus_arguments, bus_config, number_in, port_number
from groundstation.cli.errors import CliError, UsageError
from groundstation.cli.parser import print_warning
from groundstation.cli.signals import StopOnSignals
from groundstation.cli.sim import vehicle_id
from groundstation.infra.protocol import DEFAULT_VID, PRESET_NAMES, is_valid_id

if TYPE_CHECKING:
    from groundstation.ground.ui.dashboard import Dashboard
    from groundstation.infra.bus import Bus
    from groundstation.vehicle.sim_node import SimNode, Start


def gs_id(text: str) -> str:
    if not is_valid_id(text):
        raise argparse.ArgumentTypeError(f"{text!r} is not a ground-station id: 1-16 of [A-Za-z0-9_-]")
    return text


def register(sub: Subparsers) -> None:
    p = sub.add_parser("ui", help="web dashboard (default: with the in-process simulator)",
                       description="Viser web dashboard. Without --connect it runs the simulator in-process.")
    p.add_argument("--host", default="127.0.0.1",
                   help="address the web server binds (default 127.0.0.1; an all-interfaces address opens it "
                        "to the network)")
    p.add_argument("--port", type=port_number, default=8080,
                   help="web server port (default 8080; a port in use is refused, never swapped for another)")
    p.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                   help="extra host name the page may be served under (e.g. a lab DNS name), repeatable")
    p.add_argument("--vehicle-id", default=DEFAULT_VID, type=vehicle_id,
                   help="id of the in-process simulated vehicle (default boxfish1)")
    p.add_argument("--no-sim", action="store_true", help="do not start the in-process simulator")
    p.add_argument("--speed", type=number_in(0.1, 10.0, what="--speed"), default=1.0,
                   help="in-process simulator real-time factor")
    p.add_argument("--tethered", action="store_true",
                   help="in-process simulator on the 2-DoF holder of Fig. 6 (roll and yaw free; for identification)")
    p.add_argument("--preset", default="free_swimming", choices=PRESET_NAMES,
                   help="buoyancy preset of the in-process simulator")
    p.add_argument("--start", default="loops", choices=("loops", "idle"),
                   help="what the in-process simulator does after its start-up calibration until commanded: "
                        "loops around the tank centre (default) or idle (swims straight, as `boxfish sim`)")
    p.add_argument("--plot-hz", type=number_in(0.5, 60.0, what="--plot-hz"), default=10.0,
                   help="chart refresh rate (default 10)")
    p.add_argument("--pose-hz", type=number_in(1.0, 120.0, what="--pose-hz"), default=25.0,
                   help="3D pose refresh rate (default 25; every 3D update makes the browsers render)")
    p.add_argument("--gs-id", default=None, type=gs_id, help="ground-station id on the bus (default gs-<random>)")
    p.add_argument("--duration", type=number_in(0.0, 1e9, what="--duration"), default=0.0,
                   help="stop after this many seconds (0: until ^C)")
    add_bus_arguments(p)
    p.set_defaults(handler=run)


def _web_port(args: argparse.Namespace) -> int:
    """The port the web server will bind: --port, or viser's own `_VISER_PORT_OVERRIDE` environment variable
    when it holds a number (viser reads it in its constructor and it wins over the argument)."""
    override = os.environ.get("_VISER_PORT_OVERRIDE", "")
    return int(override) if override.isdigit() and 0 < int(override) < 65536 else int(args.port)


def _port_in_use(host: str, port: int) -> UsageError:
    return UsageError(f"--port {port}: port {port} on {host} is in use (another dashboard or server?); "
                      "stop it or choose another --port")


def _check_bindable(host: str, port: int) -> None:
    """Refuse, before anything starts, a --host this machine cannot listen on (not one of its addresses)
    and a --port another process holds there. Why the port here: the web server (viser) would quietly
    take the next free port, and the operator would open the old one and find someone else's page.
    SO_REUSEADDR as the web server sets it: a port left in TIME_WAIT by a dashboard just stopped is free."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror:
        raise UsageError(f"--host {host}: unknown host name") from None
    family, _, _, _, addr = infos[0]
    for want in (0, port):
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((addr[0], want))
            except OSError as e:
                if want and e.errno == errno.EADDRINUSE:
                    raise _port_in_use(host, port) from None
                if want:
                    raise UsageError(f"--port {port}: cannot listen on {host}:{port}: {e.strerror}") from None
                raise UsageError(f"--host {host} is not an address of this machine; use 127.0.0.1 (default), "
                                 "one of this machine's addresses, or the unspecified address (all interfaces) "
                                 "to open it to every network") from None


def _start(args: argparse.Namespace) -> Start | None:
    """The in-process simulator's start behaviour (None: the vehicle's default, idle at the tank centre).
    On the holder (--tethered) the fish cannot translate: nothing to keep clear of, it starts idle."""
    if args.start != "loops" or args.tethered:
        return None
    from groundstation.vehicle.sim_node import circling_start
    from sim.params import PRESETS

    return circling_start(PRESETS[args.preset]().tank)


def is_loopback_host(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def _open_bus(args: argparse.Namespace) -> Bus:
    """The dashboard's session. A client (`--mode client`) refuses to open when nothing answers at
    --connect; zenoh says "Unable to connect to any of [...]", said here in the operator's terms."""
    import zenoh

    from groundstation.infra.bus import open_session

    cfg = bus_config(args)
    try:
        return open_session(cfg)
    except zenoh.ZError as e:
        if cfg.connect and "unable to connect" in str(e).lower():
            raise CliError(f"nothing answers at {', '.join(cfg.connect)} (--mode {cfg.mode} needs a router or "
                           "peer there: start `boxfish sim`, `boxfish bridge` or `boxfish router` first)") from None
        raise


def _serve(dash: Dashboard, stop: threading.Event, duration: float) -> None:
    """Run until a signal or `duration`, saying on stderr when a --connect endpoint answers nothing (and
    when it answers after all): zenoh opens the session either way and keeps retrying, so without this a
    mistyped --connect starts a dashboard that waits in silence. The page's link card says the same."""
    from groundstation.ground.ui.gateway import CONNECT_GRACE_S

    end = time.monotonic() + duration if duration > 0 else math.inf
    warned: set[str] = set()
    while not stop.is_set():
        left = end - time.monotonic()
        if left <= 0:
            return
        stop.wait(min(0.5, left))
        unanswered = set(dash.link.unanswered())
        for ep in sorted(unanswered - warned):
            print_warning("ui", f"nothing answers at {ep}: no zenoh link after {CONNECT_GRACE_S:g} s "
                          "(is `boxfish bridge`, `boxfish sim` or a router running there?); still trying")
        for ep in sorted(warned - unanswered):
            print(f"boxfish ui: {ep} answers now", file=sys.stderr, flush=True)
        warned = unanswered


def run(args: argparse.Namespace) -> int:
    with StopOnSignals() as stop:
        port = _web_port(args)
        _check_bindable(args.host, port)
        from groundstation.ground.ui.dashboard import Dashboard, UiConfig
        from groundstation.infra.bus import new_gs_id

        connect = list(args.connect or [])
        with_sim = not connect and not args.no_sim
        bus = _open_bus(args)
        node: SimNode | None = None
        dash: Dashboard | None = None
        try:
            if with_sim:
                from groundstation.vehicle.sim_node import SimNode

                node = SimNode(bus, args.vehicle_id, speed=args.speed, preset=args.preset,
                               tethered=args.tethered, start=_start(args)).start()
            gsid = args.gs_id or new_gs_id()
            dash = Dashboard(bus, gsid, UiConfig(host=args.host, port=args.port, plot_hz=args.plot_hz,
                                                 pose_hz=args.pose_hz, allowed_hosts=tuple(args.allow_host)))
            if dash.port != port:  # taken between the check above and the server's bind
                raise _port_in_use(args.host, port)
            dash.start()
            source = (f"in-process simulator ({args.vehicle_id})" if with_sim
                      else f"zenoh {', '.join(connect) or '(no --connect: peers on loopback only)'}")
            print(f"boxfish dashboard: {dash.url}  [{source}; ground station {gsid}]", flush=True)
            if not is_loopback_host(args.host):
                print(f"boxfish dashboard: bound to {args.host}: reachable from the network (explicitly requested)",
                      flush=True)
            _serve(dash, stop, args.duration)
        finally:
            if dash is not None:
                dash.stop()
            if node is not None:
                node.stop()
            bus.close()
    return 0
