"""`boxfish sysid` and `boxfish design`: the flight-software maths (sim.sysid, sim.design) on the command
line, so an identification or a PD design can be reproduced and scripted (--json)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from groundstation.cli.common import Subparsers, input_file, number_in
from groundstation.cli.errors import UsageError
from sim.params import PAPER_A, PAPER_K

P_COLUMNS = ("p", "p_meas", "roll_rate", "gyro_p", "p_est")  # accepted names of the roll-rate column
EXC_COLUMNS = ("u_exc", "exc", "excitation")



def load_record(path: str | Path, p_column: str | None = None, fs: float | None = None
                ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray | None]:
    """(u, p, fs, excitation or None) from a CSV with a header (t, u, p[, u_exc]) or a JSON object
    {"t"|"fs", "u", "p"[, "u_exc"]} / list of such records. fs comes from t unless given."""
    from groundstation.offline.tables import numeric, read_columns

    path = input_file(path, "record")
    cols = read_columns(path)
    u = numeric(cols, "u", path)
    p_name = p_column or next((n for n in P_COLUMNS if n in cols), None)
    if p_name is None:
        raise ValueError(f"{path}: no roll-rate column (tried {', '.join(P_COLUMNS)}; have {', '.join(cols)})")
    p = numeric(cols, p_name, path)
    exc_name = next((n for n in EXC_COLUMNS if n in cols), None)
    exc = None if exc_name is None else numeric(cols, exc_name, path)
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(p))):
        raise ValueError(f"{path}: u and {p_name} must be finite numbers")
    if fs is None:
        if "fs" in cols and not isinstance(cols["fs"], list):
            fs = float(cols["fs"])
        elif "t" in cols:
            t = numeric(cols, "t", path)
            dt = np.diff(t)
            if t.size < 2 or not np.all(dt > 0):
                raise ValueError(f"{path}: t must increase from row to row")
            fs = 1.0 / float(np.median(dt))
        else:
            raise ValueError(f"{path}: need a t column or --fs")
    if u.size < 20:
        raise ValueError(f"{path}: only {u.size} samples; identification needs at least 20")
    return u, p, float(fs), exc


def run_sysid(args: argparse.Namespace) -> Mapping[str, object]:
    from sim import sysid
    from sim.experiments.identification import sysid_experiment, sysid_validation_experiment

    exc = None
    validation = None
    fit_on = "estimation"
    try:
        if args.from_file:
            u, p, fs, exc = load_record(args.from_file, args.p_column, args.fs)
            source = str(args.from_file)
        elif args.plant == "linear":
            fs = 50.0
            u = sysid.white_noise_input(args.duration, 50.0, args.sigma, seed=args.seed)
            p = sysid.linear_experiment(u, fs, seed=args.seed)
            uv = sysid.sine_input(40.0, fs)
            validation = (uv, sysid.linear_experiment(uv, fs, seed=args.seed + 1))
            source, fit_on = "linear_model", "sine_0.05Hz"
        else:
            u, p, fs = sysid_experiment(duration=args.duration, seed=args.seed)
            source = "vehicle_sim"
            uv, pv, fsv = sysid_validation_experiment(duration=40.0, seed=args.seed + 1)
            if fsv == fs:
                validation, fit_on = (uv, pv), "sine_0.05Hz"
        if args.validate:
            uv, pv, fsv, _ = load_record(args.validate, args.p_column, args.fs)
            if abs(fsv - fs) > 1e-6 * fs:
                raise ValueError(f"validation record at {fsv} Hz, estimation record at {fs} Hz")
            validation, fit_on = (uv, pv), str(args.validate)
    except ValueError as e:
        raise UsageError(str(e)) from None
    if validation is None and not args.from_file and len(u) >= 200:
        # No separate validation record: hold out the last quarter of the experiment.
        cut = int(0.75 * len(u))
        validation = (u[cut:], p[cut:])
        u, p = u[:cut], p[:cut]
        exc = None if exc is None else exc[:cut]
        fit_on = "holdout_last_25_percent"
    method = args.method or ("iv" if exc is not None else "oe")
    res = sysid.identify(u, p, fs, method=method, excitation=exc, validation=validation)
    out = res.to_dict()
    out.update(duration_s=len(u) / fs, paper_k=PAPER_K, paper_a=PAPER_A,
               k_error_percent=100.0 * (res.k - PAPER_K) / PAPER_K,
               a_error_percent=100.0 * (res.a - PAPER_A) / PAPER_A, source=source,
               fit_on=fit_on if validation is not None else "estimation")
    return out


def run_design(args: argparse.Namespace) -> Mapping[str, object]:
    from sim.design import design_pd

    try:
        return design_pd(k=args.k, a=args.a, pm_deg=args.pm, wc=args.wc, delay=args.delay).to_dict()
    except ValueError as e:
        raise UsageError(str(e)) from None


def _print(result: Mapping[str, object], as_json: bool) -> None:
    from groundstation.offline.tables import jsonable

    if as_json:
        print(json.dumps(jsonable(result), allow_nan=False))
        return
    width = max(len(key) for key in result)
    for key, value in result.items():
        text = f"{value:.6g}" if isinstance(value, float) else str(value)
        print(f"{key:<{width}}  {text}")


def _printing(fn: Callable[[argparse.Namespace], Mapping[str, object]]) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        _print(fn(args), args.json)
        return 0

    return run


def register(sub: Subparsers) -> None:
    sp = sub.add_parser("sysid", help="identify k, a of G(s) = k/(s(s+a)) (Eq. 10-11, Fig. 3)")
    sp.add_argument("--from", dest="from_file", metavar="FILE",
                    help="CSV (t,u,p[,u_exc]) or JSON record; default: run the white-noise experiment")
    sp.add_argument("--validate", metavar="FILE", help="validation record (e.g. the 0.05 Hz sine of Fig. 3)")
    sp.add_argument("--method", choices=("ls", "oe", "iv", "closed_loop"), default=None,
                    help="default: oe, or iv when the record has an excitation column (closed loop)")
    sp.add_argument("--plant", choices=("vehicle", "linear"), default="vehicle",
                    help="without --from: the flapping-fin vehicle sim (default) or the linear Eq. 11 model")
    sp.add_argument("--duration", type=number_in(1.0, 3600.0, what="--duration"), default=60.0,
                    help="s of white noise (default 60)")
    sp.add_argument("--sigma", type=number_in(0.0, 0.5, what="--sigma"), default=0.3,
                    help="excitation std (Fig. 3: 0.3; linear plant)")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--fs", type=number_in(0.1, 1e5, what="--fs"), default=None,
                    help="sample rate of --from records without t")
    sp.add_argument("--p-column", default=None, help="name of the roll-rate column in --from/--validate")
    sp.add_argument("--json", action="store_true", help="print one JSON object")
    sp.set_defaults(handler=_printing(run_sysid))

    dp = sub.add_parser("design", help="PD roll controller by the Bode method (Eq. 11, Fig. 4)")
    dp.add_argument("--k", type=number_in(1e-6, 1e6, what="--k"), default=PAPER_K,
                    help=f"plant gain (default {PAPER_K})")
    dp.add_argument("--a", type=number_in(0.0, 1e6, what="--a"), default=PAPER_A,
                    help=f"plant pole (default {PAPER_A})")
    dp.add_argument("--pm", type=number_in(1.0, 179.0, what="--pm"), default=45.0,
                    help="phase margin, deg (default 45)")
    dp.add_argument("--wc", type=number_in(1e-6, 1e6, what="--wc"), default=None,
                    help="gain crossover, rad/s (default 4)")
    dp.add_argument("--delay", type=number_in(0.0, 10.0, what="--delay"), default=0.0,
                    help="input delay in the design, s")
    dp.add_argument("--json", action="store_true", help="print one JSON object")
    dp.set_defaults(handler=_printing(run_design))
