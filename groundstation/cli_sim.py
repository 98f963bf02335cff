"""`boxfish run SCENARIO`: batch simulator runs written to CSV or JSON (by the --out extension).

The simulation itself lives in sim/ (sim.openloop); this module only parses arguments and writes
files. Scenarios are a registry, SCENARIOS: name -> function(args) -> columns (name -> 1-D array)
or a list of row dicts; more (closed-loop) scenarios can be added to the same `run` command.

Units: times s, angles rad (aoa_deg in degrees), rates rad/s, positions m in the tank frame (z down),
speeds m/s, u dimensionless in [-0.5, 0.5] (Eq. 8), roll_authority k_f in N m per unit u (Eq. 9).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sim.dynamics import FIN_MODES
from sim.openloop import AOA_COLUMNS, OPEN_LOOP_UNITS, aoa_sweep, run_open_loop
from sim.params import PRESETS

Columns = Mapping[str, Sequence[float] | np.ndarray]
Table = Columns | list[dict[str, Any]]


def _open_loop(args: argparse.Namespace) -> Table:
    params = PRESETS[args.preset]()
    return run_open_loop(params, args.u, args.duration, fin_mode=args.fin_mode, rate_hz=args.rate)


def _aoa_sweep(args: argparse.Namespace) -> Table:
    params = PRESETS[args.preset]()
    aoas = np.linspace(0.0, math.pi / 2, args.points)
    return aoa_sweep(params, aoas, fin_mode=args.fin_mode)


SCENARIOS: dict[str, Callable[[argparse.Namespace], Table]] = {
    "open-loop": _open_loop,
    "aoa-sweep": _aoa_sweep,
}

UNITS: dict[str, str] = {**OPEN_LOOP_UNITS, "aoa_rad": "rad", "aoa_deg": "deg",
                         "forward_speed_m_s": "m/s", "roll_authority": "N m per unit u"}


def to_columns(table: Table) -> dict[str, list[float]]:
    """Normalise a scenario result (columns or rows) to ordered column lists."""
    if isinstance(table, list):
        names = list(table[0].keys()) if table else []
        return {n: [float(r[n]) for r in table] for n in names}
    return {n: [float(v) for v in np.asarray(col, dtype=float)] for n, col in table.items()}


def write_table(table: Table, out: str | None, meta: Mapping[str, Any] | None = None) -> None:
    """CSV (default, or stdout when out is None/'-') or JSON when out ends in .json."""
    cols = to_columns(table)
    names = list(cols)
    if out and out != "-" and Path(out).suffix.lower() == ".json":
        doc = {**(meta or {}), "units": {n: UNITS.get(n, "") for n in names}, "columns": cols}
        Path(out).write_text(json.dumps(doc, indent=1) + "\n")
        return
    n = len(cols[names[0]]) if names else 0
    fh = sys.stdout if not out or out == "-" else open(out, "w", newline="")  # noqa: SIM115
    try:
        w = csv.writer(fh)
        w.writerow(names)
        for i in range(n):
            w.writerow([repr(cols[c][i]) for c in names])
    finally:
        if fh is not sys.stdout:
            fh.close()


def _run(args: argparse.Namespace) -> int:
    if args.duration <= 0:
        print("boxfish run: --duration must be > 0", file=sys.stderr)
        return 2
    if not -0.5 <= args.u <= 0.5:
        print("boxfish run: --u must be in [-0.5, 0.5] (Eq. 8)", file=sys.stderr)
        return 2
    table = SCENARIOS[args.scenario](args)
    meta = {"scenario": args.scenario, "preset": args.preset, "fin_mode": args.fin_mode}
    if args.scenario == "open-loop":
        meta.update(u=args.u, duration=args.duration, rate_hz=args.rate)
    write_table(table, args.out, meta)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add `run` to the boxfish CLI."""
    p = subparsers.add_parser(
        "run", help="run a simulator scenario as fast as possible and write CSV/JSON",
        description="open-loop: constant u from rest, columns " + ",".join(OPEN_LOOP_UNITS)
        + " (u_applied: the u the fins execute, latched at stroke reversals). aoa-sweep: columns "
        + ",".join(AOA_COLUMNS) + " (Fig. 1; the trim ballast re-sized for each angle). Angles in rad.")
    p.add_argument("scenario", choices=sorted(SCENARIOS), metavar="SCENARIO",
                   help="one of: " + ", ".join(sorted(SCENARIOS)))
    p.add_argument("--u", type=float, default=0.1, help="control input in [-0.5, 0.5] (open-loop)")
    p.add_argument("--duration", type=float, default=10.0, help="simulated seconds (open-loop)")
    p.add_argument("--out", default=None, help="output file: .json for JSON, else CSV (default stdout)")
    p.add_argument("--fin-mode", choices=FIN_MODES, default="flapping", help="fin force model")
    p.add_argument("--preset", choices=sorted(PRESETS), default="neutral", help="buoyancy preset")
    p.add_argument("--rate", type=float, default=100.0, help="output sample rate, Hz (open-loop)")
    p.add_argument("--points", type=int, default=10, help="angles of attack in [0, pi/2] (aoa-sweep)")
    p.set_defaults(func=_run)
