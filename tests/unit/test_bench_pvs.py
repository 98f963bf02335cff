"""The speed benchmarks' yardstick (benchmarks/pvs.py): found only through BOXFISH_PVS_SRC, and when it is
not there the benchmark says how to get it and that its figure is recorded, not measured."""

from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks import pvs


def test_the_yardstick_is_found_only_through_the_environment(tmp_path: Path) -> None:
    assert pvs.source("") == (None, "BOXFISH_PVS_SRC is not set")
    checkout = tmp_path / "PythonVehicleSimulator"
    (checkout / "src" / "python_vehicle_simulator" / "lib").mkdir(parents=True)  # its layout (no __init__.py)
    assert pvs.source(str(checkout)) == (checkout / "src", "")
    assert pvs.source(str(checkout / "src")) == (checkout / "src", "")  # the src folder itself
    got, why = pvs.source(str(tmp_path / "elsewhere"))
    assert got is None and why == f"BOXFISH_PVS_SRC={tmp_path / 'elsewhere'} holds no src/python_vehicle_simulator"


@pytest.mark.parametrize("env", [None, "missing"])
def test_without_it_the_figure_says_recorded_not_measured_and_how_to_measure(
        env: str | None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    if env is None:
        monkeypatch.delenv("BOXFISH_PVS_SRC", raising=False)
    else:
        monkeypatch.setenv("BOXFISH_PVS_SRC", str(tmp_path / env))
    figures = pvs.measure()
    assert str(figures["source"]).startswith("recorded, not measured")
    assert figures["loop_sim_s_per_s"] == figures["process_sim_s_per_s"] == pvs.RECORDED_SIM_S_PER_S
    said = capsys.readouterr().err
    assert "recorded, not measured" in said and "BOXFISH_PVS_SRC" in said
    assert "git clone https://github.com/cybergalactic/PythonVehicleSimulator" in said
    assert ("is not set" if env is None else str(tmp_path / env)) in said
