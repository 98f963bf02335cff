"""The `boxfish` argparse tree: one parser class whose errors are one line, and the command modules.

Each module in COMMAND_MODULES has `register(subparsers) -> None`; it adds its parsers, each with
``set_defaults(handler=fn)``, where `fn(args) -> int` imports what the command needs when it runs (so
building the parser, and `--help`, import none of the heavy packages).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import NoReturn

from groundstation.cli.errors import EXIT_USAGE

COMMAND_MODULES: tuple[str, ...] = (
    "groundstation.cli.ui",  # ui (the default)
    "groundstation.cli.sim",  # sim
    "groundstation.cli.mavlink",  # sitl, bridge
    "groundstation.cli.router",  # router
    "groundstation.cli.recording",  # record, replay, export
    "groundstation.cli.run",  # run
    "groundstation.cli.sweep",  # sweep
    "groundstation.cli.design",  # sysid, design
    "groundstation.cli.estimate",  # estimate
    "groundstation.cli.tune",  # tune
    "groundstation.cli.paper",  # paper
)


class BoxfishParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are the CLI's one line: ``boxfish X: error: ...`` and exit 2."""

    def error(self, message: str) -> NoReturn:
        hint = f" (see {self.prog} --help)"
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}{hint}\n")


def build_parser() -> BoxfishParser:
    parser = BoxfishParser(prog="boxfish",
                           description="Ground station and simulator for a pectoral-fin robotic boxfish.")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    parser.add_argument("--debug", action="store_true",
                        help="show the Python traceback of an error (also BOXFISH_DEBUG=1)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=BoxfishParser)
    for module in COMMAND_MODULES:
        importlib.import_module(module).register(sub)
    return parser


def command_of(argv: list[str]) -> str:
    """The command word of an argument list, for error messages before parsing succeeded."""
    return next((a for a in argv if not a.startswith("-")), "")


def print_error(command: str, message: str) -> None:
    prog = f"boxfish {command}" if command else "boxfish"
    print(f"{prog}: error: {message}", file=sys.stderr, flush=True)
