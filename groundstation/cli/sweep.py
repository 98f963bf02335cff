"""`boxfish sweep SCENARIO`: a grid of parameter values x N Monte Carlo seeds of a closed-loop scenario on
Dask, one CSV row per run (groundstation.offline.sweep has the logic and says why)."""

from __future__ import annotations

import argparse
import re
import sys

from groundstation.cli.common import Subparsers, add_duration_argument, add_scenario_argument, number_in, output_file
from groundstation.cli.errors import EXIT_INTERRUPTED, CliError, UsageError
from groundstation.cli.parser import print_error
from groundstation.cli.signals import StopOnSignals
from groundstation.offline.batch import CLOSED_LOOP_SCENARIOS

DESCRIPTION = (  # `boxfish sweep --help`: what runs, what the CSV holds, where it runs
    "Every combination of the --grid values times --mc seeds (seed, seed+1, ...; the same seeds at every grid "
    "point) of a closed-loop scenario. Columns: run, seed, one per grid parameter, the scenario's metrics (as "
    "`boxfish run --out X.json`, nested ones flattened: segments[0].target_deg), error. Runs on a Dask "
    "LocalCluster on this machine (loopback) or, with --scheduler, on an existing cluster (`dask scheduler`, "
    "`dask worker tcp://HOST:PORT`). Results depend only on the seeds, not on the workers.")
_SCHEDULER_RE = re.compile(r"^tcp://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.\-]+):(\d{1,5})$")


def scheduler_address(text: str) -> str:
    """An argparse type: a Dask scheduler address tcp://HOST:PORT."""
    m = _SCHEDULER_RE.match(text.strip())
    if m is None or not 1 <= int(m.group(2)) <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r} is not a Dask scheduler address: expected tcp://HOST:PORT, "
                                         "e.g. tcp://127.0.0.1:8786")
    return text.strip()


def run(args: argparse.Namespace) -> int:
    from groundstation.offline import sweep

    if args.scheduler and args.workers is not None:
        raise UsageError("--workers sizes the local cluster; with --scheduler the cluster's own workers run")
    try:
        spec = sweep.make_spec(args.scenario, duration=args.duration, grid=args.grid or [], mc=args.mc,
                               sets=args.set or [])
    except ValueError as e:
        raise UsageError(str(e)) from None
    output_file(args.out, "--out", suffixes=(".csv",))
    tasks = sweep.plan(spec)
    with StopOnSignals() as stop:
        try:
            runner = sweep.DaskRunner(args.scheduler, args.workers and int(args.workers))
        except (OSError, TimeoutError) as e:
            where = args.scheduler or "a local cluster"
            raise CliError(f"cannot start the sweep on {where}: {e} (is `dask scheduler` running there?)") from None
        with runner:
            from tqdm import tqdm

            where = args.scheduler or f"{runner.slots()} local workers"
            print(f"boxfish sweep: {len(tasks)} runs of {spec.scenario} on {where}", file=sys.stderr, flush=True)

            with tqdm(total=len(tasks), desc=f"sweep {spec.scenario}", unit="run", file=sys.stderr,
                      disable=None) as bar:
                try:
                    rows = runner.run(spec, tasks, on_rows=bar.update, stop=stop)
                except sweep.SweepStopped as e:
                    bar.close()
                    print_error("sweep", str(e))
                    return EXIT_INTERRUPTED
        header, cells = sweep.table(spec, rows)
        sweep.write_csv(args.out, header, cells)
    failed = sum(1 for r in rows if r.get(sweep.ERROR_COLUMN))
    print(f"{len(rows)} runs ({failed} failed) written to {args.out}", file=sys.stderr)
    return 0


def register(sub: Subparsers) -> None:
    p = sub.add_parser("sweep", description=DESCRIPTION,
                       help="a scenario over a parameter grid x Monte Carlo seeds on Dask, one CSV row per run")
    add_scenario_argument(p, CLOSED_LOOP_SCENARIOS)
    add_duration_argument(p, "simulated seconds per run (default: the scenario's)")
    p.add_argument("--mc", type=number_in(1, 1_000_000, integer=True, what="--mc"), default=1,
                   help="Monte Carlo seeds per grid point (default 1)")
    p.add_argument("--grid", action="append", metavar="NAME=V1,V2,...",
                   help="a vehicle parameter (ROLL_KP=0.4,0.6,0.8) or numeric scenario option (target, noise, "
                        "aoa, ...) and its values; repeatable (every combination runs)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="a fixed vehicle parameter or scenario option for every run, as in `boxfish run` "
                        "(seed=S: the first Monte Carlo seed); repeatable")
    p.add_argument("--scheduler", type=scheduler_address, default=None, metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler (default: a local cluster on this machine's cores)")
    p.add_argument("--workers", type=number_in(1, 1024, integer=True, what="--workers"), default=None,
                   help="local worker processes (default: the cores this process may use)")
    p.add_argument("--out", required=True, metavar="FILE.csv", help="the CSV to write (only when every run is done)")
    p.set_defaults(handler=run)
