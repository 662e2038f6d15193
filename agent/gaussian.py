"""Isotropic 2D Gaussians in information form, float32: the only number type GBP needs here.

Robots know a global heading, so only translation is estimated and every covariance is
sigma^2 * I. A Gaussian is then three float32 numbers (eta_x, eta_y, lam) with lam = 1/sigma^2
and eta = lam * mu. We keep them as numpy float32 arrays of shape (3,) so that products of
Gaussians are plain sums and every operation rounds to float32 exactly as a microcontroller
with a single-precision FPU would.
"""

from __future__ import annotations

import math

import numpy as np

F32 = np.float32
Gaussian = np.ndarray
"""shape (3,), dtype float32: (eta_x, eta_y, lam)."""

ZERO = np.zeros(3, dtype=F32)
ZERO.setflags(write=False)


def from_moments(mean_x: float, mean_y: float, sigma: float) -> Gaussian:
    lam = F32(1.0) / (F32(sigma) * F32(sigma))
    return np.array([lam * F32(mean_x), lam * F32(mean_y), lam], dtype=F32)


def from_info(eta_x: float, eta_y: float, lam: float) -> Gaussian:
    return np.array([eta_x, eta_y, lam], dtype=F32)


def mean(g: Gaussian) -> tuple[float, float]:
    """mu = eta / lam, as Python floats (exact copies of the float32 results)."""
    m = g[:2] / g[2]
    return float(m[0]), float(m[1])


def sigma(g: Gaussian) -> float:
    return float(F32(1.0) / np.sqrt(g[2]))


def is_usable(g: Gaussian, epsilon: float, reference_lam: float = 0.0, relative: float = 0.0) -> bool:
    """The guard of DESIGN.md section 3: finite, and precision above epsilon.

    `reference_lam` and `relative` reject belief-minus-message results whose precision is
    below float32 rounding of the belief they came from: those are noise, not information.
    """
    ex, ey, lam = g.tolist()
    # lam > epsilon is False for NaN; the eta checks catch inf/NaN information vectors.
    return lam > epsilon and lam > relative * reference_lam and lam != math.inf \
        and math.isfinite(ex) and math.isfinite(ey)
