"""The study's controller with the GMF high level: M_hat = D(E(X), q) from encoder angles.

Per tick: encoder angles -> `exosim.sensors.Differentiator` (the same causal low-pass
and backward differences as the training data's `exosim.sensors.differentiate`) -> (angle,
velocity, acceleration) of both hips -> the numpy GRU estimator (both legs in one product, the
right leg reading the mirrored input) -> decoder with the wearer's q = [mass, height], as the
exact linear pieces `Decoder.for_body` finds at reset -> hip moment (left, right), Nm/kg ->
`AssistController`'s mid level. Between the stages the values are Python floats.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from controllers.base import AssistController
from controllers.gru_numpy import Decoder, GRUEstimator
from controllers.midlevel import AssistanceParams
from controllers.safety import floats, pair
from controllers.weights import check_body_parameters, check_rate, load_weights
from exosim.control import EncoderSample
from exosim.exo import ExoSpec
from exosim.sensors import Differentiator
from exosim.subject import Subject

DEFAULT_WEIGHTS = Path(__file__).resolve().parents[1] / "assets" / "weights" / "gmf_gru.safetensors"


class GMFController(AssistController):
    """`AssistController` whose estimate is the GMF model of a GRU weights file.

    Args:
        weights: the weights file (`controllers.weights`); b1, gmf and gmf_invertible GRU models.
        mode: "streaming" (default: one carried hidden state, O(1) per tick; for the shipped
            weights within 1e-4 Nm/kg of the windowed model, tests/test_controllers.py) or
            "exact" (equals the windowed model by construction, O(window) per tick); see
            `controllers.gru_numpy`.
        params, exo, **overrides: as `AssistController` (`gain_k`, `delay_s`, `cutoff_hz`).

    `reset` refuses a control rate other than the training rate and body parameters far outside
    the trained range (ValueError), and warns when they are slightly outside. Until both hips have
    given a finite reading the estimate is NaN (no assistance). Each tick's `torque` estimates
    from the angles that `step` has read, `estimate(sample)` from the sample's: both through
    `_moments`.
    """

    def __init__(self, weights: str | Path = DEFAULT_WEIGHTS, mode: str = "streaming",
                 params: AssistanceParams | None = None, exo: ExoSpec | None = None,
                 **overrides: float) -> None:
        super().__init__(params, exo, **overrides)
        self.weights = load_weights(weights)
        self._estimator = GRUEstimator(self.weights, mode)
        self._decoder = Decoder(self.weights)

    def reset(self, subject: Subject, dt: float) -> None:
        super().reset(subject, dt)
        check_rate(self.weights, 1.0 / dt)
        check_body_parameters(self.weights, subject.mass_kg, subject.height_m)
        self._decode = self._decoder.for_body(subject.body_parameters)  # q = [mass kg, height m]
        self._differentiator = Differentiator(1.0 / dt)
        self._estimator.reset()

    def estimate(self, sample: EncoderSample) -> np.ndarray:
        """Hip flexion moment (left, right), Nm/kg; NaN before the first finite readings."""
        return pair(*self._moments(*floats(sample.hip_angle_rad)))

    def torque(self, sample: EncoderSample, left_rad: float, right_rad: float,
               valid: bool) -> tuple[float, float]:
        left, right = self._moments(left_rad, right_rad)
        return self._assist(pair(left, right), left, right)

    def _moments(self, left_rad: float, right_rad: float) -> tuple[float, float]:
        """This tick's hip flexion moment (left, right), Nm/kg, from its hip angle readings
        (left, right), rad; NaN before the first finite readings."""
        kinematics = self._differentiator.step(left_rad, right_rad)  # `CHANNELS` order
        if not all(map(math.isfinite, kinematics)):
            return math.nan, math.nan
        return self._decode.pair(*self._estimator.tick_floats(kinematics))
