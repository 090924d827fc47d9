"""Real Fourier series over one cycle: evaluation with phase derivatives, shifts, penalised fits.

Coefficients are stored `[a0, a1, b1, ..., aK, bK]` for
f(phase) = a0 + sum_k a_k cos(2 pi k phase) + b_k sin(2 pi k phase), phase in cycles; the last
axis of a coefficient array may hold several curves at once: shape (2K+1, ...).
"""

from __future__ import annotations

import numpy as np


def n_harmonics(coefficients: np.ndarray) -> int:
    """K of a (2K+1, ...) coefficient array."""
    return (coefficients.shape[0] - 1) // 2


def harmonic_orders(k: int) -> np.ndarray:
    """(2K+1,) order of each coefficient: 0, 1, 1, 2, 2, ..."""
    return np.concatenate([[0], np.repeat(np.arange(1, k + 1), 2)])


def basis(phase: np.ndarray, k: int, derivative: int = 0) -> np.ndarray:
    """(..., 2K+1) basis functions (or their `derivative`-th phase derivative) at `phase`."""
    phase = np.asarray(phase, dtype=float)
    order = np.arange(1, k + 1)
    arg = 2 * np.pi * phase[..., None] * order
    omega = 2 * np.pi * order
    out = np.empty((*phase.shape, 2 * k + 1))
    out[..., 0] = 1.0 if derivative == 0 else 0.0
    # d^n/dphase^n cos = omega^n cos(arg + n pi/2); sin likewise.
    shift = derivative * np.pi / 2
    out[..., 1::2] = omega**derivative * np.cos(arg + shift)
    out[..., 2::2] = omega**derivative * np.sin(arg + shift)
    return out


def evaluate(coefficients: np.ndarray, phase: np.ndarray, derivative: int = 0) -> np.ndarray:
    """Value (or phase derivative) of the series at `phase`: shape phase.shape + curves."""
    return np.tensordot(basis(phase, n_harmonics(coefficients), derivative), coefficients, 1)


def resize(coefficients: np.ndarray, k: int) -> np.ndarray:
    """The same series with K harmonics (zero-padded or truncated)."""
    out = np.zeros((2 * k + 1, *coefficients.shape[1:]))
    n = min(coefficients.shape[0], out.shape[0])
    out[:n] = coefficients[:n]
    return out


def shift(coefficients: np.ndarray, tau: float | np.ndarray) -> np.ndarray:
    """Coefficients of g(phase) = f(phase + tau), tau in cycles (scalar or per curve)."""
    k = n_harmonics(coefficients)
    angle = 2 * np.pi * np.arange(1, k + 1)[:, None] * np.asarray(tau, float).reshape(1, -1)
    a = coefficients[1::2].reshape(k, -1)
    b = coefficients[2::2].reshape(k, -1)
    out = coefficients.reshape(2 * k + 1, -1).copy()
    out[1::2] = a * np.cos(angle) + b * np.sin(angle)
    out[2::2] = b * np.cos(angle) - a * np.sin(angle)
    return out.reshape(coefficients.shape)


def fit(phase: np.ndarray, values: np.ndarray, k: int, weights: np.ndarray | None = None,
        smoothing: float = 0.0, fixed_mean: float | None = None) -> np.ndarray:
    """Weighted least-squares series through `values` (N, ...) at `phase` (N,).

    Minimises sum_i w_i (f(phase_i) - values_i)² + smoothing * sum_k (2 pi k)^4 (a_k² + b_k²),
    a curvature penalty that makes the fit smooth where the weights are small or zero.
    `fixed_mean` pins a0 (e.g. a coordinate whose mean is a gauge choice).
    """
    design = basis(phase, k)
    w = np.ones(len(phase)) if weights is None else np.asarray(weights, float)
    penalty = smoothing * (2 * np.pi * harmonic_orders(k)) ** 4
    flat = values.reshape(len(phase), -1)
    lhs = design.T @ (w[:, None] * design) + np.diag(penalty)
    rhs = design.T @ (w[:, None] * flat)
    if fixed_mean is not None:
        rhs = rhs[1:] - lhs[1:, :1] * fixed_mean
        solution = np.vstack([np.full((1, flat.shape[1]), fixed_mean),
                              np.linalg.solve(lhs[1:, 1:], rhs)])
    else:
        solution = np.linalg.solve(lhs + 1e-12 * np.eye(len(lhs)), rhs)
    return solution.reshape((2 * k + 1, *values.shape[1:]))
