"""What stands between every assistive controller and the motors: a safety layer and a gate that
keeps assistance off while the wearer stands.

Safety layer, per tick: a non-finite command entry is replaced by the last output of that joint;
the command is clipped to ±peak torque and its change limited to rate_limit · dt. A watchdog holds
the output while the input is invalid and ramps it to zero (linearly over `ramp_down_s`, never
faster than the rate limit) once it has been invalid for longer than `stale_after_s`. Invalid
input: an encoder sample whose time has not advanced past the previous sample's (a repeated,
frozen or out-of-order reading), a non-finite or out-of-range hip angle (dropped reading, sensor
fault), or a non-finite command. The first valid tick ends the fault; the output then returns to
the command within the rate limit. The output is always finite, within ±peak and within the rate
limit of the previous output.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import numpy as np

ANGLE_RANGE_RAD = (-0.8, 1.8)
"""Plausible hip flexion angles, rad (-46° to 103°): walking spans about -20° to 35°."""
STALE_AFTER_S = 0.05
"""Grace before the watchdog acts, s: 5 ticks at 100 Hz, rides through a lone dropped reading."""
RAMP_DOWN_S = 0.25
"""Time to ramp the output to zero on a fault, s."""
WALKING_ON_RAD = math.radians(15.0)
"""Range of (left − right) hip angle over the window above which standing turns to walking, rad.
Standing sway stays below 2–3° per hip, so the difference moves less than about 5° (7–9° with 1°
encoder noise); walking moves each hip through 30–45° in antiphase, a difference range of 60–90°
(about 50° at 0.5 m/s)."""
WALKING_OFF_RAD = math.radians(10.0)
"""Range below which walking turns to standing, rad (hysteresis against chatter)."""


def _check_positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} = {value!r} must be a finite number > 0")


def floats(values: np.ndarray | Sequence[float]) -> list[float]:
    """`values` as a list of Python floats: the per-tick arithmetic on two joints is fastest on
    them (numpy spends about 0.3 µs per call on arrays of two)."""
    return values.tolist() if isinstance(values, np.ndarray) else [float(v) for v in values]


def pair(left: float, right: float) -> np.ndarray:
    """A new array (left, right), shape (2,): two element stores into `np.empty(2)` take about
    half the time of `np.array((left, right))`, which inspects the sequence first."""
    out = np.empty(2)
    out[0] = left
    out[1] = right
    return out


def angles_valid(left_rad: float, right_rad: float,
                 angle_range_rad: tuple[float, float] = ANGLE_RANGE_RAD) -> bool:
    """True if both hip angles, rad, are finite and inside `angle_range_rad`."""
    low, high = angle_range_rad
    return low <= left_rad <= high and low <= right_rad <= high  # False for NaN


def clip(x: float, limit: float) -> float:
    """x clipped to [-limit, limit] (a conditional expression: a third of the cost of
    min(max(x, -limit), limit), with the same result for any x but NaN)."""
    return -limit if x < -limit else limit if x > limit else x


def _limited(output_nm: float, command_nm: float, peak_nm: float, max_step_nm: float) -> float:
    """The next output after `output_nm` (within ±`peak_nm`): `command_nm` clipped to ±`peak_nm`
    and to within `max_step_nm` of `output_nm`, one clip to the intersection of both ranges;
    `output_nm` again for a non-finite command."""
    if not math.isfinite(command_nm):
        return output_nm
    low, high = output_nm - max_step_nm, output_nm + max_step_nm
    low, high = -peak_nm if low < -peak_nm else low, peak_nm if high > peak_nm else high
    return low if command_nm < low else high if command_nm > high else command_nm


class SafetyLayer:
    """Torque limits and encoder watchdog for both hips (see the module docstring).

    Args:
        peak_torque_nm: torque limit, ±Nm.
        rate_limit_nm_per_s: largest change of the output, Nm/s.
        dt_s: control period, s.
        stale_after_s: how long the input may stay invalid before the ramp to zero starts, s.
        ramp_down_s: duration of the ramp from the output at the fault to zero, s (longer if the
            rate limit does not allow it).

    The caller checks the hip angles (`angles_valid`) and passes the result to `step`, so that
    the walking gate and the safety layer share one check.
    """

    def __init__(self, peak_torque_nm: float, rate_limit_nm_per_s: float, dt_s: float,
                 stale_after_s: float = STALE_AFTER_S, ramp_down_s: float = RAMP_DOWN_S) -> None:
        for name, value in (("peak_torque_nm", peak_torque_nm),
                            ("rate_limit_nm_per_s", rate_limit_nm_per_s), ("dt_s", dt_s),
                            ("ramp_down_s", ramp_down_s)):
            _check_positive(name, value)
        if not (math.isfinite(stale_after_s) and stale_after_s >= 0):
            raise ValueError(f"stale_after_s = {stale_after_s!r} s must be a finite number >= 0")
        self.peak_torque_nm = peak_torque_nm
        self.max_step_nm = rate_limit_nm_per_s * dt_s
        self._ramp_fraction = dt_s / ramp_down_s
        self._grace_ticks = round(stale_after_s / dt_s)
        self.reset()

    def reset(self) -> None:
        """Output zero, no history."""
        self._out = (0.0, 0.0)
        self._last_time_s = -math.inf
        self._bad_ticks = 0
        self._ramp_step_nm: tuple[float, float] | None = None

    @property
    def tripped(self) -> bool:
        """True while the watchdog ramps (or holds) the output at zero."""
        return self._ramp_step_nm is not None

    def step(self, left_nm: float, right_nm: float, time_s: float, angles_ok: bool
             ) -> tuple[float, float]:
        """Safe torque (left, right), Nm, for this tick's command (left, right), Nm, the time of
        its encoder sample, s, and whether the sample's hip angles are valid (`angles_valid`)."""
        fresh = time_s > self._last_time_s  # False for NaN
        if math.isfinite(time_s):
            self._last_time_s = time_s
        input_ok = fresh and angles_ok
        out_l, out_r = self._out
        if input_ok and math.isfinite(left_nm) and math.isfinite(right_nm):
            self._bad_ticks = 0
            self._ramp_step_nm = None
        else:
            self._bad_ticks += 1
        if self._bad_ticks > self._grace_ticks:
            if self._ramp_step_nm is None:
                self._ramp_step_nm = (min(abs(out_l) * self._ramp_fraction, self.max_step_nm),
                                      min(abs(out_r) * self._ramp_fraction, self.max_step_nm))
            step_l, step_r = self._ramp_step_nm
            self._out = out_l - clip(out_l, step_l), out_r - clip(out_r, step_r)
        elif input_ok:  # a non-finite command entry keeps that joint's last output
            peak, max_step = self.peak_torque_nm, self.max_step_nm
            self._out = (_limited(out_l, left_nm, peak, max_step),
                         _limited(out_r, right_nm, peak, max_step))
        return self._out


