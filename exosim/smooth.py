"""The quintic smoothstep S(s) = 6s⁵ − 15s⁴ + 10s³ and its derivatives and integral (pure numpy).

S rises from 0 at s = 0 to 1 at s = 1 with its first and second derivatives zero at both ends, so
a transition shaped by it is C2: speed ramps (`exosim.protocols`), the blend toward standing
(`exosim.gait`), the double-support force share (`exosim.cycle_fit`, `exosim.dynamics`; the
smooth-transition assumption of Ren, Jones & Howard 2008). Callers clip s to [0, 1] where it may
leave that range.
"""

from __future__ import annotations

import numpy as np


def smoothstep(s: np.ndarray) -> np.ndarray:
    """S(s) = 6s⁵ − 15s⁴ + 10s³."""
    return s**3 * (10 - 15 * s + 6 * s**2)


def smoothstep_slope(s: np.ndarray) -> np.ndarray:
    """dS/ds = 30 s² (1 − s)²; 1.875 at s = 0.5."""
    return 30 * s**2 * (1 - s) ** 2


def smoothstep_curvature(s: np.ndarray) -> np.ndarray:
    """d²S/ds² = 60 s (1 − s) (1 − 2s)."""
    return 60 * s * (1 - s) * (1 - 2 * s)


def smoothstep_integral(s: np.ndarray) -> np.ndarray:
    """∫₀ˢ S = s⁶ − 3s⁵ + 2.5s⁴; 0.5 at s = 1."""
    return s**4 * (2.5 + s * (-3.0 + s))
