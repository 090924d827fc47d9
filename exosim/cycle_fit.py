"""Fits one steady gait cycle that the feet, the belt and the body's balance can all agree on.

Normative joint curves are group means: put on a rigid model they let the feet slide on the belt
and sink into it, and the whole-body motion they imply needs ground forces no foot could supply.
`fit_cycle` finds periodic coordinates (cubic B-splines over the gait phase) for the pelvis
translation and both legs that minimise, by Gauss-Newton (Levenberg-Marquardt) least squares,

- the deviation of the leg joints from the normative curves (`JOINT_SD_RAD`);
- the stance feet's deviation from poses that roll heel -> forefoot on the belt without slipping
  (`CONTACT_SD_M`, `CONTACT_SD_RAD`), extended by a landing before heel strike and a lift-off
  after toe-off in which the foot is near the belt and moving with it;
- the stance feet's slip: the velocity of each contact sphere's lowest point against the belt's
  (`SLIP_SD_M_S`), weighted by how near the sphere is to the belt (full on it, fading to 0 at
  `SLIP_BAND_M` above it): friction holds a touching foot whatever its load, so this does not
  loosen as the position targets do, and a sphere lifting off is let go smoothly; and any
  sphere's depth below the belt (`PENETRATION_SD_M`);
- the distance of the zero-moment point (the CoP the whole-body motion needs:
  p = c - (c_z c'' - L'/m) / (g + c_z''), c the CoM, L the angular momentum about it) from the
  CoP prior under the stance foot (heel to toe through stance), which over double support moves
  smoothly from the trailing to the leading foot as `exosim.dynamics` shares the load — so that
  real feet could supply the ground force (`ZMP_SD_M`);
- the rate of the whole-body angular momentum about the CoM, per body weight (`SPIN_SD_M`: the
  centroidal moment pivot stays within a few centimetres of the zero-moment point, Herr &
  Popovic 2008, J Exp Biol 211:467): without it the fit lets the swing leg's braking in terminal
  swing, rather than the CoM's acceleration, balance the ground force's lever about the CoM, and
  the stance foot gets almost no propulsion until double support;
- the whole-body CoM's vertical acceleration (`COM_ACCEL_SD_M_S2`: the vertical ground force
  stays near body weight),
  the pelvis acceleration, and the joints' acceleration beyond the normative curves'
  (`ACCEL_SD_M_S2`, `ACCEL_SD_RAD_S2`): corrections are slow;
- one-sided penalties: swing-foot clearance at mid-swing (`SWING_CLEARANCE_M`), knee flexion
  above `MIN_KNEE_FLEXION_RAD` (a straight knee is singular).
Pelvis rotations and lumbar angles stay the normative curves.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.spatial.transform

from exosim import bspline
from exosim.model import FOOT_CONTACTS, LEG_JOINTS, SIDES, G, HumanoidModel
from exosim.smooth import smoothstep
from exosim.trajectory import INDEX, pelvis_angular_motion, pelvis_quaternion

N_KNOTS = 80  # B-spline knots per cycle
N_SAMPLES = 160  # phase samples at which the residuals are evaluated
ITERATIONS = 12  # at most
HIP_GAIN_ITERATIONS = 3  # fixed-point steps of `hip_gain`
CONVERGED_RELATIVE = 1e-2  # stop once an accepted step lowers the cost by less than this
JOINT_SD_RAD = np.deg2rad(4.8)
CONTACT_SD_M = 0.0012
CONTACT_SD_RAD = np.deg2rad(0.55)
SLIP_SD_M_S = 0.005  # stance contact point's velocity against the belt's, m/s
SLIP_BAND_M = 0.01  # a stance sphere's grip fades (smoothstep) from the belt to this height, m
PENETRATION_SD_M = 0.001  # depth of a contact sphere below the belt (one-sided), m
MIN_CONTACT_LOAD = 0.1  # below this load share a stance foot's contact stops loosening
EDGE_SD_FACTOR = 2.7  # landing and lift-off targets are softer
ZMP_SD_M = 0.01
# Rate of angular momentum about the CoM per body weight, m. Chosen between 0.02, at which the
# short test person's stance foot slipped 2.2 cm/s at 1.85 m/s, and 0.04, at which the mean
# gait's hip flexion peak came back to 45 % of the cycle (0.03: 47-48 %).
SPIN_SD_M = 0.03
REFERENCE_STRIDE_FREQUENCY_HZ = 0.93  # the acceleration spreads below hold at this frequency
COM_ACCEL_SD_M_S2 = 0.8  # whole-body CoM acceleration, m/s²
ACCEL_SD_M_S2 = 3.2  # pelvis translational acceleration, m/s²
ACCEL_SD_RAD_S2 = 10.0  # joint acceleration beyond the reference's, rad/s²
SWING_CLEARANCE_M = 0.012
CLEARANCE_SD_M = 0.003
MIN_KNEE_FLEXION_RAD = np.deg2rad(3.0)
LIMIT_SD = 0.001
CONTACT_EDGE_CYCLES = 0.028  # landing before heel strike and lift-off after toe-off, cycles
LIFT_OFF_CYCLES = 0.012  # lift-off after toe-off, cycles
CONTACT_EDGE_LIFT_M = 0.008  # foot height at the far end of landing / lift-off, m
FLAT_DEAD_ZONE_RAD = np.deg2rad(2.0)  # foot pitch within this of flat counts as flat
COP_PRIOR = (0.1, 0.95)  # CoP prior along the sole over stance, heel = 0, toe = 1
_CONTACT_SPHERES = FOOT_CONTACTS
_VARIABLES = ("pelvis_x", "pelvis_y", "pelvis_z",
              *(f"{j}_{s}" for s in SIDES for j in LEG_JOINTS))


class _Body:
    """The humanoid posed sample by sample: feet, contact spheres, CoM and their Jacobians."""

    def __init__(self, built: HumanoidModel):
        m = self.model = built.model
        self.data = mujoco.MjData(m)
        self.foot = [m.body(f"foot_{s}").id for s in SIDES]
        self.pelvis = m.body("pelvis").id
        self.spheres = [[m.geom(f"{c}_{s}").id for c in _CONTACT_SPHERES] for s in SIDES]
        self.local_spheres = np.array([[m.geom_pos[g] for g in side] for side in self.spheres])
        self.radii = np.array([m.geom_size[g][0] for g in self.spheres[0]])
        self.sole = [[m.site(f"sole_{e}_{s}").pos.copy() for e in ("heel", "toe")] for s in SIDES]
        root = m.joint("root").dofadr[0]
        self.dofs = np.array([root, root + 1, root + 2] + [m.joint(n).dofadr[0]
                                                           for n in _VARIABLES[3:]])
        self.jacp = np.zeros((3, m.nv))
        self.bodies = np.arange(1, m.nbody)
        self.mass = float(m.body_subtreemass[self.pelvis])

    def set(self, q: np.ndarray, quaternion: np.ndarray | None = None) -> None:
        """Poses the body at coordinates `q` (pelvis `quaternion` if already known)."""
        d = self.data
        d.qpos[:3] = q[:3]
        d.qpos[3:7] = pelvis_quaternion(*q[3:6]) if quaternion is None else quaternion
        d.qpos[7:] = q[6:]
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)

    def poses(self, q: np.ndarray, qd: np.ndarray, omega: np.ndarray,
              quaternions: np.ndarray) -> _Poses:
        """What the cycle fit needs at every sample of coordinates `q` (N, len(COORDINATES)),
        their rates `qd`, the pelvis body-frame angular velocity `omega` (N, 3) and the pelvis
        `quaternions` (N, 4)."""
        n, m, d = len(q), self.model, self.data
        com, com_jac = np.empty((n, 3)), np.empty((n, 3, len(self.dofs)))
        momentum, foot_pos, foot_mat = np.empty((n, 3)), np.empty((n, 2, 3)), np.empty((n, 2, 9))
        nb = len(self.bodies)
        body_jacp, body_jacr = np.empty((n, nb, 3, m.nv)), np.empty((n, nb, 3, m.nv))
        body_pos, body_mat = np.empty((n, nb, 3)), np.empty((n, nb, 9))
        foot_jac = np.empty((n, 2, 6, m.nv))  # translational and rotational, all dofs
        centres = np.empty((n, 2, len(_CONTACT_SPHERES), 3))
        qvel = np.concatenate([qd[:, :3], omega, qd[:, 6:]], 1)
        jacp = self.jacp
        for i in range(n):
            self.set(q[i], quaternions[i])
            d.qvel[:] = qvel[i]
            com[i] = d.subtree_com[self.pelvis]
            mujoco.mj_jacSubtreeCom(m, d, jacp, self.pelvis)
            com_jac[i] = jacp[:, self.dofs]
            foot_pos[i] = d.xpos[self.foot]
            foot_mat[i] = d.xmat[self.foot]
            for k in range(2):
                mujoco.mj_jacBody(m, d, foot_jac[i, k, :3], foot_jac[i, k, 3:], self.foot[k])
                centres[i, k] = d.geom_xpos[self.spheres[k]]
            mujoco.mj_comVel(m, d)
            mujoco.mj_subtreeVel(m, d)
            momentum[i] = d.subtree_angmom[self.pelvis]
            for j, b in enumerate(self.bodies):
                mujoco.mj_jacBodyCom(m, d, body_jacp[i, j], body_jacr[i, j], b)
            body_pos[i], body_mat[i] = d.xipos[self.bodies], d.ximat[self.bodies]
        # Centroidal momentum matrix: sum over bodies of I_b J_w,b + m_b [c_b - c]x J_v,b.
        rot = body_mat.reshape(n, nb, 3, 3)
        inertia = np.einsum("nbij,bj,nbkj->nbik", rot, m.body_inertia[self.bodies], rot)
        arm = body_pos - com[:, None]
        momentum_jac = (np.einsum("nbij,nbjv->niv", inertia, body_jacr)
                        + np.einsum("b,nbiv->niv", m.body_mass[self.bodies],
                                    np.cross(arm[..., None], body_jacp, axis=-2)))
        # Each sphere's lowest point moves with the foot: J = J_v - [r]x J_w, r from the origin.
        heights = centres[..., 2] - self.radii
        r = centres - foot_pos[:, :, None] - self.radii[:, None] * [0.0, 0.0, 1.0]
        rotational = foot_jac[:, :, None, 3:]
        point_jac = foot_jac[:, :, None, :3] - np.cross(r[..., None], rotational, axis=-2)
        low = np.argmin(heights, -1)[..., None]
        lowest_jac = np.take_along_axis(point_jac[..., 2, :], low[..., None], 2)[:, :, 0]
        return _Poses(com=com, com_jac=com_jac, momentum=momentum,
                      momentum_jac=momentum_jac[..., self.dofs], foot_pos=foot_pos,
                      foot_mat=foot_mat.reshape(n, 2, 3, 3), foot_jac=foot_jac[..., self.dofs],
                      lowest=np.take_along_axis(heights, low, 2)[..., 0],
                      lowest_jac=lowest_jac[..., self.dofs], heights=heights,
                      contact_vel=np.einsum("nkcjv,nv->nkcj", point_jac[..., :2, :], qvel),
                      contact_vel_jac=point_jac[..., :2, self.dofs])


@dataclass(frozen=True, eq=False)
class _Poses:
    """The body along the cycle's samples (N), Jacobians over the fitted variables (V).

    Attributes:
        com: (N, 3) whole-body centre of mass, m; com_jac: (N, 3, V) its Jacobian.
        momentum: (N, 3) angular momentum about the centre of mass, world frame, kg·m²/s;
            momentum_jac: (N, 3, V) its gradient in the fitted variables' rates (the centroidal
            momentum matrix; its change with the pose is left out).
        foot_pos, foot_mat: (N, 2, 3) origins and (N, 2, 3, 3) orientations of the feet.
        foot_jac: (N, 2, 6, V) the feet's translational and rotational Jacobians.
        lowest: (N, 2) height of each foot's lowest contact sphere above the belt, m;
            lowest_jac: (N, 2, V) its gradient.
        heights: (N, 2, C) height of every contact sphere (C of them) above the belt, m.
        contact_vel: (N, 2, C, 2) horizontal velocity of each sphere's lowest point, m/s;
            contact_vel_jac: (N, 2, C, 2, V) its gradient in the fitted variables' rates.
    """

    com: np.ndarray
    com_jac: np.ndarray
    momentum: np.ndarray
    momentum_jac: np.ndarray
    foot_pos: np.ndarray
    foot_mat: np.ndarray
    foot_jac: np.ndarray
    lowest: np.ndarray
    lowest_jac: np.ndarray
    heights: np.ndarray
    contact_vel: np.ndarray
    contact_vel_jac: np.ndarray


@dataclass(frozen=True, eq=False)
class FootTargets:
    """Target poses of one foot over its stance, extended by landing and lift-off.

    Attributes:
        idx: sample indices in time order, wrapping around the cycle.
        in_stance: (n,) True on the belt.
        origin: (n, 3) foot origins; x and y relative to the touchdown point, z absolute.
        rot: (n, 3, 3) foot orientations.
        cop: (n, 2) CoP prior on the belt, relative to the touchdown point.
    """

    idx: np.ndarray
    in_stance: np.ndarray
    origin: np.ndarray
    rot: np.ndarray
    cop: np.ndarray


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


def foot_targets(body: _Body, side: int, pos: np.ndarray, mat: np.ndarray,
                 stance_idx: np.ndarray, belt_step_m: float) -> FootTargets:
    """Foot poses that roll on the belt without slipping during stance.

    The lowest contact sphere touches the belt and rolls on it: its centre moves back at belt
    speed plus radius × pitch rate. Pitch is the reference foot's, with mid-stance flattened;
    yaw is the stance mean. Before heel strike the foot descends (quadratically in time) onto the
    touchdown point with its reference horizontal motion; after toe-off the last pivot keeps
    rolling with the belt while it rises.

    Args:
        pos, mat: reference foot origins (N, 3) and orientations (N, 3, 3), pelvis at the origin.
        stance_idx: sample indices of the stance, heel strike first.
        belt_step_m: belt travel per sample, m.
    """
    n_total = len(pos)
    n_edge = round(CONTACT_EDGE_CYCLES * n_total)
    n_stance = len(stance_idx)
    n_after = round(LIFT_OFF_CYCLES * n_total)
    idx = np.concatenate([stance_idx[0] - np.arange(n_edge, 0, -1), stance_idx,
                          stance_idx[-1] + np.arange(1, n_after + 1)]) % n_total
    yaw, pitch = _yaw_pitch(mat[idx])
    stance = slice(n_edge, n_edge + n_stance)
    middle = pitch[stance][int(0.25 * n_stance):int(0.55 * n_stance)]
    pitch = pitch - np.median(middle)
    pitch = pitch - FLAT_DEAD_ZONE_RAD * np.tanh(pitch / FLAT_DEAD_ZONE_RAD)
    rot = _rz_ry(np.full(len(idx), np.mean(yaw[stance])), pitch)
    spheres, radii = body.local_spheres[side], body.radii
    origin = np.zeros((len(idx), 3))
    pivot = 0

    def roll(i: int) -> None:
        centre = origin[i - 1] + rot[i - 1] @ spheres[pivot]
        centre[0] += -belt_step_m + radii[pivot] * (pitch[i] - pitch[i - 1])
        origin[i] = centre - rot[i] @ spheres[pivot]

    for i in range(n_edge, n_edge + n_stance):
        heights = (rot[i] @ spheres.T)[2] - radii
        if i > n_edge:
            roll(i)
        origin[i, 2] = -heights.min()  # lowest sphere on the belt (z = 0)
        pivot = int(np.argmin(heights))
    lift = CONTACT_EDGE_LIFT_M * (np.arange(1, n_edge + 1) / n_edge) ** 2
    for step, i in enumerate(range(n_edge - 1, -1, -1)):  # landing, backward in time
        # Far from contact the foot keeps its reference swing motion; near it, the belt's.
        near = 1 - (step + 1) / n_edge
        belt = near * near * (3 - 2 * near)
        swing = pos[idx[i], :2] - pos[idx[n_edge], :2]
        with_belt = np.array([belt_step_m * (n_edge - i), 0.0])
        origin[i, :2] = origin[n_edge, :2] + (1 - belt) * swing + belt * with_belt
        origin[i, 2] = origin[n_edge, 2] + lift[step]
    last = n_edge + n_stance - 1
    for i in range(n_edge + n_stance, len(idx)):  # lift-off: first, the last pivot rolling on
        roll(i)
    rolled = origin[last + 1:].copy()
    for step, i in enumerate(range(last + 1, len(idx))):
        # Near toe-off the foot rolls with the belt; later it takes up its reference swing
        # motion. It rises throughout.
        near = 1 - (step + 1) / n_after
        belt = near * near * (3 - 2 * near)
        swing = pos[idx[i], :2] - pos[idx[last], :2]
        origin[i, :2] = belt * rolled[step, :2] + (1 - belt) * (origin[last, :2] + swing)
        origin[i, 2] = rolled[step, 2] + CONTACT_EDGE_LIFT_M * ((step + 1) / n_after) ** 2
    in_stance = np.zeros(len(idx), bool)
    in_stance[stance] = True
    progress = np.clip((np.arange(len(idx)) - n_edge + 0.5) / n_stance, 0, 1)
    along = COP_PRIOR[0] + (COP_PRIOR[1] - COP_PRIOR[0]) * progress
    heel = origin + np.einsum("nij,j->ni", rot, body.sole[side][0])
    toe = origin + np.einsum("nij,j->ni", rot, body.sole[side][1])
    cop = (heel + along[:, None] * (toe - heel))[:, :2]
    return FootTargets(idx, in_stance, origin, rot, cop)


def _reference_feet(body: _Body, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pos, mat = np.empty((len(q), 2, 3)), np.empty((len(q), 2, 3, 3))
    for i, qi in enumerate(q):
        body.set(qi)
        pos[i] = body.data.xpos[body.foot]
        mat[i] = body.data.xmat[body.foot].reshape(2, 3, 3)
    return pos, mat


def _side_phases() -> np.ndarray:
    """(2, N_SAMPLES) each leg's phase at the samples (left-leg phases i / N_SAMPLES), cycles."""
    phase = np.arange(N_SAMPLES) / N_SAMPLES
    return np.stack([phase, (phase + 0.5) % 1.0])


