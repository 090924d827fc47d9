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


def evaluate_with_derivatives(coefficients: np.ndarray, phase: np.ndarray,
                              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The curve and its first and second phase derivatives at `phase` (T,), each (T, ...)."""
    index, t = _knots(np.atleast_1d(phase), len(coefficients))
    near = coefficients[index]
    return tuple(np.einsum("tk,tk...->t...", _weights(t, order) * float(len(coefficients))
                           ** order, near) for order in range(3))


def basis_weights(phase: np.ndarray, n: int, derivative: int = 0,
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The 4 non-zero basis functions at each `phase` (T,): knot indices (T, 4) and weights."""
    index, t = _knots(phase, n)
    return index, _weights(t, derivative) * float(n) ** derivative


def _knots(phase: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices (T, 4) of the knots whose basis functions are non-zero at `phase` (T,), and the
    position (T,) in [0, 1) within the knot interval."""
    u = np.mod(np.asarray(phase, float), 1.0) * n
    i = np.floor(u).astype(int)
    return (i[:, None] + np.arange(-1, 3)) % n, u - i


def _weights(t: np.ndarray, derivative: int) -> np.ndarray:
    """(T, 4) the uniform cubic B-spline's pieces (or their derivatives in t) at `t` (T,)."""
    if derivative == 0:
        w = [(1 - t) ** 3 / 6, (3 * t**3 - 6 * t**2 + 4) / 6,
             (-3 * t**3 + 3 * t**2 + 3 * t + 1) / 6, t**3 / 6]
    elif derivative == 1:
        w = [-((1 - t) ** 2) / 2, (3 * t**2 - 4 * t) / 2, (-3 * t**2 + 2 * t + 1) / 2, t**2 / 2]
    elif derivative == 2:
        w = [1 - t, 3 * t - 2, 1 - 3 * t, t]
    else:
        raise ValueError(f"derivative = {derivative!r}; allowed: 0, 1, 2")
    return np.stack(w, -1)
