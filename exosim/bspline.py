"""Uniform periodic cubic B-splines over one cycle: C2 curves with analytic phase derivatives.

A curve through N equally spaced knot values y_i at phase i/N (cycles) is
f(phase) = sum_j c_j B(N phase - j), B the cubic B-spline; the coefficients c solve the circulant
system (c_{i-1} + 4 c_i + c_{i+1}) / 6 = y_i.
"""

from __future__ import annotations

import numpy as np


def interpolate(values: np.ndarray) -> np.ndarray:
    """B-spline coefficients (N, ...) of the periodic C2 curve through `values` (N, ...)."""
    n = len(values)
    eigen = (4 + 2 * np.cos(2 * np.pi * np.arange(n) / n)) / 6
    spectrum = np.fft.fft(values, axis=0) / eigen.reshape((n,) + (1,) * (values.ndim - 1))
    return np.fft.ifft(spectrum, axis=0).real


def evaluate(coefficients: np.ndarray, phase: np.ndarray, derivative: int = 0) -> np.ndarray:
    """Curve (or its `derivative`-th phase derivative, 0-2) at `phase` (T,): shape (T, ...)."""
    index, weights = basis_weights(np.atleast_1d(phase), len(coefficients), derivative)
    return np.einsum("tk,tk...->t...", weights, coefficients[index])


def smooth(values: np.ndarray, penalty: float, order: int = 3) -> np.ndarray:
    """B-spline coefficients of a smoothed periodic curve through `values` (N, ...).

    Minimises |A c - y|² + penalty |D c|², with A the knot-value map and D the periodic
    `order`-th difference of the coefficients (a P-spline; order 3 penalises the jerk of the
    curve, which keeps accelerations smooth where the values have kinks). Both operators are
    circulant, so the solution is exact in the Fourier domain.
    """
    n = len(values)
    frequency = 2 * np.pi * np.arange(n) / n
    a_hat = (4 + 2 * np.cos(frequency)) / 6
    d_hat = (1 - np.exp(-1j * frequency)) ** order
    gain = a_hat / (a_hat**2 + penalty * np.abs(d_hat) ** 2)
    shape = (n,) + (1,) * (values.ndim - 1)
    return np.fft.ifft(np.fft.fft(values, axis=0) * gain.reshape(shape), axis=0).real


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
