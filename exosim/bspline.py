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
    n = len(coefficients)
    u = np.mod(np.asarray(phase, float), 1.0) * n
    i = np.floor(u).astype(int)
    t = u - i
    if derivative == 0:
        weights = [(1 - t) ** 3 / 6, (3 * t**3 - 6 * t**2 + 4) / 6,
                   (-3 * t**3 + 3 * t**2 + 3 * t + 1) / 6, t**3 / 6]
    elif derivative == 1:
        weights = [-((1 - t) ** 2) / 2, (3 * t**2 - 4 * t) / 2, (-3 * t**2 + 2 * t + 1) / 2,
                   t**2 / 2]
    elif derivative == 2:
        weights = [1 - t, 3 * t - 2, 1 - 3 * t, t]
    else:
        raise ValueError(f"derivative = {derivative!r}; allowed: 0, 1, 2")
    scale = float(n) ** derivative
    out = np.zeros((len(u), *coefficients.shape[1:]))
    extra = (slice(None),) + (None,) * (coefficients.ndim - 1)
    for offset, w in zip((-1, 0, 1, 2), weights, strict=True):
        out += (scale * w)[extra] * coefficients[(i + offset) % n]
    return out
