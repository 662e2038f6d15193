"""Optional compilation of the firmware's array kernels: numba if it is installed, else Python.

Rules:
1. A kernel is written once, in the subset of Python that numba compiles (loops over
   NumPy arrays, scalars, tuples), and decorated with `kernel`. It runs as Python until
   `compile_kernels()` runs (the first GraphBatch of a process calls it, and so does
   agent/graph_arrays.warm, which the shells call before a run): then, if
   numba is installed, every kernel is replaced in its module by numba's compiled form
   (`njit`, cached on disk next to the module, so the compile is paid once per machine).
   Kernels call each other through their module's globals, so the compiled ones call the
   compiled ones. A process that never runs the firmware (the world of `dsa run`) never
   imports numba, which costs about 120 MiB of memory.
2. `error_model="numpy"`: a float division by zero gives inf or NaN, as NumPy's float32
   scalars do, never ZeroDivisionError; the guards of agent/graph_kernels.py (`_usable`) catch them.
3. No fastmath: every operation is the IEEE single-precision one, in the order written,
   so compiled and interpreted kernels give the same bits (tests/test_graph_arrays.py).
4. numba's own NUMBA_DISABLE_JIT=1 keeps the Python form with numba installed (to compare
   the two forms; tests/test_graph_arrays.py does); on a robot without numba that is what
   runs anyway, with the same results, slower.
5. The cache is numba's, in __pycache__ beside this package's modules, keyed by the source
   and the CPU: like a .pyc it is a build artefact, not firmware state. The key is the
   kernel's own module: a kernel that calls another module's (tick_kernels -> draws,
   exchange_kernels -> graph_kernels -> robust) keeps its compiled copy of the callee when
   only the callee's module changes. An install or a clean checkout compiles afresh; after
   editing a callee in place, delete agent/__pycache__.
6. A `native` is a primitive kernels call that numba cannot compile from Python (a call
   through a C function pointer, agent/draws.py): its Python form runs interpreted, and
   `compile_kernels` swaps in the compiled form its factory builds (numba imported there
   only), before any kernel that calls it compiles.
7. A kernel passes another kernel a constant as `np.int64(c)` or `np.bool_(c)`, not bare:
   numba types a bare constant as its literal value (`Literal[int](6)`) and compiles the
   callee once more for every distinct value passed. The value, and every bit, is the same.
"""

from __future__ import annotations

import importlib.util
import pickle
import sys
from collections.abc import Callable
from typing import TypeVar

F = TypeVar("F", bound=Callable)

AVAILABLE: bool = importlib.util.find_spec("numba") is not None
"""Whether numba is installed (found, not imported)."""
_KERNELS: list[Callable] = []
_NATIVES: list[tuple[Callable, Callable[[], Callable]]] = []
_compiled = False


def kernel(fn: F) -> F:
    """Register `fn` as a kernel (rule 1): the Python function until compile_kernels, its
    compiled form when defined after it."""
    _KERNELS.append(fn)
    return _njit(fn) if _compiled else fn


def native(factory: Callable[[], Callable]) -> Callable[[F], F]:
    """Register the decorated Python function as a native (rule 6): `factory()` builds its
    compiled form, called by compile_kernels only."""
    def register(fn: F) -> F:
        _NATIVES.append((fn, factory))
        return factory() if _compiled and compiled() else fn  # type: ignore[return-value]
    return register


def _njit(fn: F) -> F:
    import numba

    return numba.njit(cache=True, error_model="numpy", nogil=True)(fn)  # type: ignore[return-value]


def compile_kernels() -> bool:
    """Replace every registered kernel by its numba form, once per process (the compile
    itself happens at each kernel's first call, or loads from the cache). Whether the
    kernels are now compiled: False without numba or with NUMBA_DISABLE_JIT=1."""
    global _compiled
    if not AVAILABLE:
        return False
    if not _compiled:
        import numba

        if not getattr(numba.config, "DISABLE_JIT", False):  # interpreted kernels call the Python forms
            for fn, factory in _NATIVES:
                setattr(sys.modules[fn.__module__], fn.__name__, factory())
        for fn in _KERNELS:
            setattr(sys.modules[fn.__module__], fn.__name__, _njit(fn))
        _compiled = True
    return compiled()


def cache_cold(*kernels: Callable) -> bool:
    """Whether numba's cache (rule 5) holds no current compiled form of one of these compiled
    kernels, so a first compile is ahead (a shell may then compile on two cores at once). False
    when it cannot tell: kernels interpreted, or a numba whose cache reads otherwise."""
    if not compiled():
        return False
    try:
        return any(not k._cache._cache_file._load_index() for k in kernels)  # type: ignore[attr-defined]
    except (AttributeError, TypeError, ValueError, OSError, EOFError, pickle.UnpicklingError):
        return False  # numba's private cache layout: unknown is "not cold", the plain warm follows


def compiled() -> bool:
    """Whether the kernels run compiled in this process."""
    if not _compiled:
        return False
    import numba

    return not getattr(numba.config, "DISABLE_JIT", False)
