"""The layout rules of docs/design.md, checked on the source: import direction, no cycles, module size, and
its layout table naming exactly the modules there are.

Every import counts, also the ones inside functions (lazy imports): a cycle that only closes at run time
is still a cycle. The graph is built from the source with `ast`, nothing is imported.
"""

from __future__ import annotations

import ast
import re
import subprocess
from pathlib import Path

import pytest

from groundstation.infra import protocol
from sim import control, params
from tests.support.ports import ROOT

PACKAGES = ("sim", "groundstation")
MAX_LINES = 600


def _modules() -> dict[str, Path]:
    out: dict[str, Path] = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The project module an import names (the longest known prefix), or None for third-party code."""
    parts = name.split(".")
    while parts:
        cand = ".".join(parts)
        if cand in MODULES:
            return cand
        parts.pop()
    return None


def _imports(module: str, path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    base = module.split(".") if is_pkg else module.split(".")[:-1]
    found: set[str] = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = base[: len(base) - node.level + 1]
                prefix = ".".join(anchor + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            names = [prefix] + [f"{prefix}.{a.name}" for a in node.names]
        for n in names:
            target = _resolve(n)
            if target is not None and target != module:
                found.add(target)
    return found


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


def _cycles() -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in GRAPH:
        if v not in index:
            visit(v)
    return out


def _is_package_of(parent: str, child: str) -> bool:
    return child.startswith(parent + ".")


def test_no_import_cycle_lazy_imports_included() -> None:
    # A package's __init__ re-exporting its own submodules is not a cycle of the design.
    cycles = [c for c in _cycles() if not all(_is_package_of(c[0], m) or m == c[0] for m in c)]
    assert cycles == []


def test_sim_imports_nothing_of_groundstation() -> None:
    bad = {m: sorted(d for d in deps if d.startswith("groundstation")) for m, deps in GRAPH.items()
           if m.startswith("sim")}
    assert {m: d for m, d in bad.items() if d} == {}


def test_the_wire_contract_imports_nothing_of_sim() -> None:
    bad = {m: sorted(d for d in deps if d.startswith("sim")) for m, deps in GRAPH.items()
           if m == "groundstation.infra.protocol" or m.startswith("groundstation.infra.protocol.")}
    assert {m: d for m, d in bad.items() if d} == {}


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_module_over_600_lines(module: str) -> None:
    n = len(MODULES[module].read_text().splitlines())
    assert n <= MAX_LINES, f"{MODULES[module].relative_to(ROOT)} has {n} lines"


def test_the_contract_vocabularies_agree_with_the_vehicle_software() -> None:
    assert protocol.MODES == control.MODES
    assert set(protocol.PRESET_NAMES) == set(params.PRESETS)


# A folder of one machine: the workspace or a user's home, as an absolute path (after a space, a quote, a
# bracket, `=` or at a line's start: never the tail of a URL such as github.com/<user>/...).
_MACHINE_PATH = re.compile(r"(?:^|(?<=[\s'\"`(\[=:,]))(?:/(?:work|root|home/[\w.-]+|Users/[\w.-]+)/"
                           r"|[A-Za-z]:\\Users\\)", re.MULTILINE)
_NOT_SOURCE = {".git", ".venv", "node_modules", "__pycache__", ".mypy_cache", ".ruff_cache", ".pytest_cache",
               "test-artifacts", "boxfish_groundstation.egg-info"}


def _tracked_files() -> list[Path]:
    """The files of the repository: git's list, or (a copy without .git) every file but caches and venvs."""
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z"], capture_output=True, check=True, timeout=60)
        names = [n for n in out.stdout.decode().split("\0") if n]
    except (OSError, subprocess.CalledProcessError):
        names = []
    if names:
        return [ROOT / n for n in names if (ROOT / n).is_file()]
    return [p for p in ROOT.rglob("*") if p.is_file() and not _NOT_SOURCE & set(p.relative_to(ROOT).parts)]


def test_no_file_holds_a_path_of_one_particular_machine() -> None:
    """What runs or is read elsewhere must not name where it happened to live (a benchmark that looked
    for its yardstick in one machine's folder, silently falling back elsewhere): settings come from the
    environment (BOXFISH_PVS_SRC) or paths relative to the checkout."""
    files = _tracked_files()
    assert len(files) > 50, "found too few files to check"
    found = []
    for path in files:
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue  # a binary file (a PNG, a mesh)
        for m in _MACHINE_PATH.finditer(text):
            line = text.count("\n", 0, m.start()) + 1
            found.append(f"{path.relative_to(ROOT)}:{line}: {text[m.start():m.start() + 60].splitlines()[0]}")
    assert not found, "machine-specific paths:\n" + "\n".join(found)


