"""The numba kernels start as plain Python; `load()` swaps in the compiled ones from numba's cache.

Why: importing numba (~0.5 s) and the first call of any cached function (~0.7 s: numba initialises its
target) are 1.3 s that no project code can shorten, more than the 1 s `boxfish run` may spend before its
first step. The kernels (sim._fastcore, sim._fastestimator, sim._fastcontrol, sim._fastloop) are scalar code
without fastmath, so numba evaluates each one with the same IEEE operations in the same order as CPython:
run as Python they give the same numbers to the bit, only slower (~2.5x real time for a vehicle). So:

- `kernels(globals())` gives a kernel module its `njit`: it takes numba's options, registers the function
  (its module, the name it gets there, the options) and returns it unchanged, so importing sim.vehicle does
  not import numba and a vehicle's first ticks run the Python functions (the "Python phase").
- `load()` (blocking, idempotent, thread-safe) imports numba, builds every dispatcher, loads the machine code
  of those Python calls (`want`) from numba's on-disk cache, and only then installs the dispatchers into
  the kernel modules' globals, so compiled kernels call compiled kernels and a caller flying the Python
  phase waits at most for the assignments. A cache hit needs no callee installed; typing a kernel (a cache
  miss) resolves its callees in those globals, so the install goes callees first: any dispatcher that can
  be reached has compiled callees, and a Python function that meets a dispatcher just calls it (same bits).
  A missing or stale cache (sim._jitcache drops stale ones) loads nothing: the dispatchers are installed
  all the same and the first call compiles.
- `start_background_load()` runs `load()` once in a daemon thread. The objects that call kernels from
  Python step by step start it: sim.loopstate.CompiledLoop (a compiled vehicle) and sim.dynamics.Plant (numba
  backend) when built, sim.estimator's kernel filters at their first sample (sim.flight builds a probe
  filter at import, which must not import numba); the bulk callers (sim.batch, a whole record through the
  filter) call `load()` and never run the Python phase; sim.warmup calls it before it compiles.
- `one_tier()`: hold it around a call from Python that must see one tier throughout (sim.loopstate: no
  compiled helper met half-way through a Python tick); `ready()`: the compiled kernels are installed;
  `allow_python_phase()`: a command that runs flat out and shows nothing before it ends (`boxfish run`)
  opts in; `python_phase_wanted()`: only then, and only on the main thread, does a caller fly the Python
  phase, everyone else waits for `load()` (PYTHON_SHARE says why); `python_phase_ran(seconds)`: it reports
  its Python-phase calls and is paused so that the loader, which needs the GIL, gets most of it.

Kernel modules call each other through module aliases (`fc.step_n`), never `from ... import` a kernel: an
imported name would keep the Python function for good.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from types import CodeType, FunctionType
from typing import TYPE_CHECKING, Literal, Protocol, TypedDict, TypeVar, Unpack, cast, overload

if TYPE_CHECKING:
    from numba.core.dispatcher import Dispatcher

log = logging.getLogger(__name__)

F = TypeVar("F", bound=Callable[..., object])
Namespace = dict[str, object]  # a kernel module's globals()


class Decorator(Protocol):
    def __call__(self, fn: F, /) -> F: ...


class Options(TypedDict, total=False):
    """The numba.njit options the kernel modules use."""

    cache: bool
    error_model: Literal["python", "numpy"]
    inline: Literal["never", "always"]


class _Kernel:
    """One registered kernel. A plain class, not a dataclass: a dispatcher is a descriptor, and a
    class-level field of that type would be read as one."""

    def __init__(self, namespace: Namespace, py: FunctionType, options: Options, taken: frozenset[str]) -> None:
        self.namespace = namespace  # the kernel module's globals: where its dispatcher goes
        self.py = py
        self.options = options
        self.taken = taken  # names bound to `py` before it was registered (its import, its def): not ours
        self.dispatcher: Dispatcher[FunctionType] | None = None
        self.names: tuple[str, ...] = ()  # what it is called in `namespace` (set when its dispatcher is built)


_KERNELS: list[_Kernel] = []
_WANTED: set[Callable[..., object]] = set()  # want(): loaded before the install
_REGISTRY = threading.Lock()  # _KERNELS and _built
_LOADING = threading.Lock()  # one load at a time
_SWITCH = threading.Lock()  # held while the dispatchers are swapped in (or out), and by one_tier's callers
_built = False  # every registered kernel has its dispatcher: a kernel registered now is compiled at once
_ready = False
_ready_at: float | None = None
_started = False
# Who flies the Python phase (python_phase_wanted): the main thread of a process that opted in
# (allow_python_phase: `boxfish run`, a run as fast as possible whose result comes at its end). Everyone else
# (a sim node, the SITL, the dashboard's simulator, a pool; they pace themselves at real time) waits once for
# the compiled kernels instead: flying the Python phase while sharing the GIL with the loader, a sim node fell
# from 50 Hz to 33-40 Hz on a loaded machine and the SITL's telemetry to 21-29 Hz, and a service that has
# started to answer must not then run below its rate. Opting in is explicit because guessing it (from the
# thread, from gaps between calls) misjudged the SITL, whose catch-up ticks look like a flat-out run.
# The flat-out caller is paused after each call so that it takes
PYTHON_SHARE = 0.1
SWITCH_INTERVAL_S = 0.0005  # the GIL's switch interval while the loader thread runs (_load_in_background)
_phase_busy = 0.0
_python_phase_allowed = False


def kernels(namespace: Namespace) -> Njit:
    """The `njit` of the kernel module whose globals() these are: `njit = kernels(globals())`."""
    return Njit(namespace)


class Njit:
    """A kernel module's `njit` (module docstring): registers instead of compiling until `load()`."""

    def __init__(self, namespace: Namespace) -> None:
        self._ns = namespace

    @overload
    def __call__(self, fn: F, /) -> F: ...

    @overload
    def __call__(self, /, **options: Unpack[Options]) -> Decorator: ...

    def __call__(self, fn: F | None = None, /, **options: Unpack[Options]) -> F | Decorator:
        if fn is not None:
            return self._register(fn, {})
        return _Register(self, options)

    def _register(self, fn: F, options: Options) -> F:
        assert isinstance(fn, FunctionType), "a kernel is a Python function"
        taken = frozenset(n for n, v in self._ns.items() if v is fn)
        with _REGISTRY:
            if not _built:
                _KERNELS.append(_Kernel(self._ns, fn, Options(**options), taken))
                return fn
        import numba  # loaded already: a kernel module imported late is compiled as numba.njit would

        return cast(F, numba.njit(**options)(fn))  # a dispatcher, called as `fn` is


