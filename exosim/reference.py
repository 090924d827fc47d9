"""Speed-dependent reference gait (joint-angle curves, timing) and normative comparison bands.

Pure numpy; loads ``exosim/data/gait_reference.json`` and ``exosim/data/normative_bands.csv``,
both written by ``scripts/fit_gait_reference.py`` (the only code that reads the raw data).

Sources
    Bovi G, Rabuffetti M, Mazzoleni P, Ferrarin M (2011). Gait Posture 33(1):6-13, adult group,
    tasks XS, S, Natural, M, L: all leg and pelvis curves and the timing (the backbone).
    Schwartz MH, Rozumalski A, Trost JP (2008). J Biomech 41(8):1639-1650, typically developing
    children, 5 speed groups: speed trend at the slow and fast ends, lumbar curves.
    Winter DA (1991). The Biomechanics and Motor Control of Human Gait, 2nd ed.: ankle offset.
    Winter DA (2009). Biomechanics and Motor Control of Human Movement, 4th ed., Fig. 4.1: hip
    height 0.530 x body height (``LEG_LENGTH_OVER_HEIGHT``).

Conventions
    Phase phi in [0, 1), 0 = heel strike of the reference limb (the limb of the leg curves).
    Angles in rad, 0 in upright standing, curve(phi) = a0 + sum_k a_k cos(2 pi k phi)
    + b_k sin(2 pi k phi), coefficients [a0, a1, b1, a2, b2, ...], ``N_HARMONICS`` = 10.
    Positive directions: pelvis_tilt anterior (top forward); pelvis_obliquity reference-side iliac
    crest up; pelvis_rotation reference side forward; hip_flexion, hip_adduction, hip_rotation
    (internal), knee_flexion, ankle_dorsiflexion; lumbar_extension trunk extended relative to the
    pelvis; lumbar_bending trunk bent toward the reference side; lumbar_rotation trunk turned so
    that its reference-side shoulder moves forward relative to the pelvis (same sense as
    pelvis_rotation; the trunk counter-rotates, so it is about -9 deg at heel strike at v* 0.43).
    The other limb follows the same curves half a cycle later; pelvis and lumbar curves are seen
    from the reference side, so the other side's view is the same half-cycle shift.

Speed
    v* = v / sqrt(g L), L = leg length (hip height). Bovi gives speed in body heights per second:
    v* = s H / sqrt(g 0.530 H), with H per task = stride length [m] / stride length [%BH]
    (1.699-1.727 m). Bovi's tasks fall at v* = 0.284 (XS), 0.401 (S), 0.409 (Natural),
    0.501 (M), 0.660 (L); cadence* x step length* reproduces these within 0.7 %. A 5 % error in
    L/H shifts v* by 2.5 %. Schwartz's L is a measured leg length (a slightly different definition).

Mapping of the data to the humanoid (deg, applied before fitting)
    Bovi pelvic tilt is negative anterior, so anterior tilt = -tilt. The static anatomical tilt
    T0 = 9.009 deg (cycle mean of the Natural task) is removed from pelvis_tilt and hip_flexion
    (hip_flexion = hip - T0): the model's pelvis is level when standing and the thigh's angle in
    the lab (hip - anterior tilt) is unchanged. One T0 for every task, so the extra anterior tilt
    at fast speed (L: +3.9 deg) is kept. Ankle: +19.293 deg, so that the mean over 0-60 % of the
    cycle of Bovi's Natural curve equals Winter's natural-cadence curve (Bovi's foot axis; at heel
    strike this gives -3.0 vs Winter 0.0 deg). Obliquity, pelvic rotation, hip adduction and
    rotation and knee are as published (same signs as here); their lab static offsets remain
    (hip rotation mean about -4 deg). Lumbar = Schwartz trunk (taken as lab-referenced) minus
    pelvis: extension = -(trunk tilt - pelvic tilt), bending = -(trunk obliquity - pelvic
    obliquity), rotation = trunk rotation - pelvic rotation; each group's cycle mean removed
    (children's standing posture unknown), so lumbar curves carry only the dynamic part.

Fit
    Each curve: least-squares Fourier series (K = 10) over all points; RMSE <= 0.31 deg.
    Speed model: every Fourier coefficient, cycle-mean SD and timing value is a cubic polynomial
    in v*, least squares over 7 points: Bovi's 5 tasks plus 2 anchors at Schwartz's Very Slow
    (v* 0.172) and Very Fast (0.694) group speeds. Anchor = Bovi's end task + the change Schwartz
    shows from that Bovi speed (linear between the two nearest groups) to the group speed. In
    dimensionless form children and adults agree (Schwartz Slow v* 0.290, cadence* 0.455; Bovi XS
    0.284, 0.447), so the speed *trend* transfers; absolute curves (children, other marker set)
    do not, so only the change is borrowed. The slow anchor brings the range down to 0.5 m/s;
    the fast one steadies the extrapolation past Bovi's L. Cubic: speed-model RMSE 0.1-1.1 deg
    at Bovi's tasks (worst: hip rotation at L; quadratic: up to 1.6 deg). Lumbar curves: the same
    cubic over Schwartz's 5 groups (RMSE <= 0.2 deg). The polynomials are C-infinity inside
    ``SPEED_STAR_RANGE`` = (0.15, 0.72), which extends 0.02-0.03 beyond the outermost points;
    inputs outside it are clipped (constant beyond the ends).

Timing
    Bovi Parameters sheet: cadence [steps/min] -> cadence* = f_step sqrt(L/g); step length / L;
    stance time; first double support = ipsilateral foot strike to contralateral foot off, as a
    fraction of the whole cycle (per limb; total double support is about twice it). Schwartz:
    cadence*, step length*, ipsilateral foot off, opposite foot off (integer %). Stance fraction
    falls from 0.726 (v* 0.15) to 0.576 (0.72); 0.627 at v* 0.40.

SDs (between-subject, for seeded style variation)
    Joint SDs: the published SD averaged over the cycle; dominated by static offsets (marker
    placement, posture: pelvic tilt about 7 deg, hip rotation about 10 deg), so they are better
    used as offset amplitudes than as shape noise. Lumbar SDs: Schwartz's trunk SD of that plane
    (proxy; the trunk-pelvis covariance is not published). Timing SDs include the spread of speed
    within each Bovi class (n counts trials, up to 140), so they overstate variation at a fixed
    speed.

Normative bands (``normative_bands``; for comparison plots only, not used by the model)
    bovi2011_adults: hip_flexion, knee_flexion, ankle_dorsiflexion, rad, mapped as above.
    schwartz2008_children (5 speed groups, v* given) and winter_adults (slow, natural, fast
    cadence; no speed, ``speed_star`` NaN): hip_flexion_moment, knee_flexion_moment,
    ankle_dorsiflexion_moment (Nm/kg, internal, + flexor / dorsiflexor: the sources' hip and knee
    + extensor and ankle + plantarflexor are negated), grf_vertical (BW; Winter N/kg / 9.81),
    hip_power and ankle_power (W/kg, + generation). Moments and powers are per kg, children and
    adults agree only roughly.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from functools import cache
from importlib.resources import files

import numpy as np
from numpy.typing import ArrayLike

_DATA = files("exosim") / "data"
_MODEL = json.loads((_DATA / "gait_reference.json").read_text())

G: float = _MODEL["g"]
"""Gravitational acceleration used for the dimensionless quantities, m/s^2."""
LEG_LENGTH_OVER_HEIGHT: float = _MODEL["leg_length_over_height"]
"""Leg length (hip height) / body height used to convert Bovi's speeds (Winter Fig. 4.1)."""
N_HARMONICS: int = _MODEL["n_harmonics"]
JOINTS: tuple[str, ...] = tuple(_MODEL["joints"])
SPEED_STAR_RANGE: tuple[float, float] = tuple(_MODEL["speed_star_range"])
"""v* range of the model: 0.5-1.85 m/s for leg lengths 0.70-1.10 m; inputs are clipped to it."""

