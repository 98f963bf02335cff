"""`boxfish record`, `boxfish replay`, `boxfish export`: MCAP recordings of the bus."""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from groundstation.cli.common import (
    Subparsers,
    add_bus_arguments,
    bus_config,
    input_file,
    number_in,
    output_dir,
    output_file,
)
from groundstation.cli.errors import CliError, UsageError
from groundstation.cli.parser import print_warning
from groundstation.cli.signals import StopOnSignals
from groundstation.cli.sim import vehicle_id
from groundstation.infra.protocol import MAX_REPLAY_SPEED

if TYPE_CHECKING:
    from groundstation.offline.recording import RecorderStats, Unfinished

DEFAULT_SELECTOR = "boxfish/**"


def _recording(path: str) -> str:
    """An existing MCAP file (its magic checked, so a wrong file is one clear line)."""
    from groundstation.offline.recording import check_mcap

    p = input_file(path, "recording")
    try:
        check_mcap(p)
    except ValueError as e:
        raise UsageError(str(e)) from None
    return str(p)


def _selector(text: str) -> str:
    """A zenoh key expression, checked by zenoh itself before any session opens (one clear line)."""
    import zenoh

    try:
        zenoh.KeyExpr(text)
    except Exception as e:  # zenoh.ZError; its text ends with the Rust source location
        reason = str(e).split(" at /", 1)[0]
        raise UsageError(f"--selector {text!r} is not a zenoh key expression ({reason}); e.g. boxfish/** or "
                         "boxfish/fishA/**") from None
    return text


def summary_line(stats: RecorderStats, out: Path, *, foxglove: bool) -> str:
    """The one line `boxfish record` ends with: what the file holds (the Recorder itself logs it only at
    debug level, so the operator reads it once)."""
    line = f"recorded {stats.written} messages on {stats.channels} channels ({stats.dropped} dropped, " \
           f"{stats.errors} errors) to {out}"
    if foxglove:
        line += f", plus {stats.derived} Foxglove messages for its 3D panel"
        if stats.derive_errors:
            line += f" ({stats.derive_errors} States it could not derive)"
    return line


def run_record(args: argparse.Namespace) -> int:
    _selector(args.selector)
    out = output_file(args.out, "--out", suffixes=(".mcap",))
    with StopOnSignals() as stop:
        from groundstation.infra.bus import open_session
        from groundstation.offline.recording import Recorder

        with open_session(bus_config(args)) as bus:
            rec = Recorder(bus, out, args.selector, foxglove=not args.no_foxglove)
            print(f"recording {args.selector} to {out} (Ctrl-C to stop)", flush=True)
            t_end = None if args.duration is None else time.monotonic() + args.duration
            try:
                while not stop.wait(0.1):
                    if t_end is not None and time.monotonic() >= t_end:
                        break
                    if args.max_messages and rec.stats.received + rec.stats.dropped >= args.max_messages:
                        break
            finally:
                stats = rec.close()
    print(summary_line(stats, out, foxglove=not args.no_foxglove), flush=True)
    if stats.dropped or stats.errors:
        raise CliError(f"{stats.dropped} messages dropped and {stats.errors} errors while recording to {out}")
    return 0


def run_replay(args: argparse.Namespace) -> int:
    path = _recording(args.file)
    with StopOnSignals() as stop:
        from groundstation.infra.bus import open_session
        from groundstation.offline.recording import Replayer

        with open_session(bus_config(args)) as bus:
            try:
                rep = Replayer(bus, path, speed=args.speed, start_s=args.start, vehicle_id=args.vehicle_id,
                               only_vehicle=args.vehicle, loop=args.loop, exit_at_end=args.exit_at_end,
                               paused=args.paused, on_unfinished=_warn_unfinished("replay"))
            except ValueError as e:
                raise UsageError(str(e)) from None
            if args.wait_subscribers > 0 and not rep.wait_for_subscribers(args.wait_subscribers, stop.is_set):
                if stop.is_set():
                    rep.close()
                    return 0
                print(f"no subscriber after {args.wait_subscribers} s: replaying anyway", flush=True)
            rep.start()
            names = ", ".join(f"{s} as {d}" for s, d in rep.vid_map.items())
            print(f"replaying {path} ({rep.duration_s:.1f} s): {names}, speed {args.speed}", flush=True)
            try:
                while not stop.is_set() and not rep.wait(0.1):
                    pass
            finally:
                rep.close()
    print(f"replay sent {rep.sent} messages ({rep.skipped} skipped)", flush=True)
    return 0


def _warn_unfinished(command: str) -> Callable[[Unfinished], None]:
    """What `boxfish <command>` does on an unfinished recording: one warning line, and it goes on."""
    return lambda info: print_warning(command, info.describe())


def run_export(args: argparse.Namespace) -> int:
    path = _recording(args.file)
    out = output_dir(args.csv, "--csv folder", create=False)  # export_csv creates it once the file reads
    from groundstation.offline.recording import export_csv

    files = export_csv(path, out, on_unfinished=_warn_unfinished("export"))
    for topic, p in files.items():
        print(f"{topic} -> {p}")
    if not files:
        print(f"{path} holds no bus messages: no CSV written")
    return 0


def register(sub: Subparsers) -> None:
    p = sub.add_parser("record", help="record bus traffic to an MCAP file (Foxglove/PlotJuggler)")
    p.add_argument("--out", required=True, help="output .mcap file")
    p.add_argument("--selector", default=DEFAULT_SELECTOR, help="key expression to record")
    p.add_argument("--duration", type=number_in(0.0, 1e9, what="--duration"), default=None,
                   help="stop after this many seconds")
    p.add_argument("--max-messages", type=number_in(0, 1e15, integer=True, what="--max-messages"), default=0,
                   help="stop after this many messages (0: no limit)")
    p.add_argument("--no-foxglove", action="store_true",
                   help="record the bus only, without the derived foxglove.FrameTransform / PoseInFrame / "
                        "SceneUpdate channels (docs/foxglove-layout.json shows them)")
    add_bus_arguments(p)
    p.set_defaults(handler=run_record)

    p = sub.add_parser("replay", help="publish a recording on the bus as a vehicle (REPLAY)")
    p.add_argument("file", help="recorded .mcap file")
    p.add_argument("--speed", type=number_in(0.0, MAX_REPLAY_SPEED, what="--speed"), default=1.0,
                   help="time scale; 0 = as fast as possible")
    p.add_argument("--start", type=number_in(0.0, 1e9, what="--start"), default=0.0,
                   help="start this many seconds into the recording")
    p.add_argument("--vehicle", default=None, type=vehicle_id, help="replay only this recorded vehicle id")
    p.add_argument("--vehicle-id", default=None, type=vehicle_id, help="publish under this vehicle id instead")
    p.add_argument("--loop", action="store_true", help="start over at the end")
    p.add_argument("--exit-at-end", action="store_true", help="exit at the end (default: pause and serve)")
    p.add_argument("--paused", action="store_true", help="start paused (press play in the dashboard)")
    p.add_argument("--wait-subscribers", type=number_in(0.0, 3600.0, what="--wait-subscribers"), default=0.0,
                   metavar="S", help="before playing, wait up to S seconds for a subscriber to the state stream")
    add_bus_arguments(p)
    p.set_defaults(handler=run_replay)

    p = sub.add_parser("export", help="export a recording to one CSV per stream")
    p.add_argument("file", help="recorded .mcap file")
    p.add_argument("--csv", required=True, metavar="DIR", help="output folder (created if its parent exists)")
    p.set_defaults(handler=run_export)
