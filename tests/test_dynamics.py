"""Inverse dynamics: consistency with forward dynamics, energy, scaling, published ranges."""

import copy

import mujoco
import numpy as np
import pytest

from exosim.dynamics import COPIES, _copies, _inverse_pass, inverse_dynamics
from exosim.exo import ExoSpec
from exosim.gait import GaitStyle, gait_family, reference_gait
from exosim.model import HINGE_JOINTS, SIDES, G, build
from exosim.protocols import constant
from exosim.strides import normalise, stride_windows
from exosim.subject import Subject
from exosim.trajectory import COORDINATES, INDEX, Trajectory

SUBJECT = Subject(1.70, 67.0, "male")
SPEEDS = (0.5, 1.25, 1.85)


@pytest.fixture(scope="module")
def family():
    return gait_family(SUBJECT, SPEEDS, GaitStyle())


@pytest.fixture(scope="module")
def walks(family):
    built = build(SUBJECT, scene="none")
    out = {}
    for speed in SPEEDS:
        trajectory = reference_gait(SUBJECT, constant(speed, 4.0), rate_hz=400, family=family)
        out[speed] = (trajectory, inverse_dynamics(built, trajectory))
    return out


def _wrench_forces(model, data, result, i):
    """Generalised forces of the feet's ground wrenches and the pelvis residual at sample i."""
    qfrc = np.zeros(model.nv)
    for k, side in enumerate(SIDES):
        if not np.all(np.isfinite(result.cop_m[i, k])):
            continue
        torque = np.array([0.0, 0.0, result.free_moment_nm[i, k]])
        mujoco.mj_applyFT(model, data, result.grf_n[i, k], torque, result.cop_m[i, k],
                          model.body(f"foot_{side}").id, qfrc)
    mujoco.mj_applyFT(model, data, result.residual_force_n[i], result.residual_moment_nm[i],
                      data.xpos[model.body("pelvis").id], model.body("pelvis").id, qfrc)
    return qfrc


def _free_model(built):
    model = copy.copy(built.model)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    return model


def test_forward_dynamics_of_the_moments_reproduces_the_motion(family):
    """Joint moments + ground wrenches + residual, applied to the model, give back the
    trajectory's accelerations at every sample, and integrated forward, its motion."""
    built = build(SUBJECT, scene="none")
    rate = 2000.0
    trajectory = reference_gait(SUBJECT, constant(1.25, 0.7), rate_hz=rate, family=family)
    result = inverse_dynamics(built, trajectory)
    model = _free_model(built)
    model.opt.timestep = 1 / rate
    data = mujoco.MjData(model)
    qpos, qvel, qacc = trajectory.mujoco_state(model)
    dofs = [model.joint(j).dofadr[0] for j in HINGE_JOINTS]

    def apply(i):
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        data.qfrc_applied[:] = _wrench_forces(model, data, result, i)
        data.qfrc_applied[dofs] += result.moment_nm[i]

    for i in range(0, len(trajectory), 50):
        data.qpos[:], data.qvel[:] = qpos[i], qvel[i]
        apply(i)
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(data.qacc, qacc[i], atol=1e-6 * (1 + np.abs(qacc[i]).max()))

    start, steps = 400, 100  # 0.05 s from 0.2 s on (open loop: errors grow with the horizon)
    data.qpos[:], data.qvel[:] = qpos[start], qvel[start]
    for i in range(start, start + steps):
        apply(i)
        mujoco.mj_step(model, data)
    end = start + steps
    assert np.abs(data.qpos[:3] - qpos[end, :3]).max() < 0.001  # m
    hinge_qpos = [model.joint(j).qposadr[0] for j in HINGE_JOINTS]
    assert np.abs(data.qpos[hinge_qpos] - qpos[end, hinge_qpos]).max() < np.deg2rad(0.5)


