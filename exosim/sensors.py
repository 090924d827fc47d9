"""Hip encoder model and the causal filters that turn encoder angles into network inputs.

Encoder reading = quantise(true angle `encoder_delay_s` ago + white noise), or NaN when dropped.
`Encoder.read` works one control tick at a time; `encode` does a whole trial at once and gives the
same values from the same generator, because both draw four standard normals per reading, in order:
two for the noise of (left, right) and two that decide the dropouts (z < Φ⁻¹(dropout)). `Encoder`
draws them `_BLOCK_READINGS` readings ahead (one generator call per block, not per tick).

Derivatives ("velocity and acceleration by differentiation at the sampling rate"): the angle goes
through a causal 2nd-order Butterworth low-pass (default cut-off 10 Hz: above the gait harmonics
that matter, < 6 Hz, and well below the noise that a double difference at 100 Hz amplifies), then
backward differences give velocity and acceleration. Group delay of the low-pass at gait
frequencies ≈ √2 / (2π f_c) = 22 ms at 10 Hz. `differentiate` (a trial at once) and
`Differentiator` (one tick at a time) give identical values. A dropped (non-finite) angle is
replaced by the last finite angle of that joint; each joint's filter starts settled at its first
finite angle, and its outputs before that are NaN.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from scipy.signal import butter, lfilter, lfilter_zi
from scipy.special import ndtri

from exosim.exo import ExoSpec

DERIVATIVE_CUTOFF_HZ = 10.0
"""Default low-pass cut-off before differentiation, Hz."""
_TIME_TOLERANCE_S = 1e-9
"""Slack when comparing reading times against the delay, s (absorbs rounding of k·dt)."""
_BLOCK_READINGS = 1024
"""Readings whose noise and dropouts `Encoder` draws in one generator call."""


def _dropout_threshold(dropout: float) -> float:
    """z below which a standard normal marks a dropped reading: P(z < threshold) = dropout."""
    if not 0.0 <= dropout <= 1.0:
        raise ValueError(f"dropout = {dropout!r} must lie in [0, 1]")
    return float(ndtri(dropout))


def _noise(spec: ExoSpec, rng: np.random.Generator, n: int, threshold: float,
           ) -> tuple[np.ndarray, np.ndarray]:
    """White noise (n, 2), rad, and dropouts (n, 2) of n readings (left, right) from four standard
    normals per reading, in order."""
    z = rng.standard_normal((n, 4))
    return spec.encoder_noise_rad * z[:, :2], z[:, 2:] < threshold


def _reading(delayed_rad: np.ndarray, noise_rad: np.ndarray, dropped: np.ndarray | None,
             resolution_rad: float) -> np.ndarray:
    """Encoder output, rad, from delayed true angles, noise (same shape) and dropouts (same shape,
    or None when nothing can drop)."""
    counts = delayed_rad + noise_rad
    counts /= resolution_rad
    quantised = np.rint(counts, out=counts)
    quantised *= resolution_rad
    return quantised if dropped is None else np.where(dropped, np.nan, quantised)


class Encoder:
    """The two hip encoders, read once per control tick.

    Args:
        spec: encoder resolution, noise and delay (`ExoSpec.encoder_*`).
        rng: source of noise and dropouts (drawn `_BLOCK_READINGS` readings ahead).
        dropout: probability that a joint's reading is lost (NaN), per reading, in [0, 1].

    The delay line keeps the (time, angle) pairs of the last `encoder_delay_s` (a few ticks): a
    reading returns the newest true angle at least `encoder_delay_s` old, or the oldest one held
    while less history than that exists.
    """

    def __init__(self, spec: ExoSpec, rng: np.random.Generator, dropout: float = 0.0) -> None:
        self.spec = spec
        self._rng = rng
        self._threshold = _dropout_threshold(dropout)
        self._drops = dropout > 0.0
        self._resolution_rad = spec.encoder_resolution_rad
        self._history: deque[tuple[float, np.ndarray]] = deque()
        self._noise = self._dropped = np.empty((0, 2))
        self._next = 0  # row of `_noise` and `_dropped` of the next reading

    def reset(self) -> None:
        """Forget the delay line (the generator runs on)."""
        self._history.clear()

    def read(self, time_s: float, true_angle_rad: np.ndarray) -> np.ndarray:
        """Reading (left, right), rad, at `time_s` (non-decreasing), s, of the true angles (2,)."""
        history = self._history
        if history and time_s < history[-1][0]:
            raise ValueError(f"time_s = {time_s!r} s went back from {history[-1][0]!r} s")
        history.append((time_s, np.array(true_angle_rad, dtype=float)))
        due = time_s - self.spec.encoder_delay_s + _TIME_TOLERANCE_S
        while len(history) > 1 and history[1][0] <= due:
            history.popleft()
        if self._next == len(self._noise):
            self._noise, self._dropped = _noise(self.spec, self._rng, _BLOCK_READINGS,
                                                self._threshold)
            self._next = 0
        k = self._next
        self._next = k + 1
        return _reading(history[0][1], self._noise[k], self._dropped[k] if self._drops else None,
                        self._resolution_rad)


def encode(time_s: np.ndarray, angle_rad: np.ndarray, spec: ExoSpec, rng: np.random.Generator,
           dropout: float = 0.0) -> np.ndarray:
    """Readings (T, 2) in rad of true angles `angle_rad` (T, 2) at non-decreasing `time_s` (T,).

    Equal to calling `Encoder(spec, rng, dropout).read` on each sample in turn.
    """
    time_s = np.asarray(time_s, dtype=float)
    angle_rad = np.asarray(angle_rad, dtype=float)
    if np.any(np.diff(time_s) < 0):
        raise ValueError("time_s must be non-decreasing")
    threshold = _dropout_threshold(dropout)
    due = time_s - spec.encoder_delay_s + _TIME_TOLERANCE_S
    source = np.maximum(np.searchsorted(time_s, due, side="right") - 1, 0)  # (T,)
    noise, dropped = _noise(spec, rng, len(time_s), threshold)
    return _reading(angle_rad[source], noise, dropped, spec.encoder_resolution_rad)


def butterworth_lowpass(cutoff_hz: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of a 2nd-order Butterworth low-pass; ValueError unless 0 < cutoff_hz < rate_hz / 2."""
    nyquist_hz = rate_hz / 2.0
    if not 0.0 < cutoff_hz < nyquist_hz:
        raise ValueError(f"cutoff_hz = {cutoff_hz!r} Hz must lie in (0, {nyquist_hz!r}) Hz "
                         f"(the Nyquist frequency at {rate_hz!r} Hz)")
    b, a = butter(2, cutoff_hz / nyquist_hz)
    return b, a


