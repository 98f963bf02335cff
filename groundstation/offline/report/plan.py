"""The paper report's job plan: which experiment runs with what, over which seeds.

The paper designs its PD on its identified plant, Eq. 11 (Fig. 4); so do we, both ways (groundstation.
report.experiments, "Fig. 4"), before anything is flown: the default PD is sim.control's shipped gains
(designed on Eq. 11 with the fins' delay; checked equal), the paper-faithful one is designed without the
delay. Our own identification (Fig. 3, every seed) checks that the simulated fish is Eq. 11's plant, and
the PD designed on its mean k and a is reported beside (it differs from the shipped one by the
identification's spread). So nothing waits for anything: every experiment (Fig. 1-3, 7, 10-15) over the
same N seeds and the robustness sweeps (groundstation.offline.report.robustness) are submitted at once. A job is
one experiment over a chunk of seeds (at most a quarter of the seeds and about RUNS_PER_JOB_S simulated
seconds, so that the workers stay busy), longest first; the runner (groundstation.offline.report.runner) returns
them as they finish and this module puts them back in seed order as the typed results of
groundstation.offline.report.results.

Fig. 10's neutral step to pi/4 is Fig. 11's step to 45 deg (the same runs, flown once).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, TypeVar

import numpy as np

from groundstation.offline.report.results import (
    AOA_FIG1_DEG,
    AOA_FIG2_DEG,
    HELD_ROLL_DEG,
    PAPER,
    PDS,
    STEP_TARGETS_DEG,
    YAW_TARGETS_DEG,
    DesignResult,
    Durations,
    ExperimentResults,
    RobustnessResult,
    RollRun,
    Run,
    SysidResult,
    from_fields,
)
from groundstation.offline.report.trials import (
    LOOPS_PARAMS,
    durations,
    exp_aoa,
    exp_estimators,
    exp_loops,
    exp_roll_step,
    exp_sine,
    exp_sysid,
    exp_yaw_try,
)

if TYPE_CHECKING:
    from sim.design import PdDesign
from groundstation.offline.report.runner import Done, Job, Runner

Progress = Callable[[float, str], None]  # (fraction done 0..1, what just finished)
SEEDS_FULL, SEEDS_QUICK = 20, 5
RUNS_PER_JOB_S = 300.0
BOTTOM_HEAVY = "bottom_heavy"
T = TypeVar("T")


def n_seeds(quick: bool, seeds: int | None = None) -> int:
    """Monte Carlo seeds of every closed-loop experiment: 20 (full), 5 (--quick), or as asked."""
    return int(seeds) if seeds is not None else (SEEDS_QUICK if quick else SEEDS_FULL)


def _chunks(seeds: Sequence[int], seconds: float) -> list[tuple[int, ...]]:
    size = max(1, min(int(RUNS_PER_JOB_S // max(seconds, 1e-9)), math.ceil(len(seeds) / 4)))
    return [tuple(seeds[i:i + size]) for i in range(0, len(seeds), size)]


Experiment = tuple[str, Callable[..., object], tuple[object, ...], float]  # (name, fn, args before seeds, sim s)


def _jobs(experiments: Sequence[Experiment], seeds: Sequence[int], sweeps: Sequence[Job] = ()) -> list[Job]:
    """Each experiment over chunks of the seeds, and the sweeps' chunks (groundstation.offline.sweep.run_chunk(spec,
    tasks)), longest (simulated seconds in all) first."""
    out: list[tuple[float, Job]] = [(_sweep_seconds(args), (name, fn, args)) for name, fn, args in sweeps]
    for name, fn, args, seconds in experiments:
        for i, chunk in enumerate(_chunks(seeds, seconds)):
            out.append((seconds * len(chunk), (f"{name}#{i}", fn, (*args, chunk))))
    return [job for _, job in sorted(out, key=lambda x: -x[0])]


def _sweep_seconds(args: tuple[object, ...]) -> float:
    """Simulated seconds of a sweep job's arguments (spec, tasks): the spec's duration times its runs."""
    from groundstation.offline.sweep import SweepSpec

    spec, tasks = args
    if not isinstance(spec, SweepSpec) or spec.duration is None or not isinstance(tasks, Sequence):
        raise TypeError(f"a sweep job's arguments are (SweepSpec with a duration, tasks), got {args!r}")
    return float(spec.duration) * len(tasks)


def open_loop_jobs(d: Durations) -> list[Job]:
    """Fig. 1: one run per angle of attack (open loop, no noise: no seeds)."""
    return [(f"aoa_{a}", exp_aoa, (a, d.aoa_settle, d.aoa_average)) for a in AOA_FIG1_DEG]


def experiments(d: Durations, gains: dict[str, dict[str, float]]) -> list[Experiment]:
    """Fig. 3 and 7, and the flights of Fig. 2, 10-15: the default PD everywhere, the paper's PD beside it
    in Fig. 10-11."""
    g = gains["default"]
    ex: list[Experiment] = [("sysid", exp_sysid, (d.sysid, d.sysid_validation), d.sysid + d.sysid_validation),
                            ("estimators", exp_estimators, (d.estimators,), d.estimators)]
    ex += [(f"loops_{v}", exp_loops, (d.loops, v, g), d.loops) for v in LOOPS_PARAMS]
    ex += [(f"yaw_{t}", exp_yaw_try, (t, d.yaw_try, g), d.yaw_try) for t in YAW_TARGETS_DEG]
    ex += [("sine_pd", exp_sine, (d.sine, {**g, "ROLL_FF": 0.0}), d.sine),
           ("sine_ff", exp_sine, (d.sine, {**g, "ROLL_FF": 1.0}), d.sine)]
    ex += [(f"held_{r}", exp_roll_step, (d.held_roll, {"target": math.radians(r)}, g), d.held_roll)
           for r in HELD_ROLL_DEG]
    ex += [(f"aoa_step_{a}", exp_roll_step, (d.roll_step, {"target": math.pi / 2, "aoa": math.radians(a)}, g),
            d.roll_step) for a in AOA_FIG2_DEG]
    for pd in PDS:
        ex += [(f"step_{pd}_{t}", exp_roll_step, (d.roll_step, {"target": math.radians(t)}, gains[pd]), d.roll_step)
               for t in STEP_TARGETS_DEG]
        ex.append((f"preset_{pd}_{BOTTOM_HEAVY}", exp_roll_step,
                   (d.roll_step, {"target": math.pi / 4, "preset": BOTTOM_HEAVY}, gains[pd]), d.roll_step))
    return ex


def identified_design(sysid: Sequence[SysidResult]) -> PdDesign:
    """The default PD (45 deg with the fins' delay) designed on our identified plant, the seeds' mean k, a."""
    from sim.control import DEFAULT_DELAY_S
    from sim.design import design_pd

    k = float(np.mean([s.k for s in sysid]))
    a = float(np.mean([s.a for s in sysid]))
    return design_pd(k, a, pm_deg=PAPER.phase_margin_deg, delay=DEFAULT_DELAY_S)


def design() -> DesignResult:
    """Fig. 4: the two PDs by the Bode method (45 deg) on Eq. 11, as the paper designs, with their Bode
    data, and the shipped gains' phase margins on Eq. 11 without and with the fins' delay."""
    from sim.control import DEFAULT_DELAY_S, DEFAULT_KD, DEFAULT_KP
    from sim.design import bode_data, design_pd, loop_margins

    k, a = PAPER.k, PAPER.a
    default = design_pd(k, a, pm_deg=PAPER.phase_margin_deg, delay=DEFAULT_DELAY_S)
    paper = design_pd(k, a, pm_deg=PAPER.phase_margin_deg, delay=0.0)
    omega = np.logspace(-1, 2, 400)
    return DesignResult(
        default=default, paper=paper,
        bode=bode_data(k, a, default.kp, default.kd, omega, delay=DEFAULT_DELAY_S),
        bode_paper=bode_data(k, a, paper.kp, paper.kd, omega, delay=DEFAULT_DELAY_S),
        delay_s=DEFAULT_DELAY_S,
        paper_pm_with_delay_deg=loop_margins(k, a, paper.kp, paper.kd, delay=DEFAULT_DELAY_S)[0],
        shipped_kp=DEFAULT_KP, shipped_kd=DEFAULT_KD,
        pm_eq11_deg=loop_margins(PAPER.k, PAPER.a, DEFAULT_KP, DEFAULT_KD, delay=0.0)[0],
        pm_with_delay_deg=loop_margins(PAPER.k, PAPER.a, DEFAULT_KP, DEFAULT_KD, delay=DEFAULT_DELAY_S)[0])


def _gains(design: DesignResult) -> dict[str, dict[str, float]]:
    return {"default": {"ROLL_KP": design.default.kp, "ROLL_KD": design.default.kd},
            "paper": {"ROLL_KP": design.paper.kp, "ROLL_KD": design.paper.kd}}


Runs = Sequence[object]  # one job's runs (one per seed, or a sweep chunk's rows)


def _merge(raw: Mapping[str, list[tuple[int, Runs]]], name: str) -> tuple[object, ...]:
    """A chunked experiment's runs in seed order (chunks come back in any order)."""
    return tuple(run for _, chunk in sorted(raw[name], key=lambda c: c[0]) for run in chunk)


Merge = Callable[[str], tuple[object, ...]]
Piece = tuple[tuple[str, ...], Callable[[Merge], object]]  # (experiments it needs, how it is made of their runs)


def pieces(d: Durations, design: DesignResult, robust_names: Sequence[str]) -> dict[str, Piece]:
    """Every field of ExperimentResults made of runs: the experiments (job base names) it needs and how it
    is put together from them, so that each is ready (and its figure can be drawn) as soon as they are in."""
    from groundstation.offline.report import robustness

    step = [f"step_{pd}_{t}" for pd in PDS for t in STEP_TARGETS_DEG]

    def steps(m: Merge) -> dict[str, dict[int, tuple[object, ...]]]:
        return {pd: {t: m(f"step_{pd}_{t}") for t in STEP_TARGETS_DEG} for pd in PDS}

    def rob(m: Merge) -> RobustnessResult:
        rows = [_row(row) for name in robust_names for row in m(name)]
        return robustness.assemble(rows, _of(RollRun, m("step_default_45")), _of(Run, m("sine_pd")),
                                   design.default.k, design.default.a,
                                   design.default.kp, design.default.kd, d.roll_step - 1.0)

    return {
        "sysid": (("sysid",), lambda m: m("sysid")),
        "identified_design": (("sysid",), lambda m: identified_design(_of(SysidResult, m("sysid")))),
        "estimators": (("estimators",), lambda m: m("estimators")),
        "aoa": (tuple(f"aoa_{a}" for a in AOA_FIG1_DEG), lambda m: {a: m(f"aoa_{a}")[0] for a in AOA_FIG1_DEG}),
        "aoa_steps": (tuple(f"aoa_step_{a}" for a in AOA_FIG2_DEG),
                      lambda m: {a: m(f"aoa_step_{a}") for a in AOA_FIG2_DEG}),
        "steps": (tuple(step), steps),
        "presets": ((*step, *(f"preset_{pd}_{BOTTOM_HEAVY}" for pd in PDS)),
                    lambda m: {pd: {"neutral": m(f"step_{pd}_45"), BOTTOM_HEAVY: m(f"preset_{pd}_{BOTTOM_HEAVY}")}
                               for pd in PDS}),
        "held": (tuple(f"held_{r}" for r in HELD_ROLL_DEG), lambda m: {r: m(f"held_{r}") for r in HELD_ROLL_DEG}),
        "yaw": (tuple(f"yaw_{t}" for t in YAW_TARGETS_DEG), lambda m: {t: m(f"yaw_{t}") for t in YAW_TARGETS_DEG}),
        "sine_pd": (("sine_pd",), lambda m: m("sine_pd")),
        "sine_ff": (("sine_ff",), lambda m: m("sine_ff")),
        "loops": (tuple(f"loops_{v}" for v in LOOPS_PARAMS), lambda m: {v: m(f"loops_{v}") for v in LOOPS_PARAMS}),
        "robustness": ((*robust_names, "step_default_45", "sine_pd"), rob),
    }


def workers(jobs: int | None) -> int:
    """Worker processes: as asked, default 2 (at most this machine's cores); 1 runs in this process."""
    return max(1, min(2, os.cpu_count() or 1) if jobs is None else int(jobs))


def run_experiments(quick: bool, progress: Progress | None, runner: Runner, seeds: int | None = None,
                    on_piece: Callable[[str, object], None] | None = None,
                    on_other: Callable[[Done], None] | None = None, others: int = 0) -> ExperimentResults:
    """Every experiment's data over the seeds and the wall and CPU time each took, run on `runner`
    (groundstation.offline.report.runner.make_runner). on_piece(field, value) is called as each field of
    ExperimentResults is complete (the design first); jobs it submits to the runner come back to
    on_other (a job is an experiment's when its name is one of the plan's); `others` of them are counted in
    the progress."""
    from groundstation.offline.report import robustness

    d = durations(quick)
    seed_list = tuple(range(n_seeds(quick, seeds)))
    de = design()
    gains = _gains(de)
    jobs = _jobs(experiments(d, gains), seed_list, robustness.jobs(d.roll_step, d.sine, gains["default"],
                                                                   len(seed_list))) + open_loop_jobs(d)
    chunks: dict[str, int] = {}
    for name, _, _ in jobs:
        base = name.partition("#")[0]
        chunks[base] = chunks.get(base, 0) + 1
    todo = pieces(d, de, [b for b in chunks if b.startswith("robust_")])
    raw: dict[str, list[tuple[int, Runs]]] = {}
    wall: dict[str, float] = {}
    cpu: dict[str, float] = {}
    made: dict[str, object] = {"design": de}
    runner.submit(jobs)
    if on_piece is not None:
        on_piece("design", de)
    count, total = 0, len(jobs) + others
    while runner.pending():
        done = runner.next_done()
        name, value, took, cpu_s = done
        base, _, idx = name.partition("#")
        count += 1
        if progress is not None:
            progress(count / total, base)
        if base not in chunks:
            if on_other is not None:
                on_other(done)
            continue
        raw.setdefault(base, []).append((int(idx or 0), _runs(name, value) if idx else (value,)))
        wall[base] = round(wall.get(base, 0.0) + took, 3)
        cpu[base] = round(cpu.get(base, 0.0) + cpu_s, 3)
        for field, (needs, make) in list(todo.items()):
            if all(len(raw.get(n, ())) == chunks[n] for n in needs):
                made[field] = make(lambda n: _merge(raw, n))
                del todo[field]
                if on_piece is not None:
                    on_piece(field, made[field])
    return from_fields(ExperimentResults, {"seeds": seed_list, "durations": d, "wall_s": wall, "cpu_s": cpu, **made})


def _runs(name: str, value: object) -> Runs:
    """A chunked job's result: its runs (a tuple of results, or a sweep chunk's list of rows)."""
    if not isinstance(value, tuple | list):
        raise TypeError(f"job {name} returned {type(value).__name__}, not its runs")
    return value


def _of(cls: type[T], runs: Sequence[object]) -> tuple[T, ...]:
    """An experiment's runs as what they are (each a `cls`; TypeError otherwise)."""
    wrong = [type(r).__name__ for r in runs if not isinstance(r, cls)]
    if wrong:
        raise TypeError(f"expected {cls.__name__} runs, got {', '.join(sorted(set(wrong)))}")
    return tuple(r for r in runs if isinstance(r, cls))


def _row(row: object) -> Mapping[str, object]:
    """One sweep row (groundstation.offline.sweep.run_chunk)."""
    if not isinstance(row, Mapping):
        raise TypeError(f"a robustness run is a row, got {type(row).__name__}")
    return row
