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

import mujoco
import numpy as np

from exosim import bspline, fourier, reference
from exosim.model import LEG_JOINTS, SIDES, HumanoidModel, build
from exosim.protocols import SpeedProfile
from exosim.subject import Subject
from exosim.trajectory import COORDINATES, INDEX, Trajectory, matrix_to_quaternion, pelvis_matrix

N_SAMPLES = 200  # phase samples per cycle used for synthesis
K_PELVIS = 24  # harmonics of the pelvis translation
K_CORRECTION = 30  # harmonics of the inverse-kinematics corrections
K_CYCLE = max(K_PELVIS, K_CORRECTION, reference.N_HARMONICS)
FLAT_DEAD_ZONE_RAD = np.deg2rad(2.0)  # foot pitch within this of flat counts as flat
# In double support the trailing leg (bent, on its forefoot) adapts; the leading leg, nearly
# straight at heel strike, cannot: the pelvis follows the leading foot.
TRAILING_WEIGHT = 0.02
LOADING_WEIGHT, LOADING_PHASE = 20.0, 0.05  # heel strike: the straight leading leg sets the pelvis
LANDING_WEIGHT = 0.05  # weight of the landing targets in the pelvis fit
TRAILING_FROM, TRAILING_TO = 0.44, 0.50  # phase of the fall of a foot's weight in the pelvis fit
_MAX_IK_STEP_RAD = 0.1
MIN_KNEE_FLEXION_RAD = np.deg2rad(2.0)
CONTACT_EDGE_CYCLES = 0.02  # landing before heel strike and lift-off after toe-off, cycles
CONTACT_EDGE_LIFT_M = 0.012  # foot height at the far end of landing / lift-off, m
EDGE_WEIGHT = 0.1  # weight of the landing / lift-off targets in the correction fit
SWING_CLEARANCE_M = 0.015  # least height of the swing foot at mid-swing, m
SWING_WEIGHT = 0.01  # weight of the interpolated swing correction in the correction fit
CORRECTION_SMOOTHING = 1e-10
PELVIS_SMOOTHING = (1e-7, 1e-7, 1e-11)  # curvature penalty of the pelvis x, y, z fits
_CURVE_JOINTS = ("hip_flexion", "hip_adduction", "hip_rotation", "knee_flexion",
                 "ankle_dorsiflexion")  # leg joints with normative curves
