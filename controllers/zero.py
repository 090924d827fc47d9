"""Assist-off: the exo is worn and powered but commands no torque."""

from __future__ import annotations

import numpy as np

from exosim.control import EncoderSample
from exosim.subject import Subject


class ZeroController:
    """Always 0 Nm (Controller protocol)."""

    def reset(self, subject: Subject, dt: float) -> None:
        """Nothing to prepare."""

    def step(self, sample: EncoderSample) -> np.ndarray:
        """(0, 0) Nm."""
        return np.zeros(2)
