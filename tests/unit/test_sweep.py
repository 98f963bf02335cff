"""`boxfish sweep` without Dask or processes: the plan of runs, the rows, their flattening, the CSV, and the
command line's refusals (one line, exit 2, before any work)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from groundstation.cli import main
from groundstation.offline import sweep


def test_flatten_names_nested_metrics_by_dots_and_indices() -> None:
    m = {"a": 1.0, "segments": [{"target_deg": 45.0, "x": {"y": 2}}, {"target_deg": -45.0}],
         "depth_range_m": [0.1, 0.2], "ok": True}
    assert sweep.flatten(m) == {"a": 1.0, "segments[0].target_deg": 45.0, "segments[0].x.y": 2,
                                "segments[1].target_deg": -45.0, "depth_range_m[0]": 0.1,
                                "depth_range_m[1]": 0.2, "ok": True}


def test_plan_is_every_grid_combination_times_the_seeds() -> None:
    spec = sweep.make_spec("roll-step", grid=["ROLL_KP=0.4,0.8", "target=0.5,1,1.5"], mc=2, sets=["seed=10"])
    tasks = sweep.plan(spec)
    assert spec.n_runs == len(tasks) == 12
    assert [t.run for t in tasks] == list(range(12))
    assert [t.seed for t in tasks[:4]] == [10, 11, 10, 11]  # the same seeds at every grid point
    assert tasks[0].values == (("ROLL_KP", 0.4), ("target", 0.5))
    assert tasks[2].values == (("ROLL_KP", 0.4), ("target", 1.0))
    assert tasks[-1].values == (("ROLL_KP", 0.8), ("target", 1.5))  # the first --grid varies slowest


def test_table_sorts_rows_and_a_failed_run_keeps_its_row() -> None:
    spec = sweep.make_spec("yaw-steps", grid=["YAW_KP=1,2"])
    rows = [{"run": 1, "seed": 0, "YAW_KP": 2.0, "error": "ValueError: boom"},
            {"run": 0, "seed": 0, "YAW_KP": 1.0, "m": np.float64(0.5), "segments[0].x": math.inf, "ok": np.True_,
             "error": ""}]
    header, cells = sweep.table(spec, rows)
    assert header == ["run", "seed", "YAW_KP", "m", "segments[0].x", "ok", "error"]
    assert cells[0] == [0, 0, "1.0", "0.5", "inf", 1, ""]
    assert cells[1] == [1, 0, "2.0", "", "", "", "ValueError: boom"]


def test_run_one_gives_the_metrics_of_boxfish_run_and_errors_become_rows() -> None:
    from groundstation.offline.batch import RunSpec, run_closed_loop

    spec = sweep.make_spec("roll-step", duration=1.5, grid=["aoa=0.8,2.0"])
    good, bad = (sweep.run_one(spec, t) for t in sweep.plan(spec))
    want = run_closed_loop(RunSpec("roll-step", 1.5, {}, {"aoa": 0.8, "seed": 0})).metrics
    assert {k: good[k] for k in want} == want and good["error"] == ""
    assert bad["aoa"] == 2.0 and "FIN_AOA" in bad["error"] and "overshoot_percent" not in bad


def test_write_csv_replaces_the_file_whole_and_leaves_no_temporary(tmp_path: Path) -> None:
    out = tmp_path / "s.csv"
    out.write_text("old\n")
    sweep.write_csv(out, ["run", "x"], [[0, "0.1"], [1, "0.2"]])
    assert list(csv.reader(out.open())) == [["run", "x"], ["0", "0.1"], ["1", "0.2"]]
    assert [p.name for p in tmp_path.iterdir()] == ["s.csv"]

    class Boom:
        def __str__(self) -> str:
            raise RuntimeError("cannot format")

    with pytest.raises(RuntimeError):
        sweep.write_csv(out, ["run"], [[Boom()]])
    assert out.read_text().startswith("run,x")  # the old sweep stays whole
    assert [p.name for p in tmp_path.iterdir()] == ["s.csv"]


def test_chunks_cover_every_run_once_in_order() -> None:
    tasks = sweep.plan(sweep.make_spec("roll-step", mc=1000))
    for slots in (1, 2, 7):
        groups = sweep.chunks(tasks, slots)
        assert [t for g in groups for t in g] == tasks
        sizes = [len(g) for g in groups]
        assert max(sizes) == 16 and sizes == sorted(sizes, reverse=True)  # largest first ...
        assert sizes[-1] <= 2  # ... the last ones small: the workers finish together
    assert [len(g) for g in sweep.chunks(tasks[:3], 2)] == [2, 1]


@pytest.mark.parametrize(("argv", "needle"), [
    (["--grid", "BOGUS=1,2"], "--grid BOGUS: not a vehicle parameter"),
    (["--grid", "bogus=1,2"], "--grid bogus: unknown name"),
    (["--grid", "ROLL_KP="], "--grid ROLL_KP: empty value"),
    (["--grid", "ROLL_KP=0.1,,0.2"], "--grid ROLL_KP: empty value"),
    (["--grid", "ROLL_KP=0.1,fast"], "--grid ROLL_KP: 'fast' is not a number"),
    (["--grid", "ROLL_KP=0.1,nan"], "NaN or infinite"),
    (["--grid", "ROLL_KP=9"], "--grid ROLL_KP: 9 outside [0, 5]"),
    (["--grid", "ROLL_KP=1", "--grid", "ROLL_KP=2"], "given twice"),
    (["--grid", "ROLL_KP=1", "--set", "ROLL_KP=2"], "both in --grid and in --set"),
    (["--grid", "seed=1,2"], "--grid seed: unknown name"),
    (["--grid", "preset=1"], "--grid preset: unknown name"),
    (["--grid", "ROLL_KP"], "--grid expects NAME=V1,V2"),
    (["--mc", "0"], "--mc must be in [1, 1e+06]"),
    (["--mc", "2.5"], "--mc must be an integer"),
    (["--set", "seed=1.5"], "--set seed must be a whole number"),
    (["--set", "nope=1"], "unknown --set name 'nope'"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"], "--workers sizes the local cluster"),
    (["--scheduler", "127.0.0.1:8786"], "not a Dask scheduler address"),
])
def test_bad_input_is_one_line_and_exit_2_before_any_work(argv: list[str], needle: str, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str],
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    def no_work(*_a: object, **_k: object) -> None:
        raise AssertionError("the sweep started")

    monkeypatch.setattr(sweep, "DaskRunner", no_work)
    out = tmp_path / "s.csv"
    try:
        code = main(["sweep", "roll-step", *argv, "--out", str(out)])
    except SystemExit as e:  # argparse's own refusals
        code = e.code
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.count("\n") == 0 and err.startswith("boxfish sweep: error:"), err
    assert needle in err
    assert not out.exists()


def test_output_file_is_checked_before_the_work(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sweep, "DaskRunner", lambda *a, **k: pytest.fail("the sweep started"))
    assert main(["sweep", "roll-step", "--out", str(tmp_path / "nowhere" / "s.csv")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["sweep", "roll-step", "--out", str(tmp_path / "s.json")]) == 2
    assert "must end in .csv" in capsys.readouterr().err


def test_a_chunk_flies_its_runs_together_with_the_rows_of_single_runs() -> None:
    spec = sweep.make_spec("roll-step", duration=1.5, grid=["ROLL_KP=0.5,0.9", "aoa=0.8,2.0"], mc=2)
    tasks = sweep.plan(spec)
    together = sweep.run_chunk(spec, tasks)
    alone = [sweep.run_one(spec, t) for t in tasks]
    assert [r["run"] for r in together] == [t.run for t in tasks]
    assert sweep.table(spec, together) == sweep.table(spec, alone)
    assert sum(1 for r in together if r["error"]) == 4  # aoa = 2.0 is out of FIN_AOA's range