class WalkingDetector:
    """Walking or standing, from the range of (left − right) hip angle over the last `window_s`.

    The difference cancels what both hips do together (pelvic tilt, posture) and doubles the
    antiphase swing of walking. Samples with invalid angles are not fed (`step(None)`); the
    first valid one fills the whole window. The window's largest and smallest values come from
    two monotonic queues (a sliding-window maximum: O(1) per tick, where a max and min over the
    window cost about 2 µs).

    Args:
        dt_s: control period, s.
        window_s: length of the window, s (one stride, about 1 s, catches a whole swing).
        on_rad: range above which standing turns to walking, rad.
        off_rad: range below which walking turns to standing, rad, <= on_rad.
    """

    def __init__(self, dt_s: float, window_s: float = 1.0, on_rad: float = WALKING_ON_RAD,
                 off_rad: float = WALKING_OFF_RAD) -> None:
        _check_positive("dt_s", dt_s)
        _check_positive("window_s", window_s)
        if not 0 < off_rad <= on_rad:
            raise ValueError(f"off_rad = {off_rad!r} rad and on_rad = {on_rad!r} rad must satisfy "
                             "0 < off_rad <= on_rad")
        self.on_rad = on_rad
        self.off_rad = off_rad
        self._size = max(1, round(window_s / dt_s))  # samples in the window
        self.reset()

    def reset(self) -> None:
        """Standing, empty window."""
        self.walking = False
        self._index = -1  # of the newest sample; the first counts as `_size` samples
        # (index, difference) of the samples that can still be the window's largest (values
        # decreasing from the front) and smallest (increasing).
        self._highs: deque[tuple[int, float]] = deque()
        self._lows: deque[tuple[int, float]] = deque()

    def step(self, difference_rad: float | None) -> bool:
        """True while walking, after this tick's (left − right) hip angle, rad (None for a sample
        with invalid angles: nothing changes)."""
        if difference_rad is None:
            return self.walking
        index = self._index = self._index + (self._size if self._index < 0 else 1)
        highs, lows, oldest = self._highs, self._lows, index - self._size
        while highs and highs[-1][1] <= difference_rad:
            highs.pop()
        while lows and lows[-1][1] >= difference_rad:
            lows.pop()
        entry = (index, difference_rad)
        highs.append(entry)
        lows.append(entry)
        if highs[0][0] <= oldest:  # at most one sample leaves the window per tick
            highs.popleft()
        if lows[0][0] <= oldest:
            lows.popleft()
        spread = highs[0][1] - lows[0][1]
        self.walking = spread > (self.off_rad if self.walking else self.on_rad)
        return self.walking
