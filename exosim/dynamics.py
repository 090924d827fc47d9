"""Inverse dynamics along a trajectory: joint moments, ground reaction forces, pelvis residuals.

Method (kinematics-only inverse dynamics, as with motion capture without force plates):
1. `mj_inverse` on the subject's model with contacts and all other constraints disabled gives
   the generalised forces the motion needs; those on the pelvis free joint are the total external
   wrench (the ground's).
2. That wrench is shared between the feet on the belt: all of it on the single stance foot;
   over double support the vertical force passes from the trailing to the leading foot along a
   C2 smoothstep in time (the smooth-transition assumption of Ren, Jones & Howard 2008, J Biomech
   41:2750; when standing, by where the wrench's centre of pressure lies between the feet,
   `load_shares`), and each foot's fore-aft force leans toward the centre of mass, so the
   leading foot brakes while the trailing foot pushes off (`split_force`).
3. Each loaded foot's centre of pressure (on the belt plane) and free moment (about the vertical)
   are the least-norm deviation from a prior (CoP travelling heel -> toe through stance, no free
   moment) that reproduces the required moment exactly — over double support the load share
   may move too (`SHARE_SD`) — and the CoP is then kept inside the foot's sole. What the feet
   cannot supply is the pelvis residual.
4. Joint moments are `mj_inverse`'s generalised forces minus the joint torques of the foot
   wrenches (J^T F, from the joint axes and anchors).
MuJoCo's own soft-contact forces are not used: along a prescribed trajectory they depend on
millimetres of penetration and would make the moments an artefact of contact parameters.
Moments are internal (what the muscles produce on the distal segment), positive in the joint's
positive direction (hip flexion positive, so the early-stance hip extension moment is negative).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import mujoco
import numpy as np

from exosim.model import HINGE_JOINTS, SIDES, HumanoidModel
from exosim.trajectory import Trajectory

G = 9.81
COP_PRIOR_SD_M = 0.05  # spread allowed around the heel-to-toe CoP prior, m
FREE_MOMENT_SD_NM_PER_KG = 0.005  # spread allowed for the free moment, Nm/kg
COP_PRIOR_START, COP_PRIOR_END = 0.1, 0.95  # CoP prior along the sole, heel = 0, toe = 1
STANDING_AFTER_S = 0.4  # double support longer than this is standing
SHARE_SD = 0.3  # how far moment balance may move a double-support load share


@dataclass(frozen=True, eq=False)
class IDResult:
    """Inverse-dynamics results along a trajectory (T samples).

    Attributes:
        time_s: (T,) s.
        joint_names: hinge joints, the columns of the moment and power arrays.
        moment_nm: (T, J) internal joint moments, Nm.
        power_w: (T, J) joint powers (moment × angular velocity), W.
        grf_n: (T, 2, 3) ground reaction force on the left / right foot, world frame, N.
        cop_m: (T, 2, 3) centre of pressure of each foot on the belt plane (NaN when unloaded), m.
        free_moment_nm: (T, 2) moment of each foot about the vertical, Nm.
        residual_force_n: (T, 3) external force the feet could not supply, world frame, N.
        residual_moment_nm: (T, 3) external moment the feet could not supply, about the pelvis
            origin, world frame, Nm.
        mass_kg: body mass used for normalisation (the person and what they wear), kg.
    """

    time_s: np.ndarray
    joint_names: tuple[str, ...]
    moment_nm: np.ndarray
    power_w: np.ndarray
    grf_n: np.ndarray
    cop_m: np.ndarray
    free_moment_nm: np.ndarray
    residual_force_n: np.ndarray
    residual_moment_nm: np.ndarray
    mass_kg: float

    @property
    def moment_nm_per_kg(self) -> np.ndarray:
        return self.moment_nm / self.mass_kg

    @property
    def grf_bw(self) -> np.ndarray:
        """(T, 2, 3) ground reaction forces in body weights."""
        return self.grf_n / (self.mass_kg * G)

    @property
    def residual_force_bw(self) -> np.ndarray:
        return self.residual_force_n / (self.mass_kg * G)

    def moment(self, joint: str) -> np.ndarray:
        """(T,) moment of one joint, Nm."""
        return self.moment_nm[:, self.joint_names.index(joint)]


def _id_model(model: mujoco.MjModel) -> mujoco.MjModel:
    """A copy of `model` without contacts, limits, friction loss or equality constraints."""
    out = copy.copy(model)
    out.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    return out


def load_shares(stance: np.ndarray, rate_hz: float, force_n: np.ndarray, moment_nm: np.ndarray,
                cop_prior_m: np.ndarray) -> np.ndarray:
    """(T, 2) share of the external force carried by each foot.

    1 on the single stance foot, 0 in the air. Over a walking double support (shorter than
    `STANDING_AFTER_S`) the share passes from the foot that was already down to the one that just
    landed along a C2 quintic smoothstep in time (Ren, Jones & Howard 2008). When both feet stay
    down longer (standing), the share follows the zero-moment point of the total wrench
    (p = (-M_y, M_x) / F_z, M about the origin): where it lies on the segment between the feet's
    CoP priors (`cop_prior_m` (T, 2, 2)), as static balance requires.
    """
    n = len(stance)
    shares = stance.astype(float)
    both = stance.all(axis=1)
    vertical = np.where(np.abs(force_n[:, 2]) > 1e-6, force_n[:, 2], 1e-6)
    zmp = np.stack([-moment_nm[:, 1], moment_nm[:, 0]], 1) / vertical[:, None]
    along = cop_prior_m[:, 1] - cop_prior_m[:, 0]
    projected = np.clip(np.sum((zmp - cop_prior_m[:, 0]) * along, 1)
                        / np.maximum(np.sum(along**2, 1), 1e-9), 0.0, 1.0)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], both.astype(int), [0]])))
    for start, end in zip(edges[::2], edges[1::2], strict=True):  # double support [start, end)
        if (end - start) / rate_hz > STANDING_AFTER_S:
            shares[start:end, 0] = 1 - projected[start:end]
            shares[start:end, 1] = projected[start:end]
            continue
        # The leading foot is the one whose stance began most recently.
        began = [start - np.flatnonzero(~stance[:start + 1, k][::-1])[:1] for k in range(2)]
        began = [b[0] if len(b) else -n for b in began]
        lead = int(np.argmax(began))
        u = (np.arange(end - start) + 0.5) / (end - start)
        rise = u**3 * (10 - 15 * u + 6 * u**2)
        shares[start:end, lead] = rise
        shares[start:end, 1 - lead] = 1 - rise
    return shares


def split_force(force_n: np.ndarray, shares: np.ndarray, cop_prior_m: np.ndarray,
                com_m: np.ndarray) -> np.ndarray:
    """(T, 2, 3) each foot's ground force from the total `force_n` (T, 3).

    Vertically and laterally the feet carry `shares` of the total. Fore-aft each foot's force
    first points along the line from its CoP prior (`cop_prior_m` (T, 2, 3)) to the centre of
    mass `com_m` (T, 3) in the sagittal plane, as an inverted pendulum's does, so that over
    double support the leading foot brakes while the trailing one pushes off; what that leaves of
    the total fore-aft force is shared like the vertical force. The feet's forces sum to the
    total.
    """
    vertical = shares * force_n[:, None, 2]
    lean = (com_m[:, None, 0] - cop_prior_m[..., 0]) / np.maximum(
        com_m[:, None, 2] - cop_prior_m[..., 2], 0.1)
    forward = vertical * lean
    forward += shares * (force_n[:, None, 0] - forward.sum(1, keepdims=True))
    lateral = shares * force_n[:, None, 1]
    return np.stack([forward, lateral, vertical], -1)


def _cop_system(foot_force: np.ndarray, prior: np.ndarray, loaded: np.ndarray, free_sd: float,
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The linear system A x = moment (about the origin) in the unknowns
    x = (px_l, py_l, tz_l, px_r, py_r, tz_r): each foot's CoP on the belt and free moment, with
    the prior x0 and the spread (variance) each unknown may move by (0 for an unloaded foot)."""
    n = len(foot_force)
    a = np.zeros((n, 3, 6))
    for k in range(2):
        fx, fy, fz = foot_force[:, k].T
        a[:, 0, 3 * k + 1] = fz
        a[:, 1, 3 * k + 0] = -fz
        a[:, 2, 3 * k + 0], a[:, 2, 3 * k + 1], a[:, 2, 3 * k + 2] = fy, -fx, 1.0
    x0 = np.concatenate([np.concatenate([prior[:, k, :2], np.zeros((n, 1))], 1)
                         for k in range(2)], 1)
    spread = (np.repeat(loaded, 3, axis=1)
              * np.tile([COP_PRIOR_SD_M**2, COP_PRIOR_SD_M**2, free_sd**2], 2))
    return a, x0, spread


