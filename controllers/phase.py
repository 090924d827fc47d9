"""Gait-phase controller: an adaptive oscillator tracks the stride, a fixed profile gives torque.

Oscillator (Righetti et al. 2006 adaptive frequency oscillators, pooled as in Ronsse et al. 2011,
IEEE TBME 58(4):1001), learning the signal x = theta_l − theta_r (posture cancels, the stride's
fundamental doubles):

    x_hat = a_0 + sum_i a_i sin(phi_i),   e = x − x_hat,   s = max(sum_i a_i, A_MIN_RAD)
    phi_i' = i w + NU_PHI e / s cos(phi_i),   w' = NU_OMEGA e / s cos(phi_1)
    a_i' = ETA e sin(phi_i),   a_0' = ETA e                         (forward Euler, i = 1..3)

with NU_PHI = sqrt(24.2 NU_OMEGA) (Ronsse's critically damped choice). The fundamental's phase
phi_1 locks to the stride. In the reference gait (`exosim.reference`, Bovi's adult natural speed)
the fundamental of x is 2 A sin(2π p + psi) over the left gait phase p (0 = left heel strike), so
p = (phi_1 − psi) / 2π, and the right leg's phase is p + 0.5. On a synthetic hip curve at
0.6–1.2 Hz, starting from 0.9 Hz, it locks to the frequency within 0.3 % and to the phase within
about 0.015 cycle in 10 s. Samples with invalid angles leave it running free (e = 0).

Torque profile per leg over its gait phase p (two periodic Gaussian bumps, hip flexion positive):

    tau(p) = −extension_nm · g(p − extension_phase) + flexion_nm · g(p − flexion_phase),
    g(d) = exp(−d² / (2 width²)), d wrapped to [−0.5, 0.5)

Defaults: 8 Nm extension at 10 % of the stride (loading response, when the hip extensors work
hardest) and 4 Nm flexion at 60 % (toe-off, the hip flexors' pull-off), width 0.08 stride (full
width at half maximum 19 %), like the study's peaks of 7.8 Nm in stance and 4.3 Nm in swing.

The tick runs on Python floats (`math`, tuples): on three harmonics and two legs numpy's cost
per call (about 0.5 µs) is far above the arithmetic; `profile` and `gait_phase` give the same
values as arrays.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.base import GuardedController
from controllers.midlevel import check_range
from exosim import reference
from exosim.control import EncoderSample
from exosim.exo import ExoSpec
from exosim.subject import Subject

N_HARMONICS = 3
NU_OMEGA = 10.0
"""Frequency adaptation gain, 1/s² per unit of normalised error."""
NU_PHI = math.sqrt(24.2 * NU_OMEGA)
"""Phase adaptation gain, 1/s per unit of normalised error."""
ETA = 2.0
"""Amplitude learning rate, 1/s."""
A_MIN_RAD = 0.05
"""Floor of the amplitude normaliser, rad (bounds the phase gain while amplitudes are small)."""
A_START_RAD = 0.3
"""Starting amplitude of the fundamental, rad (a walking-sized guess)."""
FREQUENCY_RANGE_HZ = (0.3, 2.0)
"""The stride frequency estimate is kept in this range, Hz (walking: about 0.6–1.2)."""
NATURAL_SPEED_STAR = 0.409
"""Bovi's natural-speed task, dimensionless speed v*."""
_HIP = reference.joint_coefficients(NATURAL_SPEED_STAR)["hip_flexion"]
PSI_RAD = math.atan2(_HIP[1], _HIP[2])
"""Phase of the fundamental of theta_l − theta_r at left heel strike, rad (a1 cos + b1 sin =
A sin(x + psi))."""
_TAU = 2 * math.pi


