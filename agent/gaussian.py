"""Isotropic 2D Gaussians in information form, float32: the only number type GBP needs here.

Robots know a global heading, so only translation is estimated and every covariance is
sigma^2 * I. A Gaussian is then three float32 numbers (eta_x, eta_y, lam) with lam = 1/sigma^2
and eta = lam * mu. We keep them as a tuple of three numpy float32 *scalars*: every operation
rounds to float32 exactly as a microcontroller with a single-precision FPU would, and
scalar arithmetic costs a third of what the same operation on a (3,) array does (numpy's
per-call overhead dominates three-element arrays; docs/decisions.md#d01).
The results are the same bits: elementwise float32 +, -, *, / are IEEE operations either way.

Rule: every component is an np.float32, never a Python float. Mixing in a Python float
would still round to float32 (NumPy 2, NEP 50), but two Python floats would not; keeping
the type uniform keeps every operation in single precision by construction.
"""

from __future__ import annotations

import math

import numpy as np

F32 = np.float32
Gaussian = tuple
"""(eta_x, eta_y, lam), three np.float32 scalars."""

ONE32 = F32(1.0)
"""ONE32 * x is np.float32(x) for a Python float x, four times faster: NumPy 2 casts a Python
scalar to the other operand's type before the operation (NEP 50), and * 1 is exact."""
ZERO32 = F32(0.0)
ZERO: Gaussian = (ZERO32, ZERO32, ZERO32)


def from_moments(mean_x: float, mean_y: float, sigma: float) -> Gaussian:
    s = F32(sigma)
    lam = F32(1.0) / (s * s)
    return (lam * F32(mean_x), lam * F32(mean_y), lam)


def from_info(eta_x: float, eta_y: float, lam: float) -> Gaussian:
    return (F32(eta_x), F32(eta_y), F32(lam))


def as_array(g: Gaussian) -> np.ndarray:
    """The Gaussian as a (3,) float32 array, for tests and tools."""
    return np.array(g, dtype=F32)


def mean(g: Gaussian) -> tuple[float, float]:
    """mu = eta / lam, as Python floats (exact copies of the float32 results)."""
    lam = g[2]
    return float(g[0] / lam), float(g[1] / lam)


def sqrt32(x: np.float32) -> np.float32:
    """The float32 square root of a float32, the same bits as np.sqrt(x) without a ufunc call
    (a few thousand machine instructions on a scalar): the square root in double precision,
    rounded once to float32. That is the correctly rounded float32 result, as IEEE sqrtf
    gives it, because rounding twice is harmless for sqrt when 53 >= 2 * 24 + 2 bits
    (Figueroa, "When is double rounding innocuous?", 1995). NaN for x < 0, like np.sqrt."""
    v = float(x)
    return ONE32 * math.sqrt(v) if v >= 0.0 else F32(math.nan)


def sigma(g: Gaussian) -> float:
    return float(ONE32 / sqrt32(g[2]))


def add(a: Gaussian, b: Gaussian) -> Gaussian:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def sub(a: Gaussian, b: Gaussian) -> Gaussian:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def is_usable(g: Gaussian, epsilon: float, reference_lam: float = 0.0, relative: float = 0.0) -> bool:
    """The guard of docs/design.md section 3: finite, and precision above epsilon.

    `reference_lam` and `relative` reject belief-minus-message results whose precision is
    below float32 rounding of the belief they came from: those are noise, not information.
    The comparisons are made on Python floats: a float32 compared with a Python float would
    round the threshold to float32 first (NEP 50) and move the guard.
    """
    lam = float(g[2])
    # lam > epsilon is False for NaN; the eta checks catch inf/NaN information vectors.
    return lam > epsilon and lam > relative * reference_lam and lam != math.inf \
        and math.isfinite(g[0]) and math.isfinite(g[1])
