"""`boxfish sweep`: a closed-loop scenario over a grid of parameter values x N Monte Carlo seeds, run on Dask.

Why: the questions researchers ask of the paper's controller need many runs, not one: Monte Carlo over the
sensor noise of §IV (the IMU's seeded noise and bias draws), grids over the PD gains of the Bode design
(Fig. 4, Eq. 11), robustness of that design to parameter errors. One run is `boxfish run`'s
(`groundstation.offline.batch.run_closed_loop`: the full vehicle of Eq. 1-12 at its real rates); a sweep is every
combination of the grid values times the seeds `seed, seed + 1, ..., seed + mc - 1` (common random numbers:
every grid point sees the same sensors, so gains are compared on equal terms).

Where it runs: an existing distributed engine, Dask (`dask.distributed`), never a home-made one. By default a
LocalCluster of worker processes on this machine's cores, bound to loopback; with `scheduler` an existing
cluster (`dask scheduler` on one host, `dask worker tcp://HOST:PORT` on the others). Runs travel in chunks,
largest first (up to 16 runs per task, so the scheduler's per-task cost stays small against the simulation's;
2 at the end, so the workers finish together). A local cluster's housekeeping is made rarer
(QUIET_LOCAL_CLUSTER): on 2 cores it competes with the workers.

Determinism: a run is a pure function of (scenario, duration, parameters, options, seed); its row never
depends on which worker ran it, how many there were or in which order they finished (rows are sorted by
run index, the metric columns are the union in run order).

Rows: `run, seed`, one column per grid parameter (the name as given), the scenario's metrics (the same as
`boxfish run --out X.json`) flattened (`segments[0].target_deg`, `depth_range_m[1]`), and `error` (empty,
or why that run failed: a failed run is a row, not a lost sweep).
"""

from __future__ import annotations

import itertools
import logging
import math
import os
import queue
import tempfile
import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from groundstation.offline.batch import CLOSED_LOOP_SCENARIOS, TEXT_OPTIONS

if TYPE_CHECKING:
    from dask.distributed import Client, Future, LocalCluster

    from sim.experiments.scenarios import OptionValue

GRID_EXCLUDED = ("seed", "start")  # seeds come from --mc; `start` is a position, not one number
MAX_RUNS = 1_000_000
FIXED_COLUMNS = ("run", "seed")
ERROR_COLUMN = "error"


@dataclass(frozen=True)
class SweepSpec:
    """What to sweep: the scenario, its duration, the grid (name -> values, in the order given), the number
    of Monte Carlo seeds from `base_seed`, and the fixed `--set` parameters (UPPER_CASE) and options."""

    scenario: str
    duration: float | None = None
    grid: tuple[tuple[str, tuple[float, ...]], ...] = ()
    mc: int = 1
    base_seed: int = 0
    params: Mapping[str, float] = field(default_factory=dict)
    options: Mapping[str, OptionValue] = field(default_factory=dict)

    @property
    def grid_names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.grid)

    @property
    def n_runs(self) -> int:
        return math.prod(len(v) for _, v in self.grid) * self.mc


@dataclass(frozen=True)
class RunTask:
    """One run of a sweep: its index, its seed and its grid values."""

    run: int
    seed: int
    values: tuple[tuple[str, float], ...]


class SweepStopped(Exception):
    """The sweep was stopped (a signal) before every run was done; nothing was written."""

    def __init__(self, done: int, total: int) -> None:
        super().__init__(f"stopped after {done} of {total} runs; nothing written")
        self.done, self.total = done, total


