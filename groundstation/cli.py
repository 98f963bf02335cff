"""`boxfish` entry point: one argparse tree; each area registers its own subcommands.

Each module listed in COMMAND_MODULES exposes `register(subparsers) -> None`, adding parsers whose
`func(args) -> int` default runs the command. With no subcommand, `boxfish` starts the dashboard
with the in-process simulator (the same as `boxfish ui`).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

COMMAND_MODULES: tuple[str, ...] = (
    "groundstation.cli_sim",  # run
    "groundstation.cli_design",  # sysid, design
    "groundstation.sim_node",  # sim
    "groundstation.ui.app",  # ui
    "groundstation.mavlink.cli",  # sitl, bridge
    "groundstation.record",  # record, replay, export
    "groundstation.paper",  # paper
    "groundstation.tune",  # tune
    "groundstation.router",  # router
)


def _available(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="boxfish",
        description="Ground station and simulator for a pectoral-fin robotic boxfish.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMAND_MODULES:
        if _available(module):
            importlib.import_module(module).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not [a for a in argv if not a.startswith("-")]:
        argv = [*argv, "ui"]  # bare `boxfish`: the dashboard with the in-process simulator
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    return int(func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