class AdaptiveOscillator:
    """Learns the phase and frequency of a periodic signal (see the module docstring).

    Args:
        dt_s: step, s.
        frequency_hz: starting frequency, Hz.

    Attributes:
        phase_rad: phases phi_i of the harmonics, rad in [0, 2π), a tuple of N_HARMONICS floats.
        omega_rad_s: frequency w, rad/s.
        offset_rad, amplitude_rad: a_0, rad, and a_i, rad (a tuple of N_HARMONICS floats), of
            the learnt signal.
    """

    def __init__(self, dt_s: float, frequency_hz: float) -> None:
        self.dt_s = dt_s
        self._start_omega = 2 * math.pi * frequency_hz
        self._omega_range = tuple(2 * math.pi * f for f in FREQUENCY_RANGE_HZ)
        self.reset()

    def reset(self) -> None:
        """Back to the starting frequency, zero phases, a walking-sized fundamental."""
        self.phase_rad = (0.0,) * N_HARMONICS
        self.omega_rad_s = self._start_omega
        self.offset_rad = 0.0
        self.amplitude_rad = (A_START_RAD,) + (0.0,) * (N_HARMONICS - 1)

    @property
    def frequency_hz(self) -> float:
        """Estimated frequency of the signal, Hz."""
        return self.omega_rad_s / (2 * math.pi)

    def step(self, x: float | None) -> None:
        """Advance one step on this tick's signal `x`, rad (None: run free).

        The N_HARMONICS = 3 harmonics are written out: on Python floats that is a third of the
        cost of loops over them."""
        (phi_1, phi_2, phi_3), (a_1, a_2, a_3) = self.phase_rad, self.amplitude_rad
        sin_1, sin_2, sin_3 = math.sin(phi_1), math.sin(phi_2), math.sin(phi_3)
        cos_1 = math.cos(phi_1)
        error = 0.0 if x is None else x - self.offset_rad - (a_1 * sin_1 + a_2 * sin_2
                                                             + a_3 * sin_3)
        normalised = error / max(a_1 + a_2 + a_3, A_MIN_RAD)
        dt, omega, phase_gain = self.dt_s, self.omega_rad_s, NU_PHI * normalised
        self.phase_rad = ((phi_1 + dt * (omega + phase_gain * cos_1)) % _TAU,
                          (phi_2 + dt * (2 * omega + phase_gain * math.cos(phi_2))) % _TAU,
                          (phi_3 + dt * (3 * omega + phase_gain * math.cos(phi_3))) % _TAU)
        low, high = self._omega_range
        self.omega_rad_s = min(max(omega + dt * NU_OMEGA * normalised * cos_1, low), high)
        amplitude_gain = dt * ETA * error
        self.amplitude_rad = (a_1 + amplitude_gain * sin_1, a_2 + amplitude_gain * sin_2,
                              a_3 + amplitude_gain * sin_3)
        self.offset_rad += amplitude_gain


class GaitPhaseController(GuardedController):
    """Torque from a fixed profile over the oscillator's gait phase, behind gate and safety layer.

    Args:
        extension_nm: peak extension torque, Nm, >= 0.
        flexion_nm: peak flexion torque, Nm, >= 0.
        extension_phase: gait phase of the extension peak, cycles, in [0, 1].
        flexion_phase: gait phase of the flexion peak, cycles, in [0, 1].
        width: standard deviation of each bump, cycles, in (0, 0.5].
        start_frequency_hz: the oscillator's first guess of the stride frequency, Hz, in
            `FREQUENCY_RANGE_HZ`.
        exo: the device (default `ExoSpec()`).
    """

    def __init__(self, extension_nm: float = 8.0, flexion_nm: float = 4.0,
                 extension_phase: float = 0.10, flexion_phase: float = 0.60, width: float = 0.08,
                 start_frequency_hz: float = 0.9, exo: ExoSpec | None = None) -> None:
        super().__init__(exo)
        check_range("extension_nm", extension_nm, (0.0, math.inf), " Nm")
        check_range("flexion_nm", flexion_nm, (0.0, math.inf), " Nm")
        check_range("extension_phase", extension_phase, (0.0, 1.0))
        check_range("flexion_phase", flexion_phase, (0.0, 1.0))
        check_range("width", width, (1e-3, 0.5))
        check_range("start_frequency_hz", start_frequency_hz, FREQUENCY_RANGE_HZ, " Hz")
        self._peaks_nm = np.array([-extension_nm, flexion_nm])
        self._centres = np.array([extension_phase, flexion_phase])
        self._bumps = ((-extension_nm, extension_phase), (flexion_nm, flexion_phase))
        self.width = width
        self.start_frequency_hz = start_frequency_hz

    def reset(self, subject: Subject, dt: float) -> None:
        super().reset(subject, dt)
        self.oscillator = AdaptiveOscillator(dt, self.start_frequency_hz)

    def _left_phase(self) -> float:
        """The left leg's gait phase, cycles in [0, 1) (the right one is half a cycle on)."""
        return (self.oscillator.phase_rad[0] - PSI_RAD) / (2 * math.pi) % 1.0

    def gait_phase(self) -> np.ndarray:
        """Current gait phase (left, right), cycles in [0, 1), 0 = that leg's heel strike."""
        left = self._left_phase()
        return np.array([left, (left + 0.5) % 1.0])

    def profile(self, phase: np.ndarray) -> np.ndarray:
        """Profile torque, Nm, at gait phases `phase` (...,), cycles."""
        d = (np.asarray(phase)[..., None] - self._centres + 0.5) % 1.0 - 0.5  # (..., 2 bumps)
        return np.exp(-0.5 * (d / self.width) ** 2) @ self._peaks_nm

    def _profile_nm(self, phase: float) -> float:
        """`profile` at one gait phase, cycles, on Python floats (the tick's path)."""
        torque_nm, width = 0.0, self.width
        for peak_nm, centre in self._bumps:
            d = (phase - centre + 0.5) % 1.0 - 0.5
            torque_nm += peak_nm * math.exp(-0.5 * (d / width) ** 2)
        return torque_nm

    def torque(self, sample: EncoderSample, left_rad: float, right_rad: float,
               valid: bool) -> tuple[float, float]:
        self.oscillator.step(left_rad - right_rad if valid else None)
        phase = self._left_phase()
        return self._profile_nm(phase), self._profile_nm((phase + 0.5) % 1.0)
