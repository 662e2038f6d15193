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
   and the CPU: like a .pyc it is a build artefact, not firmware state. numba keys each
   kernel by its own module only, and a kernel that calls another module's (tick_kernels ->
   draws, exchange_kernels -> graph_kernels -> robust) holds its own compiled copy of the
   callee; so the cache also carries a digest of every kernel module's source
   (KERNEL_DIGEST_FILE), and a process's first kernel removes the kernels' cached forms
   when it differs (a `git pull` that changed a callee alone, an edit in place), before any
   is loaded (docs/decisions.md#d118).
6. A `native` is a primitive kernels call that numba cannot compile from Python (a call
   through a C function pointer, agent/draws.py): its Python form runs interpreted, and
   `compile_kernels` swaps in the compiled form its factory builds (numba imported there
   only), before any kernel that calls it compiles.
7. A kernel passes another kernel a constant as `np.int64(c)` or `np.bool_(c)`, not bare:
   numba types a bare constant as its literal value (`Literal[int](6)`) and compiles the
   callee once more for every distinct value passed. The value, and every bit, is the same.
8. A kernel makes no view or reshape of an array: numba compiles those with their error
   messages' string formatting, in every process that compiles (about 2 s of a first
   compile). The caller passes the views NumPy makes (a response's u32 words and their
   float32 view, agent/exchange_kernels.py rule 1); a scalar's bit view
   (`np.float32(x).view(np.uint32)`) compiles without a message (tests/test_warm.py,
   docs/decisions.md#d119).
9. A kernel is compiled without numba's C-callable wrapper (`no_cfunc_wrapper`), which only
   a first-class function needs (one jitted function passed to another as a value): no kernel
   is used so (a native is called through its own pointer, rule 6), and the wrapper costs
   about a tenth of a first compile's CPU (docs/decisions.md#d121).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import pickle
import sys
import tempfile
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable)

AVAILABLE: bool = importlib.util.find_spec("numba") is not None
"""Whether numba is installed (found, not imported)."""
_KERNELS: list[Callable] = []
_NATIVES: list[tuple[Callable, Callable[[], Callable]]] = []
_compiled = False
_cache_checked = False
_NJIT_OPTIONS: dict[str, Any] = {"cache": True, "error_model": "numpy", "nogil": True, "no_cfunc_wrapper": True}
"""numba's options for every kernel (rules 2, 3, 5, 9); no_cfunc_wrapper is one numba's stubs omit."""
KERNEL_DIGEST_FILE = "dsa-kernels.sha256"
"""Beside numba's cache files: the digest of the kernel modules' sources they were compiled from (rule 5)."""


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
    global _cache_checked
    import numba

    compiled = numba.njit(**_NJIT_OPTIONS)(fn)
    if not _cache_checked:  # the first kernel made: before any is loaded from the cache (rule 5)
        _cache_checked = True
        if not getattr(numba.config, "DISABLE_JIT", False):
            _drop_stale_cache(compiled)
    return compiled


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


def _kernel_modules() -> list[tuple[str, bytes]]:
    """(file name, source) of every module of this package that defines kernels, imported yet or not."""
    here = os.path.dirname(os.path.abspath(__file__))
    out = []
    for name in sorted(os.listdir(here)):
        if name.endswith(".py"):
            with open(os.path.join(here, name), "rb") as f:
                src = f.read()
            if b"\n@kernel" in src or b"\n@native" in src:
                out.append((name, src))
    return out


def kernel_digest() -> str:
    """The digest of the kernel modules' sources (rule 5)."""
    return _digest(_kernel_modules())


def _digest(modules: list[tuple[str, bytes]]) -> str:
    h = hashlib.sha256()
    for name, src in modules:
        h.update(name.encode() + b"\0" + src + b"\0")
    return h.hexdigest()


def _drop_stale_cache(dispatcher: Callable) -> None:
    """Remove this package's cached kernels when they were compiled from other sources (rule 5);
    numba's cache layout is private: one it does not recognise is left alone."""
    try:
        path = dispatcher._cache._cache_path  # type: ignore[attr-defined]
    except AttributeError:
        return
    stamp = os.path.join(path, KERNEL_DIGEST_FILE)
    modules = _kernel_modules()
    digest = _digest(modules)
    try:
        with open(stamp) as f:
            if f.read().strip() == digest:
                return
    except OSError:
        pass
    try:
        names = os.listdir(path)
    except OSError:
        names = []  # no cache yet: numba makes the directory when it writes
    stems = tuple(name[:-3] + "." for name, _ in modules)  # numba's files: <module>.<kernel>-<line>.<python>...
    for n in names:
        if n.endswith((".nbi", ".nbc")) and n.startswith(stems):
            try:
                os.remove(os.path.join(path, n))
            except OSError:
                pass  # another process removed it first
    try:  # written whole or not at all
        os.makedirs(path, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path, prefix=KERNEL_DIGEST_FILE)
        with os.fdopen(fd, "w") as f:
            f.write(digest + "\n")
        os.replace(tmp, stamp)
    except OSError:
        pass  # a read-only cache directory: numba does not cache there either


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
