"""Strides: cutting a record at heel strikes and time-normalising it to 0-100 % of the gait cycle;
the runs of a stance mask (`true_runs`).

A stride runs from one heel strike of a leg to its next. Each stride is resampled onto `points`
equally spaced instants from 0 % (its heel-strike sample) to 100 % (the next heel-strike sample)
by linear interpolation between samples, so events are resolved to one sample period.
"""

from __future__ import annotations

import itertools

import numpy as np

DEFAULT_POINTS = 101  # 0, 1, ..., 100 % of the cycle


def true_runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and stop (exclusive) indices of the runs of True in a (T,) boolean mask (stance
    phases, double supports)."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], np.asarray(mask, dtype=int), [0]])))
    return edges[::2], edges[1::2]


def stride_windows(heel_strike_mask: np.ndarray) -> list[slice]:
    """The complete strides of a (T,) heel-strike mask (True at each heel-strike sample).

    Each slice runs from one heel-strike sample to the next, both included (neighbouring strides
    share their boundary sample). Partial strides before the first and after the last heel
    strike are dropped; fewer than two heel strikes give no stride.
    """
    mask = np.asarray(heel_strike_mask)
    if mask.ndim != 1:
        raise ValueError(f"heel_strike_mask has shape {mask.shape}; must be (T,)")
    strikes = np.flatnonzero(mask)
    return [slice(int(a), int(b) + 1) for a, b in itertools.pairwise(strikes)]


def normalise(values: np.ndarray, strides: list[slice],
              points: int = DEFAULT_POINTS) -> np.ndarray:
    """(n_strides, points, ...) each stride of `values` (T, ...) resampled over 0-100 % of it.

    Point p of a stride lies at the fraction p / (points - 1) of the way from its first to its
    last sample, linearly interpolated. A NaN sample makes the interpolated points beside it NaN.

    Raises:
        ValueError: for points < 2, or a stride of fewer than 2 samples or reaching past T.
    """
    data = np.asarray(values, dtype=float)
    if points < 2:
        raise ValueError(f"points = {points!r}; must be >= 2")
    out = np.empty((len(strides), points, *data.shape[1:]))
    trailing = (1,) * (data.ndim - 1)  # broadcast the weights over the trailing axes
    for k, stride in enumerate(strides):
        segment = data[stride]
        if len(segment) < 2 or stride.stop > len(data):
            raise ValueError(f"stride {k} = {stride} must span >= 2 of the {len(data)} samples")
        x = np.linspace(0.0, len(segment) - 1, points)
        left = np.minimum(x.astype(int), len(segment) - 2)
        weight = (x - left).reshape(-1, *trailing)
        out[k] = (1 - weight) * segment[left] + weight * segment[left + 1]
    return out


def mean_sd(normalised: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and sample SD (ddof 1) over strides of `normalise`'s output, each (points, ...).

    The SD of a single stride is NaN. Raises ValueError when there is no stride.
    """
    data = np.asarray(normalised, dtype=float)
    if len(data) == 0:
        raise ValueError("no complete stride to average")
    sd = data.std(axis=0, ddof=1) if len(data) > 1 else np.full(data.shape[1:], np.nan)
    return data.mean(axis=0), sd
