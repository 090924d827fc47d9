"""Recordings, the input windows cut from them, the train/validation split and subject folds.

A window is the last `window` samples of the six kinematic channels (`controllers.weights.CHANNELS`:
angle, velocity, acceleration of the left and right hip) ending at sample t; its target is the hip
flexion moment at t. One network serves both legs: every sample gives a left-leg window (the input
as recorded, target = left moment) and a right-leg window (the input mirrored by swapping the left
and right channels, `controllers.weights.MIRROR`, target = right moment). The study estimates one
moment per leg with the same kinematic inputs; mirroring doubles the data and makes the estimate
symmetric by construction, and the controller applies the same mirroring to run one network for
both legs.

Windows are index arrays (recording sample at the window's end, leg), never materialised as a
whole: a (n, window, 6) array of every window of a 20-subject dataset would take gigabytes.
`WindowSet.batch` gathers a batch with one fancy index.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.weights import CHANNELS, MIRROR, BodyRange

LEFT, RIGHT = 0, 1
"""Leg codes in `WindowSet.leg`; also the column of `Recording.moment_nm_per_kg`."""


@dataclass(frozen=True)
class Recording:
    """One subject walking one trial, sampled at `rate_hz`.

    Attributes:
        subject_id: who walked.
        mass_kg: body mass, kg.
        height_m: standing height, m.
        speed_m_s: (T,) belt speed per sample, m/s.
        kinematics: (T, 6) float32 encoder-derived channels in `CHANNELS` order: hip angle
            (left, right) rad, angular velocity rad/s, angular acceleration rad/s².
        moment_nm_per_kg: (T, 2) float32 true hip flexion moment (left, right), Nm/kg, flexor +.
        rate_hz: sample rate, Hz.
    """

    subject_id: str
    mass_kg: float
    height_m: float
    speed_m_s: np.ndarray
    kinematics: np.ndarray
    moment_nm_per_kg: np.ndarray
    rate_hz: float

    def __post_init__(self) -> None:
        n = len(self.kinematics)
        if self.kinematics.shape != (n, len(CHANNELS)):
            raise ValueError(f"Recording.kinematics has shape {self.kinematics.shape}, "
                             f"expected (T, {len(CHANNELS)})")
        if self.moment_nm_per_kg.shape != (n, 2):
            raise ValueError(f"Recording.moment_nm_per_kg has shape "
                             f"{self.moment_nm_per_kg.shape}, expected ({n}, 2)")
        if self.speed_m_s.shape != (n,):
            raise ValueError(f"Recording.speed_m_s has shape {self.speed_m_s.shape}, "
                             f"expected ({n},)")
        if not (self.rate_hz > 0 and self.mass_kg > 0 and self.height_m > 0):
            raise ValueError(f"Recording {self.subject_id!r}: rate_hz, mass_kg and height_m must "
                             f"be positive")

    @property
    def body_parameters(self) -> np.ndarray:
        """q = [mass kg, height m], shape (2,)."""
        return np.array([self.mass_kg, self.height_m])


@dataclass(frozen=True)
class WindowSet:
    """Windows over concatenated recordings, as index arrays.

    Attributes:
        window: samples per window.
        rate_hz: sample rate shared by all recordings, Hz.
        kinematics: (N, 6) float32, all recordings' samples end to end.
        moment_nm_per_kg: (N, 2) float32, moments of those samples.
        speed_m_s: (N,) belt speed of those samples.
        body: (R, 2) float32, q = [mass kg, height m] per recording.
        subject_ids: (R,) subject of each recording.
        end: (n,) int64, sample (row of `kinematics`) at each window's end.
        leg: (n,) int8, `LEFT` or `RIGHT` (mirrored input, right moment).
        recording: (n,) int64, row of `body` of each window.
    """

    window: int
    rate_hz: float
    kinematics: np.ndarray
    moment_nm_per_kg: np.ndarray
    speed_m_s: np.ndarray
    body: np.ndarray
    subject_ids: tuple[str, ...]
    end: np.ndarray
    leg: np.ndarray
    recording: np.ndarray

    def __len__(self) -> int:
        return len(self.end)

    def subset(self, index: np.ndarray) -> WindowSet:
        """The windows at `index` (integer array or boolean mask), sharing the sample arrays."""
        return WindowSet(self.window, self.rate_hz, self.kinematics, self.moment_nm_per_kg,
                         self.speed_m_s, self.body, self.subject_ids, self.end[index],
                         self.leg[index], self.recording[index])

    def batch(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Inputs and targets of the windows at `index`.

        Returns:
            x: (b, window, 6) float32, right-leg windows mirrored.
            q: (b, 2) float32, [mass kg, height m].
            m: (b,) float32, target moment, Nm/kg.
        """
        end, leg = self.end[index], self.leg[index]
        rows = end[:, None] + np.arange(1 - self.window, 1)  # (b, window)
        x = self.kinematics[rows]  # (b, window, 6)
        right = leg == RIGHT
        x[right] = x[right][..., MIRROR]
        return x, self.body[self.recording[index]], self.moment_nm_per_kg[end, leg]

    @property
    def targets(self) -> np.ndarray:
        """(n,) target moment of every window, Nm/kg."""
        return self.moment_nm_per_kg[self.end, self.leg]

    @property
    def speeds(self) -> np.ndarray:
        """(n,) belt speed at every window's end, m/s."""
        return self.speed_m_s[self.end]

    @property
    def subjects(self) -> np.ndarray:
        """(n,) subject id of every window."""
        return np.asarray(self.subject_ids)[self.recording]


