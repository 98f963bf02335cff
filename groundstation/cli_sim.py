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


# Closed-loop scenario columns: the model's columns first (truth), then the onboard view.
CLOSED_LOOP_COLUMNS: tuple[tuple[str, str], ...] = (
    ("t", "t"), ("u", "u"), ("roll", "true_roll"), ("pitch", "true_pitch"), ("yaw", "true_yaw"),
    ("p", "true_p"), ("q", "true_q"), ("r", "true_r"), ("x", "x"), ("y", "y"), ("z", "z"),
    ("u_body", "speed"), ("beta_l", "beta_l"), ("beta_r", "beta_r"),
    ("est_roll", "est_roll"), ("est_pitch", "est_pitch"), ("est_yaw", "est_yaw"),
    ("est_p", "est_p"), ("est_q", "est_q"), ("est_r", "est_r"),
    ("roll_ref", "roll_ref"), ("yaw_ref", "yaw_ref"), ("mode", "mode"),
    ("u_applied", "u_applied"), ("u_exc", "u_exc"), ("amp_l", "amp_l"), ("amp_r", "amp_r"),
    ("failsafe", "failsafe"), ("calibrating", "calibrating"), ("in_contact", "in_contact"),
    ("saturated", "saturated"),
)


def _parse_sets(items: Sequence[str]) -> tuple[dict[str, float], dict[str, Any]]:
    """--set NAME=VALUE: UPPER_CASE names are vehicle parameters, lower-case ones scenario options."""
    from sim.scenarios import SCENARIO_OPTIONS

    params: dict[str, float] = {}
    opts: dict[str, Any] = {}
    for item in items:
        name, sep, raw = item.partition("=")
        if not sep or not name:
            raise ValueError(f"--set expects NAME=VALUE, got {item!r}")
        if name.isupper():
            params[name] = float(raw)
        elif name in SCENARIO_OPTIONS:
            opts[name] = raw if name in ("preset", "fin_mode") else float(raw)
        else:
            raise ValueError(f"unknown --set name {name!r}: use a vehicle parameter (ROLL_KP, ...) "
                             f"or one of {', '.join(SCENARIO_OPTIONS)}")
    return params, opts


def _closed_loop(name: str) -> Callable[[argparse.Namespace], Table]:
    def run(args: argparse.Namespace) -> Table:
        from tqdm import tqdm

        from sim.scenarios import DEFAULT_DURATION
        from sim.scenarios import SCENARIOS as CLOSED

        params, opts = _parse_sets(args.set or [])
        opts.setdefault("preset", args.preset)
        opts.setdefault("fin_mode", args.fin_mode)
        duration = args.duration if args.duration is not None else DEFAULT_DURATION[name]
        with tqdm(total=100, desc=name, unit="%", disable=duration < 30 or not sys.stderr.isatty(),
                  file=sys.stderr) as bar:
            def progress(frac: float) -> None:
                bar.update(int(frac * 100) - bar.n)

            res = CLOSED[name](duration, opts, params, progress)
        args.metrics = res.metrics
        cols = res.columns
        return {out: cols[src] for out, src in CLOSED_LOOP_COLUMNS if src in cols}
    return run


SCENARIOS: dict[str, Callable[[argparse.Namespace], Table]] = {
    "open-loop": _open_loop,
    "aoa-sweep": _aoa_sweep,
    **{name: _closed_loop(name) for name in
       ("roll-step", "roll-sine", "yaw-steps", "loops", "sysid-noise", "estimator-compare")},
}

UNITS: dict[str, str] = {**OPEN_LOOP_UNITS, "aoa_rad": "rad", "aoa_deg": "deg",
                         "forward_speed_m_s": "m/s", "roll_authority": "N m per unit u"}


def _cell(v: Any) -> float | str:
    """Numbers as floats, flags as 0/1, mode names as text."""
    if isinstance(v, str):
        return v
    return float(v)


def to_columns(table: Table) -> dict[str, list[float | str]]:
    """Normalise a scenario result (columns or rows) to ordered column lists."""
    if isinstance(table, list):
        names = list(table[0].keys()) if table else []
        return {n: [_cell(r[n]) for r in table] for n in names}
    return {n: [_cell(v) for v in col] for n, col in table.items()}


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
            w.writerow([c if isinstance(c, str) else repr(c) for c in (cols[name][i] for name in names)])
    finally:
        if fh is not sys.stdout:
            fh.close()


def _run(args: argparse.Namespace) -> int:
    if args.duration is not None and args.duration <= 0:
        print("boxfish run: --duration must be > 0", file=sys.stderr)
        return 2
    if args.scenario in ("open-loop", "aoa-sweep"):
        if args.set:
            print("boxfish run: --set applies to the closed-loop scenarios only", file=sys.stderr)
            return 2
        args.duration = 10.0 if args.duration is None else args.duration
    if not -0.5 <= args.u <= 0.5:
        print("boxfish run: --u must be in [-0.5, 0.5] (Eq. 8)", file=sys.stderr)
        return 2
    try:
        table = SCENARIOS[args.scenario](args)
    except (ValueError, KeyError) as e:
        print(f"boxfish run: {e}", file=sys.stderr)
        return 2
    meta: dict[str, Any] = {"scenario": args.scenario, "preset": args.preset, "fin_mode": args.fin_mode}
    if getattr(args, "metrics", None) is not None:
        meta["metrics"] = args.metrics
        print(json.dumps(args.metrics, default=str), file=sys.stderr)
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
        + ",".join(AOA_COLUMNS) + " (Fig. 1; the trim ballast re-sized for each angle). Closed-loop scenarios "
        "(roll-step, roll-sine, yaw-steps, loops, sysid-noise, estimator-compare; the full vehicle with "
        "estimator and controller, Fig. 3, 7, 10-15): columns "
        + ",".join(c for c, _ in CLOSED_LOOP_COLUMNS) + " at 50 Hz (roll.. r truth, est_* onboard "
        "estimate). Angles in rad.")
    p.add_argument("scenario", choices=sorted(SCENARIOS), metavar="SCENARIO",
                   help="one of: " + ", ".join(sorted(SCENARIOS)))
    p.add_argument("--u", type=float, default=0.1, help="control input in [-0.5, 0.5] (open-loop)")
    p.add_argument("--duration", type=float, default=None,
                   help="simulated seconds (open-loop: 10; closed-loop: the scenario's default)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="closed-loop: a vehicle parameter (ROLL_KP=0.5) or a scenario option "
                        "(target=0.785, preset=bottom_heavy, amp, freq, seed, noise, aoa, sigma); repeatable")
    p.add_argument("--out", default=None, help="output file: .json for JSON, else CSV (default stdout)")
    p.add_argument("--fin-mode", choices=FIN_MODES, default="flapping", help="fin force model")
    p.add_argument("--preset", choices=sorted(PRESETS), default="neutral", help="buoyancy preset")
    p.add_argument("--rate", type=float, default=100.0, help="output sample rate, Hz (open-loop)")
    p.add_argument("--points", type=int, default=10, help="angles of attack in [0, pi/2] (aoa-sweep)")
    p.set_defaults(func=_run)
