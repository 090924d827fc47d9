"""Treadmill belt-speed schedules: steady holds joined by C2-smooth ramps.

Transitions use the quintic smoothstep S(s) = 6s^5 - 15s^4 + 10s^3 (s = 0..1), whose first and
second derivatives vanish at both ends, so speed is C2 and acceleration and jerk are continuous.
Speed, acceleration, jerk and belt travel (distance) are all evaluated analytically.

Ramp placement
    In a `SpeedProfile` each transition STARTS at the knot of the segment it leads into and takes
    the first `ramp_s` of that segment; the first segment has no ramp. The factories below
    (`constant`, `study`, `start_stop`) ADD the ramps between holds, so every steady window lasts
    exactly the requested hold (or stand) time and the total duration is
    sum(holds) + (number of holds - 1) * ramp_s. For `study()` that is 28 * 30 s = 840 s of holds
    plus 27 * 3 s = 81 s of ramps: 921 s in all.

Study protocol (Camargo et al. 2021, as used in the GMF paper)
    7 trials of 4 speeds: the first 0.50, 1.20, 1.55, 0.85 m/s, every later trial each speed
    +0.05 m/s, giving `STUDY_SPEEDS_M_S`, the 28 speeds 0.50-1.85 m/s in 0.05 m/s steps, each
    once. The belt ramps straight from one speed to the next, also between trials (no stop), so
    the whole protocol is one continuous schedule.

Times outside [0, duration_s] (and NaN times) raise ValueError rather than being clipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from exosim.smooth import smoothstep_curvature, smoothstep_integral, smoothstep_slope

SPEED_RANGE_M_S = (0.5, 1.85)
DEFAULT_RAMP_S = 3.0
PROTOCOLS = ("constant", "study", "start-stop", "short")
FIXED_PROTOCOLS = ("study", "short")
"""Protocols whose speeds and durations are fixed (speed and duration options do not apply)."""

_STUDY_FIRST_TRIAL_M_S = (0.50, 1.20, 1.55, 0.85)
_STUDY_TRIALS = 7
_STUDY_STEP_M_S = 0.05
STUDY_SPEEDS_M_S = tuple(round(v + _STUDY_STEP_M_S * trial, 2)
                         for trial in range(_STUDY_TRIALS) for v in _STUDY_FIRST_TRIAL_M_S)
"""The study's 28 hold speeds in the order they are run, m/s."""
SHORT_SPEEDS_M_S = (0.8, 1.2, 1.6)
"""The hold speeds of the "short" protocol (quick datasets and tests), m/s."""

_MAKE_PROTOCOL_DEFAULTS = {"speed_m_s": 1.25, "duration_s": 10.0}


def _smoothstep(s: np.ndarray) -> np.ndarray:
    """`exosim.smooth.smoothstep` in Horner form, s^3 (10 + s (-15 + 6s)).

    Kept because belt speeds made with it are in the training labels: the expanded form rounds
    differently (1e-15 m/s), which moves the start-stop protocol's moments by up to 7e-6 Nm.
    """
    return s**3 * (10.0 + s * (-15.0 + 6.0 * s))


def _check_positive(where: str, field: str, value: float) -> None:
    if not (0.0 < value < math.inf):  # also rejects NaN
        raise ValueError(f"{where}: {field} = {value!r} s must be positive and finite")


def _check_speed_range(where: str, field: str, value: float) -> None:
    low, high = SPEED_RANGE_M_S
    if not (low <= value <= high):  # also rejects NaN
        raise ValueError(f"{where}: {field} = {value!r} m/s is outside the allowed range "
                         f"[{low}, {high}] m/s")


