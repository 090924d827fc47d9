"""Reference treadmill gait for any speed in [0.5, 1.85] m/s and any subject.

One gait cycle per (subject, speed) is synthesised by `synthesize_cycle`:
1. Joint curves come from the normative Fourier fits of `exosim.reference` (Bovi 2011 adults)
   at the subject's dimensionless speed v* = v / sqrt(g L), L = the model's hip height, with the
   subject's seeded `GaitStyle`. The right leg is the left half a cycle later.
2. The hip flexion excursion is scaled (a few per cent) so that the stance foot's backward sweep
   under the pelvis, from its heel strike to the other foot's, matches the belt's travel.
3. Each stance foot gets a target motion that satisfies contact: it rolls heel -> forefoot on its
   contact spheres without slipping on the belt (moving backward at the belt speed), its lowest
   sphere touching the belt, its yaw fixed and its pitch that of the reference curves (with the
   foot-flat part flattened).
4. The pelvis translation (x, y, z) is the smooth periodic curve that best puts the reference
   feet on their targets (least squares over both stance feet).
5. Leg joints (hip 3-D, knee, ankle) are corrected by inverse kinematics so that each stance foot
   meets its target exactly; the corrections are blended smoothly through swing.
Every coordinate of the cycle is then a Fourier series in the gait phase: C-infinity, periodic,
with analytic derivatives. `reference_gait` evaluates cycles along a speed protocol.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from exosim import bspline, cycle_fit, fourier, reference
from exosim.model import HumanoidModel, build
from exosim.protocols import SpeedProfile
from exosim.subject import Subject
from exosim.trajectory import COORDINATES, INDEX, Trajectory

K_CYCLE = reference.N_HARMONICS
HIP_GAIN_ITERATIONS = 3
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
        spline: (N_SAMPLES, len(COORDINATES)) coefficients of the periodic cubic B-spline of
            the coordinates (m, rad) over the left leg's phase (0 = left heel strike), with
            `exosim.cycle_fit.N_KNOTS` knots.
        hip_gain: the scale applied to the hip flexion excursion (step 2 above).
        max_contact_error_m: largest distance of a stance foot from its rolling target, m.
    """

    speed_m_s: float
    stride_frequency_hz: float
    stance_fraction: float
    spline: np.ndarray
    hip_gain: float
    max_contact_error_m: float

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


def _sweep_ratio(body, reference: np.ndarray, stance_fraction: float, belt_step_m: float,
                 ) -> float:
    """Backward travel of the reference feet under the pelvis, from heel strike to the other
    foot's heel strike (while the pelvis rides on this foot), over that of rolling targets."""
    q = reference.copy()
    q[:, :3] = 0.0
    pos, mat = cycle_fit._reference_feet(body, q)
    n = len(q)
    phase = np.arange(n) / n
    ratios = []
    for k in range(2):
        side = (phase + 0.5 * k) % 1.0
        idx = np.flatnonzero(side < stance_fraction)
        idx = np.roll(idx, -int(np.argmin(side[idx])))
        target = cycle_fit.foot_targets(body, k, pos[:, k], mat[:, k], idx, belt_step_m)
        half = np.flatnonzero(side[idx] <= 0.5)[-1]
        origin = target.origin[target.in_stance]
        ratios.append((pos[idx[0], k, 0] - pos[idx[half], k, 0])
                      / (origin[0, 0] - origin[half, 0]))
    return float(np.mean(ratios))


def synthesize_cycle(built: HumanoidModel, speed_m_s: float, style: GaitStyle) -> GaitCycle:
    """The steady gait cycle of `built.subject` at `speed_m_s` with `style` (see module doc)."""
    leg_length = built.dims.hip_height_m
    speed_star = reference.dimensionless_speed(speed_m_s, leg_length)
    timing = reference.spatiotemporal(speed_star)
    frequency = timing.stride_frequency_hz(leg_length) * style.cadence_scale
    stance = timing.stance_fraction
    phase = np.arange(cycle_fit.N_SAMPLES) / cycle_fit.N_SAMPLES
    belt_step = speed_m_s / frequency / cycle_fit.N_SAMPLES
    body = cycle_fit._Body(built)
    gain = 1.0
    for _ in range(HIP_GAIN_ITERATIONS):
        curves = fourier.evaluate(reference_coefficients(style, speed_star, gain), phase)
        gain /= _sweep_ratio(body, curves, stance, belt_step)
    coefficients = reference_coefficients(style, speed_star, gain)
    fit = cycle_fit.fit_cycle(built, fourier.evaluate(coefficients, phase),
                              fourier.evaluate(coefficients, phase, 2), stance, frequency,
                              speed_m_s)
    return GaitCycle(speed_m_s=speed_m_s, stride_frequency_hz=frequency, stance_fraction=stance,
                     spline=fit.spline, hip_gain=gain,
                     max_contact_error_m=fit.max_contact_error_m)


def standing_pose(built: HumanoidModel) -> np.ndarray:
    """(len(COORDINATES),) the upright standing pose (all angles 0, feet on the belt)."""
    pose = np.zeros(len(COORDINATES))
    pose[INDEX["pelvis_z"]] = built.dims.hip_height_m
    return pose