# -- the command line's values ------------------------------------------------------------------------------
def parse_grid(items: Sequence[str]) -> tuple[tuple[str, tuple[float, ...]], ...]:
    """--grid NAME=V1,V2,...: a vehicle parameter (UPPER_CASE, values within its range) or a numeric scenario
    option. ValueError with one line saying what is wrong and what is allowed."""
    from groundstation.offline.tables import finite_number
    from sim.experiments.scenarios import SCENARIO_OPTIONS
    from sim.flight import param_specs

    specs = {s.name: s for s in param_specs()}
    options = [o for o in SCENARIO_OPTIONS if o not in TEXT_OPTIONS and o not in GRID_EXCLUDED]
    grid: list[tuple[str, tuple[float, ...]]] = []
    for item in items:
        name, sep, raw = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"--grid expects NAME=V1,V2,..., got {item!r}")
        if name in (n for n, _ in grid):
            raise ValueError(f"--grid {name} given twice: list all its values in one --grid {name}=V1,V2,...")
        if name.isupper():
            if name not in specs:
                raise ValueError(f"--grid {name}: not a vehicle parameter; one of {', '.join(specs)}")
        elif name not in options:
            raise ValueError(f"--grid {name}: unknown name; use a vehicle parameter (ROLL_KP, ...) or one of "
                             f"{', '.join(options)} (seeds come from --mc, words go in --set)")
        cells = [c.strip() for c in raw.split(",")]
        if not raw.strip() or any(not c for c in cells):
            raise ValueError(f"--grid {name}: empty value in {raw!r}; give numbers separated by commas")
        values = tuple(finite_number(c, f"--grid {name}") for c in cells)
        spec = specs.get(name)
        for v in values:
            if spec is not None and not spec.minimum <= v <= spec.maximum:
                raise ValueError(f"--grid {name}: {v:g} outside [{spec.minimum:g}, {spec.maximum:g}] {spec.unit}")
        grid.append((name, values))
    return tuple(grid)


def make_spec(scenario: str, *, duration: float | None = None, grid: Sequence[str] = (), mc: int = 1,
              sets: Sequence[str] = ()) -> SweepSpec:
    """A SweepSpec from the command line's words; ValueError (one line) for anything wrong, before any work."""
    from groundstation.offline.batch import parse_sets

    if scenario not in CLOSED_LOOP_SCENARIOS:
        raise ValueError(f"{scenario!r} has no metrics to sweep; one of {', '.join(CLOSED_LOOP_SCENARIOS)}")
    if not 1 <= int(mc) <= MAX_RUNS or int(mc) != mc:
        raise ValueError(f"--mc must be a whole number of runs in [1, {MAX_RUNS}], got {mc}")
    params, opts = parse_sets(sets)
    cells = parse_grid(grid)
    for name, _ in cells:
        if name in params or name in opts:
            raise ValueError(f"{name} is both in --grid and in --set: keep one")
    seed = opts.pop("seed", 0.0)
    if seed != int(seed) or not 0 <= seed < 2**32:
        raise ValueError(f"--set seed must be a whole number in [0, 2^32), got {seed:g}")
    spec = SweepSpec(scenario, duration, cells, int(mc), int(seed), params, opts)
    if spec.n_runs > MAX_RUNS:
        raise ValueError(f"{spec.n_runs} runs is more than {MAX_RUNS}: shorten the grid or --mc")
    return spec


def plan(spec: SweepSpec) -> list[RunTask]:
    """Every run: the grid's combinations (the first --grid varies slowest) times the Monte Carlo seeds."""
    names = spec.grid_names
    combos = itertools.product(*(values for _, values in spec.grid))
    tasks = []
    for i, combo in enumerate(combos):
        for k in range(spec.mc):
            tasks.append(RunTask(i * spec.mc + k, spec.base_seed + k, tuple(zip(names, combo, strict=True))))
    return tasks


# -- one run, one row ----------------------------------------------------------------------------------------
Row = dict[str, object]  # one run: run, seed, the grid values, the flattened metrics, error


def flatten(value: object, prefix: str = "") -> Row:
    """Nested metrics as flat columns: dicts by dotted names, lists by index (`segments[0].target_deg`)."""
    if isinstance(value, Mapping):
        out: Row = {}
        for k, v in value.items():
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    if isinstance(value, list | tuple):
        out = {}
        for i, v in enumerate(value):
            out.update(flatten(v, f"{prefix}[{i}]"))
        return out
    return {prefix: value}


def _task_inputs(spec: SweepSpec, task: RunTask) -> tuple[Row, dict[str, float], dict[str, OptionValue]]:
    """(row so far, parameters, options) of one run: the fixed --set values, the grid's, the seed."""
    row: Row = {"run": task.run, "seed": task.seed, **dict(task.values)}
    params = dict(spec.params)
    opts = dict(spec.options)
    for name, value in task.values:
        (params if name.isupper() else opts)[name] = value
    opts["seed"] = task.seed
    return row, params, opts


def _error(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}".splitlines()[0]