@dataclass(frozen=True, eq=False)
class SpeedProfile:
    """Belt speed schedule: piecewise-constant holds joined by smooth (C2) ramps.

    Segment k runs from `knots_s[k]` to the next knot (the last one to `duration_s`). For k >= 1
    its first `ramp_s` is the quintic transition from `speeds_m_s[k - 1]` to `speeds_m_s[k]`
    (the ramp starts at the knot); the rest, and all of segment 0, is held at `speeds_m_s[k]`.

    Attributes:
        knots_s: start time of each segment, s; strictly increasing, first 0, last < duration_s.
        speeds_m_s: hold speed of each segment, m/s; in SPEED_RANGE_M_S, or 0 for standing.
        ramp_s: duration of each transition, s; > 0 and shorter than every segment after the first.
        duration_s: end of the schedule, s.
        name: label used in results.
    """

    knots_s: np.ndarray
    speeds_m_s: np.ndarray
    ramp_s: float
    duration_s: float
    name: str

    def __post_init__(self) -> None:
        where = f"SpeedProfile {self.name!r}"
        knots = np.array(self.knots_s, dtype=float)
        speeds = np.array(self.speeds_m_s, dtype=float)
        if knots.ndim != 1 or knots.shape != speeds.shape or knots.size == 0:
            raise ValueError(f"{where}: knots_s (shape {knots.shape}) and speeds_m_s (shape "
                             f"{speeds.shape}) must be 1-D, non-empty and of equal length")
        _check_positive(where, "ramp_s", self.ramp_s)
        _check_positive(where, "duration_s", self.duration_s)
        if knots[0] != 0.0:
            raise ValueError(f"{where}: knots_s[0] = {knots[0].item()!r} s must be 0")
        ends = np.append(knots[1:], self.duration_s)
        lengths = ends - knots
        if not np.all(lengths > 0.0):  # also rejects NaN
            bad = int(np.flatnonzero(~(lengths > 0.0))[0])
            start, end = knots[bad].item(), ends[bad].item()
            raise ValueError(f"{where}: knots_s must be strictly increasing and below duration_s "
                             f"= {self.duration_s!r} s; segment {bad} runs from {start!r} s to "
                             f"{end!r} s")
        if np.any(lengths[1:] <= self.ramp_s):
            bad = 1 + int(np.argmax(lengths[1:] <= self.ramp_s))
            raise ValueError(f"{where}: ramp_s = {self.ramp_s!r} s must be shorter than every "
                             f"segment it starts; segment {bad} lasts {lengths[bad].item()!r} s")
        for k, speed in enumerate(speeds.tolist()):
            if speed != 0.0:
                _check_speed_range(where, f"speeds_m_s[{k}]", speed)
        knots.flags.writeable = False
        speeds.flags.writeable = False
        object.__setattr__(self, "knots_s", knots)
        object.__setattr__(self, "speeds_m_s", speeds)
        object.__setattr__(self, "ramp_s", float(self.ramp_s))
        object.__setattr__(self, "duration_s", float(self.duration_s))

    def _segment_ends(self) -> np.ndarray:
        """End time of each segment, s."""
        return np.append(self.knots_s[1:], self.duration_s)

    def _steps(self) -> np.ndarray:
        """Speed change made by the ramp at the start of each segment, m/s (0 for the first)."""
        return np.diff(self.speeds_m_s, prepend=self.speeds_m_s[:1])

    def _travel(self, target, step, elapsed) -> np.ndarray:
        """Belt travel since the start of a segment, m: the exact integral of its speed."""
        s = np.clip(elapsed / self.ramp_s, 0.0, 1.0)
        return (target - step) * elapsed + step * (self.ramp_s * smoothstep_integral(s)
                                                   + elapsed - self.ramp_s * s)

    def _locate(self, time_s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per time: segment index, time since the segment started (s), ramp fraction (0..1)."""
        t = np.asarray(time_s, dtype=float)
        inside = (t >= 0.0) & (t <= self.duration_s)  # False for NaN
        if not np.all(inside):
            bad = float(t[~inside].flat[0])
            raise ValueError(f"SpeedProfile {self.name!r}: time {bad!r} s is outside "
                             f"[0, {self.duration_s!r}] s")
        k = np.searchsorted(self.knots_s, t, side="right") - 1
        elapsed = t - self.knots_s[k]
        return k, elapsed, np.clip(elapsed / self.ramp_s, 0.0, 1.0)

    def speed(self, time_s) -> np.ndarray:
        """Belt speed, m/s, same shape as `time_s` (s)."""
        k, _, s = self._locate(time_s)
        # written about the target speed so that steady windows hold it exactly
        return self.speeds_m_s[k] - self._steps()[k] * (1.0 - _smoothstep(s))

    def acceleration(self, time_s) -> np.ndarray:
        """Belt acceleration, m/s^2, same shape as `time_s` (s)."""
        k, _, s = self._locate(time_s)
        return self._steps()[k] * smoothstep_slope(s) / self.ramp_s

    def jerk(self, time_s) -> np.ndarray:
        """Belt jerk, m/s^3, same shape as `time_s` (s)."""
        k, _, s = self._locate(time_s)
        return self._steps()[k] * smoothstep_curvature(s) / self.ramp_s**2

    def distance(self, time_s) -> np.ndarray:
        """Belt travel since t = 0, m, same shape as `time_s` (s)."""
        k, elapsed, _ = self._locate(time_s)
        steps = self._steps()
        whole = self._travel(self.speeds_m_s, steps, self._segment_ends() - self.knots_s)
        before = np.concatenate(([0.0], np.cumsum(whole[:-1])))
        return before[k] + self._travel(self.speeds_m_s[k], steps[k], elapsed)

    def holds(self) -> list[tuple[float, float, float]]:
        """(start_s, end_s, speed_m_s) of the steady part of each segment, ramps excluded."""
        starts = self.knots_s + np.where(np.arange(self.knots_s.size) > 0, self.ramp_s, 0.0)
        return [(float(a), float(b), float(v))
                for a, b, v in zip(starts, self._segment_ends(), self.speeds_m_s, strict=True)]


def _chain(name: str, speeds_m_s: tuple[float, ...], holds_s: tuple[float, ...],
           ramp_s: float) -> SpeedProfile:
    """Holds of the given speeds (m/s) and steady durations (s), with a ramp_s (s) added between
    consecutive holds."""
    if len(holds_s) > 1 and ramp_s > min(holds_s):  # other checks: callers and SpeedProfile
        raise ValueError(f"{name}: ramp_s = {ramp_s!r} s is longer than the shortest hold, "
                         f"{min(holds_s)!r} s; it must not exceed any hold")
    lengths = np.array(holds_s, dtype=float) + np.where(np.arange(len(holds_s)) > 0, ramp_s, 0.0)
    knots = np.concatenate(([0.0], np.cumsum(lengths[:-1])))
    return SpeedProfile(knots, np.array(speeds_m_s, dtype=float), ramp_s, float(lengths.sum()),
                        name)


def constant(speed_m_s: float, duration_s: float) -> SpeedProfile:
    """One hold at speed_m_s (m/s, in SPEED_RANGE_M_S) for duration_s (s).

    There are no transitions; ramp_s is set to DEFAULT_RAMP_S and never used."""
    _check_speed_range("constant", "speed_m_s", speed_m_s)
    _check_positive("constant", "duration_s", duration_s)
    return _chain("constant", (speed_m_s,), (duration_s,), DEFAULT_RAMP_S)


def study(hold_s: float = 30.0, ramp_s: float = DEFAULT_RAMP_S) -> SpeedProfile:
    """The 28 `STUDY_SPEEDS_M_S`, each held hold_s (s), joined by ramp_s (s) ramps.

    Duration 28 hold_s + 27 ramp_s (921 s by default)."""
    _check_positive("study", "hold_s", hold_s)
    return _chain("study", STUDY_SPEEDS_M_S, (hold_s,) * len(STUDY_SPEEDS_M_S), ramp_s)


def start_stop(speed_m_s: float = 1.25, hold_s: float = 10.0, stand_s: float = 5.0,
               ramp_s: float = DEFAULT_RAMP_S) -> SpeedProfile:
    """Stand stand_s (s), ramp up to speed_m_s (m/s), hold hold_s (s), ramp down, stand stand_s.

    Duration 2 stand_s + hold_s + 2 ramp_s (26 s by default)."""
    _check_speed_range("start_stop", "speed_m_s", speed_m_s)
    _check_positive("start_stop", "hold_s", hold_s)
    _check_positive("start_stop", "stand_s", stand_s)
    return _chain("start-stop", (0.0, speed_m_s, 0.0), (stand_s, hold_s, stand_s), ramp_s)


def short(hold_s: float = 10.0, ramp_s: float = 1.0) -> SpeedProfile:
    """The 3 `SHORT_SPEEDS_M_S`, each held hold_s (s), joined by ramp_s (s) ramps: a quick
    stand-in for the study's protocol (32 s by default)."""
    _check_positive("short", "hold_s", hold_s)
    return _chain("short", SHORT_SPEEDS_M_S, (hold_s,) * len(SHORT_SPEEDS_M_S), ramp_s)


def make_protocol(name: str, *, speed_m_s: float = _MAKE_PROTOCOL_DEFAULTS["speed_m_s"],
                  duration_s: float = _MAKE_PROTOCOL_DEFAULTS["duration_s"]) -> SpeedProfile:
    """The protocol called `name` (one of PROTOCOLS).

    "constant": speed_m_s (m/s) for duration_s (s). "start-stop": `start_stop` with speed_m_s held
    for duration_s. "study" and "short": `study()` and `short()`, whose speeds and holds are
    fixed, so speed_m_s and duration_s must be left at their defaults.
    """
    if name == "constant":
        return constant(speed_m_s, duration_s)
    if name == "start-stop":
        return start_stop(speed_m_s, hold_s=duration_s)
    if name in FIXED_PROTOCOLS:
        given = {"speed_m_s": speed_m_s, "duration_s": duration_s}
        for field, value in given.items():
            if value != _MAKE_PROTOCOL_DEFAULTS[field]:
                raise ValueError(f"make_protocol: {field} = {value!r} cannot be set for {name!r} "
                                 f"(its speeds and holds are fixed); leave it at "
                                 f"{_MAKE_PROTOCOL_DEFAULTS[field]!r}")
        return study() if name == "study" else short()
    raise ValueError(f"make_protocol: unknown protocol {name!r}; allowed: {PROTOCOLS}")
