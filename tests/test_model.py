"""The compiled humanoid and exo: masses, geometry, inertias, symmetry, stability."""

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from exosim import model as model_module
from exosim.exo import ExoSpec
from exosim.model import HINGE_JOINTS, SEGMENTS, build, standing_summary
from exosim.subject import Subject


def check_physics(subject: Subject) -> None:
    """Every property the foundation promises, for one subject."""
    plain = build(subject, exo=None)
    worn = build(subject, exo=ExoSpec())
    assert plain.person_mass_kg() == pytest.approx(subject.mass_kg, rel=1e-6)
    assert worn.person_mass_kg() - plain.person_mass_kg() == pytest.approx(3.2, rel=1e-9)

    summary = standing_summary(plain)
    assert summary.standing_height_m == pytest.approx(subject.height_m, rel=0.02)
    assert 0.53 <= summary.com_height_m / subject.height_m <= 0.58

    m = worn.model
    for body in range(1, m.nbody):
        moments = m.body_inertia[body]
        if m.body_mass[body] == 0:
            continue
        a, b, c = moments
        assert a + b >= c * (1 - 1e-9) and b + c >= a * (1 - 1e-9) and a + c >= b * (1 - 1e-9)
        assert np.all(moments > 0)
    for left in [b for b in SEGMENTS if b.endswith("_l")] + ["exo_thigh_link_l", "exo_motor_l"]:
        right = left[:-2] + "_r"
        bl, br = m.body(left), m.body(right)
        assert bl.mass == pytest.approx(br.mass, rel=1e-12)
        np.testing.assert_allclose(bl.inertia, br.inertia, rtol=1e-9)
        np.testing.assert_allclose(bl.ipos * [1, -1, 1], br.ipos, atol=1e-12)
        np.testing.assert_allclose(bl.pos * [1, -1, 1], br.pos, atol=1e-12)


@pytest.mark.parametrize("subject", [Subject(1.70, 67.0, "male"), Subject(1.62, 58.0, "female"),
                                     Subject(1.40, 35.0, "female"), Subject(2.10, 150.0, "male")])
def test_physics_of_typical_and_extreme_subjects(subject):
    check_physics(subject)


@st.composite
def valid_subjects(draw):
    height = draw(st.floats(1.40, 2.10))
    low, high = max(35.0, 15.001 * height**2), min(150.0, 44.999 * height**2)
    mass = draw(st.floats(low, high))
    return Subject(height, mass, draw(st.sampled_from(["male", "female"])))


@settings(max_examples=200, deadline=None)
@given(valid_subjects())
def test_random_valid_subjects_compile_and_hold(subject):
    check_physics(subject)


def test_names_are_identical_across_subjects():
    def names(built):
        m = built.model
        return [[mujoco.mj_id2name(m, kind, i) for i in range(count)]
                for kind, count in ((mujoco.mjtObj.mjOBJ_BODY, m.nbody),
                                    (mujoco.mjtObj.mjOBJ_JOINT, m.njnt),
                                    (mujoco.mjtObj.mjOBJ_GEOM, m.ngeom),
                                    (mujoco.mjtObj.mjOBJ_SITE, m.nsite))]
    a = build(Subject(1.50, 45.0, "female"), ExoSpec())
    b = build(Subject(1.95, 95.0, "male"), ExoSpec())
    assert names(a) == names(b)
    assert set(HINGE_JOINTS) <= set(names(a)[1])


def test_standing_pose_has_zero_angles_and_feet_on_the_belt():
    built = build(Subject(1.70, 67.0))
    m = built.model
    data = mujoco.MjData(m)
    mujoco.mj_forward(m, data)
    for joint in HINGE_JOINTS:
        assert data.joint(joint).qpos[0] == 0.0
    for side in "lr":
        sole = data.site(f"sole_heel_{side}").xpos[2]
        assert abs(sole) < 1e-9  # belt surface at z = 0


def test_exo_acts_on_and_reads_the_hip_flexion_joints():
    exo = ExoSpec()
    m = build(Subject(1.70, 67.0), exo).model
    for side in "lr":
        actuator = m.actuator(f"exo_hip_flexion_{side}")
        assert actuator.trnid[0] == m.joint(f"hip_flexion_{side}").id
        np.testing.assert_allclose(actuator.forcerange, [-20, 20])
        dof = m.joint(f"hip_flexion_{side}").dofadr[0]
        assert m.dof_armature[dof] == pytest.approx(exo.armature_kg_m2)
        assert m.dof_frictionloss[dof] == pytest.approx(exo.friction_torque_nm)
        assert m.sensor(f"exo_encoder_{side}").objid[0] == m.joint(f"hip_flexion_{side}").id


def test_exo_torque_produces_the_expected_joint_acceleration():
    # A flexion torque on the hip, free body in zero gravity: qacc = M^-1 tau, and the thigh
    # accelerates into flexion (independent check of the sign convention and of the armature).
    m = build(Subject(1.70, 67.0), ExoSpec(friction_torque_nm=0), scene="none").model
    m.opt.gravity[:] = 0
    data = mujoco.MjData(m)
    data.ctrl[m.actuator("exo_hip_flexion_l").id] = 5.0
    mujoco.mj_forward(m, data)
    dof = m.joint("hip_flexion_l").dofadr[0]
    mass_matrix = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, data, mass_matrix)
    tau = np.zeros(m.nv)
    tau[dof] = 5.0
    np.testing.assert_allclose(data.qacc, np.linalg.solve(mass_matrix, tau), atol=1e-8)
    assert data.qacc[dof] > 0


def test_scene_runs_a_second_under_random_control_without_warnings():
    built = build(Subject(1.70, 67.0), ExoSpec())
    m = built.model
    data = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for _ in range(100):
        data.ctrl[:] = rng.uniform(m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1])
        mujoco.mj_step(m, data, nstep=5)
    assert np.all(np.isfinite(data.qpos))
    assert all(w.number == 0 for w in data.warning)


def test_unknown_scene_and_missing_asset_are_named(monkeypatch, tmp_path):
    with pytest.raises(ValueError, match="scene = 'moon'"):
        build(Subject(1.70, 67.0), scene="moon")
    monkeypatch.setattr(model_module, "ASSETS_DIR", tmp_path)
    with pytest.raises(FileNotFoundError, match=str(tmp_path / "treadmill.xml")):
        build(Subject(1.70, 67.0))
