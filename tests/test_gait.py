"""Reference gait: analytic derivatives, periodicity, symmetry, contact with the belt."""

import mujoco
import numpy as np
import pytest

from exosim import bspline, gait
from exosim.cycle_fit import _VARIABLES, _Body
from exosim.gait import GaitStyle, gait_family, reference_gait
from exosim.model import build
from exosim.protocols import constant, start_stop
from exosim.subject import Subject
from exosim.trajectory import COORDINATES, INDEX

SUBJECT = Subject(1.70, 67.0, "male")
SPEEDS = (0.5, 1.25, 1.85)


@pytest.fixture(scope="module")
def family():
    return gait_family(SUBJECT, SPEEDS, GaitStyle())


def test_velocities_and_accelerations_are_the_derivatives_of_the_motion(family):
    for protocol in (constant(1.25, 2.0), start_stop(hold_s=1.0, stand_s=1.0, ramp_s=1.0)):
        trajectory = reference_gait(SUBJECT, protocol, rate_hz=1000, family=family)
        dt = 1 / trajectory.rate_hz
        fd_velocity = (trajectory.q[2:] - trajectory.q[:-2]) / (2 * dt)
        fd_acceleration = (trajectory.qd[2:] - trajectory.qd[:-2]) / (2 * dt)
        scale_v = np.abs(trajectory.qd).max(0) + 1e-3
        scale_a = np.abs(trajectory.qdd).max(0) + 1e-2
        assert np.all(np.abs(fd_velocity - trajectory.qd[1:-1]).max(0) < 0.01 * scale_v)
        assert np.all(np.abs(fd_acceleration - trajectory.qdd[1:-1]).max(0) < 0.05 * scale_a)


def test_cycles_are_periodic_and_c2(family):
    for cycle in family.cycles:
        for order in range(3):
            start, end = cycle.evaluate(np.array([0.0]), order), cycle.evaluate(
                np.array([1.0 - 1e-12]), order)
            np.testing.assert_allclose(start, end, atol=1e-6 * (1 + np.abs(start).max()))
        # Second derivative is continuous across every knot (a cubic spline's is piecewise
        # linear): the jump over ±1e-7 of a knot vanishes with the step.
        n = len(cycle.spline)
        knots = np.arange(n) / n
        left = bspline.evaluate(cycle.spline, knots - 1e-7, 2)
        right = bspline.evaluate(cycle.spline, knots + 1e-7, 2)
        assert np.abs(left - right).max() < 1e-3 * (1 + np.abs(left).max())


def test_legs_are_half_a_cycle_apart(family):
    trajectory = reference_gait(SUBJECT, constant(1.25, 4.0), rate_hz=500, family=family)
    period = 1 / family.cycles[1].stride_frequency_hz
    shift = round(period / 2 * trajectory.rate_hz)
    left = trajectory.coordinate("knee_flexion_l")[shift:]
    right = trajectory.coordinate("knee_flexion_r")[:-shift]
    assert np.abs(left - right).max() < np.deg2rad(1.0)
    strikes = trajectory.heel_strikes()
    left_times = trajectory.time_s[strikes[:, 0]]
    right_times = trajectory.time_s[strikes[:, 1]]
    gaps = (right_times[:, None] - left_times[None, :]) % period
    assert np.min(np.abs(gaps - period / 2)) < 2 / trajectory.rate_hz


def test_styles_differ_between_people_within_published_spread():
    a = GaitStyle.sample(1)
    b = GaitStyle.sample(2)
    assert a.offsets_rad != b.offsets_rad
    assert GaitStyle.sample(1) == a  # the seed alone decides
    for style in (a, b):
        assert all(abs(v) < np.deg2rad(10) for v in style.offsets_rad.values())
        assert all(0.8 < v < 1.2 for v in style.amplitudes.values())


def _contact_metrics(trajectory, built):
    """Slip of the lowest contact sphere (m/s) and its height (m), per sample and foot."""
    body = _Body(built)
    model, data = body.model, body.data
    qpos, qvel, _ = trajectory.mujoco_state(model)
    slip, low = np.zeros((len(trajectory), 2)), np.zeros((len(trajectory), 2))
    velocity = np.zeros(6)
    for i in range(len(trajectory)):
        data.qpos[:], data.qvel[:] = qpos[i], qvel[i]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_comVel(model, data)
        for k in range(2):
            heights = data.geom_xpos[body.spheres[k], 2] - body.radii
            j = int(np.argmin(heights))
            low[i, k] = heights[j]
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_GEOM, body.spheres[k][j],
                                     velocity, 0)
            point = velocity[3:] + np.cross(velocity[:3], [0, 0, -body.radii[j]])
            slip[i, k] = np.hypot(point[0] + trajectory.belt_speed_m_s[i], point[1])
    return slip, low


