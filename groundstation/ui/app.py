"""`boxfish ui` (and bare `boxfish`): the dashboard, with the in-process simulator unless --connect.

Without --connect: a zenoh peer session on loopback, a SimNode publishing vehicle `--vehicle-id` on
it, and the dashboard subscribing to that same bus like any remote client would (DESIGN.md: the UI
only ever sees the bus). With --connect ENDPOINT: attach to a headless `boxfish sim`, a vehicle
bridge or a router; vehicles are discovered by liveliness and picked in the Vehicle list.
Web server: 127.0.0.1:8080 by default; --host opens it to a network on purpose. If the port is busy
viser takes the next free one: the URL printed is the real one.
"""

from __future__ import annotations

import argparse
import logging
import signal
import threading
from typing import Any

from groundstation import protocol
from groundstation.bus import add_bus_arguments, config_from_args, new_gs_id, open_session

log = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "ui", help="web dashboard (default: with the in-process simulator)",
        description="Viser web dashboard. Without --connect it runs the simulator in-process.")
    p.add_argument("--host", default="127.0.0.1",
                   help="address the web server binds (default 127.0.0.1; an all-interfaces address opens it "
                        "to the network)")
    p.add_argument("--port", type=int, default=8080, help="web server port (default 8080; next free if busy)")
    p.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                   help="extra host name the page may be served under (e.g. a lab DNS name), repeatable")
    p.add_argument("--vehicle-id", default=protocol.DEFAULT_VID,
                   help="id of the in-process simulated vehicle (default boxfish1)")
    p.add_argument("--no-sim", action="store_true", help="do not start the in-process simulator")
    p.add_argument("--speed", type=float, default=1.0, help="in-process simulator real-time factor")
    p.add_argument("--tethered", action="store_true",
                   help="in-process simulator on the 2-DoF holder of Fig. 6 (roll and yaw free; for identification)")
    p.add_argument("--preset", default="free_swimming", choices=("neutral", "free_swimming", "bottom_heavy"),
                   help="buoyancy preset of the in-process simulator")
    p.add_argument("--plot-hz", type=float, default=20.0, help="chart refresh rate (default 20)")
    p.add_argument("--pose-hz", type=float, default=50.0, help="3D pose refresh rate (default 50)")
    p.add_argument("--gs-id", default=None, help="ground-station id on the bus (default gs-<random>)")
    p.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0: until ^C)")
    add_bus_arguments(p)
    p.set_defaults(func=run_cli)


def run_cli(args: argparse.Namespace) -> int:
    from groundstation.ui.dashboard import Dashboard, UiConfig

    connect = list(getattr(args, "connect", None) or [])
    with_sim = not connect and not args.no_sim
    cfg = config_from_args(args)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    bus = open_session(cfg)
    node: Any = None
    dash: Dashboard | None = None
    try:
        if with_sim:
            from groundstation.sim_node import SimNode

            node = SimNode(bus, args.vehicle_id, speed=args.speed, preset=args.preset,
                           tethered=args.tethered).start()
        gs_id = args.gs_id or new_gs_id()
        dash = Dashboard(bus, gs_id, UiConfig(host=args.host, port=args.port, plot_hz=args.plot_hz,
                                              pose_hz=args.pose_hz, allowed_hosts=tuple(args.allow_host)))
        dash.start()
        source = (f"in-process simulator ({args.vehicle_id})" if with_sim
                  else f"zenoh {', '.join(connect) or '(no --connect: peers on loopback only)'}")
        print(f"boxfish dashboard: {dash.url}  [{source}; ground station {gs_id}]", flush=True)
        if args.host not in ("127.0.0.1", "localhost", "::1"):
            print(f"boxfish dashboard: bound to {args.host}: reachable from the network (explicitly requested)",
                  flush=True)
        stop.wait(args.duration if args.duration > 0 else None)
    finally:
        if dash is not None:
            dash.stop()
        if node is not None:
            node.stop()
        bus.close()
    return 0
