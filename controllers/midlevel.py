"""The mid level of the study's controller: tau(t) = lowpass(k · M_hat(t − delta)).

`M_hat` is the high level's hip moment estimate in Nm (the per-kg estimate times body mass); the
low-pass is a 2nd-order Butterworth (`controllers.filters.ScalarLowPass`, the float twin of
`exosim.sensors.LowPass`), so the DC gain is k. Both stages work on Python floats: on two joints
numpy's per-call overhead would cost more than the arithmetic. Defaults are
the study's k = 0.15 and delta = 0.3 s (found by trial on people); the 6 Hz cut-off is ours.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from controllers.filters import ScalarLowPass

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
    """Ring buffer giving each tick the input of `ticks` ticks before (zeros before that).

    Args:
        ticks: delay in ticks, >= 0.
        n: number of channels.
    """

    def __init__(self, ticks: int, n: int = 2) -> None:
        if ticks < 0:
            raise ValueError(f"ticks = {ticks!r} must be >= 0")
        self.ticks = ticks
        self._n = n
        self.reset()

    def reset(self) -> None:
        """Empty the line (zeros)."""
        self._buffer = [[0.0] * self._n for _ in range(self.ticks)]
        self._next = 0

    def values(self, x: Sequence[float]) -> list[float]:
        """The n inputs of `ticks` ticks ago, as floats; stores this tick's `x` (n)."""
        if self.ticks == 0:
            return [float(v) for v in x]
        out = self._buffer[self._next]
        self._buffer[self._next] = [float(v) for v in x]
        self._next = (self._next + 1) % self.ticks
        return out

    def step(self, x: np.ndarray) -> np.ndarray:
        """The input (n,) of `ticks` ticks ago; stores this tick's `x` (n,)."""
        return np.array(self.values(x))


class MidLevel:
    """tau = lowpass(k · M(t − delta)) on n joints, one control tick at a time.

    Args:
        params: k, delta, cut-off.
        dt_s: control period, s; delta is rounded to round(delta / dt_s) ticks.
        n: number of joints.
    """

    def __init__(self, params: AssistanceParams, dt_s: float, n: int = 2) -> None:
        self.params = params
        self._delay = DelayLine(round(params.delay_s / dt_s), n)
        self._lowpass = ScalarLowPass(params.cutoff_hz, 1.0 / dt_s, n)

    def reset(self) -> None:
        """Back to rest: no past moments, filter at zero."""
        self._delay.reset()
        self._lowpass.reset()

    def values(self, moment_nm: Sequence[float]) -> list[float]:
        """Assistance torque, n floats, Nm, from this tick's moment estimate (n), Nm."""
        k = self.params.gain_k
        return self._lowpass.step([k * m for m in self._delay.values(moment_nm)])

    def step(self, moment_nm: Sequence[float]) -> np.ndarray:
        """Assistance torque (n,), Nm, from this tick's moment estimate (n,), Nm."""
        return np.array(self.values(moment_nm))
