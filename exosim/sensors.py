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

import math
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
        self._history: deque[tuple[float, float, float]] = deque()  # (time, left, right)
        self._noise: list[list[float]] = []  # a block of noise (left, right), rad, as floats
        self._dropped: list[list[bool]] = []
        self._next = 0  # row of `_noise` and `_dropped` of the next reading

    def reset(self) -> None:
        """Forget the delay line (the generator runs on)."""
        self._history.clear()

    def read(self, time_s: float, true_angle_rad: np.ndarray) -> np.ndarray:
        """Reading (left, right), rad, at `time_s` (non-decreasing), s, of the true angles (2,)."""
        history = self._history
        if history and time_s < history[-1][0]:
            raise ValueError(f"time_s = {time_s!r} s went back from {history[-1][0]!r} s")
        left, right = np.asarray(true_angle_rad, dtype=float).tolist()
        history.append((time_s, left, right))
        due = time_s - self.spec.encoder_delay_s + _TIME_TOLERANCE_S
        while len(history) > 1 and history[1][0] <= due:
            history.popleft()
        if self._next == len(self._noise):
            noise, dropped = _noise(self.spec, self._rng, _BLOCK_READINGS, self._threshold)
            self._noise, self._dropped = noise.tolist(), dropped.tolist()
            self._next = 0
        k = self._next
        self._next = k + 1
        _, *delayed = history[0]
        return np.array([math.nan if self._drops and drop else self._quantise(angle + n)
                         for angle, n, drop in zip(delayed, self._noise[k], self._dropped[k],
                                                   strict=True)])

    def _quantise(self, angle_rad: float) -> float:
        """`_reading`'s rounding to the resolution in floats, bit for bit (round() rounds half to
        even as np.rint; copysign keeps its signed zeros): cheaper than numpy on two values."""
        counts = angle_rad / self._resolution_rad
        if not math.isfinite(counts):
            return counts
        return math.copysign(float(round(counts)), counts) * self._resolution_rad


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


class LowPass:
    """Streaming 2nd-order Butterworth low-pass of the two hips (left, right), direct form II
    transposed: the operations of `scipy.signal.lfilter`, in the same order, so the outputs are
    identical. Starts at rest. Python floats, not numpy: on two values numpy spends about 0.3 µs
    per call on overhead where the arithmetic takes a few tens of ns.

    Attributes:
        b, a: the filter's coefficients (`exosim.sensors.butterworth_lowpass`).
    """

    def __init__(self, cutoff_hz: float, rate_hz: float) -> None:
        self.b, self.a = butterworth_lowpass(cutoff_hz, rate_hz)
        self._coefficients = (*self.b.tolist(), *self.a[1:].tolist())  # b0, b1, b2, a1, a2
        self._zi = lfilter_zi(self.b, self.a).tolist()  # steady state for a unit input
        self.reset()

    def reset(self) -> None:
        """Back to rest."""
        self._state = (0.0, 0.0, 0.0, 0.0)  # z0, z1 of the left input, then of the right

    def settle(self, side: int, value: float) -> None:
        """Put `side` (0 left, 1 right) in the steady state of a constant input `value`."""
        state = list(self._state)
        state[2 * side:2 * side + 2] = self._zi[0] * value, self._zi[1] * value
        self._state = tuple(state)

    def step(self, left: float, right: float) -> tuple[float, float]:
        """Filtered (left, right) of this tick's inputs."""
        (b0, b1, b2, a1, a2), (z0_l, z1_l, z0_r, z1_r) = self._coefficients, self._state
        y_l = z0_l + b0 * left
        y_r = z0_r + b0 * right
        self._state = (z1_l + left * b1 - y_l * a1, left * b2 - y_l * a2,
                       z1_r + right * b1 - y_r * a1, right * b2 - y_r * a2)
        return y_l, y_r


class Differentiator:
    """`differentiate` one tick at a time, for the control loop: angle, velocity and
    acceleration of both hips (dropped angles held, each joint's filter settled at its first
    finite angle, NaN before), on Python floats like `LowPass`.

    Args:
        rate_hz: sampling rate, Hz.
        cutoff_hz: low-pass cut-off, Hz, in (0, rate_hz / 2).

    Attributes:
        angle: the last angles used (left, right), dropped samples held, rad; NaN before the
            first finite one.
    """

    def __init__(self, rate_hz: float, cutoff_hz: float = DERIVATIVE_CUTOFF_HZ) -> None:
        self.rate_hz = rate_hz
        self._lowpass = LowPass(cutoff_hz, rate_hz)
        self.reset()

    def reset(self) -> None:
        """Forget all history."""
        self._lowpass.reset()
        self.angle = (math.nan, math.nan)
        self._last = (math.nan, math.nan, math.nan, math.nan)  # filtered, velocity (l, r)
        self._started = False

    def _hold(self, left: float, right: float) -> tuple[float, float]:
        """The angles to use for this tick's readings: a non-finite one replaced by the joint's
        last angle, a joint's first finite one settling its filter."""
        angle, last = list(self.angle), list(self._last)
        for side, value in enumerate((left, right)):
            if math.isfinite(value):
                if math.isnan(angle[side]):  # the joint's first finite angle
                    self._lowpass.settle(side, value)
                    last[side], last[2 + side] = value, 0.0
                angle[side] = value
        self._last = tuple(last)
        self._started = not any(map(math.isnan, angle))
        return angle[0], angle[1]

    def step(self, left: float, right: float) -> tuple[float, float, float, float, float, float]:
        """(angle l, angle r rad, velocity l, r rad/s, acceleration l, r rad/s²) after this
        tick's readings (left, right), rad (the estimator's channel order)."""
        if not (self._started and math.isfinite(left) and math.isfinite(right)):
            left, right = self._hold(left, right)
        self.angle = (left, right)
        filtered_l, filtered_r = self._lowpass.step(left, right)
        rate, (last_l, last_r, last_velocity_l, last_velocity_r) = self.rate_hz, self._last
        velocity_l, velocity_r = (filtered_l - last_l) * rate, (filtered_r - last_r) * rate
        self._last = (filtered_l, filtered_r, velocity_l, velocity_r)
        return (left, right, velocity_l, velocity_r,
                (velocity_l - last_velocity_l) * rate, (velocity_r - last_velocity_r) * rate)