class LowPass:
    """Streaming 2nd-order Butterworth low-pass on n channels (direct form II transposed).

    Same operations, in the same order, as `scipy.signal.lfilter`, so the outputs are identical.
    Starts at rest (zero state).
    """

    def __init__(self, cutoff_hz: float, rate_hz: float, n: int = 2) -> None:
        self.b, self.a = butterworth_lowpass(cutoff_hz, rate_hz)
        self._zi = lfilter_zi(self.b, self.a)  # (2,), steady state for a unit input
        self._z = np.zeros((2, n))

    def reset(self) -> None:
        """Back to rest."""
        self._z[:] = 0.0

    def settle(self, value: np.ndarray | float, channels: np.ndarray | slice = slice(None)) -> None:
        """Put `channels` in the steady state of a constant input `value`."""
        self._z[:, channels] = self._zi[:, None] * value

    def step(self, x: np.ndarray) -> np.ndarray:
        """Filtered value (n,) of this tick's input `x` (n,)."""
        b, a, z = self.b, self.a, self._z
        y = z[0] + b[0] * x
        z[0] = z[1] + x * b[1] - y * a[1]
        z[1] = x * b[2] - y * a[2]
        return y


def _hold_last_finite(x: np.ndarray) -> np.ndarray:
    """`x` (T,) with each non-finite entry replaced by the last finite one before (NaN if none)."""
    index = np.maximum.accumulate(np.where(np.isfinite(x), np.arange(len(x)), -1))
    return np.where(index >= 0, x[index], np.nan)


def differentiate(angle_rad: np.ndarray, rate_hz: float, cutoff_hz: float = DERIVATIVE_CUTOFF_HZ
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(angle rad, velocity rad/s, acceleration rad/s²), each (T, 2), of a trial `angle_rad` (T, 2).

    The angle is the input with dropped samples held; velocity and acceleration are backward
    differences of its causal low-pass (see the module docstring). Equal to `Differentiator`.
    """
    b, a = butterworth_lowpass(cutoff_hz, rate_hz)
    zi = lfilter_zi(b, a)
    held = np.column_stack([_hold_last_finite(col) for col in np.asarray(angle_rad, float).T])
    velocity = np.full_like(held, np.nan)
    acceleration = np.full_like(held, np.nan)
    for j, col in enumerate(held.T):
        start = np.argmax(np.isfinite(col))
        if not np.isfinite(col[start]):
            continue
        x = col[start:]
        filtered, _ = lfilter(b, a, x, zi=zi * x[0])
        vel = (filtered - np.concatenate(([x[0]], filtered[:-1]))) * rate_hz
        velocity[start:, j] = vel
        acceleration[start:, j] = (vel - np.concatenate(([0.0], vel[:-1]))) * rate_hz
    return held, velocity, acceleration


class Differentiator:
    """`differentiate` one tick at a time, for the control loop.

    Args:
        rate_hz: sampling rate, Hz.
        cutoff_hz: low-pass cut-off, Hz, in (0, rate_hz / 2).
        n: number of channels.

    Attributes:
        angle: the last angle used (dropped samples held), rad, (n,); NaN before the first.
    """

    def __init__(self, rate_hz: float, cutoff_hz: float = DERIVATIVE_CUTOFF_HZ, n: int = 2) -> None:
        self.rate_hz = rate_hz
        self._lowpass = LowPass(cutoff_hz, rate_hz, n)
        self._n = n
        self.reset()

    def reset(self) -> None:
        """Forget all history."""
        self.angle = np.full(self._n, np.nan)
        self._filtered = np.full(self._n, np.nan)
        self._velocity = np.full(self._n, np.nan)

    def step(self, angle_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(velocity rad/s, acceleration rad/s²), each (n,), after this tick's angle (n,), rad."""
        finite = np.isfinite(angle_rad)
        starting = finite & np.isnan(self.angle)
        self.angle = np.where(finite, angle_rad, self.angle)
        if starting.any():
            self._lowpass.settle(self.angle[starting], starting)
            self._filtered = np.where(starting, self.angle, self._filtered)
            self._velocity = np.where(starting, 0.0, self._velocity)
        filtered = self._lowpass.step(self.angle)
        velocity = (filtered - self._filtered) * self.rate_hz
        acceleration = (velocity - self._velocity) * self.rate_hz
        self._filtered, self._velocity = filtered, velocity
        return velocity, acceleration