_COEF = {j: np.array(_MODEL["joints"][j]["coef_poly_rad"]) for j in JOINTS}
_SD = {j: np.array(_MODEL["joints"][j]["sd_poly_rad"]) for j in JOINTS}
_TIMING = {
    k: (np.array(v["mean_poly"]), np.array(v["sd_poly"])) for k, v in _MODEL["timing"].items()
}


def _clip(speed_star: float) -> float:
    return min(max(float(speed_star), SPEED_STAR_RANGE[0]), SPEED_STAR_RANGE[1])


def _x(speed_star: float) -> float:
    return (_clip(speed_star) - _MODEL["poly_x_center"]) / _MODEL["poly_x_scale"]


def _poly(coef: np.ndarray, speed_star: float) -> np.ndarray:
    return np.polynomial.polynomial.polyval(_x(speed_star), coef)


def dimensionless_speed(speed_m_s: float, leg_length_m: float) -> float:
    """v* = v / sqrt(g L) for speed in m/s and leg length (hip height) in m."""
    return speed_m_s / math.sqrt(G * leg_length_m)


def joint_coefficients(speed_star: float) -> dict[str, np.ndarray]:
    """Fourier coefficients [a0, a1, b1, ..., aK, bK] (rad) of each joint's mean curve at v*."""
    return {j: _poly(c, speed_star) for j, c in _COEF.items()}


