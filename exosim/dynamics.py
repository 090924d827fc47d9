"""Inverse dynamics along a trajectory: joint moments, ground reaction forces, pelvis residuals.

Method (kinematics-only inverse dynamics, as with motion capture without force plates):
1. `mj_inverse` on the subject's model with contacts and all other constraints disabled gives
   the generalised forces the motion needs; those on the pelvis free joint are the total external
   wrench (the ground's).
2. That wrench is shared between the feet on the belt: all of it on the single stance foot;
   over double support the vertical force passes from the trailing to the leading foot along a
   C2 smoothstep in time (the smooth-transition assumption of Ren, Jones & Howard 2008, J Biomech
   41:2750; when standing, by where the wrench's centre of pressure lies between the feet,
   `load_shares`), and each foot's fore-aft force leans toward a virtual pivot point above the
   centre of mass, where walking's ground forces point (Maus et al. 2010, Nat Commun 1:70;
   used to predict ground forces from kinematics by Wagner et al. 2024, Front Bioeng Biotechnol
   12:1286644), so the leading foot brakes while the trailing foot pushes off (`split_force`).
3. Each loaded foot's centre of pressure (on the belt plane, inside its sole) and free moment
   (about the vertical) are the least-norm deviation from a prior (CoP travelling heel -> toe
   through stance, no free moment) that reproduces the required moment exactly; a CoP that
   would leave its sole is held at the sole's edge and the rest solved again
   (`_bounded_least_norm`). Over double support the load share may move first (`SHARE_SD`),
   where that balances the moments about the horizontal axes (the zero-moment point) better
   than the centres of pressure alone; the moment about the vertical falls on the free moments,
   as it must in single support. What the feet cannot supply (a zero-moment point outside
   the support) is the pelvis residual.
4. Joint moments are `mj_inverse`'s generalised forces minus the joint torques of the foot
   wrenches (J^T [M; F], with MuJoCo's motion of each degree of freedom, `cdof`).
With measured ground forces (force plates, `inverse_dynamics(..., grf=...)`), each foot's
measured force, centre of pressure and free torque replace steps 2-3, as in OpenSim's ID tool;
the centres of pressure are registered to the model by one constant horizontal shift
(`_measured_loads`), and what the forces leave unbalanced is the pelvis residual.
MuJoCo's own soft-contact forces are not used: along a prescribed trajectory they depend on
millimetres of penetration and would make the moments an artefact of contact parameters.
Moments are internal (what the muscles produce on the distal segment), positive in the joint's
positive direction (hip flexion positive, so the early-stance hip extension moment is negative).
"""

from __future__ import annotations

import copy
import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from exosim.model import HINGE_JOINTS, LEG_JOINTS, SIDES, G, HumanoidModel
from exosim.smooth import smoothstep
from exosim.strides import true_runs
from exosim.trajectory import PELVIS_ROTATION, Trajectory, consecutive, cross, pelvis_matrix

if TYPE_CHECKING:
    from exosim.measured import GroundForces

COP_PRIOR_SD_M = 0.05  # spread allowed around the heel-to-toe CoP prior, m
# Spread allowed for the free moment, Nm/kg: about what a lateral CoP shift gives against the
# fore-aft force, so that over double support the vertical moment falls on the free moments
# (as it must in single support) rather than on CoPs pushed across the soles.
FREE_MOMENT_SD_NM_PER_KG = 0.05
COP_PRIOR_START, COP_PRIOR_END = 0.1, 0.95  # CoP prior along the sole, heel = 0, toe = 1
STANDING_AFTER_S = 0.4  # double support longer than this is standing
# Stance time taken for a stance the record cuts off when it holds no complete one to compare
# with (a single step), s: 62 % of a 1.05 s stride, adults walking at about 1.2 m/s.
TYPICAL_STANCE_S = 0.65
SHARE_SD = 0.3  # how far moment balance may move a double-support load share
# Height of the virtual pivot point above the CoM, m. Tuned on OpenSim's subject01 (measured
# forces): the hip-moment correlation is 0.85 / 0.88 (left / right) with the forces leaning toward
# the CoM itself, 0.92 / 0.95 at 0.2 m, 0.93 / 0.97 at 0.4 m; the RMSE is least at 0.2-0.3 m.
VPP_HEIGHT_M = 0.2
COPIES = 8  # samples MuJoCo poses per call, on copies of the person side by side (`_Copies`)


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
        cop_shift_m: (3,) with measured forces, the shift that registered their centres of
            pressure to the model (`_measured_loads`), m; None for the kinematics-only estimate.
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
    cop_shift_m: np.ndarray | None = None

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