@dataclass(frozen=True)
class NormStats:
    """Per-channel input normalisation, from training windows only.

    Attributes:
        x_mean, x_sd: (6,) mean and SD of each input channel (`CHANNELS` units).
        q_mean, q_sd: (2,) mean and SD of q = [mass kg, height m].
    """

    x_mean: np.ndarray
    x_sd: np.ndarray
    q_mean: np.ndarray
    q_sd: np.ndarray


def _check_rates(recordings: list[Recording]) -> float:
    if not recordings:
        raise ValueError("no recordings")
    rates = {r.rate_hz for r in recordings}
    if len(rates) != 1:
        raise ValueError(f"recordings have different sample rates {sorted(rates)} Hz")
    return rates.pop()


def _window_set(recordings: list[Recording], window: int,
                ends_per_recording: list[np.ndarray]) -> WindowSet:
    """Windows ending at the given samples (indices within each recording), both legs."""
    offsets = np.cumsum([0] + [len(r.kinematics) for r in recordings])
    end = np.concatenate([e + o for e, o in zip(ends_per_recording, offsets[:-1], strict=True)])
    recording = np.concatenate([np.full(len(e), i) for i, e in enumerate(ends_per_recording)])
    n = len(end)
    return WindowSet(
        window=window,
        rate_hz=_check_rates(recordings),
        kinematics=np.concatenate([r.kinematics for r in recordings]).astype(np.float32),
        moment_nm_per_kg=np.concatenate([r.moment_nm_per_kg for r in recordings]).astype(
            np.float32),
        speed_m_s=np.concatenate([r.speed_m_s for r in recordings]),
        body=np.stack([r.body_parameters for r in recordings]).astype(np.float32),
        subject_ids=tuple(r.subject_id for r in recordings),
        end=np.tile(end, 2).astype(np.int64),
        leg=np.repeat(np.array([LEFT, RIGHT], dtype=np.int8), n),
        recording=np.tile(recording, 2).astype(np.int64),
    )


def _check_window(window: int, stride: int) -> None:
    if window < 1 or stride < 1:
        raise ValueError(f"window ({window}) and stride ({stride}) must be at least 1")


def build_windows(recordings: list[Recording], window: int = 100, stride: int = 1) -> WindowSet:
    """All full windows of the recordings (every `stride`-th end sample), both legs."""
    _check_window(window, stride)
    ends = [np.arange(window - 1, len(r.kinematics), stride) for r in recordings]
    return _window_set(recordings, window, ends)


def _validation_blocks(n_blocks: int, val_fraction: float) -> np.ndarray:
    """(n_blocks,) bool, True for the validation blocks: spread evenly, a share of `val_fraction`
    (block i is chosen when i f + 1/2 passes an integer in the block: with f = 0.2 blocks 2, 7,
    12, ..., so even 3 blocks give one)."""
    i = np.arange(n_blocks)
    return np.floor((i + 1) * val_fraction + 0.5) > np.floor(i * val_fraction + 0.5)


