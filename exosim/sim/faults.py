"""Faults in the closed loop: `Fault` (one fault over a span of a run, `SimConfig.faults`), how
`Simulation` applies them, and the metrics of each faulted span (`FAULT_METRIC_KEYS`).

| kind | acts on (both hips) | value (default) |
|---|---|---|
| `noise` | the encoder reading the controller sees: + white noise | SD, rad (0.05) |
| `dropout` | the reading is lost (NaN) | — |
| `stuck` | the reading freezes (its time stamp advances) | angle, rad (the first faulty reading) |
| `delay` | the whole sample (time stamp, angles, true moment) arrives late | latency, s (0.2) |
| `saturation` | the motor's applied torque: its peak drops | the peak, Nm (2) |

Encoder faults wrap the sample the loop hands the controller (`SampleFaults`), saturation the
motor's peak (`MotorFaults`), both built only for runs that have such faults: a run without
faults runs the same loop as before, at the same cost. Spans are [start, start + duration) in
control ticks (times rounded to the tick).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from exosim.control import EncoderSample

FAULT_KINDS = ("noise", "dropout", "stuck", "delay", "saturation")
ENCODER_FAULTS = ("noise", "dropout", "stuck", "delay")
DEFAULT_VALUES = {"noise": 0.05, "dropout": None, "stuck": None, "delay": 0.2, "saturation": 2.0}
"""Each kind's value when none is given (units as in the module's table)."""
DEFAULT_START_S = 5.0
DEFAULT_DURATION_S = 2.0
"""The span of a fault given by its kind alone, s."""
SAFE_TORQUE_NM = 0.01
"""|command| at or below which the controller counts as in its safe state (zero torque), Nm."""
ON_REFERENCE_M = 0.05
"""Largest pelvis drift from its reference, m, for a person who kept walking (normal walking on
the support: about 4 mm)."""
FAULT_METRIC_KEYS = ("start_s", "duration_s", "peak_exo_torque_nm", "time_to_safe_s",
                     "pelvis_drift_max_m", "kept_walking")
"""Keys of each faulted span's metrics (`SimResult.fault_metrics`): the peak |applied exo torque|
at the ends of the span's ticks, Nm; the time from the fault's start until the command stays within
`SAFE_TORQUE_NM` on both hips to the span's end, s (NaN if it does not); the largest pelvis
drift from its reference from the fault's start to the run's end, m; and 1.0 when the run
reached its end with that drift within `ON_REFERENCE_M`, else 0.0."""
_FAULT_STREAM = 17
"""Second seed word of the noise faults' generator (the run's seed is the first)."""


@dataclass(frozen=True)
class Fault:
    """One fault over [start_s, start_s + duration_s) of a run (kinds: the module's table).

    Attributes:
        kind: one of `FAULT_KINDS`.
        start_s: start, s, >= 0.
        duration_s: length, s, > 0.
        value: the kind's parameter (`DEFAULT_VALUES` when None); dropout takes none.
    """

    kind: str
    start_s: float = DEFAULT_START_S
    duration_s: float = DEFAULT_DURATION_S
    value: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"Fault.kind = {self.kind!r}; allowed: {FAULT_KINDS}")
        for name, low, strict in (("start_s", 0.0, False), ("duration_s", 0.0, True)):
            number = getattr(self, name)
            if isinstance(number, bool) or not isinstance(number, int | float) \
                    or not math.isfinite(number) or number < low or (strict and number == low):
                raise ValueError(f"Fault.{name} = {number!r} s must be a finite number "
                                 f"{'>' if strict else '>='} {low:g} s")
        if self.value is None:
            object.__setattr__(self, "value", DEFAULT_VALUES[self.kind])
        elif self.kind == "dropout":
            raise ValueError(f"Fault.value = {self.value!r}: a dropout takes no value")
        elif isinstance(self.value, bool) or not isinstance(self.value, int | float) \
                or not math.isfinite(self.value) \
                or (self.kind != "stuck" and self.value < 0):
            raise ValueError(f"Fault.value = {self.value!r} for {self.kind!r} must be a finite "
                             f"number{'' if self.kind == 'stuck' else ' >= 0'}")

    @classmethod
    def parse(cls, text: str) -> Fault:
        """`KIND[:start_s:duration_s[:value]]` (`exosim simulate --fault`), e.g. `dropout:5:1`,
        `noise:5:2:0.1`."""
        kind, *numbers = text.split(":")
        if len(numbers) not in (0, 2, 3):
            raise ValueError(f"--fault {text!r} must be KIND[:start_s:duration_s[:value]] "
                             f"with KIND one of {', '.join(FAULT_KINDS)}")
        try:
            values = [float(n) for n in numbers]
        except ValueError:
            raise ValueError(f"--fault {text!r}: start, duration and value must be numbers") \
                from None
        return cls(kind, *values)

    def ticks(self, rate_hz: float) -> range:
        """The control ticks of the span at `rate_hz`."""
        start = round(self.start_s * rate_hz)
        return range(start, start + max(1, round(self.duration_s * rate_hz)))


class SampleFaults:
    """The encoder faults of a run applied to each tick's sample from `source(i)` (what the
    controller sees); call with the tick index, in order from 0.

    Args:
        faults: the run's faults (those that are not encoder faults are ignored).
        rate_hz: control rate, Hz.
        seed: the run's seed (the noise faults draw from (seed, `_FAULT_STREAM`)).
        source: the fault-free sample of tick i.
    """

    def __init__(self, faults: tuple[Fault, ...], rate_hz: float, seed: int,
                 source: Callable[[int], EncoderSample]) -> None:
        self._spans = [(f, f.ticks(rate_hz)) for f in faults if f.kind in ENCODER_FAULTS]
        self._source = source
        self._rng = np.random.default_rng((seed, _FAULT_STREAM))
        self._delays = [round(f.value * rate_hz) if f.kind == "delay" else 0
                        for f, _ in self._spans]  # ticks
        self._history: deque[EncoderSample] = deque(maxlen=max(self._delays, default=0) + 1)
        self._stuck: dict[int, np.ndarray] = {}  # span index -> the frozen reading

    def __call__(self, i: int) -> EncoderSample:
        sample = self._source(i)
        self._history.append(sample)
        for index, (fault, span) in enumerate(self._spans):
            if i in span:
                sample = self._apply(index, fault, i == span.start, sample)
        return sample

    def _apply(self, index: int, fault: Fault, first: bool, sample: EncoderSample,
               ) -> EncoderSample:
        """`sample` under span `index`'s `fault` (`first`: at the span's first tick)."""
        kind = fault.kind
        if kind == "delay":
            history = self._history
            return history[max(0, len(history) - 1 - self._delays[index])]
        if kind == "noise":
            angle = sample.hip_angle_rad + fault.value * self._rng.standard_normal(2)
        elif kind == "dropout":
            angle = np.full(2, np.nan)
        else:  # stuck
            if first:
                self._stuck[index] = (np.full(2, fault.value) if fault.value is not None
                                      else sample.hip_angle_rad.copy())
            angle = self._stuck[index]
        return replace(sample, hip_angle_rad=angle)


class MotorFaults:
    """The motor's peak torque at each tick under the run's saturation faults.

    Args:
        faults: the run's faults (only `saturation` ones count).
        rate_hz: control rate, Hz.
        peak_nm: the motor's own peak torque, Nm.
    """

    def __init__(self, faults: tuple[Fault, ...], rate_hz: float, peak_nm: float) -> None:
        self._spans = [(f.value, f.ticks(rate_hz)) for f in faults if f.kind == "saturation"]
        self._peak_nm = peak_nm

    def peak_nm(self, i: int) -> float:
        """Peak torque during tick i, Nm."""
        return min((value for value, span in self._spans if i in span), default=self._peak_nm)


def fault_metrics(fault: Fault, rate_hz: float, command_nm: np.ndarray, torque_nm: np.ndarray,
                  drift_m: np.ndarray, failed: bool) -> dict[str, float]:
    """`FAULT_METRIC_KEYS` of `fault` in a run of `len(drift_m)` ticks: its commands and applied
    torques (T, 2), Nm, pelvis drift from the reference (T,), m, and whether it failed."""
    span = fault.ticks(rate_hz)
    start, stop = span.start, min(span.stop, len(drift_m))
    out = {"start_s": fault.start_s, "duration_s": fault.duration_s,
           "peak_exo_torque_nm": math.nan, "time_to_safe_s": math.nan,
           "pelvis_drift_max_m": math.nan, "kept_walking": 0.0}
    if start >= stop:  # the run ended before the fault
        return out
    if start + 1 < len(torque_nm):  # row i holds the torque at the start of tick i
        out["peak_exo_torque_nm"] = float(np.abs(torque_nm[start + 1:stop + 1]).max())
    unsafe = np.flatnonzero(np.abs(command_nm[start:stop]).max(axis=1) > SAFE_TORQUE_NM)
    safe_from = 0 if not len(unsafe) else int(unsafe[-1]) + 1
    if stop == span.stop and safe_from < stop - start:
        out["time_to_safe_s"] = safe_from / rate_hz
    drift = float(drift_m[start:].max())
    out["pelvis_drift_max_m"] = drift
    out["kept_walking"] = float(not failed and drift <= ON_REFERENCE_M)
    return out
