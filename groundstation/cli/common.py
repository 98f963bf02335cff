"""Arguments and checks shared by the commands: the zenoh bus flags, value types with ranges, files.

Everything here fails before any work starts, with a message that names the flag and what to do: an
output folder that does not exist is found before a two-minute report runs, not after it.
"""

from __future__ import annotations

import argparse
import ipaddress
import math
import os
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TypeAlias

from groundstation.cli.errors import UsageError
from groundstation.infra.bus import DEFAULT_PORT, BusConfig
from groundstation.infra.bus import MODES as BUS_MODES

__all__ = ["DEFAULT_PORT", "add_bus_arguments", "add_duration_argument", "add_scenario_argument", "bus_config",
           "endpoint", "input_file", "number_in", "output_dir", "output_file", "port_number"]

# What each command module's `register` gets from the parser (argparse's class is generic in the stubs only).
Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"

ENDPOINT_PROTOCOLS = ("tcp", "udp", "tls", "quic")
_ENDPOINT_RE = re.compile(r"^(?P<proto>[a-z]+)/(?P<host>\[[0-9A-Fa-f:.]+\]|[^/:\[\]]+):(?P<port>[^/#?]+)$")


# -- value types (argparse `type=`: a ValueError/ArgumentTypeError becomes the one-line usage error) ----------
def number_in(lo: float, hi: float, *, integer: bool = False, what: str = "value") -> Callable[[str], float]:
    """An argparse type: a finite number in [lo, hi]."""

    def parse(text: str) -> float:
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be a{'n integer' if integer else ' number'}, "
                                             f"got {text!r}") from None
        if not (math.isfinite(value) and lo <= value <= hi):
            raise argparse.ArgumentTypeError(f"{what} must be in [{lo:g}, {hi:g}], got {text}")
        return value

    return parse


def port_number(text: str) -> int:
    """A TCP/UDP port, 1-65535."""
    return int(number_in(1, 65535, integer=True, what="port")(text))


def endpoint(text: str) -> str:
    """A zenoh endpoint ``proto/host:port`` with a real port and, for a literal IP, a real address."""
    m = _ENDPOINT_RE.match(text.strip())
    if m is None:
        raise argparse.ArgumentTypeError(f"{text!r} is not a zenoh endpoint: expected tcp/HOST:PORT, "
                                         "e.g. tcp/127.0.0.1:7447")
    if m["proto"] not in ENDPOINT_PROTOCOLS:
        raise argparse.ArgumentTypeError(f"{text!r}: protocol {m['proto']!r} not one of {ENDPOINT_PROTOCOLS}")
    try:
        port = int(m["port"])
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: port {m['port']!r} is not a number") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: port {port} outside 0-65535")
    host = m["host"].strip("[]")
    if re.fullmatch(r"[0-9.]+", host) or ":" in host:
        try:
            ipaddress.ip_address(host)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: {host} is not an IP address") from None
    return text.strip()


# -- the scenario flags of `boxfish run` and `boxfish sweep` ------------------------------------------------
def add_scenario_argument(parser: argparse.ArgumentParser, scenarios: Sequence[str]) -> None:
    """The positional SCENARIO, one of `scenarios`."""
    parser.add_argument("scenario", choices=scenarios, metavar="SCENARIO", help="one of: " + ", ".join(scenarios))


def add_duration_argument(parser: argparse.ArgumentParser, help_text: str) -> None:
    """--duration: the simulated seconds of a run, one range for both commands (None: the scenario's default)."""
    parser.add_argument("--duration", type=number_in(1e-3, 1e6, what="--duration"), default=None, help=help_text)