def run_one(spec: SweepSpec, task: RunTask) -> Row:
    """One run as a row, exactly as `boxfish run` runs it; an exception becomes the row's `error`."""
    from groundstation.offline.batch import RunSpec, run_closed_loop

    row, params, opts = _task_inputs(spec, task)
    try:
        result = run_closed_loop(RunSpec(spec.scenario, spec.duration, params, opts))
    except Exception as exc:  # noqa: BLE001 - the row says what happened
        row[ERROR_COLUMN] = _error(exc)
        return row
    row.update(flatten(result.metrics))
    row[ERROR_COLUMN] = ""
    return row


def warm_worker() -> None:
    """A short batched run: imports the simulator and loads its compiled kernels in this process."""
    from sim.batch import run_plans
    from sim.experiments.scenarios import PLANS

    run_plans([PLANS["roll-step"](1.2, {}, {})])


def run_chunk(spec: SweepSpec, tasks: Sequence[RunTask]) -> list[Row]:
    """The unit of work a Dask worker runs: a few runs flown side by side in one compiled batch (sim.batch,
    the same metrics as one by one); a run that cannot be set up is a row with its error, and if the batch
    fails the runs are retried one by one so that the error lands on the run that caused it."""
    from sim.batch import run_plans
    from sim.experiments.scenarios import DEFAULT_DURATION, PLANS

    duration = spec.duration if spec.duration is not None else DEFAULT_DURATION[spec.scenario]
    rows, plans, flown = [], [], []
    for task in tasks:
        row, params, opts = _task_inputs(spec, task)
        rows.append(row)
        try:
            plans.append(PLANS[spec.scenario](duration, opts, params))
        except Exception as exc:  # noqa: BLE001 - a parameter out of range, an unknown preset, ...
            row[ERROR_COLUMN] = _error(exc)
            continue
        flown.append((task, row))
    try:
        results = run_plans(plans)
    except Exception:  # noqa: BLE001 - find the run that fails
        return [run_one(spec, t) for t in tasks]
    for (_task, row), res in zip(flown, results, strict=True):
        row.update(flatten(res.metrics))
        row[ERROR_COLUMN] = ""
    return rows


def _run_index(row: Mapping[str, object]) -> int:
    run = row["run"]
    if not isinstance(run, int):  # every row is made here, with its RunTask's index
        raise TypeError(f"a sweep row without an integer run index: {run!r}")
    return run


def table(spec: SweepSpec, rows: Iterable[Mapping[str, object]]) -> tuple[list[str], list[list[object]]]:
    """Header and cells, rows sorted by run: fixed and grid columns, the metric columns in first-seen order,
    `error` last; a run without a metric leaves its cell empty."""
    ordered = sorted(rows, key=_run_index)
    head = [*FIXED_COLUMNS, *spec.grid_names]
    metrics: dict[str, None] = {}
    for r in ordered:
        for k in r:
            if k not in head and k != ERROR_COLUMN:
                metrics.setdefault(k)
    header = [*head, *metrics, ERROR_COLUMN]
    return header, [[_cell(r.get(k, "")) for k in header] for r in ordered]


def _cell(v: object) -> object:
    """CSV text of a value: floats with repr() (read back exactly), flags 0/1, None empty."""
    if hasattr(v, "item") and not isinstance(v, str):  # a numpy scalar: its Python value
        v = v.item()
    if v is None:
        return ""
    if isinstance(v, bool):
        return int(v)
    if isinstance(v, float):
        return repr(v)
    return v


def user_file_mode() -> int:
    """The mode a file the user creates gets (0o666 less the umask): what `open(path, "w")` gives, and what a
    file made by mkstemp (always 0o600, for temporary secrets) must be given before it becomes an output."""
    mask = os.umask(0o022)  # reading the umask means setting it: set it back at once
    os.umask(mask)
    return 0o666 & ~mask


def write_csv(path: str | os.PathLike[str], header: Sequence[str], cells: Sequence[Sequence[object]]) -> None:
    """Write to a temporary file beside `path`, then rename: a reader never sees half a sweep. The file gets
    the user's usual permissions (umask), like every other output, not mkstemp's private 0o600."""
    import csv

    target = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent or Path("."))
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            os.fchmod(fh.fileno(), user_file_mode())
            w = csv.writer(fh)
            w.writerow(header)
            w.writerows(cells)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


