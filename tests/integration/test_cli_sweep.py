"""`boxfish sweep` through the real command line on real Dask workers: a LocalCluster of one and of two
workers, and a `dask scheduler` + `dask worker` pair started as processes on 127.0.0.1, give the same CSV
to the byte; Ctrl-C and SIGTERM stop the workers and write nothing; no process outlives the command."""

from __future__ import annotations

import csv
import os
import signal
import stat
import time
from pathlib import Path

import pytest

from tests.support.child import Child, wait_until
from tests.support.ports import PYTHON, free_port

SWEEP = ["roll-step", "--duration", "2.5", "--mc", "2", "--grid", "ROLL_KP=0.4,0.8", "--set", "target=0.6"]
DONE_S = 240.0  # a sweep of 4 short runs, worker start-up included, on a loaded 2-core machine


def _session(sid: int) -> list[int]:
    """Processes still alive in the session a child started (its workers, their helpers)."""
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if int(fields[3]) == sid and fields[0] != "Z":
            pids.append(int(entry))
    return pids


def _sweep(out: Path, *extra: str) -> bytes:
    with Child.boxfish("sweep", *SWEEP, *extra, "--out", str(out)) as child:
        assert wait_until(lambda: not child.alive(), DONE_S), child.output()
        assert child.proc.returncode == 0, child.output()
        assert "4 runs (0 failed) written" in child.output()
        assert wait_until(lambda: not _session(child.proc.pid), 10.0), "the sweep left processes behind"
    umask = os.umask(0o022)
    os.umask(umask)
    assert oct(stat.S_IMODE(out.stat().st_mode)) == oct(0o666 & ~umask)  # as any file the user writes, not 0o600
    return out.read_bytes()


def test_the_rows_depend_on_the_seeds_not_on_the_workers(tmp_path: Path) -> None:
    one = _sweep(tmp_path / "one.csv", "--workers", "1")
    two = _sweep(tmp_path / "two.csv", "--workers", "2")
    port = free_port()
    with Child([PYTHON, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", str(port),
                "--no-dashboard"], name="dask scheduler") as scheduler, \
         Child([PYTHON, "-m", "dask", "worker", f"tcp://127.0.0.1:{port}", "--host", "127.0.0.1",
                "--nworkers", "1", "--nthreads", "1", "--no-dashboard"], name="dask worker") as worker:
        scheduler.wait_line("Scheduler at")
        worker.wait_line("Registered to")
        remote = _sweep(tmp_path / "remote.csv", "--scheduler", f"tcp://127.0.0.1:{port}")
        assert scheduler.alive() and worker.alive()  # an existing cluster is used, not shut down
    assert one == two == remote
    rows = list(csv.DictReader((tmp_path / "one.csv").open()))
    assert [(r["run"], r["seed"], r["ROLL_KP"]) for r in rows] == [
        ("0", "0", "0.4"), ("1", "1", "0.4"), ("2", "0", "0.8"), ("3", "1", "0.8")]
    assert all(r["error"] == "" and float(r["est_rms_error_deg"]) < 2.0 for r in rows)
    assert rows[0]["overshoot_percent"] != rows[1]["overshoot_percent"]  # another seed, other sensors
    assert rows[0]["rise_s"] != rows[2]["rise_s"]  # another gain, another response


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_workers_and_writes_nothing(tmp_path: Path, sig: int) -> None:
    out = tmp_path / "s.csv"
    with Child.boxfish("sweep", "roll-step", "--duration", "8", "--mc", "3000", "--workers", "2",
                       "--out", str(out)) as child:
        child.wait_line("3000 runs of roll-step")
        time.sleep(3.0)  # the workers are busy
        assert child.alive(), child.output()
        t0 = time.monotonic()
        child.signal(sig)
        assert wait_until(lambda: not child.alive(), 10.0), child.output()
        assert time.monotonic() - t0 < 5.0
        assert child.proc.returncode in (130, 128 + sig), child.output()
        assert wait_until(lambda: not _session(child.proc.pid), 10.0), "workers outlived the sweep"
    assert list(tmp_path.iterdir()) == []  # no CSV, no temporary


def test_an_unreachable_scheduler_is_one_line_at_run_time(tmp_path: Path) -> None:
    with Child.boxfish("sweep", "roll-step", "--scheduler", f"tcp://127.0.0.1:{free_port()}",
                       "--out", str(tmp_path / "s.csv")) as child:
        assert wait_until(lambda: not child.alive(), 90.0), child.output()
        assert child.proc.returncode == 1, child.output()
        errors = [ln for ln in child.output().splitlines() if "error" in ln]
        assert len(errors) == 1 and "cannot start the sweep on tcp://127.0.0.1" in errors[0], child.output()
    assert list(tmp_path.iterdir()) == []


def _worker_housekeeping() -> tuple[object, object]:
    import dask

    return dask.config.get("distributed.worker.profile.enabled"), dask.config.get("distributed.admin.tick.interval")


def test_the_local_cluster_workers_run_with_rarer_housekeeping() -> None:
    """The quiet config reaches the spawned worker processes (their profiler off, the tick at 1 s), and the
    client process's own config is left as it was."""
    import dask
    import dask.distributed  # noqa: F401 - its defaults in dask.config

    from groundstation.offline.sweep import QUIET_LOCAL_CLUSTER, DaskRunner

    before = dask.config.get("distributed.admin.tick.interval")
    with DaskRunner(None, 1) as runner:
        got = set(runner.client.run(_worker_housekeeping).values())
    assert got == {(False, QUIET_LOCAL_CLUSTER["distributed.admin.tick.interval"])}
    assert dask.config.get("distributed.admin.tick.interval") == before
