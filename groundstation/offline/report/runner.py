"""Where the paper report's runs go: in this process (one worker) or on the sweep's Dask cluster.

Why one interface: the report submits jobs in stages (the identification first, then every flight with the
gains designed from it) and takes each result as it finishes (progress, the dashboard's abort). With more
than one worker the jobs run on groundstation.offline.sweep.DaskRunner's LocalCluster (worker processes on this
machine, loopback), the same engine `boxfish sweep` runs on, so the robustness runs, which are sweeps
(groundstation.offline.sweep.run_chunk), and the Monte Carlo flights share one pool of workers. A job is
(name, top-level function, arguments); its result travels back pickled.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from dask.distributed import Client, Future, as_completed

Job = tuple[str, Callable[..., object], tuple[object, ...]]  # (name, experiment function, its arguments)
Done = tuple[str, object, float, float]  # (name, what it returned, wall seconds, CPU seconds of its process)


def call_named(target: str, *args: object) -> object:
    """`module:function`(*args), imported where the job runs (a figure job names its function, so that the
    process that plans the jobs never loads matplotlib)."""
    import importlib

    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name)(*args)


def call(job: Job) -> Done:
    """Run one job (in whichever process the runner chose) and time it: wall clock and this process's CPU
    (the CPU seconds say what the job costs whatever else the machine is doing)."""
    name, fn, args = job
    t0, c0 = time.perf_counter(), time.process_time()
    value = fn(*args)
    return name, value, time.perf_counter() - t0, time.process_time() - c0


class Runner(Protocol):
    """Jobs in, results out in the order they finish."""

    def submit(self, jobs: Sequence[Job], first: bool = False) -> None: ...

    def share(self, data: object) -> object: ...

    def pending(self) -> int: ...

    def next_done(self) -> Done: ...

    def close(self) -> None: ...


class SerialRunner:
    """Every job in this process, in the order submitted (no extra processes: the dashboard's choice)."""

    def __init__(self) -> None:
        self._queue: deque[Job] = deque()

    def submit(self, jobs: Sequence[Job], first: bool = False) -> None:
        """Queue jobs at the end, or (first) before everything still queued."""
        if first:
            self._queue.extendleft(reversed(jobs))
        else:
            self._queue.extend(jobs)

    def share(self, data: object) -> object:
        """Data for jobs (here: itself)."""
        return data

    def pending(self) -> int:
        return len(self._queue)

    def next_done(self) -> Done:
        return call(self._queue.popleft())

    def close(self) -> None:
        self._queue.clear()


class DaskJobRunner:
    """Jobs on groundstation.offline.sweep.DaskRunner (a LocalCluster of `workers` processes, or `scheduler`)."""

    def __init__(self, workers: int, scheduler: str | None = None) -> None:
        from dask.distributed import as_completed

        from groundstation.offline.sweep import DaskRunner

        self._dask = DaskRunner(scheduler, workers)
        self._done: as_completed = as_completed([], with_results=False)
        self._futures: set[Future[Done]] = set()  # the pending ones (a finished one is let go with its result)

    @property
    def client(self) -> Client:
        return self._dask.client

    def submit(self, jobs: Sequence[Job], first: bool = False) -> None:
        """In order: the scheduler starts the first submitted first (longest first); `first` jobs go before
        every job still queued (Dask priority)."""
        for job in jobs:
            fut = self._dask.client.submit(call, job, pure=False, priority=1 if first else 0)
            self._futures.add(fut)
            self._done.add(fut)

    def share(self, data: object) -> object:
        """Large data for jobs, sent to the workers once (a future a job's arguments may hold in place of it)."""
        return self._dask.client.scatter(data, direct=True)

    def pending(self) -> int:
        return int(self._done.count())

    def next_done(self) -> Done:
        fut = next(self._done)
        self._futures.discard(fut)
        result: Done = fut.result()  # a job's exception is raised here, with its traceback
        return result

    def close(self) -> None:
        """Cancel what is still pending, then close the client and the local cluster."""
        try:
            if self._futures:
                self._dask.client.cancel(list(self._futures), force=True)
        finally:
            self._dask.close()


def make_runner(workers: int, scheduler: str | None = None) -> Runner:
    """One worker: in this process; more: the sweep's Dask cluster."""
    if workers <= 1 and scheduler is None:
        return SerialRunner()
    return DaskJobRunner(workers, scheduler)
