"""How lingonav compiles its numba kernels, and which threading layer they run on.

**Compilation.** Every kernel is compiled on first use and kept in numba's on-disk cache
(``cache=True``: next to the module in ``__pycache__``, or under ``NUMBA_CACHE_DIR``), so only
the first run on a fresh install pays for it, and only for the kernels the task uses (a module
import compiles nothing). ``benchmarks/cold_start_bench.py`` measures that first run. Where the
time went, and the two decorators that avoid it:

* :func:`kernel` -- an entry point called from Python: ``numba.njit(cache=True,
  no_cfunc_wrapper=True)``. The C-callable wrapper that numba builds by default only serves
  passing the function as a first-class value to other compiled code, which lingonav never does.
* :func:`helper` -- a function called only from other compiled code:
  ``numba.extending.register_jitable`` without the Python and C wrappers. A plain
  ``@njit`` helper is compiled once per *type signature of the call*, and numba types a constant
  argument as a literal (``Literal[int](0)``) and an argument still being inferred by its first
  assignment, so one call site can compile the helper two or three times (the renderer's
  ``_write_pixel`` and ``_draw_box_run``: three times each, about 40 % of PointNav's cold
  start in ``cold_start_bench``'s baseline). An overload is typed with plain types first, so
  it compiles once per process. It is embedded in (and cached with) the kernels that call it;
  called from Python it runs as plain Python. ``inline="always"`` is the other way to avoid the
  repeat, but it types and lowers the body again at every call site, and LLVM inlines small
  helpers anyway; keep it only where it measurably speeds the kernel up (GraphSim's candidate
  ordering does).

Explicit signatures (``njit("void(...)")``) would also pin one specialisation, but numba
compiles them eagerly when the module is imported, so every task would pay for every kernel;
the simulators normalise their arrays' dtypes instead, so each kernel sees one signature.

**Cold-start notice.** The first time a lingonav kernel is actually compiled in a process (numba
emits its ``numba:compile`` event only on a cache miss), one line goes to stderr: ``lingonav:
compiling kernels (first run only, ~N s)``, N from :func:`expect_compile` (set by the code that
knows what it is about to run, e.g. :class:`~lingonav.sim.grid_sim.GridSim`) or
:data:`COMPILE_ESTIMATE_S`. Kernels that compile much later than the first step and for long
(the tilted-camera renderer: a first LOOK_UP) are registered with :func:`announce_compile` and
get a line of their own when they compile, even after the first notice. ``LINGONAV_JIT_NOTICE=0``
silences both.

**Threading layer.** numba's default layer on Linux is GNU OpenMP when TBB is missing, and a
child process forked after the parent ran a parallel kernel dies on its first parallel kernel
(``Terminating: fork() called from a process already using GNU OpenMP``), which breaks
Gymnasium's ``AsyncVectorEnv`` (fork is its default context on Linux) and SB3's
``SubprocVecEnv(start_method="fork")``. :mod:`lingonav` therefore selects numba's
``"forksafe"`` layer unless ``NUMBA_THREADING_LAYER`` is set: TBB when it is installed (``pip
install tbb``; fork- and thread-safe), else numba's ``workqueue``. Caveat of ``workqueue``: it
is not thread-safe -- two Python threads launching parallel kernels at the same time abort the
process -- so code that renders from several threads should hold :func:`parallel_guard`, install
TBB, or choose ``NUMBA_THREADING_LAYER=omp`` (and give up fork). See :func:`threading_layer_policy`.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

import numba
import numba.extending  # register_jitable (imported here so `numba.extending` is always loaded)
from numba.core import event as _event

F = TypeVar("F", bound=Callable[..., Any])

#: The layer lingonav asks numba for when ``NUMBA_THREADING_LAYER`` is not set by the user.
DEFAULT_THREADING_LAYER = "forksafe"

#: Seconds of first-run compilation announced when no caller said what to expect: a grid task's
#: first ``reset()`` + ``step()`` with RGB-D (``benchmarks/cold_start_bench.py``: 8.9 CPU s on the
#: 2-core machine; more wall time when it is shared).
COMPILE_ESTIMATE_S = 10.0

#: Environment variable that turns the cold-start notice off (``0``, ``false``, ``no``, ``off``).
NOTICE_ENV = "LINGONAV_JIT_NOTICE"

_PREFIX = "lingonav."


# --------------------------------------------------------------------------------------------
# Decorators
# --------------------------------------------------------------------------------------------
def kernel(func: F | None = None, /, **options: Any) -> Any:
    """``numba.njit(cache=True, no_cfunc_wrapper=True, **options)`` for a function called from
    Python (see the module docstring). Usable bare (``@kernel``) or with options
    (``@kernel(nogil=True)``)."""
    opts = {"cache": True, "no_cfunc_wrapper": True, **options}
    if func is not None:
        return numba.njit(**opts)(func)
    return numba.njit(**opts)


def helper(func: F | None = None, /, **options: Any) -> Any:
    """A function called only from compiled code: ``numba.extending.register_jitable`` without
    the Python and C wrappers (see the module docstring). Returns the Python function itself,
    so a call from Python runs it uncompiled. Usable bare or with numba options."""
    opts = {"no_cpython_wrapper": True, "no_cfunc_wrapper": True, **options}

    def wrap(fn: F) -> F:
        numba.extending.register_jitable(**opts)(fn)
        return fn

    return wrap(func) if func is not None else wrap


# --------------------------------------------------------------------------------------------
# Cold-start notice
# --------------------------------------------------------------------------------------------
class _ColdCompileNotice(_event.Listener):
    """Prints the one-line notice at the first compilation of a lingonav function, and a line of
    its own at the first compilation of each group registered with :func:`announce_compile`."""

    def __init__(self) -> None:
        self.printed = False
        self.estimate_s: float | None = None
        self.groups: dict[tuple[str, str], tuple[str, float]] = {}  # (module, qualname) -> (what, seconds)
        self.groups_printed: set[str] = set()
        self._lock = threading.Lock()

    def on_start(self, ev: Any) -> None:
        dispatcher = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
        func = getattr(dispatcher, "py_func", None)
        module = getattr(func, "__module__", "") or ""
        if not module.startswith(_PREFIX):
            return
        group = self.groups.get((module, getattr(func, "__qualname__", "")))
        with self._lock:
            if group is not None:
                if group[0] in self.groups_printed:
                    return
                self.groups_printed.add(group[0])
            elif self.printed:
                return
            self.printed = True  # (a group's line says all the first notice would)
        if notice_enabled():
            if group is not None:
                line = f"lingonav: compiling {group[0]} (first use only, ~{group[1]:.0f} s)"
            else:
                n = self.estimate_s if self.estimate_s is not None else COMPILE_ESTIMATE_S
                line = f"lingonav: compiling kernels (first run only, ~{n:.0f} s)"
            print(line, file=sys.stderr, flush=True)

    def on_end(self, ev: Any) -> None:
        pass


_NOTICE = _ColdCompileNotice()
_event.register("numba:compile", _NOTICE)


def notice_enabled() -> bool:
    """Whether the cold-start notice is printed (``LINGONAV_JIT_NOTICE`` not set to 0/false/no/off)."""
    return os.environ.get(NOTICE_ENV, "1").strip().lower() not in ("0", "false", "no", "off")


def expect_compile(seconds: float) -> None:
    """Say how many seconds of compilation the work about to start costs on a cold cache (the
    ``~N s`` of the notice; the largest figure given in the process wins, as its work compiles
    the union). Cheap: call it where the kernels are about to be needed."""
    prev = _NOTICE.estimate_s
    _NOTICE.estimate_s = float(seconds) if prev is None else max(prev, float(seconds))


def announce_compile(module: str, names: tuple[str, ...], what: str, seconds: float) -> None:
    """Give the kernels ``names`` of ``module`` (qualified names) a notice of their own when
    they compile (``lingonav: compiling <what> (first use only, ~<seconds> s)``), once per
    process for the group, whether or not the first notice was printed before."""
    for name in names:
        _NOTICE.groups[(module, name)] = (what, float(seconds))


def notice_printed() -> bool:
    """Whether this process has printed the cold-start notice (i.e. compiled a lingonav kernel)."""
    return _NOTICE.printed


# --------------------------------------------------------------------------------------------
# Threading layer
# --------------------------------------------------------------------------------------------
def _threads_launched() -> bool:
    try:
        from numba.np.ufunc import parallel
    except ImportError:  # pragma: no cover - numba without the parallel backend
        return False
    return bool(getattr(parallel, "_is_initialized", False))


def _user_chose_layer() -> bool:
    import lingonav

    return bool(getattr(lingonav, "_NUMBA_LAYER_FROM_USER", "NUMBA_THREADING_LAYER" in os.environ))


def configure_threading() -> str:
    """Apply lingonav's threading-layer policy (module docstring) and return the layer setting
    in force: the user's ``NUMBA_THREADING_LAYER`` if set, else :data:`DEFAULT_THREADING_LAYER`.

    :mod:`lingonav` sets the environment variable before numba is imported; this also covers a
    process that imported numba first. It changes nothing once numba has started its threads
    (the layer is fixed then) and returns what numba has.
    """
    if _user_chose_layer():
        return str(numba.config.THREADING_LAYER)
    os.environ.setdefault("NUMBA_THREADING_LAYER", DEFAULT_THREADING_LAYER)
    if not _threads_launched() and str(numba.config.THREADING_LAYER) == "default":
        numba.config.THREADING_LAYER = DEFAULT_THREADING_LAYER
    return str(numba.config.THREADING_LAYER)


def threading_layer_policy() -> dict[str, Any]:
    """What was asked for and what runs: ``{"requested": ..., "from_user": bool, "active": layer
    or None}`` (``active`` is ``None`` until the first parallel kernel starts numba's threads)."""
    active: str | None
    try:
        active = numba.threading_layer() if _threads_launched() else None
    except ValueError:
        active = None
    return {"requested": str(numba.config.THREADING_LAYER), "from_user": _user_chose_layer(), "active": active}


_PARALLEL_LOCK = threading.Lock()


@contextlib.contextmanager
def parallel_guard() -> Iterator[None]:
    """Hold around a call of a ``parallel=True`` kernel that other Python threads may make at
    the same time: serialises the calls under ``workqueue`` (not thread-safe), a no-op otherwise."""
    layer = threading_layer_policy()["active"] or str(numba.config.THREADING_LAYER)
    if layer in ("workqueue", "forksafe"):
        with _PARALLEL_LOCK:
            yield
    else:
        yield


configure_threading()