@dataclass(frozen=True, eq=False)
class _InversePass:
    """What MuJoCo computes along a motion (T samples) that the ground wrenches need.

    Attributes:
        qfrc: (T, nv) generalised forces the motion needs (`mj_inverse`'s qfrc_inverse).
        site_pos: (T, nsite, 3) site positions, world frame, m.
        cdof: (T, nv, 6) each degree of freedom's motion (rotation; translation of the point at
            `com`), world axes: J^T [moment about `com`; force] is a wrench's generalised force.
        com: (T, 3) centre of mass of the pelvis subtree (the person), m.
    """

    qfrc: np.ndarray
    site_pos: np.ndarray
    cdof: np.ndarray
    com: np.ndarray


@dataclass(frozen=True, eq=False)
class _Copies:
    """`count` copies of a person-only model side by side in one MuJoCo model, each a tree of its
    own hanging from the world, so that each call of MuJoCo's pipeline poses `count` samples.
    Every copy has the single model's parameters and goes through the same arithmetic, so it
    computes exactly what the single model does.

    Attributes:
        model: the compiled copies; copy k's bodies, joints, degrees of freedom and sites come
            after copy k - 1's, each in the single model's order.
        count: the number of copies.
        pelvis: body id of the first copy's pelvis.
    """

    model: mujoco.MjModel
    count: int
    pelvis: int


# The copies of each compiled model, built at its first inverse dynamics and dropped with it.
_COPIES: weakref.WeakKeyDictionary[mujoco.MjModel, _Copies | None] = weakref.WeakKeyDictionary()
# Parameters every copy must share with the single model (per body, joint, dof, site).
_SHARED = ("body_mass", "body_inertia", "body_ipos", "body_iquat", "body_pos", "body_quat",
           "body_gravcomp", "jnt_type", "jnt_pos", "jnt_axis", "jnt_stiffness", "dof_armature",
           "dof_damping", "site_pos", "site_quat")


def _copies(built: HumanoidModel) -> _Copies | None:
    """`COPIES` copies of `built`'s person (`_Copies`), built once per compiled model; None
    where the model holds more than the person (the treadmill) or the copies would not have its
    parameters (its spec changed after compiling)."""
    if built.model not in _COPIES:
        _COPIES[built.model] = _build_copies(built, COPIES)
    return _COPIES[built.model]


def _build_copies(built: HumanoidModel, count: int) -> _Copies | None:
    """`count` copies of `built`'s person compiled from its spec, or None (see `_copies`)."""
    single = built.model
    pelvis = single.body("pelvis").id
    if np.any(single.body_rootid[1:] != pelvis) or np.any(single.site_bodyid == 0):
        return None
    spec = built.spec.copy()
    for k in range(1, count):  # each attach consumes its child: a fresh copy each time
        spec.worldbody.add_frame().attach_body(built.spec.copy().body("pelvis"), f"copy{k}_", "")
    model = spec.compile()
    if (model.nq, model.nv, model.nsite) != (count * single.nq, count * single.nv,
                                             count * single.nsite):
        return None
    for name in _SHARED:
        ours, theirs = getattr(model, name), getattr(single, name)
        world = int(name.startswith("body_"))  # the world body is not copied
        if not np.array_equal(ours[world:], np.tile(theirs[world:], (count,) + (1,) * (
                theirs.ndim - 1))):
            return None
    return _Copies(model=model, count=count, pelvis=pelvis)


