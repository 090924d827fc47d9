"""Uniform periodic cubic B-splines over one cycle: C2 curves with analytic phase derivatives.

With N equally spaced knots over the phase (cycles), f(phase) = sum_j c_j B(N phase - j), B the
uniform cubic B-spline and c the N coefficients; f is periodic and C2, its second derivative
piecewise linear.
"""

from __future__ import annotations

import numpy as np


def evaluate(coefficients: np.ndarray, phase: np.ndarray, derivative: int = 0) -> np.ndarray:
    """Curve (or its `derivative`-th phase derivative, 0-2) at `phase` (T,): shape (T, ...)."""
    index, weights = basis_weights(np.atleast_1d(phase), len(coefficients), derivative)
    return np.einsum("tk,tk...->t...", weights, coefficients[index])


def basis_weights(phase: np.ndarray, n: int, derivative: int = 0,
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The 4 non-zero basis functions at each `phase` (T,): knot indices (T, 4) and weights."""
    u = np.mod(np.asarray(phase, float), 1.0) * n
    i = np.floor(u).astype(int)
    t = u - i
    if derivative == 0:
        w = [(1 - t) ** 3 / 6, (3 * t**3 - 6 * t**2 + 4) / 6,
             (-3 * t**3 + 3 * t**2 + 3 * t + 1) / 6, t**3 / 6]
    elif derivative == 1:
        w = [-((1 - t) ** 2) / 2, (3 * t**2 - 4 * t) / 2, (-3 * t**2 + 2 * t + 1) / 2, t**2 / 2]
    elif derivative == 2:
        w = [1 - t, 3 * t - 2, 1 - 3 * t, t]
    else:
        raise ValueError(f"derivative = {derivative!r}; allowed: 0, 1, 2")
    index = (i[:, None] + np.arange(-1, 3)) % n
    return index, np.stack(w, -1) * float(n) ** derivative
