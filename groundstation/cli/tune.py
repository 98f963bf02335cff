"""`boxfish tune`: closed-loop identification on the live vehicle, PD design and (with --apply) the gains."""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from typing import TYPE_CHECKING

from groundstation.cli.common import Subparsers, add_bus_arguments, bus_config, number_in
from groundstation.cli.errors import CliError
from groundstation.cli.signals import StopOnSignals
from groundstation.cli.sim import vehicle_id
from groundstation.infra.protocol import DEFAULT_VID

if TYPE_CHECKING:
    from groundstation.ground.tune import Tuner


def _jsonable(v: object) -> object:
    """JSON has no inf/nan: such numbers (an infinite gain margin) are printed as null."""
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _wait_for_telemetry(tuner: Tuner, timeout: float, stop: threading.Event) -> None:
    """The vehicle's first State within `timeout` s; a signal meanwhile ends the wait at once."""
    deadline = time.monotonic() + timeout
    while not stop.is_set():
        try:
            tuner.wait_state(min(0.25, max(0.01, deadline - time.monotonic())))
            return
        except TimeoutError:
            if time.monotonic() >= deadline:
                raise CliError(f"no telemetry from {tuner.vid!r} within {timeout:g} s: is the vehicle on this "
                               "bus? (check --connect and --vehicle-id)") from None
    raise CliError("interrupted before the vehicle's telemetry arrived")


def run(args: argparse.Namespace) -> int:
    with StopOnSignals() as stop:
        from groundstation.ground.client import GroundClient
        from groundstation.ground.tune import FREE_SWIMMING_RISK, HOLDER_REMEDY, NotOnHolder, TuneAborted, Tuner
        from groundstation.infra.bus import open_session

        with (open_session(bus_config(args)) as bus, GroundClient(bus, prefix="tune") as client,
              Tuner(client, args.vehicle_id) as tuner):
            try:
                _wait_for_telemetry(tuner, args.connect_timeout, stop)
                previous = tuner.gains()

                def progress(f: float, msg: str) -> None:
                    if not args.json:
                        print(f"\r{msg} {100 * f:5.1f} %", end="", file=sys.stderr, flush=True)

                ident = tuner.identify(sigma=args.sigma, duration=args.duration, progress=progress,
                                       abort_event=stop, free=args.free)
                prop = tuner.propose(ident, pm_deg=args.pm, wc=args.wc, delay=args.delay)
                confirmed = tuner.apply(prop) if args.apply else previous
            except NotOnHolder as e:
                raise CliError(f"{e.vid} is not on the holder ({e.why}): {FREE_SWIMMING_RISK}; {HOLDER_REMEDY} or "
                               "pass --free to run it free-swimming anyway") from None
            except TuneAborted as e:
                if not args.json:
                    print(file=sys.stderr)
                after = e.recovery.describe() if e.recovery is not None else "the vehicle was told to idle"
                raise CliError(f"aborted: {e.reason}; {after}; gains restored") from None
            except (TimeoutError, ValueError) as e:
                raise CliError(str(e)) from None
    out = {"vid": args.vehicle_id, "k": ident.k, "a": ident.a, "fit_percent": ident.fit_percent,
           "method": ident.method, "n_samples": ident.n_samples, "kp": prop.kp, "kd": prop.kd,
           "phase_margin_deg": prop.phase_margin_deg, "gain_margin_db": prop.gain_margin_db,
           "crossover_rad_s": prop.crossover_rad_s, "overshoot_percent": prop.overshoot_percent,
           "settling_s": prop.settling_s, "applied": bool(args.apply), "confirmed": confirmed,
           "previous": previous, "max_roll_deg": ident.max_roll_deg, "fs": ident.fs,
           "input_shift": ident.input_shift, "sigma": ident.sigma}
    if args.json:
        print(json.dumps({k: _jsonable(v) for k, v in out.items()}))
    else:
        print(file=sys.stderr)
        print(f"plant   k = {ident.k:.3f}  a = {ident.a:.3f}  (fit {ident.fit_percent:.1f} % on validation, "
              f"{ident.method}, {ident.n_samples} samples, excitation sigma {ident.sigma:g}"
              f"{' after backing off' if ident.sigma < args.sigma else ''})")
        print(f"design  Kp = {prop.kp:.4f}  Kd = {prop.kd:.4f}  pm {prop.phase_margin_deg:.1f} deg  "
              f"gm {prop.gain_margin_db:.1f} dB  wc {prop.crossover_rad_s:.2f} rad/s")
        print(f"gains   {'applied, confirmed' if args.apply else 'not applied, current'}: {confirmed}")
    return 0


def register(sub: Subparsers) -> None:
    from groundstation.ground.tune import DEFAULT_DURATION_S, DEFAULT_SIGMA
    from sim.control import DEFAULT_DELAY_S

    p = sub.add_parser("tune", help="identify the roll plant on the live vehicle and design the PD",
                       description="Closed-loop identification (white noise on a gentle roll hold), "
                                   "PD design for a phase margin, optional apply. Runs only on a vehicle on "
                                   "the holder unless --free; an abort leaves the vehicle idle and waits for it "
                                   "to be upright.")
    add_bus_arguments(p)
    p.add_argument("--vehicle-id", default=DEFAULT_VID, type=vehicle_id, help="vehicle id (default boxfish1)")
    p.add_argument("--pm", type=number_in(1.0, 89.0, what="--pm"), default=45.0,
                   help="phase margin, deg (default 45, the paper's)")
    p.add_argument("--wc", type=number_in(0.01, 1000.0, what="--wc"), default=None,
                   help="crossover, rad/s (default: sim.design's 4)")
    p.add_argument("--delay", type=number_in(0.0, 2.0, what="--delay"), default=DEFAULT_DELAY_S,
                   help="fin input delay in the design, s")
    p.add_argument("--sigma", type=number_in(0.0, 0.5, what="--sigma"), default=DEFAULT_SIGMA,
                   help="excitation std, u units")
    p.add_argument("--duration", type=number_in(2.0, 3600.0, what="--duration"), default=DEFAULT_DURATION_S,
                   help="excitation, s of vehicle time")
    p.add_argument("--free", action="store_true",
                   help="run on a vehicle that does not report the 2-DoF holder (free-swimming: it may reach a "
                        "wall or tumble; an abort leaves it idle and checks that it is upright)")
    p.add_argument("--apply", action="store_true", help="write the proposed gains to the vehicle")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--connect-timeout", type=number_in(0.1, 600.0, what="--connect-timeout"), default=10.0,
                   help="s to wait for the vehicle's telemetry")
    p.set_defaults(handler=run)
