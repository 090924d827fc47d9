"""Whole-body trajectories in named coordinates, and their mapping onto MuJoCo's qpos/qvel/qacc.

Coordinates: pelvis translation `pelvis_x, pelvis_y, pelvis_z` (m, treadmill frame: x forward, y
left, z up, belt surface at z = 0), pelvis orientation `pelvis_tilt, pelvis_obliquity,
pelvis_rotation` (rad; R = Rz(rotation) Rx(obliquity) Ry(tilt): tilt + anterior, obliquity + left
side up, rotation + turning left), then every hinge joint of the humanoid by its MJCF name (rad).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from exosim.model import HINGE_JOINTS
from exosim.subject import Subject

PELVIS_TRANSLATION = ("pelvis_x", "pelvis_y", "pelvis_z")
PELVIS_ROTATION = ("pelvis_tilt", "pelvis_obliquity", "pelvis_rotation")
COORDINATES = PELVIS_TRANSLATION + PELVIS_ROTATION + HINGE_JOINTS
INDEX = {name: i for i, name in enumerate(COORDINATES)}


def pelvis_matrix(tilt: np.ndarray, obliquity: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Pelvis-to-world rotation matrices Rz(rotation) Rx(obliquity) Ry(tilt), shape (..., 3, 3)."""
    return _matrix(*_cos_sin(tilt, obliquity, rotation))


def _cos_sin(*angles: np.ndarray) -> tuple[np.ndarray, ...]:
    """Cosine and sine of each angle (rad), in turn."""
    return tuple(f(angle) for angle in angles for f in (np.cos, np.sin))


def _matrix(cy: np.ndarray, sy: np.ndarray, cx: np.ndarray, sx: np.ndarray, cz: np.ndarray,
            sz: np.ndarray) -> np.ndarray:
    """`pelvis_matrix` from the cosines and sines of tilt (y), obliquity (x) and rotation (z)."""
    return np.stack([
        np.stack([cz * cy - sz * sx * sy, -sz * cx, cz * sy + sz * sx * cy], -1),
        np.stack([sz * cy + cz * sx * sy, cz * cx, sz * sy - cz * sx * cy], -1),
        np.stack([-cx * sy, sx, cx * cy], -1),
    ], -2)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """`np.cross` of (..., 3) vectors, with the same arithmetic but without its axis handling,
    which costs it twice as long on (T, 3) arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], -1)


def _pelvis_axes(cx: np.ndarray, sx: np.ndarray, cz: np.ndarray, sz: np.ndarray,
                 ) -> tuple[np.ndarray, ...]:
    """World directions of the three Euler axes: z, then x after Rz, then y after Rz Rx, from the
    cosines and sines of obliquity (x) and rotation (z)."""
    zeros, ones = np.zeros_like(cz), np.ones_like(cz)
    axis_z = np.stack([zeros, zeros, ones], -1)
    axis_x = np.stack([cz, sz, zeros], -1)
    axis_y = np.stack([-sz * cx, cz * cx, sx], -1)
    return axis_z, axis_x, axis_y


def pelvis_angular_motion(angles: np.ndarray, rates: np.ndarray, accelerations: np.ndarray,
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame angular velocity (rad/s) and acceleration (rad/s²) of the pelvis.

    Args: (T, 3) arrays of (tilt, obliquity, rotation), their rates and accelerations.
    Returns: (T, 3) angular velocity and (T, 3) angular acceleration in pelvis axes, as MuJoCo's
        free joint expects in qvel[3:6] and qacc[3:6].
    """
    cy, sy, cx, sx, cz, sz = _cos_sin(*angles.T)
    dtilt, dobl, drot = rates.T
    axis_z, axis_x, axis_y = _pelvis_axes(cx, sx, cz, sz)
    omega_zx = drot[:, None] * axis_z + dobl[:, None] * axis_x
    omega = omega_zx + dtilt[:, None] * axis_y
    # d/dt of each rotating axis is (angular velocity of its frame) × axis.
    alpha = (accelerations[:, 2:3] * axis_z + accelerations[:, 1:2] * axis_x
             + dobl[:, None] * cross(drot[:, None] * axis_z, axis_x)
             + accelerations[:, 0:1] * axis_y + dtilt[:, None] * cross(omega_zx, axis_y))
    world_to_body = np.swapaxes(_matrix(cy, sy, cx, sx, cz, sz), -1, -2)
    # d/dt (R^T w) = R^T dw/dt - omega_body × omega_body = R^T dw/dt.
    return (np.einsum("tij,tj->ti", world_to_body, omega),
            np.einsum("tij,tj->ti", world_to_body, alpha))


