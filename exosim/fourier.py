"""Real Fourier series over one cycle: evaluation with phase derivatives, resizing and shifts.

Coefficients are stored `[a0, a1, b1, ..., aK, bK]` for
f(phase) = a0 + sum_k a_k cos(2 pi k phase) + b_k sin(2 pi k phase), phase in cycles; the last
axis of a coefficient array may hold several curves at once: shape (2K+1, ...).
"""

from __future__ import annotations

import numpy as np


def n_harmonics(coefficients: np.ndarray) -> int:
    """K of a (2K+1, ...) coefficient array."""
    return (coefficients.shape[0] - 1) // 2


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
