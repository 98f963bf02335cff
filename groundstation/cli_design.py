"""`boxfish sysid` and `boxfish design`: the flight-software maths (sim/sysid.py, sim/design.py) on the
command line, so an identification or a PD design can be reproduced and scripted (--json)."""

from __future__ import annotations

import argparse
import csv
import importlib
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from sim.params import PAPER_A, PAPER_K

P_COLUMNS = ("p", "p_meas", "roll_rate", "gyro_p", "p_est")  # accepted names of the roll-rate column
EXC_COLUMNS = ("u_exc", "exc", "excitation")


def _jsonable(d: dict[str, Any]) -> dict[str, Any]:
    """Non-finite floats -> null (strict JSON has no inf/nan)."""
    out: dict[str, Any] = {}
    for key, value in d.items():
        if isinstance(value, float | np.floating) and not math.isfinite(float(value)):
            out[key] = None
        elif isinstance(value, np.floating | np.integer):
            out[key] = value.item()
        else:
            out[key] = value
    return out


def _pick(cols: dict[str, Any], names: tuple[str, ...], what: str, required: bool = True) -> Any:
    for name in names:
        if name in cols:
            return cols[name]
    if required:
        raise ValueError(f"no {what} column (tried {', '.join(names)}; have {', '.join(cols)})")
    return None


def load_record(path: str | Path, p_column: str | None = None, fs: float | None = None
                ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray | None]:
    """(u, p, fs, excitation or None) from a CSV with a header (t, u, p[, u_exc]) or a JSON object
    {"t"|"fs", "u", "p"[, "u_exc"]} / list of such records. fs comes from t unless given."""
    path = Path(path)
    text = path.read_text()
    cols: dict[str, Any]
    if path.suffix.lower() == ".json" or text.lstrip()[:1] in "[{":
        data = json.loads(text)
        if isinstance(data, list):
            cols = {key: [row[key] for row in data] for key in data[0]}
        else:
            cols = dict(data)
    else:
        rows = list(csv.DictReader(text.splitlines()))
        if not rows:
            raise ValueError(f"{path}: no data rows")
        cols = {key.strip(): [float(row[key]) for row in rows] for key in rows[0] if key is not None}
    u = np.asarray(_pick(cols, ("u",), "u"), dtype=float)
    p = np.asarray(cols[p_column] if p_column else _pick(cols, P_COLUMNS, "roll-rate"), dtype=float)
    exc_raw = _pick(cols, EXC_COLUMNS, "excitation", required=False)
    exc = None if exc_raw is None else np.asarray(exc_raw, dtype=float)
    if fs is None:
        if "fs" in cols and not isinstance(cols["fs"], list):
            fs = float(cols["fs"])
        elif "t" in cols:
            t = np.asarray(cols["t"], dtype=float)
            fs = 1.0 / float(np.median(np.diff(t)))
        else:
            raise ValueError(f"{path}: need a t column or fs")
    return u, p, float(fs), exc


