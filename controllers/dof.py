"""Delayed output feedback (Lim et al. 2019, IEEE T-RO 35(4):1055; Samsung GEMS, Exo-plore).

    y(t) = sin(theta_r(t) − theta_l(t)),   tau_l(t) = +kappa · y(t − Δt),   tau_r(t) = −tau_l(t)

with hip flexion positive. Without delay the hip that is behind (extended) gets flexion torque and
the hip in front extension torque, in phase with the person's own hip moment (about −stiffness ×
angle). Each hip angle is close to a sinusoid of the stride in antiphase with the other, so
y ≈ −2 (theta_l − its mean), and a delay of a quarter stride (0.25 s at the usual 1 Hz) makes the
torque follow hip velocity: flexion torque while a leg swings forward, extension torque while it
extends in stance, positive work on both. Exo-plore tunes kappa and Δt per person; the defaults
are that quarter-stride delay and a gain giving peaks of about 6.5 Nm (10 Nm · sin 40°, the
largest hip angle difference in walking), between the study's 4.3 (swing) and 7.8 Nm (stance).
"""

from __future__ import annotations

import math

from controllers.base import GuardedController
from controllers.midlevel import DELAY_RANGE_S, DelayLine, check_range
from exosim.control import EncoderSample
from exosim.exo import ExoSpec
from exosim.subject import Subject


class DelayedOutputFeedback(GuardedController):
    """tau_l = −tau_r = kappa · sin(theta_r − theta_l)(t − delay_s), behind gate and safety layer.

    Args:
        kappa_nm: feedback gain, Nm, >= 0.
        delay_s: feedback delay Δt, s, in [0, 1]; rounded to control ticks.
        exo: the device (default `ExoSpec()`).

    A sample with invalid hip angles feeds y = 0 into the delay line.
    """

    def __init__(self, kappa_nm: float = 10.0, delay_s: float = 0.25,
                 exo: ExoSpec | None = None) -> None:
        super().__init__(exo)
        check_range("kappa_nm", kappa_nm, (0.0, math.inf), " Nm")
        check_range("delay_s", delay_s, DELAY_RANGE_S, " s")
        self.kappa_nm = kappa_nm
        self.delay_s = delay_s

    def reset(self, subject: Subject, dt: float) -> None:
        super().reset(subject, dt)
        self._delay = DelayLine(round(self.delay_s / dt))

    def torque(self, sample: EncoderSample, left_rad: float, right_rad: float,
               valid: bool) -> tuple[float, float]:
        left_nm = self.kappa_nm * (math.sin(right_rad - left_rad) if valid else 0.0)
        return self._delay.step(left_nm, -left_nm)