def _reference_targets(body: _Body, reference: np.ndarray, stance_fraction: float,
                       belt_step_m: float) -> tuple[np.ndarray, list[FootTargets]]:
    """The feet of `reference` (N_SAMPLES, len(COORDINATES)) with the pelvis at the origin,
    (N_SAMPLES, 2, 3) m, and each foot's rolling targets over its stance (`foot_targets`)."""
    q = reference.copy()
    q[:, :3] = 0.0
    pos, mat = _reference_feet(body, q)
    targets = []
    for k, side in enumerate(_side_phases()):
        idx = np.flatnonzero(side < stance_fraction)
        idx = np.roll(idx, -int(np.argmin(side[idx])))
        targets.append(foot_targets(body, k, pos[:, k], mat[:, k], idx, belt_step_m))
    return pos, targets


def _sweep_ratio(body: _Body, reference: np.ndarray, stance_fraction: float,
                 belt_step_m: float) -> float:
    """Backward travel of the reference feet under the pelvis, from heel strike to the other
    foot's heel strike (while the pelvis rides on this foot), over that of rolling targets."""
    pos, targets = _reference_targets(body, reference, stance_fraction, belt_step_m)
    ratios = []
    for k, (side, target) in enumerate(zip(_side_phases(), targets, strict=True)):
        idx = target.idx[target.in_stance]
        half = np.flatnonzero(side[idx] <= 0.5)[-1]
        origin = target.origin[target.in_stance]
        ratios.append((pos[idx[0], k, 0] - pos[idx[half], k, 0])
                      / (origin[0, 0] - origin[half, 0]))
    return float(np.mean(ratios))