@dataclass(frozen=True)
class _Register:
    """`njit(**options)`: the decorator that registers with those options."""

    njit: Njit
    options: Options

    def __call__(self, fn: F, /) -> F:
        return self.njit._register(fn, self.options)


def want(*fns: Callable[..., object]) -> None:
    """The kernels a Python-phase caller calls from Python (sim.loopstate, sim.dynamics): the loader loads
    these from the cache before it installs, so the caller's first compiled call does not wait for a disk
    read; the others load at their first call."""
    _WANTED.update(fns)


def ready() -> bool:
    """True when the compiled kernels are installed in the kernel modules."""
    return _ready


def ready_at() -> float | None:
    """time.perf_counter() when they were installed (None before): start-up figures."""
    return _ready_at


def python_kernels(namespace: Namespace) -> dict[str, FunctionType]:
    """The kernels registered in a kernel module's globals, by the name each is installed under, as Python
    functions (before or after the load): for a module that compiles inlined copies of another's kernels
    (sim._fastloop)."""
    with _REGISTRY:
        ks = [k for k in _KERNELS if k.namespace is namespace]
    found = {n: k.py for k in ks for n, v in namespace.items()
             if n not in k.taken and (v is k.py or (k.dispatcher is not None and v is k.dispatcher))}
    for n, v in namespace.items():  # a module imported after the load got numba's dispatchers directly
        py = getattr(v, "py_func", None)
        if n not in found and isinstance(py, FunctionType) and type(v).__module__.startswith("numba"):
            found[n] = py
    return found


def python_phase_s() -> float:
    """Seconds this process has run kernels as Python (accounted by python_phase_ran): start-up figures."""
    return _phase_busy


def one_tier() -> contextlib.AbstractContextManager[bool | None]:
    """Hold around a call from Python that must run one tier throughout: the install waits for it (the
    Python phase only; a no-op once the compiled kernels are in place)."""
    return contextlib.nullcontext() if _ready else _SWITCH


@contextlib.contextmanager
def kernel_call() -> Iterator[bool]:
    """Around one kernel call from Python step by step (sim.loopstate, sim.dynamics): waits for the compiled
    kernels unless this caller flies the Python phase (python_phase_wanted), holds one_tier() for the call and
    yields whether it runs compiled; after a Python-phase call, with the switch free again, python_phase_ran."""
    if _ready:
        yield True
        return
    if not python_phase_wanted():
        load()
    t0 = time.perf_counter()
    with one_tier():
        compiled = _ready
        yield compiled
    if not compiled:
        python_phase_ran(time.perf_counter() - t0)  # may sleep: the loader needs the GIL


def allow_python_phase(allowed: bool = True) -> None:
    """Let this process's main thread fly the Python phase (the rule above PYTHON_SHARE): for a command
    that runs flat out and has nothing to show before it ends (`boxfish run`). Off by default."""
    global _python_phase_allowed
    _python_phase_allowed = allowed


def python_phase_wanted() -> bool:
    """Whether the caller should fly its next kernel call as Python; if not, it calls `load()`."""
    return _python_phase_allowed and threading.current_thread() is threading.main_thread()


def python_phase_ran(seconds: float) -> None:
    """The caller ran kernels as Python for `seconds`: pause it (the GIL free for the loader) so that it
    takes PYTHON_SHARE of the wall time, while a load is under way."""
    global _phase_busy
    _phase_busy += seconds
    if _LOADING.locked() and not _ready:
        time.sleep(seconds * (1.0 / PYTHON_SHARE - 1.0))