_CONTACT_SPHERES = ("heel", "mtp_medial", "mtp_lateral", "toe")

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
        knots: (N_SAMPLES, len(COORDINATES)) coordinates (m, rad) at left-leg phases i / N
            (0 = left heel strike); the cycle is the periodic cubic B-spline through them.
        hip_gain: the scale applied to the hip flexion excursion (step 2 above).
        max_correction_rad: the largest inverse-kinematics joint correction (step 5).
    """

    speed_m_s: float
    stride_frequency_hz: float
    stance_fraction: float
    knots: np.ndarray
    hip_gain: float
    max_correction_rad: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "_spline", bspline.interpolate(self.knots))

    def evaluate(self, phase: np.ndarray, derivative: int = 0) -> np.ndarray:
        """(T, len(COORDINATES)) coordinates (or phase derivatives) at left-leg `phase` (T,)."""
        return bspline.evaluate(self._spline, phase, derivative)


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


class _LegKinematics:
    """Forward kinematics and foot Jacobians of the humanoid, sample by sample."""

    def __init__(self, built: HumanoidModel):
        self.model = built.model
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.foot = {s: m.body(f"foot_{s}").id for s in SIDES}
        self.spheres = {s: np.array([m.geom_pos[m.geom(f"{c}_{s}").id] for c in _CONTACT_SPHERES])
                        for s in SIDES}
        self.radii = np.array([m.geom_size[m.geom(f"{c}_l").id][0] for c in _CONTACT_SPHERES])
        self.leg_dofs = {s: np.array([m.joint(f"{j}_{s}").dofadr[0] for j in LEG_JOINTS])
                         for s in SIDES}
        self.leg_coords = {s: np.array([INDEX[f"{j}_{s}"] for j in LEG_JOINTS]) for s in SIDES}
        self.thigh = {s: m.body(f"thigh_{s}").id for s in SIDES}
        thigh, shank = -m.body("shank_l").pos[2], -m.body("foot_l").pos[2]
        self.reach = np.sqrt(thigh**2 + shank**2 + 2 * thigh * shank * np.cos(MIN_KNEE_FLEXION_RAD))
        ranges = np.array([m.jnt_range[m.joint(f"{j}_l").id] for j in LEG_JOINTS])
        self.lower, self.upper = ranges[:, 0], ranges[:, 1]
        # A straight knee is singular: keep the solution on the flexed side.
        self.lower[LEG_JOINTS.index("knee_flexion")] = MIN_KNEE_FLEXION_RAD

    def set(self, q: np.ndarray) -> None:
        """Poses the model at coordinates `q` (len(COORDINATES),)."""
        d = self.data
        d.qpos[:3] = q[:3]
        d.qpos[3:7] = matrix_to_quaternion(pelvis_matrix(*q[3:6])[None])[0]
        d.qpos[7:] = q[6:]
        mujoco.mj_kinematics(self.model, d)

    def lowest_point(self, side: str) -> float:
        """Height above the belt of the lowest contact sphere of `side` in the current pose, m."""
        m, d = self.model, self.data
        centres = d.geom_xpos[[m.geom(f"{c}_{side}").id for c in _CONTACT_SPHERES]]
        return float((centres[:, 2] - self.radii).min())

    def feet(self, q_samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Foot origins (N, 2, 3) and orientations (N, 2, 3, 3) along `q_samples` (N, ncoord)."""
        n = len(q_samples)
        pos, mat = np.empty((n, 2, 3)), np.empty((n, 2, 3, 3))
        for i, q in enumerate(q_samples):
            self.set(q)
            for k, s in enumerate(SIDES):
                pos[i, k] = self.data.xpos[self.foot[s]]
                mat[i, k] = self.data.xmat[self.foot[s]].reshape(3, 3)
        return pos, mat

    def solve_leg(self, q: np.ndarray, side: str, target_pos: np.ndarray,
                  target_mat: np.ndarray, iterations: int = 8) -> np.ndarray:
        """Leg coordinates of `side` putting its foot at the target pose (damped least squares).

        Six joints (hip 3-D, knee, ankle, subtalar) for the six-dimensional foot pose.
        """
        q = q.copy()
        coords, dofs = self.leg_coords[side], self.leg_dofs[side]
        # Beyond reach (a landing foot ahead of a nearly straight leg): pull the target in along
        # the hip-ankle line, so the foot lands a little later instead of the solver diverging.
        self.set(q)
        hip = self.data.xpos[self.thigh[side]]
        offset = target_pos - hip
        if np.linalg.norm(offset) > self.reach:
            target_pos = hip + offset * self.reach / np.linalg.norm(offset)
        jacp, jacr = np.zeros((3, self.model.nv)), np.zeros((3, self.model.nv))
        weights = np.array([1, 1, 1, 0.04, 0.04, 0.04])  # m², and rad² × (0.2 m)²
        for _ in range(iterations):
            self.set(q)
            mujoco.mj_comPos(self.model, self.data)
            body = self.foot[side]
            mujoco.mj_jacBody(self.model, self.data, jacp, jacr, body)
            mat = self.data.xmat[body].reshape(3, 3)
            rot_error = np.zeros(3)
            quat_error = np.zeros(4)
            mujoco.mju_mat2Quat(quat_error, (target_mat @ mat.T).ravel())
            mujoco.mju_quat2Vel(rot_error, quat_error, 1.0)
            error = np.concatenate([target_pos - self.data.xpos[body], mat.T @ rot_error])
            jac = np.vstack([jacp[:, dofs], mat.T @ jacr[:, dofs]])
            lhs = jac.T @ (weights[:, None] * jac) + 1e-5 * np.eye(len(dofs))
            step = np.linalg.solve(lhs, jac.T @ (weights * error))
            q[coords] += step * min(1.0, _MAX_IK_STEP_RAD / np.abs(step).max())
            q[coords] = np.clip(q[coords], self.lower, self.upper)
        return q