def pelvis_quaternion(tilt: np.ndarray, obliquity: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z), MuJoCo's order, of `pelvis_matrix`, shape (..., 4).

    The product qz(rotation) qx(obliquity) qy(tilt) of the three half-angle quaternions.
    """
    cz, sz = np.cos(rotation / 2), np.sin(rotation / 2)
    cx, sx = np.cos(obliquity / 2), np.sin(obliquity / 2)
    cy, sy = np.cos(tilt / 2), np.sin(tilt / 2)
    return np.stack([cz * cx * cy - sz * sx * sy, cz * sx * cy - sz * cx * sy,
                     cz * cx * sy + sz * sx * cy, sz * cx * cy + cz * sx * sy], -1)


def consecutive(indices: list[int]) -> slice | list[int]:
    """`indices` as a slice where they are consecutive, so that indexing with them gives a view
    rather than a copy; else as they are."""
    start = indices[0]
    if list(indices) == list(range(start, start + len(indices))):
        return slice(start, start + len(indices))
    return indices


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A whole-body motion sampled in time, with analytic derivatives.

    Attributes:
        time_s: (T,) sample times, s.
        q, qd, qdd: (T, len(COORDINATES)) coordinates (m, rad) and their first and second time
            derivatives (m/s, rad/s; m/s², rad/s²).
        belt_speed_m_s: (T,) belt speed, m/s (the belt moves backward, -x, at this speed).
        phase: (T, 2) gait phase of the left and right leg in cycles, 0 at each heel strike.
        stance: (T, 2) True where the left / right foot is on the belt.
        subject: the person.
        rate_hz: sampling rate, Hz.
        info: free-form provenance (protocol, speeds, style), JSON-serialisable.
    """

    time_s: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    belt_speed_m_s: np.ndarray
    phase: np.ndarray
    stance: np.ndarray
    subject: Subject
    rate_hz: float
    info: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.time_s)

    def coordinate(self, name: str, derivative: int = 0) -> np.ndarray:
        """One coordinate's (T,) values (0), velocities (1) or accelerations (2)."""
        return (self.q, self.qd, self.qdd)[derivative][:, INDEX[name]]

    def heel_strikes(self) -> np.ndarray:
        """(T, 2) True at the first sample of each stance (left, right)."""
        starts = self.stance & ~np.roll(self.stance, 1, axis=0)
        starts[0] = False
        return starts

    def toe_offs(self) -> np.ndarray:
        """(T, 2) True at the first sample of each swing (left, right)."""
        ends = ~self.stance & np.roll(self.stance, 1, axis=0)
        ends[0] = False
        return ends

    def mujoco_state(self, model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(qpos, qvel, qacc) of `model` (the humanoid's free joint and hinges) along the motion.

        Degrees of freedom of `model` that are not the person's (e.g. the treadmill belt) are 0.
        """
        n = len(self)
        qpos, qvel, qacc = np.zeros((n, model.nq)), np.zeros((n, model.nv)), np.zeros((n, model.nv))
        root = model.joint("root")
        p, v = root.qposadr[0], root.dofadr[0]
        rotation = [INDEX[name] for name in PELVIS_ROTATION]
        translation = [INDEX[name] for name in PELVIS_TRANSLATION]
        qpos[:, p:p + 3] = self.q[:, translation]
        qpos[:, p + 3:p + 7] = pelvis_quaternion(*self.q[:, rotation].T)
        omega, alpha = pelvis_angular_motion(self.q[:, rotation], self.qd[:, rotation],
                                             self.qdd[:, rotation])
        qvel[:, v:v + 3], qvel[:, v + 3:v + 6] = self.qd[:, translation], omega
        qacc[:, v:v + 3], qacc[:, v + 3:v + 6] = self.qdd[:, translation], alpha
        hinges = [model.joint(name) for name in HINGE_JOINTS]
        columns = consecutive([INDEX[name] for name in HINGE_JOINTS])
        addresses = consecutive([joint.qposadr[0] for joint in hinges])
        dofs = consecutive([joint.dofadr[0] for joint in hinges])
        qpos[:, addresses] = self.q[:, columns]
        qvel[:, dofs], qacc[:, dofs] = self.qd[:, columns], self.qdd[:, columns]
        return qpos, qvel, qacc