def _least_norm(a: np.ndarray, x0: np.ndarray, spread: np.ndarray, target: np.ndarray,
                ) -> np.ndarray:
    """Per sample, the x nearest x0 (in the metric 1/spread) with A x = target."""
    gram = np.einsum("tij,tj,tkj->tik", a, spread, a)
    gram += 1e-12 * np.trace(gram, axis1=1, axis2=2)[:, None, None] * np.eye(a.shape[1])
    misfit = target - np.einsum("tij,tj->ti", a, x0)
    solved = np.linalg.solve(gram, misfit[..., None])[..., 0]
    return x0 + spread * np.einsum("tij,ti->tj", a, solved)


def stance_progress(stance: np.ndarray) -> np.ndarray:
    """(T, 2) fraction of each foot's current stance that has elapsed (0 at heel strike)."""
    progress = np.zeros(stance.shape)
    for k in range(2):
        edges = np.flatnonzero(np.diff(np.concatenate([[0], stance[:, k].astype(int), [0]])))
        for start, end in zip(edges[::2], edges[1::2], strict=True):
            progress[start:end, k] = (np.arange(end - start) + 0.5) / (end - start)
    return progress


def _cross_matrix(v: np.ndarray) -> np.ndarray:
    """(T, 3, 3) matrices [v]x with [v]x w = v × w."""
    zero = np.zeros(len(v))
    return np.stack([np.stack([zero, -v[:, 2], v[:, 1]], -1),
                     np.stack([v[:, 2], zero, -v[:, 0]], -1),
                     np.stack([-v[:, 1], v[:, 0], zero], -1)], -2)


