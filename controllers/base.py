"""Base classes of the assistive controllers.

`GuardedController`: any torque hook behind the walking gate and the safety layer,
    step(sample) = SafetyLayer(torque(sample) if walking else 0).
`AssistController`: the study's three levels, the high level as the hook `estimate`,
    torque(sample) = MidLevel(estimate(sample) × body mass).

A new moment estimator (GMF, oracle) subclasses `AssistController` and implements `estimate`
only; if it keeps state of its own it extends `reset` (calling `super().reset(subject, dt)`).

`step` is one pass on Python floats: it reads the hip angles and checks them once (for the
torque hook, the walking gate and the safety layer alike), and every stage takes and returns
floats;
the tick's only arrays are the estimate (`last_estimate_nm_per_kg`, which `exosim.sim` logs) and
the command. On two joints a numpy call costs more than the arithmetic (about 0.3 µs standalone,
twice that inside the closed loop, where the physics between ticks evicts the caches).
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod

import numpy as np

from controllers.midlevel import AssistanceParams, MidLevel
from controllers.safety import SafetyLayer, WalkingDetector, angles_valid, floats, pair
from exosim.control import EncoderSample
from exosim.exo import ExoSpec
from exosim.subject import Subject

MOMENT_LIMIT_NM_PER_KG = 5.0
"""Estimates are clipped to ±this, Nm/kg, before the mid level: above any walking (1–1.5) or
running (about 3) hip moment, and it keeps the filter state finite whatever the estimate."""


def _bounded(moment_nm_per_kg: float) -> float:
    """An estimate, Nm/kg, clipped to ±`MOMENT_LIMIT_NM_PER_KG`; 0 when not finite (`clip`
    written out: one call fewer per leg and tick)."""
    if not math.isfinite(moment_nm_per_kg):
        return 0.0
    limit = MOMENT_LIMIT_NM_PER_KG
    return -limit if moment_nm_per_kg < -limit else limit if moment_nm_per_kg > limit \
        else moment_nm_per_kg


class GuardedController(ABC):
    """A torque hook behind the walking gate and the safety layer (Controller protocol).

    Args:
        exo: the device (default `ExoSpec()`); its peak torque and torque rate limit set the
            safety layer.

    Attributes (after `reset`):
        subject: the wearer.
        dt_s: control period, s.
    """

    def __init__(self, exo: ExoSpec | None = None) -> None:
        self.exo = exo or ExoSpec()

    def reset(self, subject: Subject, dt: float) -> None:
        """Start of a run: the wearer and the control period `dt`, s. Call before `step`."""
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt = {dt!r} s must be a finite number > 0")
        self.subject = subject
        self.dt_s = dt
        self._safety = SafetyLayer(self.exo.peak_torque_nm, self.exo.torque_rate_limit_nm_per_s,
                                   dt)
        self._walking = WalkingDetector(dt)

    def step(self, sample: EncoderSample) -> np.ndarray:
        """Torque command (left, right), Nm, shape (2,).

        One pass on Python floats: the hip angles are read and checked once, for the torque
        hook, the walking gate and the safety layer alike."""
        left, right = floats(sample.hip_angle_rad)
        valid = angles_valid(left, right)
        torque_left, torque_right = self.torque(sample, left, right, valid)
        if not self._walking.step(left - right if valid else None):
            torque_left = torque_right = 0.0
        return pair(*self._safety.step(torque_left, torque_right, sample.time_s, valid))

    @abstractmethod
    def torque(self, sample: EncoderSample, left_rad: float, right_rad: float,
               valid: bool) -> tuple[float, float]:
        """Wanted torque (left, right), Nm, before gate and safety, as two floats; runs every
        tick. `left_rad`, `right_rad`: the sample's hip angles as floats, rad; `valid`: whether
        they pass `angles_valid`."""


class AssistController(GuardedController):
    """tau = SafetyLayer(lowpass(k · M_hat(t − delta) · mass)), gated off while standing.

    Args:
        params: mid-level parameters (default `AssistanceParams()`).
        exo: the device (default `ExoSpec()`).
        **overrides: fields of `AssistanceParams` by name (`gain_k`, `delay_s`, `cutoff_hz`),
            applied on top of `params`: flat keywords, so that
            `make_controller("oracle", gain_k=0.2, delay_s=0.0)` works from a command line.

    A non-finite estimate counts as no estimate (0 Nm/kg); finite ones are clipped to
    ±`MOMENT_LIMIT_NM_PER_KG`.
    """

    def __init__(self, params: AssistanceParams | None = None, exo: ExoSpec | None = None,
                 **overrides: float) -> None:
        super().__init__(exo)
        self.params = dataclasses.replace(params or AssistanceParams(), **overrides)

    def reset(self, subject: Subject, dt: float) -> None:
        super().reset(subject, dt)
        self._mid_level = MidLevel(self.params, dt)
        self.last_estimate_nm_per_kg = np.full(2, np.nan)

    def torque(self, sample: EncoderSample, left_rad: float, right_rad: float,
               valid: bool) -> tuple[float, float]:
        estimate = self.estimate(sample)
        left, right = floats(estimate)
        return self._assist(estimate, left, right)

    def _assist(self, estimate: np.ndarray, left_nm_per_kg: float,
                right_nm_per_kg: float) -> tuple[float, float]:
        """Mid-level torque (left, right), Nm, of this tick's estimate, Nm/kg: the array (kept
        as `last_estimate_nm_per_kg`) and its two entries as floats."""
        self.last_estimate_nm_per_kg = estimate  # read by exosim.sim for moment_rmse_nm_per_kg
        mass = self.subject.mass_kg
        return self._mid_level.step(_bounded(left_nm_per_kg) * mass,
                                    _bounded(right_nm_per_kg) * mass)

    @abstractmethod
    def estimate(self, sample: EncoderSample) -> np.ndarray:
        """High level: hip flexion moment (left, right), Nm/kg, shape (2,)."""
