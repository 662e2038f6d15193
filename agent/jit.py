"""Optional compilation of the firmware's array kernels: numba if it is installed, else Python.

Rules:
1. A kernel is written once, in the subset of Python that numba compiles (loops over
   NumPy arrays, scalars, tuples), and decorated with `kernel`. With numba it runs
   compiled (`njit`, cached on disk next to the module, so the compile is paid once per
   machine); without it the same function runs as Python, slower, with the same results.
2. `error_model="numpy"`: a float division by zero gives inf or NaN, as NumPy's float32
   scalars do, never ZeroDivisionError; the guards of agent/factor_graph.py rule 5 catch them.
3. No fastmath: every operation is the IEEE single-precision one, in the order written,
   so compiled and interpreted kernels give the same bits (tests/test_graph_arrays.py).
4. numba's own NUMBA_DISABLE_JIT=1 runs the kernels as Python with numba installed (to
   compare the two forms; tests/test_graph_arrays.py does); on a robot without numba that
   is what happens anyway.
5. The cache is numba's, in __pycache__ beside this package's modules, keyed by the source
   and the CPU: like a .pyc it is a build artefact, not firmware state.
"""

from __future__ import annotations

from collections.abc import Callable
from types import ModuleType
from typing import TypeVar

F = TypeVar("F", bound=Callable)

_numba: ModuleType | None
try:  # numba is optional: the robot side installs slim (deploy/ros2/requirements-robot.txt)
    import numba as _numba
except ImportError:
    _numba = None

COMPILED: bool = _numba is not None and not getattr(_numba.config, "DISABLE_JIT", False)
"""Whether the kernels run compiled (numba) or as Python."""


def kernel(fn: F) -> F:
    """`fn` compiled by numba (rule 1), or `fn` itself when numba is absent."""
    if _numba is None:
        return fn
    return _numba.njit(cache=True, error_model="numpy", nogil=True)(fn)