def inverse_dynamics(built: HumanoidModel, trajectory: Trajectory) -> IDResult:
    """Joint moments, ground reaction forces and pelvis residuals along `trajectory`."""
    model = _id_model(built.model)
    data = mujoco.MjData(model)
    qpos, qvel, qacc = trajectory.mujoco_state(model)
    n = len(trajectory)
    hinge_ids = np.array([model.joint(j).id for j in HINGE_JOINTS])
    hinge_dofs = model.jnt_dofadr[hinge_ids]
    feet = [model.body(f"foot_{s}").id for s in SIDES]
    pelvis = model.body("pelvis").id
    root_dof = model.joint("root").dofadr[0]
    # The hinges are joints 1.. njnt-1 (joint 0 is the free root): contiguous rows, so each
    # sample costs a few plain copies.
    assert np.array_equal(hinge_ids, np.arange(1, 1 + len(hinge_ids)))
    hinges = slice(1, 1 + len(hinge_ids))
    qfrc = np.empty((n, model.nv))
    anchors, axes = np.empty((n, len(hinge_ids), 3)), np.empty((n, len(hinge_ids), 3))
    body_pos, body_mat = np.empty((n, model.nbody, 3)), np.empty((n, model.nbody, 9))
    com = np.empty((n, 3))
    # Views into MjData, fetched once (each attribute access builds a new array object).
    d_qpos, d_qvel, d_qacc, d_qfrc = data.qpos, data.qvel, data.qacc, data.qfrc_inverse
    d_anchor, d_axis = data.xanchor[hinges], data.xaxis[hinges]
    d_pos, d_mat, d_com = data.xpos, data.xmat, data.subtree_com[pelvis]
    inverse = mujoco.mj_inverse
    for i in range(n):
        d_qpos[:], d_qvel[:], d_qacc[:] = qpos[i], qvel[i], qacc[i]
        inverse(model, data)
        qfrc[i], anchors[i], axes[i] = d_qfrc, d_anchor, d_axis
        body_pos[i], body_mat[i], com[i] = d_pos, d_mat, d_com
    foot_pos = body_pos[:, feet]
    foot_mat = body_mat[:, feet].reshape(n, 2, 3, 3)
    pelvis_pos, pelvis_mat = body_pos[:, pelvis], body_mat[:, pelvis].reshape(n, 3, 3)

    # Total external wrench: force, and moment about the world origin.
    force = qfrc[:, root_dof:root_dof + 3]
    moment_pelvis = np.einsum("tij,tj->ti", pelvis_mat, qfrc[:, root_dof + 3:root_dof + 6])
    moment = moment_pelvis + np.cross(pelvis_pos, force)

    heel = np.stack([foot_pos[:, k] + np.einsum("tij,j->ti", foot_mat[:, k], built.model.site(
        f"sole_heel_{s}").pos) for k, s in enumerate(SIDES)], 1)
    toe = np.stack([foot_pos[:, k] + np.einsum("tij,j->ti", foot_mat[:, k], built.model.site(
        f"sole_toe_{s}").pos) for k, s in enumerate(SIDES)], 1)
    progress = stance_progress(trajectory.stance)
    along = COP_PRIOR_START + (COP_PRIOR_END - COP_PRIOR_START) * progress
    prior = heel + along[..., None] * (toe - heel)  # (T, 2, 3)
    shares = load_shares(trajectory.stance, trajectory.rate_hz, force, moment, prior[..., :2])
    free_sd = FREE_MOMENT_SD_NM_PER_KG * built.person_mass_kg()
    # Over double support the share itself may move (by about SHARE_SD) where that balances the
    # moment better than the feet's centres of pressure alone can.
    both = (shares > 0).all(1)
    foot_force = split_force(force, shares, prior, com)
    a, x0, spread = _cop_system(foot_force, prior, shares > 0, free_sd)
    lever = np.cross(prior[:, 0] - prior[:, 1], force)  # moment of a unit share shift
    a = np.concatenate([a, lever[..., None]], -1)
    spread = np.concatenate([spread, (both * SHARE_SD**2)[:, None]], 1)
    shift = _least_norm(a, np.concatenate([x0, np.zeros((n, 1))], 1), spread, moment)[:, -1]
    shares = shares + np.where(both, np.clip(shift, -shares[:, 0], shares[:, 1]), 0.0)[:, None] \
        * np.array([1.0, -1.0])
    foot_force = split_force(force, shares, prior, com)  # (T, 2, 3)
    a, x0, spread = _cop_system(foot_force, prior, shares > 0, free_sd)
    x = _least_norm(a, x0, spread, moment)

    # Keep each CoP inside its sole (heel-toe segment, ± half the foot width).
    cop = np.stack([x[:, 0:2], x[:, 3:5]], 1)
    half_width = built.dims.foot_width_m / 2
    axis = toe[..., :2] - heel[..., :2]
    length = np.linalg.norm(axis, axis=-1, keepdims=True)
    axis = axis / length
    lateral = np.stack([-axis[..., 1], axis[..., 0]], -1)
    rel = cop - heel[..., :2]
    u = np.clip(np.sum(rel * axis, -1), 0, length[..., 0])
    w = np.clip(np.sum(rel * lateral, -1), -half_width, half_width)
    cop = heel[..., :2] + u[..., None] * axis + w[..., None] * lateral
    cop3 = np.concatenate([cop, np.zeros((n, 2, 1))], -1)
    free = np.stack([x[:, 2], x[:, 5]], 1)

    # Residual on the pelvis: what the feet do not supply.
    vertical = np.array([0, 0, 1.0])
    applied_moment = np.cross(cop3, foot_force).sum(1) + free.sum(1)[:, None] * vertical
    residual_force = force - foot_force.sum(1)
    # About the origin, then moved to the pelvis origin: M(o) = M(0) - o × F.
    residual_moment = moment - applied_moment - np.cross(pelvis_pos, residual_force)

    # Joint moments: subtract the foot wrenches' joint torques a·((p - anchor) × F + tz z).
    moments = qfrc[:, hinge_dofs].copy()
    for k, s in enumerate(SIDES):
        chain = np.array([j.endswith(f"_{s}") for j in HINGE_JOINTS])
        lever = cop3[:, k, None, :] - anchors[:, chain]
        torque = np.cross(lever, foot_force[:, k, None, :]) + free[:, k, None, None] * vertical
        moments[:, chain] -= np.sum(axes[:, chain] * torque, -1)
    velocity = qvel[:, hinge_dofs]
    loaded = shares > 0
    cop3 = np.where(loaded[..., None], cop3, np.nan)
    return IDResult(time_s=trajectory.time_s, joint_names=HINGE_JOINTS, moment_nm=moments,
                    power_w=moments * velocity, grf_n=foot_force, cop_m=cop3,
                    free_moment_nm=np.where(loaded, free, 0.0),
                    residual_force_n=residual_force, residual_moment_nm=residual_moment,
                    mass_kg=built.person_mass_kg())