def _in_batches(x: np.ndarray, size: int) -> np.ndarray:
    """(ceil(T / size), size * ...) consecutive samples of `x` (T, ...) side by side, the last
    batch filled up with copies of the last sample."""
    missing = -len(x) % size
    if missing:
        x = np.concatenate([x, np.repeat(x[-1:], missing, axis=0)])
    return x.reshape(len(x) // size, -1, *x.shape[2:])


def _inverse_pass(model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray, qacc: np.ndarray,
                  pelvis: int, copies: int = 1) -> _InversePass:
    """`mj_inverse` sample by sample on `model` (constraints disabled), with the sites and the
    degrees of freedom's motions about the centre of mass of `pelvis`, the root body.

    `model` may hold `copies` copies of one person (`_Copies`, `pelvis` the first copy's): each
    MuJoCo call then poses `copies` consecutive samples, in little more than half the time per
    sample of posing them one by one (of which the Python loop and the calls' overheads take
    about half). qpos (T, nq) and the results are the single person's all the same (nq = the
    copies' nq / copies).

    Each sample runs only the stages inverse dynamics reads — `mj_kinematics`, `mj_comPos`,
    `mj_comVel`, `mj_passive`, then recursive Newton-Euler with the accelerations (`mj_rne`),
    written straight into the output row; `mj_inverse` also builds and factorises the mass
    matrix and the bias forces, which a prescribed motion does not use (the stages run here take
    about 1.8 of its 3.1 µs per sample). Armature and passive forces are applied to all samples
    at once, qfrc = RNE(q, v, a) + armature · a − passive: what `mj_inverse` gives without
    constraints (tests/test_fast_paths.py checks the two agree, with the exo's armature and
    damping).
    """
    if model.ntendon or model.nflex:
        raise ValueError(f"inverse dynamics needs a model without tendons or flexes (their "
                         f"armature is not in RNE); this one has {model.ntendon} tendons and "
                         f"{model.nflex} flexes")
    n = len(qpos)
    qpos, qvel, qacc = (_in_batches(x, copies) for x in (qpos, qvel, qacc))
    batches = len(qpos)
    qfrc, passive = np.empty((batches, model.nv)), np.zeros((batches, model.nv))
    site_pos, cdof = np.empty((batches, model.nsite, 3)), np.empty((batches, model.nv, 6))
    com = np.empty((batches, copies, 3))
    data = mujoco.MjData(model)
    # Views into MjData, fetched once (each attribute access builds a new array object).
    d_qpos, d_qvel, d_qacc, d_passive = data.qpos, data.qvel, data.qacc, data.qfrc_passive
    d_site, d_cdof = data.site_xpos, data.cdof
    bodies_per_copy = max((model.nbody - 1) // copies, 1)  # the world is not copied
    d_com = data.subtree_com[pelvis::bodies_per_copy][:copies]
    kinematics, com_pos, com_vel = mujoco.mj_kinematics, mujoco.mj_comPos, mujoco.mj_comVel
    passive_forces, rne = mujoco.mj_passive, mujoco.mj_rne
    rows = zip(qpos, qvel, qacc, qfrc, passive, site_pos, cdof, com, strict=True)
    with_passive = _has_passive_forces(model)  # the person alone has none: skip mj_passive
    # Copies by `[...]`: `[:]` builds a slice object every time, a tenth of the loop's cost.
    for q, v, a, f, pas, site, dof, c in rows:
        d_qpos[...], d_qvel[...], d_qacc[...] = q, v, a
        kinematics(model, data)
        com_pos(model, data)
        com_vel(model, data)
        if with_passive:
            passive_forces(model, data)
            pas[...] = d_passive
        rne(model, data, 1, f)
        site[...], dof[...], c[...] = d_site, d_cdof, d_com
    qfrc += model.dof_armature * qacc - passive
    samples = batches * copies
    return _InversePass(qfrc=qfrc.reshape(samples, -1)[:n],
                        site_pos=site_pos.reshape(samples, -1, 3)[:n],
                        cdof=cdof.reshape(samples, -1, 6)[:n], com=com.reshape(samples, 3)[:n])


def _has_passive_forces(model: mujoco.MjModel) -> bool:
    """Whether `mj_passive` can give anything but 0 on `model` (tendons and flexes excluded)."""
    return bool(np.any(model.dof_damping) or np.any(model.dof_dampingpoly)
                or np.any(model.jnt_stiffness) or np.any(model.jnt_stiffnesspoly)
                or np.any(model.body_gravcomp) or model.opt.density or model.opt.viscosity)


def _runs(mask: np.ndarray, typical: int = 0,
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The runs of True in `mask` (T,): start, stop (exclusive) and length of each run, and for
    each True sample (in order) the fraction of its run elapsed at the sample's centre,
    (i - start + 0.5) / length.

    A run cut off by the start or the end of `mask` is taken to last as long as the runs inside
    it do (their median; `typical` samples where none is inside), if that is longer, its elapsed
    fraction counted from the end it has: a trajectory that starts or stops mid-stance is not a
    shorter stance."""
    start, stop = true_runs(mask)
    length = stop - start
    inside = (start > 0) & (stop < len(mask))
    typical = np.median(length[inside]) if inside.any() else typical
    length = np.where(inside, length, np.maximum(length, typical))
    run = np.repeat(np.arange(len(start)), stop - start)
    sample = np.flatnonzero(mask)
    from_start = (start == 0) & (stop < len(mask))  # cut off at its beginning
    elapsed = np.where(from_start[run], length[run] - (stop[run] - sample) + 0.5,
                       sample - start[run] + 0.5) / length[run]
    return start, stop, length, elapsed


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
    start, stop, length, u = _runs(both)  # the double supports
    run = np.repeat(np.arange(len(start)), stop - start)
    sample = np.flatnonzero(both)
    # The leading foot is the one whose stance began most recently: its last swing sample (at
    # or before the double support's start; -n if none) is the later one. A double support
    # under way at the first sample ends with the trailing foot's lift-off.
    last_swing = np.maximum.accumulate(np.where(stance, -n, np.arange(n)[:, None]), axis=0)
    lead = np.argmax(last_swing[start], axis=1)
    cut = (start == 0) & (stop < n)
    lead[cut] = np.argmax(stance[stop[cut]], axis=1)
    lead = lead[run]
    standing = (length / rate_hz > STANDING_AFTER_S)[run]
    rise = smoothstep(u)
    walking, still = sample[~standing], sample[standing]
    shares[walking, lead[~standing]] = rise[~standing]
    shares[walking, 1 - lead[~standing]] = 1 - rise[~standing]
    shares[still, 0] = 1 - projected[still]
    shares[still, 1] = projected[still]
    return shares


def _feet_sum(per_foot: np.ndarray) -> np.ndarray:
    """(T, ...) the sum over the feet of `per_foot` (T, 2, ...); `sum(1)` is slow on that axis."""
    return per_foot[:, 0] + per_foot[:, 1]


def split_force(force_n: np.ndarray, shares: np.ndarray, cop_prior_m: np.ndarray,
                com_m: np.ndarray) -> np.ndarray:
    """(T, 2, 3) each foot's ground force from the total `force_n` (T, 3).

    Vertically and laterally the feet carry `shares` of the total. Fore-aft each foot's force
    first points along the line from its CoP prior (`cop_prior_m` (T, 2, 3)) to the virtual pivot
    point `VPP_HEIGHT_M` above the centre of mass `com_m` (T, 3) in the sagittal plane, so that
    over double support the leading foot brakes while the trailing one pushes off; what that
    leaves of the total fore-aft force is shared like the vertical force. The feet's forces sum
    to the total.
    """
    vertical = shares * force_n[:, None, 2]
    lean = (com_m[:, None, 0] - cop_prior_m[..., 0]) / np.maximum(
        com_m[:, None, 2] + VPP_HEIGHT_M - cop_prior_m[..., 2], 0.1)
    forward = vertical * lean
    forward += shares * (force_n[:, None, 0] - (forward[:, :1] + forward[:, 1:]))
    lateral = shares * force_n[:, None, 1]
    return np.stack([forward, lateral, vertical], -1)


@dataclass(frozen=True, eq=False)
class _Soles:
    """Each foot's sole projected on the belt plane (T samples, 2 feet).

    Attributes:
        heel: (T, 2, 3) heel point, z = 0, m.
        axis: (T, 2, 3) unit vector from heel to toe.
        lateral: (T, 2, 3) unit vector across the sole (axis turned +90° about the vertical).
        length: (T, 2) heel-to-toe length, m.
    """

    heel: np.ndarray
    axis: np.ndarray
    lateral: np.ndarray
    length: np.ndarray

    @staticmethod
    def along_belt(heel_m: np.ndarray, toe_m: np.ndarray) -> _Soles:
        """From the heel and toe sites (T, 2, 3), m."""
        flat = np.array([1.0, 1.0, 0.0])
        axis = (toe_m - heel_m) * flat
        length = np.linalg.norm(axis, axis=-1)
        axis = axis / length[..., None]
        lateral = np.stack([-axis[..., 1], axis[..., 0], axis[..., 2]], -1)
        return _Soles(heel=heel_m * flat, axis=axis, lateral=lateral, length=length)

    def rows(self, samples: np.ndarray) -> _Soles:
        """The soles at `samples` (indices into T)."""
        return _Soles(heel=self.heel[samples], axis=self.axis[samples],
                      lateral=self.lateral[samples], length=self.length[samples])

    def point(self, u_m: np.ndarray, w_m: np.ndarray) -> np.ndarray:
        """(T, 2, 3) the belt point `u_m` along and `w_m` across each sole (T, 2), m."""
        return self.heel + u_m[..., None] * self.axis + w_m[..., None] * self.lateral

    def bounds(self, half_width_m: float) -> tuple[np.ndarray, np.ndarray]:
        """(T, 6) lower and upper bounds of `_cop_system`'s unknowns: each CoP inside its sole,
        free moments unbounded."""
        inf = np.full(self.length.shape, np.inf)
        half = np.full(self.length.shape, half_width_m)
        lower = np.stack([np.zeros_like(inf), -half, -inf], -1).reshape(len(inf), 6)
        upper = np.stack([self.length, half, inf], -1).reshape(len(inf), 6)
        return lower, upper


def _cop_system(foot_force: np.ndarray, sole: _Soles, along: np.ndarray, loaded: np.ndarray,
                free_sd: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The linear system A x + c = moment (about the origin) in the unknowns
    x = (u_l, w_l, tz_l, u_r, w_r, tz_r): each foot's CoP in sole coordinates (u along the sole
    from the heel, w across it, m) and free moment, with the prior x0 (CoP at `along` (T, 2) of
    the sole, no free moment), the spread (variance) each unknown may move by (0 for an unloaded
    foot) and the constant c."""
    n = len(foot_force)
    a = np.zeros((n, 3, 6))
    a[:, :, 0::3] = cross(sole.axis, foot_force).transpose(0, 2, 1)
    a[:, :, 1::3] = cross(sole.lateral, foot_force).transpose(0, 2, 1)
    a[:, 2, 2::3] = 1.0
    c = _feet_sum(cross(sole.heel, foot_force))
    x0 = np.zeros((n, 6))
    x0[:, [0, 3]] = along * sole.length
    spread = (np.repeat(loaded, 3, axis=1)
              * np.tile([COP_PRIOR_SD_M**2, COP_PRIOR_SD_M**2, free_sd**2], 2))
    return a, x0, spread, c


def _least_norm(a: np.ndarray, x0: np.ndarray, spread: np.ndarray, target: np.ndarray,
                ) -> np.ndarray:
    """Per sample, the x nearest x0 (in the metric 1/spread) with A x = target."""
    gram = (a * spread[:, None, :]) @ a.transpose(0, 2, 1)  # A diag(spread) A^T
    diagonal = np.arange(a.shape[1])
    scale = 1e-12 * gram[:, diagonal, diagonal].sum(1) + 1e-300  # 1e-300: every unknown held
    gram[:, diagonal, diagonal] += scale[:, None]
    misfit = target - np.einsum("tij,tj->ti", a, x0)
    solved = np.linalg.solve(gram, misfit[..., None])[..., 0]
    return x0 + spread * np.einsum("tij,ti->tj", a, solved)


def _bounded_least_norm(a: np.ndarray, x0: np.ndarray, spread: np.ndarray, target: np.ndarray,
                        lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """`_least_norm` with lower <= x <= upper: an unknown that leaves its bounds is held at the
    bound it crossed and the others solved again, until none leaves (at most once per unknown).
    Where the bounds leave no exact solution, A x misses the target: the pelvis residual."""
    x = _least_norm(a, x0, spread, target)
    rows = np.flatnonzero(((x < lower) | (x > upper)).any(1))  # the samples still solved
    x0, spread = x0.copy(), spread.copy()
    for _ in range(x.shape[1]):
        held = np.clip(x[rows], lower[rows], upper[rows])
        # Hold the unknown furthest out of bounds (in its own spreads) in each sample.
        beyond = np.abs(x[rows] - held) / np.sqrt(np.where(spread[rows] > 0, spread[rows],
                                                           np.inf))
        worst = np.argmax(beyond, axis=1)
        out = beyond[np.arange(len(rows)), worst] > 0
        rows, worst, held = rows[out], worst[out], held[out]
        if not len(rows):
            break
        x0[rows, worst] = held[np.arange(len(rows)), worst]
        spread[rows, worst] = 0.0
        x[rows] = _least_norm(a[rows], x0[rows], spread[rows], target[rows])
    return np.clip(x, lower, upper)


def _share_shift(force: np.ndarray, moment: np.ndarray, shares: np.ndarray, prior: np.ndarray,
                 com: np.ndarray, sole: _Soles, along: np.ndarray, free_sd: float,
                 lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """(D,) the shift of the load share from the right foot to the left over double support (D
    samples) that, with the feet's centres of pressure, best balances the moments about the
    horizontal axes (the zero-moment point), by about `SHARE_SD`.

    The vertical moment is left out: it depends on how the fore-aft force is split, which the
    share changes non-linearly, and is balanced afterwards by the free moments. Arguments are
    `inverse_dynamics`' at the double-support samples: the total force (D, 3), N, and moment
    (D, 3), Nm; the shares (D, 2); the CoP priors (D, 2, 3) and centre of mass (D, 3), m; the
    soles, the priors' place along them (D, 2); the free moments' spread, Nm; and the bounds of
    `_cop_system`'s unknowns (D, 6).
    """
    n = len(force)
    foot_force = split_force(force, shares, prior, com)
    a, x0, spread, c = _cop_system(foot_force, sole, along, shares > 0, free_sd)
    lever = cross(prior[:, 0] - prior[:, 1], force)  # moment of a unit share shift
    return _bounded_least_norm(
        np.concatenate([a, lever[..., None]], -1)[:, :2],
        np.concatenate([x0, np.zeros((n, 1))], 1),
        np.concatenate([spread, np.full((n, 1), SHARE_SD**2)], 1), (moment - c)[:, :2],
        np.concatenate([lower, -shares[:, :1]], 1),
        np.concatenate([upper, shares[:, 1:]], 1))[:, -1]


def stance_progress(stance: np.ndarray, typical: int = 0) -> np.ndarray:
    """(T, 2) fraction of each foot's current stance that has elapsed (0 at heel strike); a
    stance the record cuts off lasts at least `typical` samples where the foot has no complete
    one (`_runs`)."""
    progress = np.zeros(stance.shape)
    for k in range(2):
        progress[stance[:, k], k] = _runs(stance[:, k], typical)[3]
    return progress


@dataclass(frozen=True, eq=False)
class _FootLoads:
    """The ground's wrench on each foot (T samples, left / right), world frame.

    Attributes:
        force: (T, 2, 3) N.
        cop: (T, 2, 3) point of application, m.
        torque: (T, 2, 3) torque about that point (the free moment), Nm.
        loaded: (T, 2) whether the foot carries load (its CoP is reported).
        cop_shift: (3,) measured forces' registration (`_measured_loads`), m; None if estimated.
    """

    force: np.ndarray
    cop: np.ndarray
    torque: np.ndarray
    loaded: np.ndarray
    cop_shift: np.ndarray | None = None


def _estimated_loads(built: HumanoidModel, trajectory: Trajectory, found: _InversePass,
                     force: np.ndarray, moment: np.ndarray) -> _FootLoads:
    """Steps 2-3 of the module docstring: the feet's share of the total external `force` (T, 3)
    and `moment` (T, 3, about the origin), from the kinematics alone."""
    model, com = built.model, found.com
    ends = found.site_pos[:, [[model.site(f"sole_{e}_{s}").id for s in SIDES]
                              for e in ("heel", "toe")]]  # (T, heel / toe, side, 3)
    sole = _Soles.along_belt(ends[:, 0], ends[:, 1])
    progress = stance_progress(trajectory.stance, round(TYPICAL_STANCE_S * trajectory.rate_hz))
    along = COP_PRIOR_START + (COP_PRIOR_END - COP_PRIOR_START) * progress
    prior = sole.point(along * sole.length, np.zeros_like(along))  # (T, 2, 3), on the belt
    shares = load_shares(trajectory.stance, trajectory.rate_hz, force, moment, prior[..., :2])
    free_sd = FREE_MOMENT_SD_NM_PER_KG * built.person_mass_kg()
    lower, upper = sole.bounds(built.dims.foot_width_m / 2)
    # Over double support the share itself may move where that balances the horizontal moments
    # better than the feet's centres of pressure alone can.
    both = np.flatnonzero((shares > 0).all(1))
    shares[both] += _share_shift(force[both], moment[both], shares[both], prior[both], com[both],
                                 sole.rows(both), along[both], free_sd, lower[both],
                                 upper[both])[:, None] * np.array([1.0, -1.0])
    foot_force = split_force(force, shares, prior, com)  # (T, 2, 3)
    a, x0, spread, c = _cop_system(foot_force, sole, along, shares > 0, free_sd)
    x = _bounded_least_norm(a, x0, spread, moment - c, lower, upper)
    torque = np.zeros_like(foot_force)
    torque[..., 2] = x[:, [2, 5]]
    return _FootLoads(force=foot_force, cop=sole.point(x[:, [0, 3]], x[:, [1, 4]]),
                      torque=torque, loaded=shares > 0)


def _measured_loads(grf: GroundForces, moment: np.ndarray) -> _FootLoads:
    """The measured wrenches `grf` (at the trajectory's samples), registered to the model.

    The lab's and the model's origins differ: the file's pelvis translation refers to its own
    model's pelvis origin (OpenSim's gait models: ~7 cm in front of the hip joints, exosim's: on
    them), so the feet of the model do not stand where the lab's did. The centres of pressure
    are therefore put on the model's floor (z = 0) and shifted horizontally by the one constant
    offset that best balances the total external `moment` (T, 3, about the origin) the motion
    needs, in least squares over the record. On OpenSim's subject01 that shift is 71 mm
    forward (gait2392's hip joints lie 70.7 mm behind its pelvis origin, unscaled) and 30 mm to
    the left (where the walk lies on the treadmill; the record has no lateral pelvis position).
    """
    force, torque = grf.force_n, grf.torque_nm
    cop = grf.point_m * np.array([1.0, 1.0, 0.0])
    unexplained = moment - _feet_sum(cross(cop, force) + torque)  # (T, 3)
    total = _feet_sum(force)
    # Shifting every CoP by s = (s_x, s_y, 0) adds s × F = s_x (e_x × F) + s_y (e_y × F).
    lever = np.stack([cross(np.broadcast_to(axis, total.shape), total)
                      for axis in np.eye(3)[:2]], -1)  # (T, 3, 2)
    shift = np.array([*np.linalg.lstsq(lever.reshape(-1, 2), unexplained.reshape(-1),
                                       rcond=None)[0], 0.0])
    return _FootLoads(force=force, cop=cop + shift, torque=torque, loaded=grf.stance(),
                      cop_shift=shift)


def inverse_dynamics(built: HumanoidModel, trajectory: Trajectory,
                     grf: GroundForces | None = None) -> IDResult:
    """Joint moments, ground reaction forces and pelvis residuals along `trajectory`.

    Args:
        built: the subject's model.
        trajectory: the motion.
        grf: measured ground forces (`measured.read_ground_forces`), covering the trajectory's
            times: applied at the feet in place of the kinematics-only estimate (`_measured_loads`);
            what they leave unbalanced is the pelvis residual.
    """
    model = built.model
    qpos, qvel, qacc = trajectory.mujoco_state(model)
    dofs = [model.joint(j).dofadr[0] for j in HINGE_JOINTS]
    hinge_dofs = consecutive(dofs)
    pelvis = model.body("pelvis").id
    root_qpos, root_dof = model.joint("root").qposadr[0], model.joint("root").dofadr[0]
    assert model.body_rootid[pelvis] == pelvis  # the person hangs from the world by the pelvis
    copies = _copies(built)
    if copies is None:
        found = _inverse_pass(_id_model(model), qpos, qvel, qacc, pelvis)
    else:
        found = _inverse_pass(copies.model, qpos, qvel, qacc, copies.pelvis, copies.count)
    qfrc, com = found.qfrc, found.com
    # The free joint sets the pelvis frame: the trajectory's own.
    pelvis_pos = qpos[:, root_qpos:root_qpos + 3]
    pelvis_mat = pelvis_matrix(*(trajectory.coordinate(c) for c in PELVIS_ROTATION))

    # Total external wrench: force, and moment about the world origin.
    force = qfrc[:, root_dof:root_dof + 3]
    moment_pelvis = np.einsum("tij,tj->ti", pelvis_mat, qfrc[:, root_dof + 3:root_dof + 6])
    moment = moment_pelvis + cross(pelvis_pos, force)
    if grf is None:
        loads = _estimated_loads(built, trajectory, found, force, moment)
    else:
        loads = _measured_loads(grf.at(trajectory.time_s), moment)

    # Residual on the pelvis: what the feet do not supply.
    applied_moment = _feet_sum(cross(loads.cop, loads.force) + loads.torque)
    residual_force = force - _feet_sum(loads.force)
    # About the origin, then moved to the pelvis origin: M(o) = M(0) - o × F.
    residual_moment = moment - applied_moment - cross(pelvis_pos, residual_force)

    # Joint moments: subtract the foot wrenches' generalised forces J^T [M; F] (moment about the
    # centre of mass, `cdof`'s origin) from the joints of each foot's leg.
    moments = qfrc[:, hinge_dofs].copy()
    legs = [HINGE_JOINTS.index(f"{j}_{s}") for s in SIDES for j in LEG_JOINTS]
    leg_cdof = found.cdof[:, consecutive([dofs[j] for j in legs])].reshape(
        len(qfrc), len(SIDES), len(LEG_JOINTS), 6)
    torque = cross(loads.cop - com[:, None], loads.force) + loads.torque
    wrench = np.concatenate([torque, loads.force], -1)  # (T, side, 6)
    moments[:, consecutive(legs)] -= np.einsum("tsjk,tsk->tsj", leg_cdof, wrench).reshape(
        len(qfrc), len(legs))
    velocity = qvel[:, hinge_dofs]
    return IDResult(time_s=trajectory.time_s, joint_names=HINGE_JOINTS, moment_nm=moments,
                    power_w=moments * velocity, grf_n=loads.force,
                    cop_m=np.where(loads.loaded[..., None], loads.cop, np.nan),
                    free_moment_nm=np.where(loads.loaded, loads.torque[..., 2], 0.0),
                    residual_force_n=residual_force, residual_moment_nm=residual_moment,
                    mass_kg=built.person_mass_kg(), cop_shift_m=loads.cop_shift)
