"""The control loop's streaming filters for the two hips on Python floats: twins of
`exosim.sensors.LowPass` and `exosim.sensors.Differentiator`.

Same operations in the same order, joint by joint, so the outputs are identical to the numpy
versions and to the training data's `exosim.sensors.differentiate` (tests/test_fast_paths.py
checks them bit for bit). On two joints numpy spends about 0.3 µs per call on overhead, a dozen
calls per tick, where float arithmetic takes a few tens of ns; each stage takes and returns the
(left, right) values as floats, so nothing is converted between stages.
"""

from __future__ import annotations

import math

from scipy.signal import lfilter_zi

from exosim.sensors import DERIVATIVE_CUTOFF_HZ, butterworth_lowpass


class ScalarLowPass:
    """Streaming 2nd-order Butterworth low-pass of (left, right) (direct form II transposed),
    starting at rest.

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


class ScalarDifferentiator:
    """Angle, velocity and acceleration of both hips, one tick at a time (`exosim.sensors`:
    dropped angles held, each joint's filter settled at its first finite angle, NaN before).

    Args:
        rate_hz: sampling rate, Hz.
        cutoff_hz: low-pass cut-off, Hz, in (0, rate_hz / 2).

    Attributes:
        angle: the last angles used (left, right), dropped samples held, rad; NaN before the
            first finite one.
    """

    def __init__(self, rate_hz: float, cutoff_hz: float = DERIVATIVE_CUTOFF_HZ) -> None:
        self.rate_hz = rate_hz
        self._lowpass = ScalarLowPass(cutoff_hz, rate_hz)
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
        tick's readings (left, right), rad: the order of `controllers.weights.CHANNELS`."""
        if not (self._started and math.isfinite(left) and math.isfinite(right)):
            left, right = self._hold(left, right)
        self.angle = (left, right)
        filtered_l, filtered_r = self._lowpass.step(left, right)
        rate, (last_l, last_r, last_velocity_l, last_velocity_r) = self.rate_hz, self._last
        velocity_l, velocity_r = (filtered_l - last_l) * rate, (filtered_r - last_r) * rate
        self._last = (filtered_l, filtered_r, velocity_l, velocity_r)
        return (left, right, velocity_l, velocity_r,
                (velocity_l - last_velocity_l) * rate, (velocity_r - last_velocity_r) * rate)