def hip_gain(built: HumanoidModel, reference: Callable[[float], np.ndarray],
             stance_fraction: float, stride_frequency_hz: float, speed_m_s: float) -> float:
    """The scale of the hip flexion excursion at which each stance foot's backward sweep under
    the pelvis, from its heel strike to the other foot's, matches the belt's travel
    (`HIP_GAIN_ITERATIONS` fixed-point steps from 1).

    Args:
        reference: the reference coordinates (N_SAMPLES, len(COORDINATES)) at left-leg phases
            i / N_SAMPLES with a given hip gain (pelvis translation ignored).
        stance_fraction: fraction of the cycle each foot is on the belt.
        stride_frequency_hz: strides per second, Hz; speed_m_s: belt speed, m/s.
    """
    body = _Body(built)
    belt_step = speed_m_s / stride_frequency_hz / N_SAMPLES
    gain = 1.0
    for _ in range(HIP_GAIN_ITERATIONS):
        gain /= _sweep_ratio(body, reference(gain), stance_fraction, belt_step)
    return gain


@dataclass(frozen=True, eq=False)
class CycleFit:
    """Result of `fit_cycle`.

    Attributes:
        spline: (N_KNOTS, len(COORDINATES)) B-spline coefficients of every coordinate.
        correction: (N_KNOTS, len(COORDINATES)) `spline` minus the reference's spline (pelvis
            translation: the spline itself); a starting point for a neighbouring speed.
        touchdown: (2, 2) horizontal touchdown point of each foot, m.
        cost: final weighted sum of squares.
        max_contact_error_m: largest stance-foot position error from its target, m.
    """

    spline: np.ndarray
    correction: np.ndarray
    touchdown: np.ndarray
    cost: float
    max_contact_error_m: float


