"""The public API (sim/__init__.py, groundstation/__init__.py): every name it lists is there, it loads lazily,
and the examples need nothing else of the project."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("sim", "groundstation")


@pytest.mark.parametrize("package", PACKAGES)
def test_every_public_name_resolves_to_what_its_home_defines(package: str) -> None:
    pkg = importlib.import_module(package)
    homes = vars(pkg)["_HOME"]
    assert pkg.__all__ == sorted(homes)
    for name in pkg.__all__:
        home = homes[name]
        module, attr = home if isinstance(home, tuple) else (home, name)
        target = importlib.import_module(module)
        assert getattr(pkg, name) is (getattr(target, attr) if attr else target), name


@pytest.mark.parametrize("package", PACKAGES)
def test_an_unknown_name_is_an_attribute_error(package: str) -> None:
    pkg = importlib.import_module(package)
    with pytest.raises(AttributeError, match="no attribute 'Vehicel'"):
        _ = pkg.Vehicel


def test_importing_the_packages_loads_no_public_module() -> None:
    probe = ("import sys, sim, groundstation; "
             "print(sorted(m for m in ('sim.vehicle', 'sim.experiments.scenarios', 'zenoh', "
             "'groundstation.ground.client', 'groundstation.infra.bus') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]"


def _project_imports(path: Path) -> list[str]:
    """The modules of sim/ and groundstation/ that `path` imports (absolute imports only)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module:
            found.append(node.module)
        elif isinstance(node, ast.Import):
            found += [a.name for a in node.names]
    return [m for m in found if m.split(".")[0] in PACKAGES]


def test_the_examples_use_the_public_api_only() -> None:
    examples = sorted((ROOT / "examples").glob("*.py"))
    assert examples, "no examples found"
    for path in examples:
        deep = [m for m in _project_imports(path) if m not in PACKAGES]
        assert not deep, f"{path.name} imports internals: {deep}"


def test_the_public_api_rule_sees_an_internal_import(tmp_path: Path) -> None:
    script = tmp_path / "s.py"
    script.write_text("from sim import Vehicle\nfrom sim.vehicle import VehicleConfig\nimport groundstation.cli\n")
    assert _project_imports(script) == ["sim", "sim.vehicle", "groundstation.cli"]