def _yaw_pitch(mat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Yaw (about z) and pitch (about y, + toes down) of foot frames (..., 3, 3), rad."""
    forward = mat[..., :, 0]
    return np.arctan2(forward[..., 1], forward[..., 0]), np.arcsin(-forward[..., 2])


def _rz_ry(yaw: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    cz, sz, cy, sy = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    zeros = np.zeros_like(yaw)
    return np.stack([np.stack([cz * cy, -sz, cz * sy], -1),
                     np.stack([sz * cy, cz, sz * sy], -1),
                     np.stack([-sy, zeros, cy], -1)], -2)


@dataclass(frozen=True, eq=False)
class _FootTargets:
    """Target foot poses of one side over its stance, extended by a landing before heel strike
    and a lift-off after toe-off.

    Attributes:
        idx: sample indices in time order (landing, stance, lift-off), wrapping around the cycle.
        in_stance: (n,) True on the belt.
        origin: (n, 3) foot origins; x and y relative to the touchdown point, z absolute.
        rot: (n, 3, 3) foot orientations.
    """

    idx: np.ndarray
    in_stance: np.ndarray
    origin: np.ndarray
    rot: np.ndarray


def _foot_targets(kin: _LegKinematics, side: str, pos: np.ndarray, mat: np.ndarray,
                  stance_idx: np.ndarray, belt_step_m: float) -> _FootTargets:
    """Foot poses that roll on the belt without slipping during stance (see `_FootTargets`).

    During stance the lowest contact sphere touches the belt and rolls on it (its centre moves
    back at belt speed plus radius × pitch rate); pitch is the reference's with the foot-flat
    part flattened, yaw is the stance mean. Around contact the foot moves with the belt and
    rises quadratically in time, so it lands and leaves with no velocity relative to the belt.
    """
    n_edge = round(CONTACT_EDGE_CYCLES * N_SAMPLES)
    n_stance = len(stance_idx)
    idx = np.concatenate([stance_idx[0] - np.arange(n_edge, 0, -1), stance_idx,
                          stance_idx[-1] + np.arange(1, n_edge + 1)]) % N_SAMPLES
    yaw, pitch = _yaw_pitch(mat[idx])
    stance = slice(n_edge, n_edge + n_stance)
    # Flatten the foot-flat part: subtract mid-stance pitch, shrink pitch near flat to zero.
    middle = pitch[stance][int(0.25 * n_stance):int(0.55 * n_stance)]
    pitch = pitch - np.median(middle)
    pitch = pitch - FLAT_DEAD_ZONE_RAD * np.tanh(pitch / FLAT_DEAD_ZONE_RAD)
    rot = _rz_ry(np.full(len(idx), np.mean(yaw[stance])), pitch)
    spheres, radii = kin.spheres[side], kin.radii
    origin = np.zeros((len(idx), 3))
    pivot = 0
    for i in range(n_edge, n_edge + n_stance):
        heights = (rot[i] @ spheres.T)[2] - radii
        if i > n_edge:
            centre = origin[i - 1] + rot[i - 1] @ spheres[pivot]
            centre[0] += -belt_step_m + radii[pivot] * (pitch[i] - pitch[i - 1])
            origin[i] = centre - rot[i] @ spheres[pivot]
        origin[i, 2] = -heights.min()  # lowest sphere on the belt (z = 0)
        pivot = int(np.argmin(heights))
    lift = CONTACT_EDGE_LIFT_M * (np.arange(1, n_edge + 1) / n_edge) ** 2
    for i, rise in zip(range(n_edge - 1, -1, -1), lift, strict=True):  # landing, backward
        # Horizontally the landing foot keeps its reference swing motion (a nearly straight leg
        # cannot reach further forward); it descends onto the touchdown point.
        origin[i] = origin[n_edge] + [pos[idx[i], 0] - pos[idx[n_edge], 0],
                                      pos[idx[i], 1] - pos[idx[n_edge], 1], rise]
    for i, rise in zip(range(n_edge + n_stance, len(idx)), lift, strict=True):  # lift-off
        # The last pivot keeps rolling with the belt while it rises.
        centre = origin[i - 1] + rot[i - 1] @ spheres[pivot]
        centre[0] += -belt_step_m + radii[pivot] * (pitch[i] - pitch[i - 1])
        origin[i] = centre - rot[i] @ spheres[pivot]
        origin[i, 2] += rise - (lift[i - n_edge - n_stance - 1] if i > n_edge + n_stance else 0)
    in_stance = np.zeros(len(idx), bool)
    in_stance[stance] = True
    return _FootTargets(idx, in_stance, origin, rot)


def _hermite(s: np.ndarray, p0: np.ndarray, m0: np.ndarray, p1: np.ndarray, m1: np.ndarray,
             ) -> np.ndarray:
    """Cubic Hermite curve at s in [0, 1] (column) between (p0, slope m0) and (p1, m1)."""
    return ((2 * s**3 - 3 * s**2 + 1) * p0 + (s**3 - 2 * s**2 + s) * m0
            + (-2 * s**3 + 3 * s**2) * p1 + (s**3 - s**2) * m1)


def _fill_swing(values: np.ndarray, known: np.ndarray) -> None:
    """Fills the samples of `values` (N, c) that are not `known` (one gap, possibly wrapping
    around the cycle), in place: from the gap's first end the values return smoothly (C1) to 0 at
    mid-gap, where the uncorrected swing is left as the reference has it, then rise to meet the
    other end."""
    n = len(values)
    start = int(np.flatnonzero(known & ~np.roll(known, -1))[0])  # last known before the gap
    gap = int(np.count_nonzero(~known))
    end = (start + gap + 1) % n  # first known after the gap
    half = (gap + 1) / 2
    zero = np.zeros(values.shape[1])
    steps = np.arange(1, gap + 1)
    first = steps < half
    s_out = (steps[first] / half)[:, None]
    s_in = ((steps[~first] - half) / half)[:, None]
    values[(start + steps[first]) % n] = _hermite(
        s_out, values[start], half * (values[start] - values[start - 1]), zero, zero)
    values[(start + steps[~first]) % n] = _hermite(
        s_in, zero, zero, values[end], half * (values[(end + 1) % n] - values[end]))


def _pelvis_weight(side_phase: np.ndarray, vertical: bool) -> np.ndarray:
    """Weight of a foot's target in the pelvis fit: 1 from landing to mid-stance, falling
    smoothly to TRAILING_WEIGHT over terminal stance (the foot then adapts by IK)."""
    s = np.clip((side_phase - TRAILING_FROM) / (TRAILING_TO - TRAILING_FROM), 0, 1)
    weight = 1 + (TRAILING_WEIGHT - 1) * s * s * (3 - 2 * s)
    if vertical:
        weight = np.where(side_phase < LOADING_PHASE, LOADING_WEIGHT, weight)
    return np.where(side_phase > 0.9, LANDING_WEIGHT, weight)


def synthesize_cycle(built: HumanoidModel, speed_m_s: float, style: GaitStyle,
                     ) -> GaitCycle:
    """The steady gait cycle of `built.subject` at `speed_m_s` with `style` (see module doc)."""
    leg_length = built.dims.hip_height_m
    speed_star = reference.dimensionless_speed(speed_m_s, leg_length)
    timing = reference.spatiotemporal(speed_star)
    frequency = timing.stride_frequency_hz(leg_length) * style.cadence_scale
    stance = timing.stance_fraction
    phase = np.arange(N_SAMPLES) / N_SAMPLES
    belt_step = speed_m_s / frequency / N_SAMPLES
    kin = _LegKinematics(built)
    side_phase = {"l": phase, "r": (phase + 0.5) % 1.0}
    stance_idx = {}
    for s in SIDES:  # each stance in time order from heel strike (the right one wraps)
        idx = np.flatnonzero(side_phase[s] < stance)
        stance_idx[s] = np.roll(idx, -int(np.argmin(side_phase[s][idx])))

    def feet_and_targets(coefficients: np.ndarray):
        q = fourier.evaluate(coefficients, phase)
        pos, mat = kin.feet(q)
        targets = {s: _foot_targets(kin, s, pos[:, k], mat[:, k], stance_idx[s], belt_step)
                   for k, s in enumerate(SIDES)}
        return pos, targets

    # Step 2: scale the hip excursion until the reference feet sweep as far as the belt moves.
    gain = 1.0
    for _ in range(3):
        pos, targets = feet_and_targets(reference_coefficients(style, speed_star, gain))
        ratios = []
        for k, s in enumerate(SIDES):
            # From heel strike to the other foot's heel strike: the part of stance in which the
            # pelvis follows this foot.
            half = np.flatnonzero(side_phase[s][stance_idx[s]] <= 0.5)[-1]
            first, last = stance_idx[s][0], stance_idx[s][half]
            t = targets[s].origin[targets[s].in_stance]
            ratios.append((pos[first, k, 0] - pos[last, k, 0]) / (t[0, 0] - t[half, 0]))
        gain /= float(np.mean(ratios))
    coefficients = reference_coefficients(style, speed_star, gain)
    pos, targets = feet_and_targets(coefficients)

    # Step 4: pelvis translation by least squares over both stance feet, one axis at a time.
    design = fourier.basis(phase, K_PELVIS)
    curvature = (2 * np.pi * fourier.harmonic_orders(K_PELVIS)) ** 4
    n_coef = 2 * K_PELVIS + 1
    touchdown = np.zeros((2, 3))
    for axis in range(3):
        rows, rhs = [], []
        for k, s in enumerate(SIDES):
            target = targets[s]
            idx = target.idx
            w = np.sqrt(_pelvis_weight(side_phase[s][idx], vertical=axis == 2))
            row = np.zeros((len(idx), n_coef + 2))
            row[:, :n_coef] = w[:, None] * design[idx]
            if axis < 2:  # the touchdown point is free horizontally, on the belt vertically
                row[:, n_coef + k] = -w
            rows.append(row)
            rhs.append(w * (target.origin[:, axis] - pos[idx, k, axis]))
        a, b = np.vstack(rows), np.concatenate(rhs)
        reg = np.concatenate([PELVIS_SMOOTHING[axis] * curvature, [0.0, 0.0]])
        if axis < 2:  # the mean horizontal pelvis position is a gauge: pin it at 0
            reg[0] = 1e6
        solution = np.linalg.solve(a.T @ a + np.diag(reg) + 1e-12 * np.eye(len(reg)), a.T @ b)
        coefficients[:n_coef, axis] = solution[:n_coef]
        touchdown[:, axis] = solution[n_coef:]

    # Step 5: inverse kinematics of each leg onto its targets, then a smooth periodic correction.
    q_pelvis = fourier.evaluate(coefficients, phase)
    correction = np.zeros((N_SAMPLES, len(COORDINATES)))
    weight = np.zeros(N_SAMPLES)
    for k, s in enumerate(SIDES):
        target = targets[s]
        cols = kin.leg_coords[s]
        weight[:] = 0
        for j, i in enumerate(target.idx):
            goal = target.origin[j] + touchdown[k] * [1, 1, 0]
            solved = kin.solve_leg(q_pelvis[i], s, goal, target.rot[j])
            correction[i, cols] = solved[cols] - q_pelvis[i, cols]
            weight[i] = 1.0 if target.in_stance[j] else EDGE_WEIGHT
        swing = weight == 0
        leg = correction[:, cols]  # a copy (fancy indexing): fill it, then write it back
        _fill_swing(leg, ~swing)
        correction[:, cols] = leg
        # Swing: lift the foot, keeping its pose otherwise, where it would pass closer to the belt
        # than a smooth clearance profile (mean curves under-estimate toe clearance).
        gap = np.flatnonzero(swing)
        gap = gap[np.argsort((side_phase[s][gap] - stance) % 1.0)]
        clearance = SWING_CLEARANCE_M * np.sin(np.pi * np.arange(1, len(gap) + 1)
                                               / (len(gap) + 1)) ** 2
        for i, wanted in zip(gap, clearance, strict=True):
            q = q_pelvis[i] + correction[i]
            kin.set(q)
            lift = wanted - kin.lowest_point(s)
            if lift > 0:
                foot = kin.foot[s]
                goal = kin.data.xpos[foot] + [0, 0, lift]
                solved = kin.solve_leg(q, s, goal, kin.data.xmat[foot].reshape(3, 3).copy())
                correction[i, cols] = solved[cols] - q_pelvis[i, cols]
                weight[i] = EDGE_WEIGHT
    return GaitCycle(speed_m_s=speed_m_s, stride_frequency_hz=frequency,
                     stance_fraction=stance, knots=q_pelvis + correction, hip_gain=gain,
                     max_correction_rad=float(np.abs(correction).max()))


def standing_knots(built: HumanoidModel) -> np.ndarray:
    """(N_SAMPLES, len(COORDINATES)) the upright standing pose (all angles 0, feet on the belt)."""
    knots = np.zeros((N_SAMPLES, len(COORDINATES)))
    knots[:, INDEX["pelvis_z"]] = built.dims.hip_height_m
    return knots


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
    standing = standing_knots(built)
    splines = {v: bspline.interpolate(c.knots) for v, c in walking.items()}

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
                q[rows] += w * standing[0]
                qd[rows] += dw * standing[0]
                qdd[rows] += ddw * standing[0]
                stance[rows] |= (w >= 0.5)
                continue
            p, dp, ddp = phase[rows], dphase[rows, None], ddphase[rows, None]
            value = bspline.evaluate(splines[v], p)
            d1 = bspline.evaluate(splines[v], p, 1)
            d2 = bspline.evaluate(splines[v], p, 2)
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
