"""The control loop's streaming filters on Python floats: twins of `exosim.sensors.LowPass` and
`exosim.sensors.Differentiator`.

Same operations in the same order, channel by channel, so the outputs are identical to the numpy
versions and to the training data's `exosim.sensors.differentiate` (tests/test_fast_paths.py
checks them bit for bit); on two channels numpy spends about 0.3 µs per operation on call
overhead, a dozen operations per step, where float arithmetic takes a few tens of ns.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from scipy.signal import lfilter_zi

from exosim.sensors import DERIVATIVE_CUTOFF_HZ, butterworth_lowpass


class ScalarLowPass:
    """Streaming 2nd-order Butterworth low-pass on n channels (direct form II transposed),
    starting at rest.

    Attributes:
        b, a: the filter's coefficients (`exosim.sensors.butterworth_lowpass`).
    """

    def __init__(self, cutoff_hz: float, rate_hz: float, n: int = 2) -> None:
        self.b, self.a = butterworth_lowpass(cutoff_hz, rate_hz)
        self._coefficients = (*self.b.tolist(), *self.a[1:].tolist())  # b0, b1, b2, a1, a2
        self._zi = lfilter_zi(self.b, self.a).tolist()  # steady state for a unit input
        self._n = n
        self.reset()

    def reset(self) -> None:
        """Back to rest."""
        self._z0, self._z1 = [0.0] * self._n, [0.0] * self._n

    def settle(self, channel: int, value: float) -> None:
        """Put `channel` in the steady state of a constant input `value`."""
        self._z0[channel], self._z1[channel] = self._zi[0] * value, self._zi[1] * value

    def step(self, x: Sequence[float]) -> list[float]:
        """Filtered values (n) of this tick's inputs `x` (n)."""
        (b0, b1, b2, a1, a2), z0, z1, out = self._coefficients, self._z0, self._z1, []
        for j, value in enumerate(x):
            y = z0[j] + b0 * value
            z0[j] = z1[j] + value * b1 - y * a1
            z1[j] = value * b2 - y * a2
            out.append(y)
        return out


class ScalarDifferentiator:
    """Angle, velocity and acceleration of n joints, one tick at a time (`exosim.sensors`:
    dropped angles held, each joint's filter settled at its first finite angle, NaN before).

    Args:
        rate_hz: sampling rate, Hz.
        cutoff_hz: low-pass cut-off, Hz, in (0, rate_hz / 2).
        n: number of channels.

    Attributes:
        angle: the last angle used (dropped samples held), rad, n floats; NaN before the first.
    """

    def __init__(self, rate_hz: float, cutoff_hz: float = DERIVATIVE_CUTOFF_HZ, n: int = 2) -> None:
        self.rate_hz = rate_hz
        self._lowpass = ScalarLowPass(cutoff_hz, rate_hz, n)
        self._n = n
        self.reset()

    def reset(self) -> None:
        """Forget all history."""
        self._lowpass.reset()
        self.angle = [math.nan] * self._n
        self._filtered = [math.nan] * self._n
        self._velocity = [math.nan] * self._n

    def step(self, angle_rad: Sequence[float]) -> tuple[list[float], list[float]]:
        """(velocity rad/s, acceleration rad/s²), n floats each, after this tick's angles, rad."""
        for j, value in enumerate(angle_rad):
            if math.isfinite(value):
                if math.isnan(self.angle[j]):  # the joint's first finite angle
                    self._lowpass.settle(j, value)
                    self._filtered[j], self._velocity[j] = value, 0.0
                self.angle[j] = value
        rate = self.rate_hz
        filtered = self._lowpass.step(self.angle)
        velocity = [(f - last) * rate for f, last in zip(filtered, self._filtered, strict=True)]
        acceleration = [(v - last) * rate for v, last in zip(velocity, self._velocity,
                                                             strict=True)]
        self._filtered, self._velocity = filtered, velocity
        return velocity, acceleration