def split_time_blocks(recordings: list[Recording], val_fraction: float = 0.2,
                      block_s: float = 10.0, window: int = 100,
                      stride: int = 1) -> tuple[WindowSet, WindowSet]:
    """Train and validation windows from contiguous time blocks of each recording.

    Each recording is cut into blocks of `block_s` seconds; `val_fraction` of them, spread evenly
    over the recording (so every speed of a speed protocol is represented), are validation
    blocks. A window belongs to a split only when all its samples lie in that split's blocks;
    windows that straddle a boundary are dropped, so no sample is seen by both splits.

    Returns:
        (train, validation) windows, both legs, every `stride`-th end sample.
    """
    _check_window(window, stride)
    if not 0.0 < val_fraction < 1.0:
        raise ValueError(f"val_fraction = {val_fraction} must lie in (0, 1)")
    block = round(block_s * _check_rates(recordings))
    if block < window:
        raise ValueError(f"block_s = {block_s} s is shorter than a window ({window} samples)")
    ends: dict[bool, list[np.ndarray]] = {False: [], True: []}
    for r in recordings:
        n = len(r.kinematics)
        is_val = _validation_blocks(-(-n // block), val_fraction)[np.arange(n) // block]  # (T,)
        changes = np.flatnonzero(np.diff(is_val)) + 1
        run_start = np.zeros(n, dtype=np.int64)
        run_start[changes] = changes
        run_start = np.maximum.accumulate(run_start)  # first sample of the run holding each sample
        candidates = np.arange(window - 1, n, stride)
        pure = candidates[run_start[candidates] <= candidates - window + 1]
        for split in (False, True):
            ends[split].append(pure[is_val[pure] == split])
    train, val = _window_set(recordings, window, ends[False]), _window_set(recordings, window,
                                                                         ends[True])
    if len(train) == 0 or len(val) == 0:
        raise ValueError(f"blocks of {block_s} s leave no {'validation' if train else 'training'}"
                         f" windows; use shorter blocks or longer recordings")
    return train, val


def leave_subjects_out_folds(subject_ids: list[str], k: int,
                             seed: int) -> list[tuple[tuple[str, ...], tuple[str, ...]]]:
    """k folds over the distinct subjects, shuffled by `seed`: (training ids, held-out ids) each.

    Every subject is held out exactly once; fold sizes differ by at most one.
    """
    unique = sorted(set(subject_ids))
    if not 2 <= k <= len(unique):
        raise ValueError(f"k = {k} folds needs 2 <= k <= {len(unique)} distinct subjects")
    order = np.random.default_rng(seed).permutation(unique)
    folds = np.array_split(order, k)
    return [(tuple(sorted(str(s) for s in order if s not in held)),
             tuple(sorted(str(s) for s in held))) for held in folds]


def norm_stats(windows: WindowSet) -> NormStats:
    """Normalisation statistics of (training) windows.

    Input statistics are over the window-end samples, mirrored for right-leg windows: each
    sample enters once per leg rather than once per window that overlaps it (which would weight
    the middle of a recording ~`window` times the first samples); the difference is confined to
    the first `window` - 1 samples of each recording. q statistics are over the windows.
    """
    if len(windows) == 0:
        raise ValueError("no windows to compute normalisation statistics from")
    x = windows.kinematics[windows.end].astype(np.float64)  # (n, 6)
    right = windows.leg == RIGHT
    x[right] = x[right][:, MIRROR]
    q = windows.body[windows.recording].astype(np.float64)  # (n, 2)
    def sd(values: np.ndarray) -> np.ndarray:  # a constant input (one body) is only centred
        spread = values.std(0)
        return np.where(spread > 1e-6 * np.abs(values.mean(0)) + 1e-12, spread, 1.0)

    return NormStats(x_mean=x.mean(0), x_sd=sd(x), q_mean=q.mean(0), q_sd=sd(q))


def body_range(windows: WindowSet) -> BodyRange:
    """Range of mass and height over the recordings that contribute windows."""
    q = windows.body[np.unique(windows.recording)]  # (r, 2)
    return BodyRange(mass_kg=(float(q[:, 0].min()), float(q[:, 0].max())),
                     height_m=(float(q[:, 1].min()), float(q[:, 1].max())))
