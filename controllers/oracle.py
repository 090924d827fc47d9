"""The study's controller with a perfect high level: the true moment instead of an estimate.

An upper bound for any estimator: what the mid level and the safety layer make of exact moments.
"""

from __future__ import annotations

import numpy as np

from controllers.base import AssistController
from exosim.control import EncoderSample


class OracleController(AssistController):
    """`AssistController` whose estimate is `sample.hip_moment_true_nm_per_kg` (privileged)."""

    def estimate(self, sample: EncoderSample) -> np.ndarray:
        """The true hip flexion moment (left, right), Nm/kg."""
        if sample.hip_moment_true_nm_per_kg is None:
            raise ValueError("OracleController needs EncoderSample.hip_moment_true_nm_per_kg "
                             "(the simulator's true moment), but the sample has None")
        return sample.hip_moment_true_nm_per_kg
