"""`boxfish`: the command line. Thin: parsing (groundstation.cli.parser and one module per command area)
and one error path (groundstation.cli.errors); the work happens in the modules the handlers import.

With no command, `boxfish` starts the dashboard with the in-process simulator (the same as `boxfish ui`).
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Sequence

from groundstation.cli.errors import EXIT_INTERRUPTED, EXIT_RUNTIME, CliError, describe
from groundstation.cli.parser import build_parser, command_of, print_error

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("BOXFISH_DEBUG", "") not in ("", "0")
    if not [a for a in argv if not a.startswith("-")] and not {"-h", "--help"} & set(argv):
        argv = [*argv, "ui"]  # bare `boxfish`: the dashboard with the in-process simulator
    parser = build_parser()
    args = parser.parse_args(argv)  # a bad command line: one line and exit 2 (BoxfishParser.error)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    handler = getattr(args, "handler", None)
    if handler is None:
        parser.print_help()
        return 2
    command = args.command or command_of(argv)
    try:
        return int(handler(args) or 0)
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    except SystemExit:
        raise
    except BaseException as exc:
        if debug:
            raise
        print_error(command, describe(exc))
        return exc.exit_code if isinstance(exc, CliError) else EXIT_RUNTIME