# -- the zenoh bus flags ------------------------------------------------------------------------------------
def add_bus_arguments(parser: argparse.ArgumentParser, *, default_listen: str | None = None) -> None:
    """The shared ``--mode/--listen/--connect/--lease-ms/--scouting-multicast`` flags.

    `default_listen`: where a server listens when it is given neither --listen nor --connect (a headless
    sim or a router on the default port). With --connect and no --listen a peer listens only on an
    ephemeral loopback port (a client on none), so several of them run on one host behind one router.
    """
    g = parser.add_argument_group("zenoh bus")
    g.add_argument("--mode", choices=BUS_MODES, default="peer", help="zenoh session mode (default peer)")
    g.add_argument("--listen", action="append", metavar="ENDPOINT", type=endpoint,
                   help=f"listen endpoint, repeatable (default {default_listen or 'loopback, any port'}; "
                        "with --connect: loopback, any free port)")
    g.add_argument("--connect", action="append", metavar="ENDPOINT", default=[], type=endpoint,
                   help="endpoint to connect to, repeatable (e.g. tcp/127.0.0.1:7447)")
    g.add_argument("--lease-ms", type=number_in(100, 600_000, integer=True, what="--lease-ms"), default=1000,
                   help="zenoh lease in ms: a hung peer is dropped after it (default 1000)")
    g.add_argument("--scouting-multicast", action="store_true",
                   help="enable UDP multicast discovery on the LAN (off by default)")
    parser.set_defaults(_default_listen=default_listen)


def bus_config(args: argparse.Namespace) -> BusConfig:
    """The BusConfig of the bus flags. Listeners: --listen if given; else, with --connect, the mode's own
    default (a peer: loopback on a free port, so peers connected to the same node still find each other by
    gossip; a client: none), never a fixed port (many processes per host); else the command's default."""
    listen = args.listen
    connect = tuple(args.connect or ())
    if listen is None and not connect and getattr(args, "_default_listen", None) and args.mode != "client":
        listen = [args._default_listen]
    try:
        return BusConfig(mode=args.mode, listen=None if listen is None else tuple(listen), connect=connect,
                         lease_ms=int(args.lease_ms), scouting_multicast=bool(args.scouting_multicast))
    except ValueError as e:
        raise UsageError(str(e)) from None


# -- files ----------------------------------------------------------------------------------------------------
def input_file(path: str | os.PathLike[str], what: str = "input file") -> Path:
    """An existing, readable, non-empty regular file."""
    p = Path(path)
    if not p.exists():
        raise UsageError(f"{what} {p} does not exist")
    if p.is_dir():
        raise UsageError(f"{what} {p} is a directory, not a file")
    if not os.access(p, os.R_OK):
        raise UsageError(f"{what} {p} is not readable (permissions)")
    if p.stat().st_size == 0:
        raise UsageError(f"{what} {p} is empty")
    return p


def output_file(path: str | os.PathLike[str], what: str = "output file", suffixes: tuple[str, ...] = ()) -> Path:
    """A file that can be written: its folder exists and is writable, it is not a folder itself."""
    p = Path(path)
    if suffixes and p.suffix.lower() not in suffixes:
        raise UsageError(f"{what} {p} must end in {' or '.join(suffixes)}")
    if p.is_dir():
        raise UsageError(f"{what} {p} is a directory; give a file name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"the folder of {what} {p} does not exist: create {parent} first")
    if not os.access(parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise UsageError(f"cannot write {what} {p} (permissions)")
    return p


def output_dir(path: str | os.PathLike[str], what: str = "output folder", *, create: bool = True) -> Path:
    """A folder to write into: created if its parent exists (with `create`; else only checked that it can
    be, so a command that then fails on its input leaves nothing behind), refused if it is a file or not
    writable."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{what} {p} is a file, not a folder")
    if not p.exists():
        if not p.parent.is_dir():
            raise UsageError(f"{what} {p}: its parent folder {p.parent} does not exist")
        if not create:
            if not os.access(p.parent, os.W_OK | os.X_OK):
                raise UsageError(f"cannot create {what} {p} (permissions of {p.parent})")
            return p
        try:
            p.mkdir()
        except OSError as e:
            raise UsageError(f"cannot create {what} {p}: {e.strerror}") from None
    if not os.access(p, os.W_OK):
        raise UsageError(f"cannot write into {what} {p} (permissions)")
    return p