def fourier_series(coefficients: np.ndarray, phase: ArrayLike) -> np.ndarray:
    """Evaluate a0 + sum_k a_k cos(2 pi k phase) + b_k sin(2 pi k phase); phase in cycles."""
    phase = np.asarray(phase, dtype=float)
    k = np.arange(1, (len(coefficients) - 1) // 2 + 1)
    arg = 2.0 * np.pi * phase[..., None] * k
    return coefficients[0] + np.cos(arg) @ coefficients[1::2] + np.sin(arg) @ coefficients[2::2]


def joint_angles(speed_star: float, phase: ArrayLike) -> dict[str, np.ndarray]:
    """Mean joint angles (rad) at v* and phase (cycles, 0 = reference-limb heel strike)."""
    return {j: fourier_series(c, phase) for j, c in joint_coefficients(speed_star).items()}


def joint_sd(speed_star: float) -> dict[str, float]:
    """Between-subject SD (rad) of each joint curve, averaged over the cycle, at v*."""
    return {j: float(_poly(c, speed_star)) for j, c in _SD.items()}


@dataclass(frozen=True)
class Spatiotemporal:
    """Dimensionless timing at ``speed_star`` (clipped to ``SPEED_STAR_RANGE``); *_sd between
    subjects. cadence* = step frequency x sqrt(L/g); step length* = step length / L; fractions
    are of the gait cycle; double support = first double support of one limb."""

    speed_star: float
    cadence_star: float
    cadence_star_sd: float
    step_length_star: float
    step_length_star_sd: float
    stance_fraction: float
    stance_fraction_sd: float
    double_support_fraction: float
    double_support_fraction_sd: float

    def stride_frequency_hz(self, leg_length_m: float) -> float:
        """Stride (full cycle) frequency in Hz for leg length L in m: cadence* sqrt(g/L) / 2."""
        return 0.5 * self.cadence_star * math.sqrt(G / leg_length_m)


def spatiotemporal(speed_star: float) -> Spatiotemporal:
    """Timing parameters and their between-subject SDs at v*."""
    values = {}
    for k, (mean, sd) in _TIMING.items():
        values[k] = float(_poly(mean, speed_star))
        values[f"{k}_sd"] = float(_poly(sd, speed_star))
    return Spatiotemporal(speed_star=_clip(speed_star), **values)


def stride_frequency_hz(speed_m_s: float, leg_length_m: float) -> float:
    """Reference stride frequency (Hz) at walking speed v (m/s) for leg length L (m)."""
    return spatiotemporal(dimensionless_speed(speed_m_s, leg_length_m)).stride_frequency_hz(
        leg_length_m
    )


@dataclass(frozen=True)
class Band:
    """One normative curve: mean +- 1 SD over pct (0-100 % of the cycle, 0 = reference-limb heel
    strike). ``speed_star`` is NaN where the source gives no speed (Winter). Units: rad, Nm/kg
    (internal moments, + in the joint's positive direction), BW (body weights), W/kg
    (+ generation)."""

    source: str
    variable: str
    speed_label: str
    speed_star: float
    unit: str
    pct: np.ndarray
    mean: np.ndarray
    sd: np.ndarray


@cache
def _bands() -> tuple[Band, ...]:
    groups: dict[tuple[str, str, str], list[dict[str, str]]] = {}
    with (_DATA / "normative_bands.csv").open() as f:
        for r in csv.DictReader(f):
            groups.setdefault((r["source"], r["variable"], r["speed_label"]), []).append(r)
    out = []
    for (source, variable, label), rows in groups.items():
        a = np.array([[float(r["pct"]), float(r["mean"]), float(r["sd"])] for r in rows])
        a.setflags(write=False)  # shared by every caller
        v = rows[0]["speed_star"]
        out.append(
            Band(
                source,
                variable,
                label,
                float(v) if v else math.nan,
                rows[0]["unit"],
                a[:, 0],
                a[:, 1],
                a[:, 2],
            )
        )
    return tuple(out)


def normative_variables() -> tuple[str, ...]:
    """Variable names available in ``normative_bands``."""
    return tuple(dict.fromkeys(b.variable for b in _bands()))


def normative_bands(variable: str, source: str | None = None) -> list[Band]:
    """Normative bands of ``variable`` (e.g. ``hip_flexion_moment``), optionally of one source
    (``bovi2011_adults``, ``schwartz2008_children``, ``winter_adults``)."""
    bands = [b for b in _bands() if b.variable == variable and source in (None, b.source)]
    if not bands:
        raise KeyError(f"no normative band for {variable!r} (source {source!r})")
    return bands