# -- on Dask -------------------------------------------------------------------------------------------------
def chunks(tasks: Sequence[RunTask], slots: int, most: int = 16, least: int = 2) -> list[list[RunTask]]:
    """Runs grouped for Dask, largest first (guided self-scheduling): each chunk is a quarter of what is left
    per slot, between `least` and `most` runs. Big chunks keep the per-task cost small against the
    simulation's; the small ones at the end let every worker finish at about the same time (with equal
    chunks of 16, one worker often ran a whole extra chunk while the other waited: a tenth of a sweep)."""
    groups: list[list[RunTask]] = []
    i = 0
    while i < len(tasks):
        size = max(least, min(most, math.ceil((len(tasks) - i) / (2 * max(1, slots)))))
        groups.append(list(tasks[i:i + size]))
        i += size
    return groups


# A LocalCluster's own housekeeping, made rarer: its event-loop tick (20 ms: a warning when the loop was
# blocked), the statistical profiler of the workers (every 10 ms, for a dashboard this cluster does not serve)
# and the resource monitors. On 2 cores the scheduler, the nannies and the client share the cores with the
# workers: idle, they took 0.075 CPU-s per second in the client process and 0.055 in each worker; with these,
# 0.015 and 0.005 (measured with psutil around a 4 s wait). A cluster given by --scheduler keeps its own config.
QUIET_LOCAL_CLUSTER = {
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.profile.enabled": False,
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
}


class DaskRunner:
    """A Dask client on a LocalCluster (loopback, `workers` processes of one thread) or on `scheduler`."""

    def __init__(self, scheduler: str | None = None, workers: int | None = None, timeout_s: float = 10.0) -> None:
        import dask
        from dask.distributed import Client, LocalCluster

        for name in ("distributed", "tornado", "asyncio"):
            logging.getLogger(name).setLevel(logging.ERROR)
        self.cluster: LocalCluster | None = None
        if scheduler is None:
            n = workers or len(os.sched_getaffinity(0))
            # no dashboard; the scheduler's own HTTP endpoints (health, metrics) on a free loopback port. The
            # nannies hand the config to the worker processes they spawn.
            with dask.config.set(QUIET_LOCAL_CLUSTER):
                self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                            dashboard_address=None, silence_logs=logging.ERROR,
                                            scheduler_kwargs={"dashboard": False,
                                                              "dashboard_address": "127.0.0.1:0"})
                self.client: Client = Client(self.cluster, timeout=timeout_s)
        else:
            self.client = Client(scheduler, timeout=timeout_s)

    def slots(self) -> int:
        return max(1, sum(self.client.nthreads().values()))

    def warm(self) -> None:
        """Load the compiled kernels on every worker now (a benchmark times the runs, not numba's loading)."""
        self.client.run(warm_worker)

    def run(self, spec: SweepSpec, tasks: Sequence[RunTask], *, on_rows: Callable[[int], None] | None = None,
            stop: threading.Event | None = None) -> list[Row]:
        """Every run's row; SweepStopped (the pending tasks cancelled) as soon as `stop` is set."""
        groups = chunks(tasks, self.slots())
        futures = self.client.map(run_chunk, [spec] * len(groups), groups, pure=False)
        owner = {f.key: g for f, g in zip(futures, groups, strict=True)}
        finished: queue.SimpleQueue[Future[list[Row]]] = queue.SimpleQueue()
        for fut in futures:  # called from the client's thread as each one ends: no polling delay
            fut.add_done_callback(finished.put)
        rows: list[Row] = []
        for _ in futures:
            while True:
                if stop is not None and stop.is_set():
                    self.client.cancel(futures, force=True)
                    raise SweepStopped(len(rows), len(tasks))
                try:
                    fut = finished.get(timeout=0.05)
                    break
                except queue.Empty:
                    continue
            try:
                got = fut.result()
            except Exception as exc:  # noqa: BLE001 - a lost worker: its runs are rows with the reason
                got = [{"run": t.run, "seed": t.seed, **dict(t.values),
                        ERROR_COLUMN: f"{type(exc).__name__}: {exc}".splitlines()[0]} for t in owner[fut.key]]
            rows.extend(got)
            if on_rows is not None:
                on_rows(len(got))
        return rows

    def close(self, timeout_s: float = 10.0) -> None:
        """Client, then the local cluster (its worker processes end with it); a slow close is not an error."""
        try:
            self.client.close(timeout=timeout_s)
        except (TimeoutError, OSError):
            pass
        if self.cluster is not None:
            try:
                self.cluster.close(timeout=timeout_s)
            except (TimeoutError, OSError, RuntimeError):
                pass

    def __enter__(self) -> DaskRunner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
