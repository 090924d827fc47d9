"""The mid level of the study's controller: tau(t) = lowpass(k · M_hat(t − delta)).

`M_hat` is the high level's hip moment estimate in Nm (the per-kg estimate times body mass); the
low-pass is a 2nd-order Butterworth (`exosim.sensors.LowPass`), so the DC gain is k. Both
stages work on Python floats: on two joints numpy's per-call overhead would cost more than the
arithmetic. Defaults are the study's k = 0.15 and delta = 0.3 s (found by trial on people); the
6 Hz cut-off is ours.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from exosim.sensors import LowPass

GAIN_RANGE = (-1.0, 1.0)
"""Allowed k: the exo never gives more than the person's own moment."""
DELAY_RANGE_S = (0.0, 1.0)
"""Allowed delta, s: at most about one stride."""


def check_range(name: str, value: float, allowed: tuple[float, float], unit: str = "") -> None:
    """ValueError naming `value` and `allowed` unless `value` is finite and within `allowed`."""
    low, high = allowed
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not (math.isfinite(value) and low <= value <= high):
        raise ValueError(f"{name} = {value!r}{unit} must lie in [{low}, {high}]{unit}")


@dataclass(frozen=True)
class AssistanceParams:
    """Mid-level parameters.

    Attributes:
        gain_k: assistance ratio k, torque per unit of estimated moment, in [-1, 1].
        delay_s: delay delta of the estimate, s, in [0, 1].
        cutoff_hz: low-pass cut-off, Hz, > 0 and below the Nyquist frequency of the control rate
            (checked by `MidLevel`).
    """

    gain_k: float = 0.15
    delay_s: float = 0.3
    cutoff_hz: float = 6.0

    def __post_init__(self) -> None:
        check_range("AssistanceParams.gain_k", self.gain_k, GAIN_RANGE)
        check_range("AssistanceParams.delay_s", self.delay_s, DELAY_RANGE_S, " s")
        if isinstance(self.cutoff_hz, bool) or not isinstance(self.cutoff_hz, int | float) \
                or not (math.isfinite(self.cutoff_hz) and self.cutoff_hz > 0):
            raise ValueError(f"AssistanceParams.cutoff_hz = {self.cutoff_hz!r} Hz must lie in "
                             "(0, Nyquist) Hz")


class DelayLine:
    """Ring buffer giving each tick the (left, right) input of `ticks` ticks before (zeros before
    that).

    Args:
        ticks: delay in ticks, >= 0.
    """

    def __init__(self, ticks: int) -> None:
        if ticks < 0:
            raise ValueError(f"ticks = {ticks!r} must be >= 0")
        self.ticks = ticks
        self.reset()

    def reset(self) -> None:
        """Empty the line (zeros)."""
        self._buffer = [(0.0, 0.0)] * self.ticks
        self._next = 0

    def step(self, left: float, right: float) -> tuple[float, float]:
        """The (left, right) input of `ticks` ticks ago; stores this tick's."""
        if not self.ticks:
            return left, right
        i, buffer = self._next, self._buffer
        out, buffer[i] = buffer[i], (left, right)
        self._next = i + 1 if i + 1 < self.ticks else 0
        return out


class MidLevel:
    """tau = lowpass(k · M(t − delta)) of both hips, one control tick at a time.

    Args:
        params: k, delta, cut-off.
        dt_s: control period, s; delta is rounded to round(delta / dt_s) ticks.
    """

    def __init__(self, params: AssistanceParams, dt_s: float) -> None:
        self.params = params
        self._gain = params.gain_k
        self._delay = DelayLine(round(params.delay_s / dt_s))
        self._lowpass = LowPass(params.cutoff_hz, 1.0 / dt_s)

    def reset(self) -> None:
        """Back to rest: no past moments, filter at zero."""
        self._delay.reset()
        self._lowpass.reset()

    def step(self, left_nm: float, right_nm: float) -> tuple[float, float]:
        """Assistance torque (left, right), Nm, from this tick's moment estimate, Nm."""
        k = self._gain
        left, right = self._delay.step(left_nm, right_nm)
        return self._lowpass.step(k * left, k * right)