class _Residuals:
    """Sparse residual rows in the unknowns x = (spline coefficients of the variables,
    touchdown x, y of each foot)."""

    def __init__(self, n_unknowns: int):
        self.n = n_unknowns
        self.rows, self.cols, self.vals, self.r = [], [], [], []
        self.count = 0

    def add(self, residuals: np.ndarray, cols: np.ndarray, vals: np.ndarray) -> None:
        """`residuals` (R,), and for each row its non-zero Jacobian entries cols/vals (R, E)."""
        rows = np.repeat(np.arange(self.count, self.count + len(residuals)), cols.shape[1])
        self.rows.append(rows)
        self.cols.append(cols.ravel())
        self.vals.append(vals.ravel())
        self.r.append(residuals)
        self.count += len(residuals)

    def system(self) -> tuple[scipy.sparse.csr_matrix, np.ndarray]:
        vals = np.concatenate(self.vals)
        nonzero = vals != 0  # most rows move one variable: the others' entries are 0
        jac = scipy.sparse.csr_matrix(
            (vals[nonzero], (np.concatenate(self.rows)[nonzero],
                             np.concatenate(self.cols)[nonzero])), shape=(self.count, self.n))
        return jac, np.concatenate(self.r)


def _transfer(side_phase: np.ndarray, stance: np.ndarray) -> np.ndarray:
    """(N,) the right foot's share of the load along a smooth transfer: 1 - S over the double
    support after left heel strike, S over the one after right heel strike, S the quintic
    smoothstep of the fraction of double support elapsed; 0 / 1 in single support."""
    both = stance.all(1)
    share = stance[:, 1].astype(float)
    duration = np.count_nonzero(both) / 2 / len(both)
    for k, rising in ((0, False), (1, True)):
        rows = both & (side_phase[k] < 0.5)  # after this side's heel strike
        u = np.clip(side_phase[k][rows] / duration, 0, 1)
        smooth = smoothstep(u)
        share[rows] = smooth if rising else 1 - smooth
    return share