def test_work_of_all_forces_equals_the_change_of_mechanical_energy(walks):
    """Over a steady stride: joints + ground wrenches + residual do the work that changes the
    body's kinetic and potential energy (zero net change over a periodic stride)."""
    trajectory, result = walks[1.25]
    built = build(SUBJECT, scene="none")
    model = _free_model(built)
    model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    data = mujoco.MjData(model)
    qpos, qvel, _ = trajectory.mujoco_state(model)
    strides = stride_windows(trajectory.heel_strikes()[:, 0])
    window = strides[1]
    power, energy = [], []
    dofs = [model.joint(j).dofadr[0] for j in HINGE_JOINTS]
    for i in range(window.start, window.stop):
        data.qpos[:], data.qvel[:] = qpos[i], qvel[i]
        mujoco.mj_fwdPosition(model, data)  # kinematics and the inertia matrix (kinetic energy)
        mujoco.mj_energyPos(model, data)
        mujoco.mj_energyVel(model, data)
        external = _wrench_forces(model, data, result, i)
        power.append(external @ qvel[i] + result.moment_nm[i] @ qvel[i, dofs])
        energy.append(data.energy.sum())
    power, energy = np.array(power), np.array(energy)
    dt = 1 / trajectory.rate_hz
    work = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * dt)])
    gross = np.sum(np.abs(power)) * dt
    assert np.abs(work - (energy - energy[0])).max() < 0.02 * gross
    assert abs(energy[-1] - energy[0]) < 0.02 * gross  # periodic stride


def test_moments_per_kg_do_not_depend_on_mass(family):
    light, heavy = Subject(1.70, 55.0), Subject(1.70, 85.0)
    trajectory = reference_gait(light, constant(1.25, 1.5), rate_hz=200, family=family)
    moved = Trajectory(**{**trajectory.__dict__, "subject": heavy})
    a = inverse_dynamics(build(light, scene="none"), trajectory)
    b = inverse_dynamics(build(heavy, scene="none"), moved)
    np.testing.assert_allclose(a.moment_nm_per_kg, b.moment_nm_per_kg, atol=1e-8)
    np.testing.assert_allclose(a.grf_bw, b.grf_bw, atol=1e-12)


def test_standing_still_puts_half_the_weight_on_each_foot():
    built = build(SUBJECT, scene="none")
    n = 200
    q = np.zeros((n, len(COORDINATES)))
    q[:, INDEX["pelvis_z"]] = built.dims.hip_height_m
    standing = Trajectory(time_s=np.arange(n) / 100, q=q, qd=q * 0, qdd=q * 0,
                          belt_speed_m_s=np.zeros(n), phase=np.zeros((n, 2)),
                          stance=np.ones((n, 2), bool), subject=SUBJECT, rate_hz=100.0)
    result = inverse_dynamics(built, standing)
    np.testing.assert_allclose(result.grf_bw[:, :, 2], 0.5, atol=1e-6)
    assert np.abs(result.residual_moment_nm).max() < 1e-6
    assert np.abs(result.moment_nm_per_kg).max() < 1e-6  # the symmetric pose needs no moment


@pytest.mark.parametrize("speed", SPEEDS)
def test_pelvis_residuals_are_small(walks, speed):
    _, result = walks[speed]
    force_rms = np.sqrt(np.mean(np.sum(result.residual_force_bw**2, 1)))
    moment_rms = np.sqrt(np.mean(np.sum(result.residual_moment_nm**2, 1))) / result.mass_kg
    assert force_rms < 0.05
    assert moment_rms < 0.05


def test_centres_of_pressure_lie_under_their_feet(walks):
    built = build(SUBJECT, scene="none")
    model, data = built.model, mujoco.MjData(built.model)
    half_width = built.dims.foot_width_m / 2
    for trajectory, result in walks.values():
        qpos, _, _ = trajectory.mujoco_state(model)
        for i in range(0, len(trajectory), 7):
            data.qpos[:] = qpos[i]
            mujoco.mj_kinematics(model, data)
            for k, side in enumerate(SIDES):
                if not np.isfinite(result.cop_m[i, k, 0]):
                    continue
                heel = data.site(f"sole_heel_{side}").xpos[:2]
                axis = data.site(f"sole_toe_{side}").xpos[:2] - heel
                rel = result.cop_m[i, k, :2] - heel
                along = rel @ axis / (axis @ axis)
                across = abs(axis[0] * rel[1] - axis[1] * rel[0]) / np.linalg.norm(axis)
                assert -1e-9 <= along <= 1 + 1e-9 and across <= half_width + 1e-9