def reference_gait(subject: Subject, protocol: SpeedProfile, rate_hz: float = 100.0,
                   style: GaitStyle | None = None) -> Trajectory:
    """The subject's reference kinematics along a speed protocol, sampled at `rate_hz`.

    Each hold speed has its own synthesised cycle; during a ramp between two holds the motion is
    the blend (1 - s) cycle_a + s cycle_b with s = (v - v_a) / (v_b - v_a) (C2 in time, like the
    speed), and the stride frequency blends alike. Speed 0 is upright standing. Contact is exact
    only in steady walking; ramps are kinematic blends.

    Args:
        subject: the person; `style` defaults to `GaitStyle.sample(subject.seed)`.
        protocol: belt speed schedule (`exosim.protocols`).
        rate_hz: sampling rate, Hz, in [50, 2000].
    """
    if not 50 <= rate_hz <= 2000:
        raise ValueError(f"rate_hz = {rate_hz!r} is outside the allowed range [50, 2000] Hz")
    style = GaitStyle.sample(subject.seed) if style is None else style
    built = build(subject, exo=None, scene="none")
    speeds = np.asarray(protocol.speeds_m_s, float)
    walking = {float(v): synthesize_cycle(built, float(v), style) for v in set(speeds) if v > 0}
    standing = standing_pose(built)

    time = np.arange(round(protocol.duration_s * rate_hz)) / rate_hz
    segment = np.searchsorted(protocol.knots_s, time, side="right") - 1
    speed, accel, jerk = protocol.speed(time), protocol.acceleration(time), protocol.jerk(time)
    distance = protocol.distance(time)

    def frequency(v: float) -> float:
        return walking[v].stride_frequency_hz if v > 0 else 0.0

    # Blend weight s of the current segment's cycle against the previous one, and the phase.
    s, ds, dds = np.ones_like(time), np.zeros_like(time), np.zeros_like(time)
    prev = np.where(segment > 0, speeds[np.maximum(segment - 1, 0)], speeds[0])
    cur = speeds[segment]
    ramp = prev != cur
    dv = np.where(ramp, cur - prev, 1.0)
    s = np.where(ramp, (speed - prev) / dv, 1.0)
    ds = np.where(ramp, accel / dv, 0.0)
    dds = np.where(ramp, jerk / dv, 0.0)
    f_prev = np.array([frequency(v) for v in prev])
    f_cur = np.array([frequency(v) for v in cur])
    knot_time = protocol.knots_s[segment]
    knot_distance = protocol.distance(knot_time)
    blend_integral = np.where(
        ramp, (distance - knot_distance - prev * (time - knot_time)) / dv, time - knot_time)
    within = f_prev * (time - knot_time) + (f_cur - f_prev) * blend_integral
    segment_phase = np.zeros(len(protocol.knots_s))
    for k in range(1, len(protocol.knots_s)):  # phase accumulated at each segment start
        t0, t1 = protocol.knots_s[k - 1], protocol.knots_s[k]
        fa = frequency(speeds[k - 2]) if k >= 2 else frequency(speeds[0])
        fb = frequency(speeds[k - 1])
        if k >= 2 and speeds[k - 2] != speeds[k - 1]:
            integral = (protocol.distance(t1) - protocol.distance(t0)
                        - speeds[k - 2] * (t1 - t0)) / (speeds[k - 1] - speeds[k - 2])
        else:
            integral = t1 - t0
        segment_phase[k] = segment_phase[k - 1] + fa * (t1 - t0) + (fb - fa) * integral
    phase = segment_phase[segment] + within
    dphase = f_prev + (f_cur - f_prev) * s
    ddphase = (f_cur - f_prev) * ds

    n = len(COORDINATES)
    q, qd, qdd = np.zeros((len(time), n)), np.zeros((len(time), n)), np.zeros((len(time), n))
    stance = np.zeros((len(time), 2), bool)
    for speed_value, weight, dweight, ddweight in (
            (prev, 1 - s, -ds, -dds), (cur, s, ds, dds)):
        for v in np.unique(speed_value):
            rows = (speed_value == v) & (weight != 0)
            if not rows.any():
                continue
            w, dw, ddw = weight[rows, None], dweight[rows, None], ddweight[rows, None]
            if v == 0:
                q[rows] += w * standing
                qd[rows] += dw * standing
                qdd[rows] += ddw * standing
                stance[rows] |= (w >= 0.5)
                continue
            p, dp, ddp = phase[rows], dphase[rows, None], ddphase[rows, None]
            value = bspline.evaluate(walking[v].spline, p)
            d1 = bspline.evaluate(walking[v].spline, p, 1)
            d2 = bspline.evaluate(walking[v].spline, p, 2)
            q[rows] += w * value
            qd[rows] += dw * value + w * d1 * dp
            qdd[rows] += ddw * value + 2 * dw * d1 * dp + w * (d2 * dp**2 + d1 * ddp)
            side_phase = np.stack([p, p + 0.5], axis=1) % 1.0
            in_stance = side_phase < walking[v].stance_fraction
            stance[rows] |= in_stance & (w >= 0.5)
    phases = np.stack([phase, phase + 0.5], axis=1) % 1.0
    info = {"protocol": protocol.name, "hold_speeds_m_s": sorted(walking),
            "stride_frequency_hz": {str(v): c.stride_frequency_hz for v, c in walking.items()},
            "hip_gain": {str(v): c.hip_gain for v, c in walking.items()},
            "style_seed": subject.seed}
    return Trajectory(time_s=time, q=q, qd=qd, qdd=qdd, belt_speed_m_s=speed, phase=phases,
                      stance=stance, subject=subject, rate_hz=rate_hz, info=info)
