"""Reference treadmill gait for any speed in [0.5, 1.85] m/s and any subject.

One gait cycle per (subject, speed) is synthesised by `synthesize_cycle`:
1. Joint curves come from the normative Fourier fits of `exosim.reference` (Bovi 2011 adults)
   at the subject's dimensionless speed v* = v / sqrt(g L), L = the model's hip height, with the
   subject's seeded `GaitStyle`. The right leg is the left half a cycle later.
2. The hip flexion excursion is scaled (a few per cent) so that the stance foot's backward sweep
   under the pelvis, from its heel strike to the other foot's, matches the belt's travel
   (`exosim.cycle_fit.hip_gain`).
3. `exosim.cycle_fit.fit_cycle` fits the pelvis translation and the leg joints (periodic cubic
   B-splines over the phase) by least squares: close to the normative curves, each stance foot
   rolling heel -> forefoot on the belt without slipping (moving backward at the belt speed, its
   lowest sphere touching the belt, its yaw fixed, its pitch the reference's with the foot-flat
   part flattened), the whole body's zero-moment point over the loaded feet, smooth corrections
   and swing clearance (see that module). Pelvis rotations and lumbar angles stay the normative
   curves.
Every coordinate of the cycle is then a periodic cubic B-spline in the gait phase: C2, with
analytic derivatives. `reference_gait` evaluates cycles along a speed protocol.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline

from exosim import bspline, cycle_fit, fourier, reference
from exosim.model import HumanoidModel, build
from exosim.protocols import SpeedProfile
from exosim.smooth import smoothstep, smoothstep_curvature, smoothstep_slope
from exosim.subject import Subject
from exosim.trajectory import COORDINATES, INDEX, Trajectory

K_CYCLE = reference.N_HARMONICS
SPEED_GRID_M_S = (0.5, 0.725, 0.95, 1.175, 1.4, 1.625, 1.85)  # cycles of long protocols
MAX_EXACT_SPEEDS = 3  # protocols with up to this many walking speeds get exact cycles
FAMILY_SPEED_JOIN_M_S = 0.15  # the family's speed leaves its slowest cycle smoothly over this
BLOCK_SAMPLES = 4096  # samples whose cycles are summed at once: the sums stay in the CPU's cache
_CURVE_JOINTS = ("hip_flexion", "hip_adduction", "hip_rotation", "knee_flexion",
                 "ankle_dorsiflexion")  # leg joints with normative curves

# Style magnitudes as fractions of the published between-subject SD (`reference.joint_sd`), which
# is dominated by static offsets (marker placement) and so overstates real kinematic differences.
_STYLE_OFFSET_OF_SD = 0.5
_STYLE_AMPLITUDE_CV = 0.08
_STYLE_PHASE_SD_CYCLES = 0.01
_STYLE_CADENCE_CV = 0.04
_STYLE_SPEED_STAR = 0.4  # style is drawn with the SDs at natural speed


@dataclass(frozen=True)
class GaitStyle:
    """A person's deviations from the mean gait; zero/one everywhere is the mean gait.

    Attributes:
        offsets_rad: added to a reference curve (name from `reference.JOINTS`), rad.
        amplitudes: scale of a curve's oscillation about its mean.
        phase_shifts: timing shift of a curve, cycles (+ earlier).
        cadence_scale: multiplies the reference stride frequency.
    """

    offsets_rad: dict[str, float] = field(default_factory=dict)
    amplitudes: dict[str, float] = field(default_factory=dict)
    phase_shifts: dict[str, float] = field(default_factory=dict)
    cadence_scale: float = 1.0

    @classmethod
    def sample(cls, seed: int) -> GaitStyle:
        """A style drawn from `seed`; every draw is clipped at ±2 SD."""
        rng = np.random.default_rng(seed)
        sd = reference.joint_sd(_STYLE_SPEED_STAR)

        def draw(scale: float) -> float:
            return float(np.clip(rng.standard_normal(), -2, 2) * scale)

        joints = reference.JOINTS
        return cls(
            offsets_rad={j: draw(_STYLE_OFFSET_OF_SD * sd[j]) for j in joints},
            amplitudes={j: 1 + draw(_STYLE_AMPLITUDE_CV) for j in joints},
            phase_shifts={j: draw(_STYLE_PHASE_SD_CYCLES) for j in joints},
            cadence_scale=1 + draw(_STYLE_CADENCE_CV),
        )

    def apply(self, name: str, coefficients: np.ndarray) -> np.ndarray:
        """The reference curve `name` with this style."""
        out = coefficients.copy()
        out[1:] *= self.amplitudes.get(name, 1.0)
        out = fourier.shift(out, self.phase_shifts.get(name, 0.0))
        out[0] += self.offsets_rad.get(name, 0.0)
        return out


@dataclass(frozen=True, eq=False)
class GaitCycle:
    """One steady gait cycle at one speed.

    Attributes:
        speed_m_s: belt speed, m/s.
        stride_frequency_hz: strides per second, Hz.
        stance_fraction: fraction of the cycle each foot is on the belt.
        spline: (N_KNOTS, len(COORDINATES)) coefficients of the periodic cubic B-spline of
            the coordinates (m, rad) over the left leg's phase (0 = left heel strike), with
            `exosim.cycle_fit.N_KNOTS` knots.
        hip_gain: the scale applied to the hip flexion excursion (step 2 above).
        max_contact_error_m: largest distance of a stance foot from its rolling target, m.
        fit: the fit it came from (a starting point for a neighbouring speed).
    """

    speed_m_s: float
    stride_frequency_hz: float
    stance_fraction: float
    spline: np.ndarray
    hip_gain: float
    max_contact_error_m: float
    fit: cycle_fit.CycleFit

    def evaluate(self, phase: np.ndarray, derivative: int = 0) -> np.ndarray:
        """(T, len(COORDINATES)) coordinates (or phase derivatives) at left-leg `phase` (T,)."""
        return bspline.evaluate(self.spline, phase, derivative)


def _half_cycle(coefficients: np.ndarray) -> np.ndarray:
    """Coefficients of f(phase + 1/2): harmonic k changes sign when k is odd."""
    return fourier.shift(coefficients, 0.5)


def reference_coefficients(style: GaitStyle, speed_star: float, hip_gain: float = 1.0,
                           ) -> np.ndarray:
    """(2K+1, len(COORDINATES)) the styled normative curves mapped onto the coordinates.

    Leg curves are the reference limb's: left at the left phase, right half a cycle later.
    Pelvis and lumbar curves are seen from the reference side; both sides' views are averaged
    so the motion is symmetric, with signs turned into the world-fixed conventions of
    `exosim.trajectory` (obliquity + left side up, rotation + turning left).
    """
    curves = {name: fourier.resize(style.apply(name, c), K_CYCLE)
              for name, c in reference.joint_coefficients(speed_star).items()}
    curves["hip_flexion"][1:] *= hip_gain
    out = np.zeros((2 * K_CYCLE + 1, len(COORDINATES)))
    for joint in _CURVE_JOINTS:
        out[:, INDEX[f"{joint}_l"]] = curves[joint]
        out[:, INDEX[f"{joint}_r"]] = _half_cycle(curves[joint])
    # (sign of the left view, sign of the right view) for each whole-body angle.
    views = {"pelvis_tilt": ("pelvis_tilt", 1, 1), "pelvis_obliquity": ("pelvis_obliquity", 1, -1),
             "pelvis_rotation": ("pelvis_rotation", -1, 1),
             "lumbar_extension": ("lumbar_extension", 1, 1),
             "lumbar_bending": ("lumbar_bending", 1, -1),
             "lumbar_rotation": ("lumbar_rotation", -1, 1)}
    for coordinate, (curve, left, right) in views.items():
        c = curves[curve]
        out[:, INDEX[coordinate]] = 0.5 * (left * c + right * _half_cycle(c))
    return out


def synthesize_cycle(built: HumanoidModel, speed_m_s: float, style: GaitStyle,
                     start_from: GaitCycle | None = None) -> GaitCycle:
    """The steady gait cycle of `built.subject` at `speed_m_s` with `style` (see module doc);
    `start_from`, a cycle at a nearby speed, speeds up the fit."""
    leg_length = built.dims.hip_height_m
    speed_star = reference.dimensionless_speed(speed_m_s, leg_length)
    timing = reference.spatiotemporal(speed_star)
    frequency = timing.stride_frequency_hz(leg_length) * style.cadence_scale
    stance = timing.stance_fraction
    phase = np.arange(cycle_fit.N_SAMPLES) / cycle_fit.N_SAMPLES
    gain = cycle_fit.hip_gain(
        built, lambda g: fourier.evaluate(reference_coefficients(style, speed_star, g), phase),
        stance, frequency, speed_m_s)
    coefficients = reference_coefficients(style, speed_star, gain)
    fit = cycle_fit.fit_cycle(built, fourier.evaluate(coefficients, phase),
                              fourier.evaluate(coefficients, phase, 2), stance, frequency,
                              speed_m_s, start_from.fit if start_from is not None else None)
    return GaitCycle(speed_m_s=speed_m_s, stride_frequency_hz=frequency, stance_fraction=stance,
                     spline=fit.spline, hip_gain=gain,
                     max_contact_error_m=fit.max_contact_error_m, fit=fit)


def standing_pose(built: HumanoidModel) -> np.ndarray:
    """(len(COORDINATES),) the upright standing pose (all angles 0, feet on the belt)."""
    pose = np.zeros(len(COORDINATES))
    pose[INDEX["pelvis_z"]] = built.dims.hip_height_m
    return pose


@dataclass(frozen=True, eq=False)
class GaitFamily:
    """Cycles of one person at several speeds, interpolated (cubic in speed) in between.

    Below the slowest cycle's speed (only in start-stop ramps) the slowest cycle fades to upright
    standing with a quintic smoothstep in speed; contact is only kinematically blended there.

    Attributes:
        cycles: the synthesised cycles, by increasing speed.
        standing: (len(COORDINATES),) the upright standing pose.
    """

    cycles: tuple[GaitCycle, ...]
    standing: np.ndarray

    def __post_init__(self) -> None:
        speeds = np.array([c.speed_m_s for c in self.cycles])
        n = len(speeds)
        if n > 1:  # speed weights of each cycle: a cubic spline through unit vectors
            weights = CubicSpline(speeds, np.eye(n), bc_type="natural") if n > 2 else None
        else:
            weights = None
        object.__setattr__(self, "_speeds", speeds)
        object.__setattr__(self, "_weights", weights)

    @property
    def speeds_m_s(self) -> np.ndarray:
        return self._speeds

    def speed_weights(self, speed: np.ndarray, derivative: int = 0) -> np.ndarray:
        """(T, n_cycles) weight of each cycle (or its derivative in speed) at `speed` (T,)."""
        v = np.clip(speed, self._speeds[0], self._speeds[-1])
        n = len(self._speeds)
        if n == 1:
            return np.full((len(v), 1), 1.0 if derivative == 0 else 0.0)
        if n == 2:
            span = self._speeds[1] - self._speeds[0]
            u = (v - self._speeds[0]) / span
            if derivative == 0:
                out = np.stack([1 - u, u], 1)
            else:
                out = np.stack([-np.ones_like(u), np.ones_like(u)], 1) / span * (derivative == 1)
        else:
            out = self._weights(v, derivative)
        if derivative:  # beyond the ends the family is held constant
            out[(speed < self._speeds[0]) | (speed > self._speeds[-1])] = 0.0
        return out

    def property_at(self, name: str, speed: np.ndarray, derivative: int = 0) -> np.ndarray:
        """A scalar cycle property (stride frequency, stance fraction) at `speed`, interpolated."""
        values = np.array([getattr(c, name) for c in self.cycles])
        return self.speed_weights(speed, derivative) @ values


def family_speeds(protocol: SpeedProfile) -> tuple[float, ...]:
    """Speeds at which to synthesise cycles for `protocol`: its hold speeds when it has at most
    `MAX_EXACT_SPEEDS` walking speeds (each then exact), else the grid `SPEED_GRID_M_S`."""
    walking = sorted({round(float(v), 6) for v in protocol.speeds_m_s if v > 0})
    if len(walking) <= MAX_EXACT_SPEEDS:
        return tuple(walking)
    return SPEED_GRID_M_S


def gait_family(subject: Subject, speeds_m_s: tuple[float, ...],
                style: GaitStyle | None = None) -> GaitFamily:
    """The subject's cycles at `speeds_m_s` (ascending, each in [0.5, 1.85] m/s)."""
    style = GaitStyle.sample(subject.seed) if style is None else style
    built = build(subject, exo=None, scene="none")
    cycles: list[GaitCycle] = []
    for v in sorted(speeds_m_s):  # each fit starts from the previous speed's
        cycles.append(synthesize_cycle(built, v, style, cycles[-1] if cycles else None))
    return GaitFamily(cycles=tuple(cycles), standing=standing_pose(built))


