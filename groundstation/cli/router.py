"""`boxfish router`: a zenoh router run from Python, the hub of a multi-host fleet."""

from __future__ import annotations

import argparse
from pathlib import Path

from groundstation.cli.common import Subparsers, endpoint, input_file, number_in
from groundstation.cli.errors import UsageError
from groundstation.cli.signals import StopOnSignals


def register(sub: Subparsers) -> None:
    from groundstation.infra.router import DEFAULT_LISTEN

    p = sub.add_parser(
        "router", help="run a zenoh router (the hub of a multi-host fleet)",
        description="A zenoh router run from Python. Sims, bridges and dashboards on other hosts reach it "
        "with --connect tcp/HOST:PORT; several routers may be chained with --connect.")
    p.add_argument("--listen", action="append", metavar="ENDPOINT", type=endpoint,
                   help=f"endpoint to listen on (repeatable; default {DEFAULT_LISTEN}, loopback only)")
    p.add_argument("--connect", action="append", metavar="ENDPOINT", type=endpoint,
                   help="another router to connect to (repeatable; retried until it answers)")
    p.add_argument("--acl", metavar="FILE", help="zenoh access_control config (json5), e.g. examples/acl.json5")
    p.add_argument("--lease-ms", type=number_in(100, 600_000, integer=True, what="--lease-ms"), default=1000,
                   help="link lease (default 1000 ms)")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    with StopOnSignals() as stop:
        from groundstation.infra.router import DEFAULT_LISTEN, AclError, RouterOptions, run_router

        acl = input_file(args.acl, "--acl file") if args.acl else None
        opts = RouterOptions(listen=tuple(args.listen or [DEFAULT_LISTEN]), connect=tuple(args.connect or []),
                             acl_file=Path(acl) if acl else None, lease_ms=int(args.lease_ms))
        try:
            return run_router(opts, stop, say=lambda s: print(s, flush=True))
        except AclError as e:
            raise UsageError(str(e)) from None
