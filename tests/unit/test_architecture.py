"""The layout rules of docs/design.md, checked on the source: import direction, no cycles, module and
function size, one flight loop behind one interface, class privacy in `sim`, and its layout table naming
exactly the modules there are.

Every import counts, also the ones inside functions (lazy imports): a cycle that only closes at run time
is still a cycle. The graph is built from the source with `ast`, nothing is imported.

- A module has at most MAX_LINES lines, a function at most MAX_FUNCTION_LINES from its `def` line to its
  last line (docstring and nested functions included; decorators not), except a compiled kernel: a
  function whose `def` line, or one of its decorator lines, carries the comment `# compiled kernel`
  (numba code written out in scalars, where splitting would cost a call per step).
- `sim.vehicle.Vehicle` picks its flight loop once: no `if` statement or conditional expression inside the
  class whose test mentions `_fast`, `compiled`, `backend` or `numba` (in its source text).
- In `sim/`, `x._name` (read, written or deleted; also `getattr(x, "_name")` and its siblings with the name
  spelled out) is a use of another class's private attribute unless `x` is `self`, `cls`, `super()` or a name
  this module binds to a module by an import (a module's private helper is the module's business, not a
  class's), or `_name` is declared by a class of the same module: a method or class-body name (assignment,
  annotation, `def`), a `__slots__` entry, or `self._name`/`cls._name` assigned in one of its methods.
  Dunder names (`__class__`) and the public namedtuple API (`_replace`, `_fields`, ...) are not private.
  The check goes by name: a class of this module declaring the same private name as the foreign one hides
  the access. A third-party library's internals that have no public API are allowed by name, each with its
  reason (THIRD_PARTY_INTERNALS).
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
MAX_LINES = 500
MAX_FUNCTION_LINES = 80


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
def test_no_module_over_500_lines(module: str) -> None:
    n = len(MODULES[module].read_text().splitlines())
    assert n <= MAX_LINES, f"{MODULES[module].relative_to(ROOT)} has {n} lines"


def test_the_contract_vocabularies_agree_with_the_vehicle_software() -> None:
    assert protocol.MODES == control.MODES
    assert set(protocol.PRESET_NAMES) == set(params.PRESETS)


# -- functions: at most MAX_FUNCTION_LINES lines, compiled kernels excepted --------------------------------
KERNEL_MARK = re.compile(r"#\s*compiled kernel\b")
_Function = ast.FunctionDef | ast.AsyncFunctionDef


def _is_kernel(fn: _Function, lines: list[str]) -> bool:
    marked = [fn.lineno] + [d.lineno for d in fn.decorator_list]
    return any(KERNEL_MARK.search(lines[n - 1]) for n in marked)


def _long_functions(source: str, limit: int = MAX_FUNCTION_LINES) -> list[tuple[int, str, int]]:
    """(line, name, length) of every function longer than `limit` lines that is not a marked kernel."""
    lines = source.splitlines()
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, _Function) and node.end_lineno is not None:
            n = node.end_lineno - node.lineno + 1
            if n > limit and not _is_kernel(node, lines):
                out.append((node.lineno, node.name, n))
    return sorted(out)


def test_no_function_over_80_lines_outside_compiled_kernels() -> None:
    found = [f"{MODULES[m].relative_to(ROOT)}:{line} {name} ({n} lines)"
             for m in sorted(MODULES) for line, name, n in _long_functions(MODULES[m].read_text())]
    assert not found, f"functions over {MAX_FUNCTION_LINES} lines:\n" + "\n".join(found)


def test_the_function_rule_finds_long_functions_and_spares_marked_kernels() -> None:
    def fn(head: str, body_lines: int, decorator: str = "") -> str:
        return decorator + head + "\n" + "    x = 1\n" * body_lines

    assert _long_functions(fn("def f():", 80)) == [(1, "f", 81)]
    assert _long_functions(fn("def f():", 79)) == []  # 80 lines: at the limit
    assert _long_functions("class C:\n" + fn("    async def g(self):", 85).replace("\n    x", "\n        x")) == [
        (2, "g", 86)]
    assert _long_functions(fn("def k():  # compiled kernel", 200)) == []
    assert _long_functions(fn("def k():", 200, "@njit(cache=True)  # compiled kernel\n")) == []
    assert _long_functions(fn("def k():", 200, "@njit(cache=True)\n")) == [(2, "k", 201)]
    assert _long_functions(fn("def k():  # a compiled kernel's helper, not marked", 200)) == [(1, "k", 201)]


# -- sim.vehicle.Vehicle: one flight loop chosen once, no branch on the backend ----------------------------
BACKEND_WORDS = re.compile(r"_fast|compiled|backend|numba", re.IGNORECASE)


def _backend_branches(source: str, cls: str = "Vehicle") -> list[tuple[int, str]] | None:
    """(line, test) of every `if`/conditional expression in class `cls` whose test mentions the backend;
    None when the source defines no such class."""
    classes = [n for n in ast.walk(ast.parse(source)) if isinstance(n, ast.ClassDef) and n.name == cls]
    if not classes:
        return None
    out = []
    for node in ast.walk(classes[0]):
        if isinstance(node, ast.If | ast.IfExp):
            test = ast.unparse(node.test)
            if BACKEND_WORDS.search(test):
                out.append((node.lineno, test))
    return sorted(out)


def test_the_vehicle_has_no_branch_on_the_backend() -> None:
    found = _backend_branches(MODULES["sim.vehicle"].read_text())
    assert found is not None, "sim/vehicle.py defines no class Vehicle"
    assert not found, "Vehicle branches on the backend:\n" + "\n".join(f"sim/vehicle.py:{n}: if {t}" for n, t in found)


def test_the_backend_rule_finds_branches_in_the_class_and_only_there() -> None:
    src = ("def outside(v):\n    return 1 if v._fast else 2\n"
           "class Vehicle:\n    def step(self):\n        if self._fast is not None:\n            pass\n"
           "        x = self.loop if sim._jit.compiled() else None\n        if self.mode == 'idle':\n            pass\n"
           "        elif self.BACKEND == 'numba':\n            pass\n")
    assert _backend_branches(src) == [(5, "self._fast is not None"), (7, "sim._jit.compiled()"),
                                      (10, "self.BACKEND == 'numba'")]
    assert _backend_branches(src, "Plant") is None
    assert _backend_branches("class Vehicle:\n    def step(self):\n        self.loop.step()\n") == []


# -- sim/: no use of another module's class privates --------------------------------------------------------
PUBLIC_UNDERSCORE = {"_replace", "_fields", "_asdict", "_make", "_field_defaults"}  # the namedtuple API


def _is_private(name: str) -> bool:
    dunder = name.startswith("__") and name.endswith("__")
    return name.startswith("_") and not dunder and name not in PUBLIC_UNDERSCORE


def _import_prefix(node: ast.ImportFrom, module: str, is_pkg: bool) -> str:
    base = module.split(".") if is_pkg else module.split(".")[:-1]
    if not node.level:
        return node.module or ""
    anchor = base[: len(base) - node.level + 1]
    return ".".join(anchor + ([node.module] if node.module else []))


def _module_names(tree: ast.Module, module: str, is_pkg: bool, modules: set[str]) -> set[str]:
    """The names the source binds to modules by its imports (`import a.b` binds `a`)."""
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.asname or a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            prefix = _import_prefix(node, module, is_pkg)
            out |= {a.asname or a.name for a in node.names if f"{prefix}.{a.name}".lstrip(".") in modules}
    return out


def _declared_privates(tree: ast.Module) -> set[str]:
    """The private names the classes of this source declare (see the module docstring)."""
    out: set[str] = set()
    for cls in (n for n in ast.walk(tree) if isinstance(n, ast.ClassDef)):
        for stmt in cls.body:
            if isinstance(stmt, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                out.add(stmt.name)
            elif isinstance(stmt, ast.Assign | ast.AnnAssign | ast.AugAssign):
                targets = stmt.targets if isinstance(stmt, ast.Assign) else [stmt.target]
                names = {t.id for t in targets if isinstance(t, ast.Name)}
                out |= names
                if "__slots__" in names and isinstance(stmt.value, ast.Tuple | ast.List):
                    out |= {e.value for e in stmt.value.elts
                            if isinstance(e, ast.Constant) and isinstance(e.value, str)}
        for node in ast.walk(cls):
            if (isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store)
                    and isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
                out.add(node.attr)
    return {n for n in out if _is_private(n)}


def _owner_ok(value: ast.expr, module_names: set[str]) -> bool:
    if isinstance(value, ast.Name):
        return value.id in ("self", "cls") or value.id in module_names
    return isinstance(value, ast.Call) and isinstance(value.func, ast.Name) and value.func.id == "super"


def _foreign_privates(source: str, module: str, is_pkg: bool, modules: set[str]) -> list[tuple[int, str]]:
    """(line, `x._name`) of every use of a private attribute no class of this source declares."""
    tree = ast.parse(source)
    own = _declared_privates(tree)
    module_names = _module_names(tree, module, is_pkg, modules)
    out: set[tuple[int, str]] = set()
    for node in ast.walk(tree):
        owner, name = _attribute_use(node)
        if owner is not None and _is_private(name) and name not in own and not _owner_ok(owner, module_names):
            out.add((owner.lineno, f"{ast.unparse(owner)}.{name}"))
    return sorted(out)


def _attribute_use(node: ast.AST) -> tuple[ast.expr | None, str]:
    """(owner, name) of `owner.name` or of `getattr(owner, "name")` (setattr, delattr, hasattr) with the name
    spelled out; (None, "") for anything else."""
    if isinstance(node, ast.Attribute):
        return node.value, node.attr
    if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
            and node.func.id in ("getattr", "setattr", "delattr", "hasattr") and len(node.args) >= 2
            and isinstance(node.args[1], ast.Constant) and isinstance(node.args[1].value, str)):
        return node.args[0], node.args[1].value
    return None, ""


# Third-party internals a module of sim/ reads by name because the library offers no public API, each with
# the module that reads them: numba's cache index (sim._jit._preload loads the cached machine code of the
# kernels the Python phase needs; if numba renames them, _preload catches the error and loads nothing).
THIRD_PARTY_INTERNALS = {"sim._jit": {"disp._cache", "cache._cache_file", "cache._cache_file._load_index",
                                      "cache._index_key"}}


def test_sim_uses_no_private_attribute_of_another_modules_class() -> None:
    found = [f"{MODULES[m].relative_to(ROOT)}:{line}: {expr}" for m in sorted(MODULES) if m.split(".")[0] == "sim"
             for line, expr in _foreign_privates(MODULES[m].read_text(), m, MODULES[m].name == "__init__.py",
                                                 set(MODULES))
             if expr not in THIRD_PARTY_INTERNALS.get(m, set())]
    assert not found, "private attributes of another module's class:\n" + "\n".join(found)


def test_the_privacy_rule_finds_foreign_privates_and_only_those() -> None:
    src = ("import numpy as np\nfrom sim import _fastcore\nfrom sim.plant import Plant\n"
           "class Loop:\n    __slots__ = ('_buf',)\n    _TABLE = ()\n"
           "    def __init__(self, plant: Plant):\n        self._state = plant._P\n        super()._setup()\n"
           "    def _step(self, other: 'Loop'):\n        other._state = other._buf + len(self._TABLE)\n"
           "        return other._step, _fastcore._derivative_py, np._core, plant.__class__, t._replace()\n"
           "    @classmethod\n    def make(cls):\n        cls._cache = 1\n"
           "def pack(imu, est):\n    imu._g_res = 0\n    return est._cfg, Plant._defaults, Loop._cache\n")
    assert _foreign_privates(src, "sim.loop", False, {"sim", "sim._fastcore", "sim.plant"}) == [
        (8, "plant._P"), (17, "imu._g_res"), (18, "Plant._defaults"), (18, "est._cfg")]
    # getattr with the name spelled out is the same access
    assert _foreign_privates("def f(d):\n    return getattr(d, '_cache'), getattr(d, 'name'), getattr(d, '__doc__')\n",
                             "sim.x", False, {"sim"}) == [(2, "d._cache")]
    # a name of this module that is not a module (`Plant` here) does not hide an access
    assert _foreign_privates("from sim import plant\nplant._P\n", "sim.x", False, {"sim", "sim.plant"}) == []
    assert _foreign_privates("from sim import plant\nplant._P\n", "sim.x", False, {"sim"}) == [(2, "plant._P")]
    # a package's relative import of its own submodule binds a module
    assert _foreign_privates("from . import core\ncore._k\n", "sim.experiments", True,
                             {"sim", "sim.experiments", "sim.experiments.core"}) == []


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