def test_a_walk_cut_mid_double_support_shares_the_load_as_the_whole_walk(walks):
    trajectory, whole = walks[1.25]
    both = np.flatnonzero(trajectory.stance.all(1))
    start, stop = both[len(both) // 3], both[2 * len(both) // 3]  # inside double supports
    assert trajectory.stance[start].all() and trajectory.stance[stop - 1].all()
    cut = Trajectory(**{**trajectory.__dict__,
                        **{name: getattr(trajectory, name)[start:stop] for name in (
                            "time_s", "q", "qd", "qdd", "belt_speed_m_s", "phase", "stance")}})
    part = inverse_dynamics(build(SUBJECT, scene="none"), cut)
    # Double supports last 53 or 54 samples here: a cut one, taken to last the median, may be
    # a sample off (the smoothstep's steepest rise is 1.875 / 53 of the load per sample). Were
    # the cut double supports squeezed into what is left of them, the shares would be off by
    # up to a half.
    np.testing.assert_allclose(part.grf_bw, whole.grf_bw[start:stop], atol=0.08)


def _left_cycle(walk, values):
    trajectory, _ = walk
    strides = stride_windows(trajectory.heel_strikes()[:, 0])
    return normalise(values, strides).mean(0)


def test_vertical_ground_force_has_two_peaks_and_a_valley_in_published_ranges(walks):
    _, result = walks[1.25]
    grf = _left_cycle(walks[1.25], result.grf_bw[:, 0, 2])
    pct = np.linspace(0, 100, len(grf))
    first, second = grf[(pct > 5) & (pct < 30)].max(), grf[(pct > 35) & (pct < 60)].max()
    valley = grf[(pct > 20) & (pct < 40)].min()
    assert 1.0 <= first <= 1.3 and 1.0 <= second <= 1.3
    assert 0.6 <= valley <= 0.9



def test_fore_aft_ground_force_brakes_then_propels_in_published_ranges(walks):
    # Winter's adults at natural cadence: braking peak -0.20 BW at 10 %, braking turns to
    # propulsion at 34 %, propulsion peak +0.22 BW at 52 % (Schwartz 2008: crossing at 30-34 %).
    _, result = walks[1.25]
    fore_aft = _left_cycle(walks[1.25], result.grf_bw[:, 0, 0])
    pct = np.linspace(0, 100, len(fore_aft))
    early, late = pct < 20, (pct > 45) & (pct < 60)
    assert -0.3 <= fore_aft[early].min() <= -0.1
    assert 0.1 <= fore_aft[late].max() <= 0.3
    single_support = (pct > 15) & (pct < 45)
    crossing = pct[single_support][np.argmax(fore_aft[single_support] >= 0)]
    assert 25 <= crossing <= 40
    assert np.all(fore_aft[(pct >= 40) & (pct <= 50)] > 0)  # pushing off through late stance

def test_hip_moment_peaks_have_published_timing_and_size(walks):
    _, result = walks[1.25]
    hip = _left_cycle(walks[1.25], result.moment_nm_per_kg[:, HINGE_JOINTS.index(
        "hip_flexion_l")])
    pct = np.linspace(0, 100, len(hip))
    extension = np.argmin(hip[pct < 40])
    flexion = np.argmax(hip[pct < 70])
    assert pct[extension] <= 15 and 0.3 <= -hip[extension] <= 1.2
    assert 45 <= pct[flexion] <= 60 and 0.3 <= hip[flexion] <= 1.2


def test_peak_hip_moments_grow_with_speed(walks):
    extension, flexion = [], []
    for speed in SPEEDS:
        _, result = walks[speed]
        hip = _left_cycle(walks[speed], result.moment_nm_per_kg[:, HINGE_JOINTS.index(
            "hip_flexion_l")])
        extension.append(-hip.min())
        flexion.append(hip.max())
    assert np.all(np.diff(extension) > 0) and np.all(np.diff(flexion) > 0)


def test_body_weight_is_the_mean_vertical_force(walks):
    for trajectory, result in walks.values():
        strides = stride_windows(trajectory.heel_strikes()[:, 0])
        window = slice(strides[0].start, strides[-1].stop)
        total = result.grf_n[window, :, 2].sum(1).mean()
        assert total == pytest.approx(result.mass_kg * G, rel=0.01)


def test_single_support_hip_moment_is_what_the_body_above_the_hip_needs(walks):
    # Newton-Euler on everything above the stance hip (pelvis, trunk, swing leg): in single
    # support nothing else touches it, so the moment about the hip centre of gravity and of the
    # bodies' linear and angular momentum rates (finite differences) is the stance hip's moment,
    # whatever the ground force distribution.
    trajectory, result = walks[1.25]
    model = build(SUBJECT, scene="none").model
    data = mujoco.MjData(model)
    joint = model.joint("hip_flexion_l")
    upper = [b for b in range(1, model.nbody)
             if model.body(b).name not in ("thigh_l", "shank_l", "foot_l")]
    inertia = model.body_inertia[upper]
    qpos, qvel, _ = trajectory.mujoco_state(model)
    n = len(trajectory)
    com, momentum = np.zeros((n, len(upper), 3)), np.zeros((n, len(upper), 3))
    centre, axis = np.zeros((n, 3)), np.zeros((n, 3))
    for i in range(n):
        data.qpos[:], data.qvel[:] = qpos[i], qvel[i]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_comVel(model, data)
        centre[i], axis[i] = data.xanchor[joint.id], data.xaxis[joint.id]
        com[i] = data.xipos[upper]
        rot = data.ximat[upper].reshape(-1, 3, 3)
        omega = data.cvel[upper, :3]  # angular velocities, world frame
        momentum[i] = np.einsum("bij,bj->bi", rot, inertia * np.einsum("bji,bj->bi", rot, omega))
    dt = 1 / trajectory.rate_hz
    acceleration = np.gradient(np.gradient(com, dt, axis=0), dt, axis=0) + np.array([0, 0, G])
    mass = model.body_mass[upper][None, :, None]
    needed = (np.cross(com - centre[:, None], mass * acceleration)
              + np.gradient(momentum, dt, axis=0)).sum(1)
    # What the thigh exerts on the body above; the internal hip moment acts on the thigh.
    needed_nm_per_kg = -np.einsum("ti,ti->t", needed, axis) / result.mass_kg
    single = trajectory.stance[:, 0] & ~trajectory.stance[:, 1]
    single &= np.roll(single, 1) & np.roll(single, -1)
    hip = result.moment_nm_per_kg[:, HINGE_JOINTS.index("hip_flexion_l")]
    error = needed_nm_per_kg[single][2:-2] - hip[single][2:-2]
    assert np.abs(error).max() < 0.02  # Nm/kg; the moment itself reaches about 0.9


@pytest.mark.parametrize("exo", [None, ExoSpec()])
def test_copies_of_the_person_compute_exactly_what_the_person_does(exo):
    """The pass over side-by-side copies (with the exo's armature and damping) gives the single
    model's numbers bit for bit, a sample count that does not fill the last batch included."""
    built = build(SUBJECT, exo=exo, scene="none")
    copies = _copies(built)
    assert copies is not None and copies.count == COPIES
    model = built.model
    rng = np.random.default_rng(1)
    n = 3 * COPIES + 5
    qpos = np.tile(model.qpos0, (n, 1)) + 0.3 * rng.standard_normal((n, model.nq))
    qpos[:, 3:7] /= np.linalg.norm(qpos[:, 3:7], axis=1, keepdims=True)  # the root quaternion
    qvel, qacc = rng.standard_normal((n, model.nv)), 5 * rng.standard_normal((n, model.nv))
    pelvis = model.body("pelvis").id
    single = _inverse_pass(model, qpos, qvel, qacc, pelvis)
    together = _inverse_pass(copies.model, qpos, qvel, qacc, copies.pelvis, copies.count)
    for name in ("qfrc", "site_pos", "cdof", "com"):
        np.testing.assert_array_equal(getattr(together, name), getattr(single, name))


def test_a_model_with_more_than_the_person_is_not_copied():
    assert _copies(build(SUBJECT, scene="treadmill")) is None