def _family_speed(speed: np.ndarray, dspeed: np.ndarray, ddspeed: np.ndarray, slowest: float,
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The speed at which the family is evaluated, and its time derivatives: the belt speed,
    held at the slowest cycle's below it, joined C2 over `FAMILY_SPEED_JOIN_M_S` by
    v = slowest + w P(x), P(x) = 6x³ - 8x⁴ + 3x⁵ (P, P', P'' = 0, 0, 0 at x = 0; 1, 1, 0 at 1)."""
    width = FAMILY_SPEED_JOIN_M_S
    x = np.clip((speed - slowest) / width, 0.0, 1.0)
    p = x**3 * (6 - 8 * x + 3 * x**2)
    dp = x**2 * (18 - 32 * x + 15 * x**2)
    ddp = x * (36 - 96 * x + 60 * x**2) / width
    joined = speed < slowest + width
    v = np.where(joined, slowest + width * p, speed)
    dv = np.where(joined, dp * dspeed, dspeed)
    ddv = np.where(joined, ddp * dspeed**2 + dp * ddspeed, ddspeed)
    return v, dv, ddv


def _walk(family: GaitFamily, phase: np.ndarray, w: np.ndarray, dw: np.ndarray, ddw: np.ndarray,
          frequency: np.ndarray, dfrequency: np.ndarray,
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The family's coordinates (T, len(COORDINATES)) at left-leg `phase` (T,), m and rad, and
    their first two time derivatives: the cycles weighted by `w` (T, n_cycles), whose time
    derivatives are `dw`, `ddw` (1/s, 1/s²), at the stride frequency `frequency` (T,), Hz,
    changing at `dfrequency` (T,), Hz/s."""
    walk, dwalk, ddwalk = (np.zeros((len(phase), len(COORDINATES))) for _ in range(3))
    for k, cycle in enumerate(family.cycles):
        value, d1, d2 = bspline.evaluate_with_derivatives(cycle.spline, phase)
        walk += w[:, k, None] * value
        dwalk += dw[:, k, None] * value + w[:, k, None] * d1 * frequency[:, None]
        ddwalk += (ddw[:, k, None] * value + 2 * dw[:, k, None] * d1 * frequency[:, None]
                   + w[:, k, None] * (d2 * frequency[:, None] ** 2 + d1 * dfrequency[:, None]))
    return walk, dwalk, ddwalk


def reference_gait(subject: Subject, protocol: SpeedProfile, rate_hz: float = 100.0,
                   style: GaitStyle | None = None, family: GaitFamily | None = None,
                   ) -> Trajectory:
    """The subject's reference kinematics along a speed protocol, sampled at `rate_hz`.

    q(t) = C(phase(t); v(t)): the cycle family evaluated at the belt speed, with
    phase' = stride frequency(v). Velocities and accelerations are analytic (chain rule through
    the phase and the speed). Speed 0 is upright standing.

    Args:
        subject: the person; `style` defaults to `GaitStyle.sample(subject.seed)`.
        protocol: belt speed schedule (`exosim.protocols`).
        rate_hz: sampling rate, Hz, in [50, 2000].
        family: precomputed cycles (`gait_family`); by default those of `family_speeds`.
    """
    if not 50 <= rate_hz <= 2000:
        raise ValueError(f"rate_hz = {rate_hz!r} is outside the allowed range [50, 2000] Hz")
    if family is None:
        family = gait_family(subject, family_speeds(protocol), style)
    time = np.arange(round(protocol.duration_s * rate_hz)) / rate_hz
    belt, dbelt, ddbelt = protocol.speed(time), protocol.acceleration(time), protocol.jerk(time)
    slowest = family.speeds_m_s[0]
    v, dv, ddv = _family_speed(belt, dbelt, ddbelt, slowest)

    frequency = family.property_at("stride_frequency_hz", v)
    dfrequency = family.property_at("stride_frequency_hz", v, 1) * dv
    stance_fraction = family.property_at("stance_fraction", v)
    # Phase: the integral of the stride frequency (Simpson's rule over each sample interval).
    middle = time[:-1] + 0.5 / rate_hz
    unused = np.zeros(len(middle))  # _family_speed's derivatives, not needed here
    middle_f = family.property_at("stride_frequency_hz", _family_speed(
        protocol.speed(middle), unused, unused, slowest)[0])
    phase = np.concatenate([[0.0], np.cumsum((frequency[:-1] + 4 * middle_f + frequency[1:])
                                             / (6 * rate_hz))])

    w, w_v = family.speed_weights(v), family.speed_weights(v, 1)
    dw = w_v * dv[:, None]
    ddw = family.speed_weights(v, 2) * dv[:, None] ** 2 + w_v * ddv[:, None]
    walk, dwalk, ddwalk = (np.empty((len(time), len(COORDINATES))) for _ in range(3))
    for start in range(0, len(time), BLOCK_SAMPLES):
        block = slice(start, start + BLOCK_SAMPLES)
        walk[block], dwalk[block], ddwalk[block] = _walk(
            family, phase[block], w[block], dw[block], ddw[block], frequency[block],
            dfrequency[block])
    # Fade to standing below the slowest cycle.
    fade = np.clip(belt / slowest, 0.0, 1.0)
    a = smoothstep(fade)
    da, dda = smoothstep_slope(fade) / slowest, smoothstep_curvature(fade) / slowest**2
    a_t, a_tt = da * dbelt, dda * dbelt**2 + da * ddbelt
    offset = walk - family.standing
    q = family.standing + a[:, None] * offset
    qd = a_t[:, None] * offset + a[:, None] * dwalk
    qdd = a_tt[:, None] * offset + 2 * a_t[:, None] * dwalk + a[:, None] * ddwalk

    phases = np.stack([phase, phase + 0.5], axis=1) % 1.0
    stance = (phases < stance_fraction[:, None]) | (a < 0.5)[:, None]
    info = {"protocol": protocol.name,
            "cycle_speeds_m_s": [float(s) for s in family.speeds_m_s],
            "stride_frequency_hz": [c.stride_frequency_hz for c in family.cycles],
            "hip_gain": [c.hip_gain for c in family.cycles],
            "max_contact_error_m": [c.max_contact_error_m for c in family.cycles],
            "style_seed": subject.seed}
    return Trajectory(time_s=time, q=q, qd=qd, qdd=qdd, belt_speed_m_s=belt, phase=phases,
                      stance=stance, subject=subject, rate_hz=rate_hz, info=info)