def test_the_machine_path_rule_finds_what_it_must_and_only_that() -> None:
    for bad in ['MIRROR = Path("/wor' 'k/.mirror/x/repo")', "see /roo" "t/.cache/y", "cd /hom" "e/alice/src",
                "C:\\" "Users\\bob\\x"]:
        assert _MACHINE_PATH.search(bad), bad
    for fine in ["https://github.com/root/x", "tests/work/x", "a/home/b/c", "~/src/x", "/tmp/x", "/usr/bin/chromium"]:
        assert not _MACHINE_PATH.search(fine), fine


# -- docs/design.md "Layout: where things are" ------------------------------------------------------------
# The block: an entry's name column (a file, `a.py, b.py`, or a folder ending in `/`) under the folder entry
# it is indented below, its description from DESC_COL on (continuation lines start there). File names in a
# description are relative to the entry's folder (a folder entry: that folder), unless they start with a
# top-level folder of the repository (`tests/unit/test_dynamics.py`).
DESC_COL = 26
_FILE_NAME = re.compile(r"(?<![\w./@-])([\w-]+(?:/[\w.-]+)*\.(?:py|mjs|json|md|png))(?!\w)")


def _layout_block(text: str) -> str:
    section = text.split("## Layout: where things are", 1)
    assert len(section) == 2, 'docs/design.md has no "Layout: where things are" section'
    parts = section[1].split("```", 2)
    assert len(parts) == 3, "the layout section has no code block"
    return parts[1]


def _layout_paths(block: str, top: set[str]) -> list[str]:
    """Every path the layout block names, relative to the repository (folders end with `/`)."""
    named: list[str] = []
    stack: list[tuple[int, str]] = []  # the folder entries the current line may be indented below
    folder = ""  # the folder a description's file names are relative to
    for line in block.splitlines():
        indent = len(line) - len(line.lstrip())
        if not line.strip():
            continue
        desc = line
        if indent < DESC_COL:
            head, _, desc = line.strip().partition("  ")
            while stack and stack[-1][0] >= indent:
                stack.pop()
            parent = stack[-1][1] if stack else ""
            names = [parent + n for n in head.split(", ")]
            named += names
            folder = names[0] if len(names) == 1 and names[0].endswith("/") else parent
            if folder != parent:
                stack.append((indent, folder))
        for m in _FILE_NAME.finditer(desc):
            name = m.group(1)
            named.append(name if name.split("/", 1)[0] in top else folder + name)
    return named


def _top_level() -> set[str]:
    return {p.name for p in ROOT.iterdir() if p.is_dir()}


def test_the_layout_parser_reads_entries_folders_and_descriptions() -> None:
    block = ("\nsim/                      x\n  a.py                    uses b.py and tests/t.py\n"
             "groundstation/            y\n  ui/                     c.py\n    panels/               d.py,\n"
             "                          e.py\n  f.py, g.py              h.py\n")
    assert _layout_paths(block, {"sim", "tests", "groundstation"}) == [
        "sim/", "sim/a.py", "sim/b.py", "tests/t.py", "groundstation/", "groundstation/ui/", "groundstation/ui/c.py",
        "groundstation/ui/panels/", "groundstation/ui/panels/d.py", "groundstation/ui/panels/e.py",
        "groundstation/f.py", "groundstation/g.py", "groundstation/h.py"]


def test_every_path_the_design_layout_names_exists() -> None:
    named = _layout_paths(_layout_block((ROOT / "docs" / "design.md").read_text(encoding="utf-8")), _top_level())
    assert len(named) > 100, f"read only {len(named)} paths from the layout block"
    missing = [p for p in named if not ((ROOT / p).is_dir() if p.endswith("/") else (ROOT / p).is_file())]
    assert not missing, "docs/design.md names what does not exist: " + ", ".join(missing)


def test_the_design_layout_names_every_module() -> None:
    named = set(_layout_paths(_layout_block((ROOT / "docs" / "design.md").read_text(encoding="utf-8")),
                              _top_level()))
    modules = [str(p.relative_to(ROOT)) for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))
               if p.name != "__init__.py" and "__pycache__" not in p.parts]
    unnamed = [m for m in modules if m not in named]
    assert not unnamed, 'modules docs/design.md "Layout: where things are" does not name: ' + ", ".join(unnamed)