class _NormalEquations:
    """The damped Gauss-Newton step of `fit_cycle`, solved in O(n · bandwidth²).

    Every residual row moves the spline coefficients of a few neighbouring knots only (and the
    touchdowns), so with the unknowns ordered knot by knot the normal matrix is banded; the
    periodic wrap-around is folded into the band by interleaving the knots from both ends
    (0, N-1, 1, N-2, ...). Two couplings are left outside the band: the four touchdown unknowns
    (a border, solved by their Schur complement) and the gauge pins (`pins`), which couple every
    knot of pelvis x and y (rank 2, by the Woodbury identity).
    """

    def __init__(self, n_var: int):
        knot = np.arange(N_KNOTS)
        folded = np.where(knot < N_KNOTS / 2, 2 * knot, 2 * (N_KNOTS - 1 - knot) + 1)
        self.n = n_var * N_KNOTS
        self.order = np.argsort((folded[None, :] * n_var + np.arange(n_var)[:, None]).ravel())
        # The cycle's mean horizontal position is otherwise free (with the touchdown points):
        # soft pins hold the mean pelvis x and y coefficients at 0.
        self.pins = np.zeros((self.n, 2))
        for v in (0, 1):
            self.pins[v * N_KNOTS:(v + 1) * N_KNOTS, v] = 1 / (N_KNOTS * CONTACT_SD_M)

    def cost(self, x: np.ndarray, r: np.ndarray) -> float:
        """The weighted sum of squares: residuals `r` and the pins at `x`."""
        pinned = self.pins.T @ x[:self.n]
        return float(r @ r + pinned @ pinned)

    def step(self, x: np.ndarray, jac: scipy.sparse.csr_matrix, r: np.ndarray,
             damping: float) -> np.ndarray:
        """The Levenberg-Marquardt step from `x`: (H + damping diag H + 1e-9) dx = -g, with H
        and g the Gauss-Newton Hessian and gradient of `cost`."""
        n, order, pins = self.n, self.order, self.pins[self.order]
        jtj = (jac.T @ jac).tocsr()
        gradient = jac.T @ r
        gradient[:n] += self.pins @ (self.pins.T @ x[:n])
        band = scipy.sparse.triu(jtj[:n, :n][order][:, order]).tocoo()
        width = int((band.col - band.row).max())
        packed = np.zeros((width + 1, n))
        packed[width + band.row - band.col, band.col] = band.data
        packed[width] += damping * (packed[width] + np.sum(pins**2, 1)) + 1e-9
        factor = scipy.linalg.cholesky_banded(packed, check_finite=False)
        border = jtj[:n, n:].toarray()[order]
        corner = jtj[n:, n:].toarray()
        corner[np.diag_indices_from(corner)] *= 1 + damping
        corner[np.diag_indices_from(corner)] += 1e-9
        solved = scipy.linalg.cho_solve_banded(
            (factor, False), np.hstack([-gradient[:n][order, None], pins, border]),
            check_finite=False)
        # Woodbury: (B + P P^T)^-1 y = B^-1 y - B^-1 P (I + P^T B^-1 P)^-1 P^T B^-1 y.
        b_pins = solved[:, 1:3]
        capacitance = np.eye(2) + pins.T @ b_pins
        with_pins = solved[:, [0, *range(3, solved.shape[1])]]
        with_pins -= b_pins @ np.linalg.solve(capacitance, pins.T @ with_pins)
        a_g, a_border = with_pins[:, 0], with_pins[:, 1:]
        touchdown = np.linalg.solve(corner - border.T @ a_border,
                                    -gradient[n:] - border.T @ a_g)
        out = np.empty(len(x))
        out[order] = a_g - a_border @ touchdown
        out[n:] = touchdown
        return out