PEOPLE = {"typical": SUBJECT, "short": Subject(1.50, 50.0, "female"),
          "tall": Subject(1.95, 95.0, "male")}


@pytest.fixture(scope="module")
def contact(family):
    """contact(person, speed): the trajectory of 2.5 s at 400 Hz, and its `_contact_metrics`."""
    families, cache = {"typical": family}, {}

    def walk(person, speed):
        if (person, speed) not in cache:
            subject = PEOPLE[person]
            if person not in families:
                families[person] = gait_family(subject, SPEEDS, GaitStyle())
            trajectory = reference_gait(subject, constant(speed, 2.5), rate_hz=400,
                                        family=families[person])
            cache[person, speed] = trajectory, *_contact_metrics(
                trajectory, build(subject, scene="none"))
        return cache[person, speed]
    return walk


@pytest.mark.parametrize("person", PEOPLE)
@pytest.mark.parametrize("speed", SPEEDS)
def test_stance_feet_stay_on_the_belt_and_swing_feet_clear_it(contact, person, speed):
    trajectory, _, low = contact(person, speed)
    stance, swing = trajectory.stance, ~trajectory.stance
    assert -low[stance].min() < 0.005  # penetration below 5 mm
    mid_swing = swing & (np.abs((trajectory.phase - 0.82 + 0.5) % 1.0 - 0.5) < 0.05)
    assert low[mid_swing].min() > 0.0


@pytest.mark.parametrize("person", PEOPLE)
@pytest.mark.parametrize("speed", SPEEDS)
def test_loaded_foot_slip_below_2_cm_s(contact, person, speed):
    trajectory, slip, low = contact(person, speed)
    assert slip[trajectory.stance & (low < 0.002)].max() < 0.02


def test_fit_momentum_gradient_is_mujocos_angular_momentum():
    # The cycle fit's centroidal momentum matrix (built from each body's Jacobian) must give
    # MuJoCo's own angular momentum about the CoM. Only the fitted variables move here: the
    # matrix covers those alone.
    built = build(SUBJECT, scene="none")
    body = _Body(built)
    rng = np.random.default_rng(0)
    q = np.zeros((4, len(COORDINATES)))
    q[:, INDEX["pelvis_z"]] = 0.9
    qd = np.zeros(q.shape)
    fitted = [INDEX[n] for n in _VARIABLES]
    qd[:, fitted] = rng.normal(0.0, 1.0, (len(q), len(fitted)))
    for j in ("hip_flexion", "knee_flexion", "ankle_dorsiflexion"):
        for side in "lr":
            q[:, INDEX[f"{j}_{side}"]] = rng.uniform(-0.4, 0.4, len(q))
    quaternions = np.tile([1.0, 0, 0, 0], (len(q), 1))
    poses = body.poses(q, qd, np.zeros((len(q), 3)), quaternions)
    velocity = np.concatenate([qd[:, :3], np.zeros((len(q), 3)), qd[:, 6:]], 1)
    np.testing.assert_allclose(
        np.einsum("nij,nj->ni", poses.momentum_jac, velocity[:, body.dofs]), poses.momentum,
        atol=1e-9)
    assert np.abs(poses.momentum).max() > 0.1  # the motion has momentum to compare


def test_protocol_validation():
    with pytest.raises(ValueError, match="rate_hz = 10"):
        reference_gait(SUBJECT, constant(1.25, 1.0), rate_hz=10)
    with pytest.raises(ValueError, match="speed"):
        constant(2.5, 1.0)


def test_coordinates_cover_every_degree_of_freedom():
    model = build(SUBJECT, scene="none").model
    assert len(COORDINATES) == model.nv  # 6 pelvis dofs + every hinge
    assert INDEX["pelvis_z"] == 2


def test_evaluating_in_blocks_changes_nothing(family, monkeypatch):
    protocol = start_stop(hold_s=1.0, stand_s=1.0, ramp_s=1.0)
    whole = reference_gait(SUBJECT, protocol, rate_hz=200, family=family)
    monkeypatch.setattr(gait, "BLOCK_SAMPLES", 37)
    blocks = reference_gait(SUBJECT, protocol, rate_hz=200, family=family)
    for name in ("q", "qd", "qdd"):
        np.testing.assert_array_equal(getattr(blocks, name), getattr(whole, name))