def load() -> None:
    """Import numba, build and load every kernel, install them (module docstring); blocks until done."""
    global _built, _ready, _ready_at
    if _ready:
        return
    with _LOADING:
        if _ready:
            return
        t0 = time.perf_counter()
        while True:
            with _REGISTRY:
                todo = [k for k in _KERNELS if k.dispatcher is None]
                if not todo:
                    _built = True
                    break
            loaded = _build(todo)
            log.debug("%d kernels built, %d overloads loaded from the cache", len(todo), loaded)
        order = _install_order(list(_KERNELS))
        with _SWITCH:
            for k in order:  # callees first
                for name in k.names:
                    k.namespace[name] = k.dispatcher
            _ready, _ready_at = True, time.perf_counter()
        log.debug("compiled kernels installed after %.2f s", _ready_at - t0)


def start_background_load() -> None:
    """`load()` in a daemon thread, once per process (a no-op when the kernels are in place)."""
    global _started
    if _started:
        return
    with _REGISTRY:
        start, _started = not (_started or _ready), True
    if start:
        threading.Thread(target=_load_in_background, name="numba-loader", daemon=True).start()


def uninstall() -> None:
    """Put the Python functions back, callers first (tests fly the Python phase in a process whose kernels
    are loaded; `load()` installs the dispatchers again)."""
    global _ready, _ready_at
    with _LOADING, _SWITCH:
        for k in reversed(_install_order(list(_KERNELS))):
            for name in k.names:
                k.namespace[name] = k.py
        _ready, _ready_at = False, None


def _load_in_background() -> None:
    # Two threads want the GIL now, and each gives it up for every file read, C call or wait: at the default
    # 5 ms switch interval each such release costs the releasing thread up to 5 ms to get it back (a
    # real-time vehicle's tick, its publish and its sleep fell from 50 Hz to 40). 0.5 ms while loading.
    interval = sys.getswitchinterval()
    sys.setswitchinterval(min(interval, SWITCH_INTERVAL_S))
    try:
        load()
    except Exception:  # the Python phase goes on (same numbers); a blocking load() will raise it again
        log.warning("loading the compiled kernels failed; the kernels run as Python", exc_info=True)
    finally:
        sys.setswitchinterval(interval)


def _build(todo: list[_Kernel]) -> int:
    """Dispatchers for `todo`, and their machine code from the cache; returns the overloads loaded."""
    import numba

    for k in todo:
        k.names = tuple(n for n, v in k.namespace.items() if v is k.py and n not in k.taken)
        k.dispatcher = numba.njit(**k.options)(k.py)
    # only what the Python-phase callers named (want): ~15 ms each, on the GIL; any other kernel loads from
    # the cache at its first call
    return sum(_preload(k.dispatcher) for k in todo
               if k.dispatcher is not None and k.options.get("cache") and k.py in _WANTED)


def _preload(disp: Dispatcher[FunctionType]) -> int:
    """Load every signature numba's cache index lists for this function's current code. Only a cache
    hit is wanted here (its callees are still Python): an entry that fails to load is left to the first call.
    """
    try:  # numba internals (0.6x), looked up by name: the index of cached signatures
        cache = getattr(disp, "_cache")  # noqa: B009
        index = cache._cache_file._load_index()
        codegen = getattr(disp, "targetctx").codegen()  # noqa: B009
        sigs = [key[0] for key in index if key[1:] == cache._index_key(key[0], codegen)[1:]]
    except Exception:  # another numba: nothing preloaded, the first call loads from the cache itself
        log.debug("no cache index for %r", disp, exc_info=True)
        return 0
    n = 0
    for sig in sigs:
        try:
            disp.compile(sig)
            n += 1
        except Exception:  # listed but unreadable: typing it here fails on its Python callees
            log.debug("cached %r%s not loaded", disp, sig, exc_info=True)
    return n


def names_used(code: CodeType) -> set[str]:
    """The global names a function's code (and the code nested in it) looks up."""
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, CodeType):
            names |= names_used(const)
    return names


def _install_order(ks: list[_Kernel]) -> list[_Kernel]:
    """Every kernel after the kernels it may call (a name it uses that one of them is installed as)."""
    by_name: dict[str, list[_Kernel]] = {}
    for k in ks:
        for name in k.names:
            by_name.setdefault(name, []).append(k)
    order: list[_Kernel] = []
    seen: set[int] = set()

    def visit(k: _Kernel) -> None:
        if id(k) in seen:
            return
        seen.add(id(k))  # before its callees: a cycle (only a recursive kernel) ends here
        for name in sorted(names_used(k.py.__code__)):
            for callee in by_name.get(name, ()):
                if callee is not k:
                    visit(callee)
        order.append(k)

    for k in ks:
        visit(k)
    return order


def _after_fork_in_child() -> None:
    """A forked child has no loader thread: fresh locks, and it may start its own."""
    global _REGISTRY, _LOADING, _SWITCH, _started
    _REGISTRY, _LOADING, _SWITCH = threading.Lock(), threading.Lock(), threading.Lock()
    _started = _ready


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)