def _vehicle_experiment(duration: float, seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    try:
        scenarios = importlib.import_module("sim.scenarios")
        experiment = scenarios.sysid_experiment
    except (ImportError, AttributeError) as exc:
        raise RuntimeError("the vehicle simulator (sim.scenarios.sysid_experiment) is not available; "
                           "use --plant linear for the linear model of Eq. 11") from exc
    u, p, fs = experiment(duration=duration, seed=seed)
    return np.asarray(u, dtype=float), np.asarray(p, dtype=float), float(fs)


def _vehicle_validation(seed: int) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The 0.05 Hz sine of Fig. 3 on the vehicle, if sim.scenarios provides it."""
    try:
        scenarios = importlib.import_module("sim.scenarios")
        experiment = scenarios.sysid_validation_experiment
    except (ImportError, AttributeError):
        return None
    u, p, fs = experiment(duration=40.0, seed=seed)
    return np.asarray(u, dtype=float), np.asarray(p, dtype=float), float(fs)


def run_sysid(args: argparse.Namespace) -> dict[str, Any]:
    from sim import sysid

    exc = None
    validation = None
    fit_on = "estimation"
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
        u, p, fs = _vehicle_experiment(args.duration, args.seed)
        source = "vehicle_sim"
        val = _vehicle_validation(args.seed + 1)
        if val is not None and val[2] == fs:
            validation, fit_on = (val[0], val[1]), "sine_0.05Hz"
    if args.validate:
        uv, pv, fsv, _ = load_record(args.validate, args.p_column, args.fs)
        if abs(fsv - fs) > 1e-6 * fs:
            raise ValueError(f"validation record at {fsv} Hz, estimation record at {fs} Hz")
        validation, fit_on = (uv, pv), str(args.validate)
    if validation is None and not args.from_file and len(u) >= 200:
        # No separate validation record: hold out the last quarter of the experiment.
        cut = int(0.75 * len(u))
        validation = (u[cut:], p[cut:])
        u, p = u[:cut], p[:cut]
        exc = None if exc is None else exc[:cut]
        fit_on = "holdout_last_25_percent"
    method = args.method
    if method is None:
        method = "iv" if exc is not None else "oe"
    res = sysid.identify(u, p, fs, method=method, excitation=exc, validation=validation)
    out = res.to_dict()
    out.update(
        duration_s=len(u) / fs,
        paper_k=PAPER_K,
        paper_a=PAPER_A,
        k_error_percent=100.0 * (res.k - PAPER_K) / PAPER_K,
        a_error_percent=100.0 * (res.a - PAPER_A) / PAPER_A,
        source=source,
        fit_on=fit_on if validation is not None else "estimation",
    )
    return out


def run_design(args: argparse.Namespace) -> dict[str, Any]:
    from sim.design import design_pd

    return design_pd(k=args.k, a=args.a, pm_deg=args.pm, wc=args.wc, delay=args.delay).to_dict()


def _print(result: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(_jsonable(result), allow_nan=False))
        return
    width = max(len(key) for key in result)
    for key, value in result.items():
        text = f"{value:.6g}" if isinstance(value, float) else str(value)
        print(f"{key:<{width}}  {text}")


def _guard(fn: Any) -> Any:
    def run(args: argparse.Namespace) -> int:
        try:
            _print(fn(args), args.json)
        except (ValueError, RuntimeError, OSError, KeyError) as exc:
            print(f"boxfish {getattr(args, 'command', '')}: error: {exc}", file=sys.stderr)
            return 2
        return 0

    return run


def main(argv: list[str] | None = None) -> int:
    """Just these two commands, without the rest of the `boxfish` tree (scripts, tests)."""
    parser = argparse.ArgumentParser(prog="boxfish")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    return int(args.func(args))


def register(subparsers: Any) -> None:
    """Add `sysid` and `design` to the `boxfish` argparse tree."""
    sp = subparsers.add_parser("sysid", help="identify k, a of G(s) = k/(s(s+a)) (Eq. 10-11, Fig. 3)")
    sp.add_argument("--from", dest="from_file", metavar="FILE",
                    help="CSV (t,u,p[,u_exc]) or JSON record; default: run the white-noise experiment")
    sp.add_argument("--validate", metavar="FILE", help="validation record (e.g. the 0.05 Hz sine of Fig. 3)")
    sp.add_argument("--method", choices=("ls", "oe", "iv", "closed_loop"), default=None,
                    help="default: oe, or iv when the record has an excitation column (closed loop)")
    sp.add_argument("--plant", choices=("vehicle", "linear"), default="vehicle",
                    help="without --from: the flapping-fin vehicle sim (default) or the linear Eq. 11 model")
    sp.add_argument("--duration", type=float, default=60.0, help="s of white noise (default 60)")
    sp.add_argument("--sigma", type=float, default=0.3, help="excitation std (Fig. 3: 0.3; linear plant)")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--fs", type=float, default=None, help="sample rate of --from records without t")
    sp.add_argument("--p-column", default=None, help="name of the roll-rate column in --from/--validate")
    sp.add_argument("--json", action="store_true", help="print one JSON object")
    sp.set_defaults(func=_guard(run_sysid))

    dp = subparsers.add_parser("design", help="PD roll controller by the Bode method (Eq. 11, Fig. 4)")
    dp.add_argument("--k", type=float, default=PAPER_K, help=f"plant gain (default {PAPER_K})")
    dp.add_argument("--a", type=float, default=PAPER_A, help=f"plant pole (default {PAPER_A})")
    dp.add_argument("--pm", type=float, default=45.0, help="phase margin, deg (default 45)")
    dp.add_argument("--wc", type=float, default=None, help="gain crossover, rad/s (default 4)")
    dp.add_argument("--delay", type=float, default=0.0, help="input delay in the design, s")
    dp.add_argument("--json", action="store_true", help="print one JSON object")
    dp.set_defaults(func=_guard(run_design))