def fit_cycle(built: HumanoidModel, reference: np.ndarray, reference_acc: np.ndarray,
              stance_fraction: float, stride_frequency_hz: float, speed_m_s: float,
              start_from: CycleFit | None = None) -> CycleFit:
    """The fitted cycle for `reference` coordinates (N_SAMPLES, len(COORDINATES)) sampled at
    left-leg phases i / N_SAMPLES (pelvis translation ignored) and their second phase
    derivatives `reference_acc`, see the module docstring. `start_from`, a fit at a nearby
    speed, gives the first guess (its correction added to this reference)."""
    body = _Body(built)
    phase = np.arange(N_SAMPLES) / N_SAMPLES
    side_phase = _side_phases()
    belt_step = speed_m_s / stride_frequency_hz / N_SAMPLES
    h = 1.0 / (stride_frequency_hz * N_SAMPLES)  # s between samples
    stance = side_phase.T < stance_fraction  # (N, 2)
    pos, targets = _reference_targets(body, reference, stance_fraction, belt_step)

    transfer = _transfer(side_phase, stance)
    # Accelerations scale with the square of the stride frequency: so do their spreads.
    tempo = (stride_frequency_hz / REFERENCE_STRIDE_FREQUENCY_HZ) ** 2
    com_accel_sd = COM_ACCEL_SD_M_S2 * tempo
    var_cols = np.array([INDEX[n] for n in _VARIABLES])
    n_var = len(var_cols)
    index, weights = bspline.basis_weights(phase, N_KNOTS)
    weights_d = [weights, *(bspline.basis_weights(phase, N_KNOTS, d)[1] for d in (1, 2))]
    # Fixed coordinates: least-squares spline of the reference; variables start there too.
    basis = np.zeros((N_SAMPLES, N_KNOTS))
    np.put_along_axis(basis, index, weights, axis=1)
    reference_spline = np.linalg.lstsq(basis, reference, rcond=None)[0]
    reference_spline[:, :3] = 0.0
    spline = reference_spline.copy()
    touchdown = np.zeros((2, 2))
    if start_from is None:
        spline[:, INDEX["pelvis_z"]] = built.dims.hip_height_m - 0.02
        for k in range(2):  # start from the reference foot at heel strike
            first = targets[k].idx[targets[k].in_stance][0]
            touchdown[k] = pos[first, k, :2] - targets[k].origin[targets[k].in_stance][0, :2]
    else:
        spline += start_from.correction
        touchdown[:] = start_from.touchdown
    # The pelvis rotations are not fitted: their quaternions are fixed.
    quaternions = pelvis_quaternion(*bspline.evaluate(spline, phase)[:, 3:6].T)
    n_unknowns = N_KNOTS * n_var + 4
    var_of = {name: i for i, name in enumerate(_VARIABLES)}
    knee = [var_of[f"knee_flexion_{s}"] for s in SIDES]
    leg_vars = np.arange(3, n_var)

    def unknowns_to_state(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = spline.copy()
        s[:, var_cols] = x[:N_KNOTS * n_var].reshape(n_var, N_KNOTS).T
        return s, x[N_KNOTS * n_var:].reshape(2, 2)

    def sample_cols(sample: np.ndarray) -> np.ndarray:
        """(R, n_var * 4) columns of the spline unknowns that move q at each sample."""
        return (np.arange(n_var)[None, :, None] * N_KNOTS + index[sample][:, None, :]).reshape(
            len(sample), 4 * n_var)

    def sample_vals(sample: np.ndarray, gradient: np.ndarray, derivative: int = 0,
                    ) -> np.ndarray:
        """(R, n_var * 4) Jacobian entries from d(residual)/d(variables) (R, n_var), or from
        d(residual)/d(the variables' `derivative`-th phase derivative)."""
        return (gradient[:, :, None] * weights_d[derivative][sample][:, None, :]).reshape(
            len(sample), 4 * n_var)

    def assemble(x: np.ndarray) -> tuple[scipy.sparse.csr_matrix, np.ndarray, float]:
        s, td = unknowns_to_state(x)
        q = bspline.evaluate(s, phase)
        res = _Residuals(n_unknowns)
        samples = np.arange(N_SAMPLES)
        # Joint prior.
        dev = (q[:, var_cols[leg_vars]] - reference[:, var_cols[leg_vars]]) / JOINT_SD_RAD
        grad = np.zeros((N_SAMPLES * len(leg_vars), n_var))
        grad[np.arange(len(grad)), np.tile(leg_vars, N_SAMPLES)] = 1.0 / JOINT_SD_RAD
        rows = np.repeat(samples, len(leg_vars))
        res.add(dev.ravel(), sample_cols(rows), sample_vals(rows, grad))
        qd = bspline.evaluate(s, phase, 1) * stride_frequency_hz
        omega, _ = pelvis_angular_motion(q[:, 3:6], qd[:, 3:6], np.zeros((N_SAMPLES, 3)))
        poses = body.poses(q, qd, omega, quaternions)
        com, com_jac, momentum = poses.com, poses.com_jac, poses.momentum
        contact_error = 0.0
        for k, target in enumerate(targets):
            # The less load a stance foot carries, the less friction holds it: contact is
            # tightest in single support and loosens as the load passes to the other foot.
            i = target.idx
            load = transfer[i] if k == 1 else 1 - transfer[i]
            sd = np.where(target.in_stance, 1 / np.sqrt(np.maximum(load, MIN_CONTACT_LOAD)),
                          EDGE_SD_FACTOR)
            goal = target.origin.copy()
            goal[:, :2] += td[k]
            error_p = poses.foot_pos[i, k] - goal
            contact_error = max(contact_error, float(np.linalg.norm(
                error_p[target.in_stance], axis=1).max()))
            error_r = scipy.spatial.transform.Rotation.from_matrix(
                poses.foot_mat[i, k] @ np.swapaxes(target.rot, 1, 2)).as_rotvec()
            spread = np.concatenate([np.outer(sd, np.full(3, CONTACT_SD_M)),
                                     np.outer(sd, np.full(3, CONTACT_SD_RAD))], 1)  # (n, 6)
            rows = np.repeat(i, 6)
            gradient = (poses.foot_jac[i, k] / spread[..., None]).reshape(-1, n_var)
            td_cols = np.tile(N_KNOTS * n_var + 2 * k + np.array([0, 1, 0, 0, 0, 0]), len(i))
            td_vals = np.zeros((len(i), 6))
            td_vals[:, :2] = -1 / spread[:, :2]
            res.add((np.concatenate([error_p, error_r], 1) / spread).ravel(),
                    np.hstack([sample_cols(rows), td_cols[:, None]]),
                    np.hstack([sample_vals(rows, gradient), td_vals.reshape(-1, 1)]))
            # No slip: every sphere on or near the belt moves with it (friction holds it however
            # light the load), and none sinks into it.
            rows = i[target.in_stance]
            for c in range(len(_CONTACT_SPHERES)):
                near = np.clip(1 - poses.heights[rows, k, c] / SLIP_BAND_M, 0, 1)
                weight = near * near * (3 - 2 * near)
                on = weight > 0
                held = np.repeat(rows[on], 2)
                sd_held = np.repeat(SLIP_SD_M_S / weight[on], 2)
                slip = (poses.contact_vel[rows[on], k, c] - [-speed_m_s, 0.0]).ravel()
                gradient = poses.contact_vel_jac[rows[on], k, c].reshape(-1, n_var)
                res.add(slip / sd_held, sample_cols(held),
                        sample_vals(held, gradient * (stride_frequency_hz / sd_held[:, None]), 1))
            deep = i[poses.lowest[i, k] < 0]
            res.add(poses.lowest[deep, k] / PENETRATION_SD_M, sample_cols(deep),
                    sample_vals(deep, poses.lowest_jac[deep, k] / PENETRATION_SD_M))
            swing = np.setdiff1d(np.arange(N_SAMPLES), target.idx)
            swing = swing[np.argsort((side_phase[k][swing] - stance_fraction) % 1.0)]
            # Required clearance: 0 over the outer quarters of the swing, a smooth bump between.
            u = np.clip((np.arange(1, len(swing) + 1) / (len(swing) + 1) - 0.25) / 0.5, 0, 1)
            clearance = SWING_CLEARANCE_M * np.sin(np.pi * u) ** 2
            low = poses.lowest[swing, k] < clearance
            rows = swing[low]
            if len(rows):
                res.add((poses.lowest[rows, k] - clearance[low]) / CLEARANCE_SD_M,
                        sample_cols(rows),
                        sample_vals(rows, poses.lowest_jac[rows, k] / CLEARANCE_SD_M))
        # Knee limit.
        for v in knee:
            low = q[:, var_cols[v]] < MIN_KNEE_FLEXION_RAD
            rows = np.flatnonzero(low)
            if len(rows):
                grad = np.zeros((len(rows), n_var))
                grad[:, v] = 1.0 / LIMIT_SD
                res.add((q[rows, var_cols[v]] - MIN_KNEE_FLEXION_RAD) / LIMIT_SD,
                        sample_cols(rows), sample_vals(rows, grad))
        # Rate of angular momentum about the CoM per kg (central difference), and its gradient
        # through the centroidal momentum matrix (its change with the pose left out).
        spin = (np.roll(momentum, -1, 0) - np.roll(momentum, 1, 0)) / (2 * h * body.mass)

        def spin_gradient(component: int, weight: float) -> tuple[list, list]:
            """Columns and values of weight * d spin[:, component] / d unknowns."""
            cols, vals = [], []
            for shift in (1, -1):
                neighbour = (samples + shift) % N_SAMPLES
                grad = (shift * weight * stride_frequency_hz / (2 * h * body.mass)
                        * poses.momentum_jac[neighbour, component])
                cols.append(sample_cols(neighbour))
                vals.append(sample_vals(neighbour, grad, 1))
            return cols, vals

        # Zero-moment point of the CoM against the CoP prior under the loaded feet.
        acc = (np.roll(com, -1, 0) - 2 * com + np.roll(com, 1, 0)) / h**2
        support = G + acc[:, 2]
        spin_term = np.stack([-spin[:, 1], spin[:, 0]], 1)
        cops = np.zeros((2, N_SAMPLES, 2))
        for k, target in enumerate(targets):
            cops[k, target.idx] = target.cop + td[k]
        # Prior: the stance foot's CoP; over double support a point moving smoothly from the
        # trailing to the leading foot's CoP, as the inverse dynamics shares the load.
        along = cops[1] - cops[0]
        prior = cops[0] + transfer[:, None] * along
        dprior = np.stack([1 - transfer, transfer], 1)  # d(prior)/d(touchdown of each foot)
        scale = G * ZMP_SD_M
        for axis in range(2):
            offset = com[:, axis] - prior[:, axis]
            r = (offset * support - com[:, 2] * acc[:, axis] + spin_term[:, axis]) / scale
            # d r / d com at samples i-1, i, i+1 (axis and vertical components).
            d_self = np.zeros((N_SAMPLES, 3))
            d_self[:, axis] = support + 2 * com[:, 2] / h**2
            d_self[:, 2] = -2 * offset / h**2 - acc[:, axis]
            d_near = np.zeros((N_SAMPLES, 3))
            d_near[:, axis] = -com[:, 2] / h**2
            d_near[:, 2] = offset / h**2
            cols, vals = spin_gradient(1 - axis, (2 * axis - 1) / scale)
            for shift, d in ((0, d_self), (1, d_near), (-1, d_near)):
                neighbour = (samples + shift) % N_SAMPLES
                grad = np.einsum("ti,tiv->tv", d, com_jac[neighbour]) / scale
                cols.append(sample_cols(neighbour))
                vals.append(sample_vals(neighbour, grad))
            td_cols = np.tile(N_KNOTS * n_var + 2 * np.arange(2) + axis, (N_SAMPLES, 1))
            td_vals = -dprior * support[:, None] / scale
            res.add(r, np.hstack([*cols, td_cols]), np.hstack([*vals, td_vals]))
        # Whole-body angular momentum about the CoM changes slowly.
        for axis in range(2):
            cols, vals = spin_gradient(axis, 1 / (G * SPIN_SD_M))
            res.add(spin[:, axis] / (G * SPIN_SD_M), np.hstack(cols), np.hstack(vals))
        # Vertical ground force near body weight: the whole-body CoM's vertical acceleration
        # (the horizontal one is the braking and propulsion that the ZMP term shapes).
        cols, vals = [], []
        for shift, w in ((-1, 1.0), (0, -2.0), (1, 1.0)):
            neighbour = (samples + shift) % N_SAMPLES
            grad = w * com_jac[neighbour, 2] / (h**2 * com_accel_sd)
            cols.append(sample_cols(neighbour))
            vals.append(sample_vals(neighbour, grad))
        res.add(acc[:, 2] / com_accel_sd, np.hstack(cols), np.hstack(vals))
        # Smoothness: the correction (fit - reference) of each joint and the pelvis translation
        # must not accelerate fast; the reference's own accelerations are kept.
        accel = bspline.evaluate(s, phase, 2)[:, var_cols] * stride_frequency_hz**2
        excess = accel - reference_acc[:, var_cols] * stride_frequency_hz**2
        for v in range(n_var):
            sd = (ACCEL_SD_M_S2 if v < 3 else ACCEL_SD_RAD_S2) * tempo
            grad = np.zeros((N_SAMPLES, n_var))
            grad[:, v] = stride_frequency_hz**2 / sd
            res.add(excess[:, v] / sd, sample_cols(samples), sample_vals(samples, grad, 2))
        jac, r = res.system()
        return jac, r, contact_error

    normal = _NormalEquations(n_var)
    x = np.concatenate([spline[:, var_cols].T.ravel(), touchdown.ravel()])
    jac, r, contact_error = assemble(x)
    cost = normal.cost(x, r)
    damping = 1e-3
    for _ in range(ITERATIONS):
        trial = x + normal.step(x, jac, r, damping)
        jac_t, r_t, error_t = assemble(trial)
        cost_t = normal.cost(trial, r_t)
        if cost_t < cost:
            converged = cost - cost_t < CONVERGED_RELATIVE * cost
            x, jac, r, cost, contact_error = trial, jac_t, r_t, cost_t, error_t
            damping = max(damping / 3, 1e-6)
            if converged:
                break
        else:
            damping *= 10
    s, td = unknowns_to_state(x)
    return CycleFit(spline=s, correction=s - reference_spline, touchdown=td, cost=cost,
                    max_contact_error_m=contact_error)
