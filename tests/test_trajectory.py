"""The pelvis orientation helpers against MuJoCo's own conversions."""

import mujoco
import numpy as np

from exosim.trajectory import consecutive, cross, pelvis_matrix, pelvis_quaternion


def test_pelvis_quaternion_is_the_pelvis_matrix():
    angles = np.random.default_rng(0).uniform(-np.pi, np.pi, (200, 3))  # tilt, obliquity, rotation
    quaternions = pelvis_quaternion(*angles.T)
    np.testing.assert_allclose(np.linalg.norm(quaternions, axis=1), 1.0, atol=1e-15)
    for quaternion, matrix in zip(quaternions, pelvis_matrix(*angles.T), strict=True):
        from_quaternion = np.empty(9)
        mujoco.mju_quat2Mat(from_quaternion, quaternion)
        np.testing.assert_allclose(from_quaternion, matrix.ravel(), atol=1e-14)


def test_pelvis_matrix_is_rz_rx_ry():
    tilt, obliquity, rotation = 0.3, -0.2, 0.5
    def axis_rotation(axis, angle):
        quaternion, matrix = np.empty(4), np.empty(9)
        mujoco.mju_axisAngle2Quat(quaternion, np.eye(3)[axis], angle)
        mujoco.mju_quat2Mat(matrix, quaternion)
        return matrix.reshape(3, 3)
    expected = axis_rotation(2, rotation) @ axis_rotation(0, obliquity) @ axis_rotation(1, tilt)
    np.testing.assert_allclose(pelvis_matrix(tilt, obliquity, rotation), expected, atol=1e-15)


def test_cross_is_np_cross_bit_for_bit():
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((50, 1, 3)), rng.standard_normal((50, 2, 3))
    np.testing.assert_array_equal(cross(a, b), np.cross(a, b))
    np.testing.assert_array_equal(cross(a[:, 0], b[:, 1]), np.cross(a[:, 0], b[:, 1]))


def test_consecutive_indices_become_a_slice():
    assert consecutive([3, 4, 5]) == slice(3, 6)
    assert consecutive([3, 5]) == [3, 5]
