"""The simulated plant: the subject's treadmill model with the person's, the pelvis support's and
the exo's actuators and the feet's force sensors added, and named accessors for its state.

The human model (a tracking controller, not a neuromuscular one):
- Every hinge joint j is driven by one MuJoCo actuator whose torque is feed-forward plus PD,
  tau_j = tau_ff,j + kp_j (q_ref,j - q_j) + kv_j (qd_ref,j - qd_j). The actuator is an integrator
  (act' = ctrl) with force kp act - kp q - kv qd, so that a control tick can ramp act linearly
  to tau_ff / kp + q_ref + kv / kp qd_ref: the PD runs at every physics step inside MuJoCo and
  its targets are the reference linearly interpolated between control samples. Stiffness is per
  kg of body mass (`_STIFFNESS`), damping kv = kp * `_DAMPING_TIME_S`.
- Pelvis support: six Cartesian PD actuators of the same kind (site transmission on
  `pelvis_origin` relative to a world site: x, y, z position and the rotation vector, world
  frame) hold the pelvis near its reference where contact and joint torques do not. The springs
  are soft (a 1 Hz natural frequency of the whole body, critically damped: a stiffer support
  holds the reference harder but then carries more of the errors) and replace the balance
  control that the tracking model lacks (it controls joint angles, not where the body is over
  its feet).
- The exo motors: an integrator actuator per hip (force = act, actrange = ±peak torque, ctrl the
  torque's rate, limited to ±`torque_rate_limit_nm_per_s`).
- Ground contact is MuJoCo's own: the feet's spheres on the belt, the humanoid's contact
  parameters untouched (`solref` 10 ms: a few mm of penetration under body weight, as the
  reference gait assumes; friction 1); a contact sensor per foot reads the net force on it.

Every actuator but the belt's velocity servo is ramped, in the order of their act, so that one
slice of `ctrl` sets them all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from exosim.model import HINGE_JOINTS, HIP_COLUMNS, SIDES, build
from exosim.sim.config import SimConfig
from exosim.subject import Subject

_STIFFNESS = {"lumbar": 10.0, "hip_flexion": 10.0, "hip_adduction": 10.0, "hip_rotation": 5.0,
              "knee_flexion": 10.0, "ankle_dorsiflexion": 10.0, "subtalar_inversion": 3.0}
"""The person's PD stiffness per joint kind, Nm/rad per kg of body mass."""
_DAMPING_TIME_S = 0.03
"""The person's PD damping over stiffness, s."""
_SUPPORT_FREQUENCY_HZ = 1.0
"""Natural frequency of the whole body on the pelvis support springs, Hz."""
_SUPPORT_RADIUS_M_PER_M = 0.6
"""Radius of gyration, per m of height, that sets the rotational support: that of the whole body
about the feet (its centre of mass is at 0.57 of height), so that the support can hold the body
upright against gravity (about m g h_com per rad), which the joint PD cannot."""
SUPPORT_SITE = "pelvis_origin"
SUPPORT_FRAME = "support_origin"
SUPPORT_AXES = ("x", "y", "z", "rx", "ry", "rz")
"""The support's actuators: force along x, y, z (N), then moment about x, y, z (Nm), world."""
_CONTACT_FORCE_DATA = 2
_CONTACT_NET_FORCE_REDUCE = 3
_CONTACT_NUM = 1
"""`mjSENS_CONTACT` intprm: report the force (data 2), summed as the net force (reduce 3), of one
slot: each foot sensor's 3 values are the net contact force on the foot, world frame, N."""


def person_gains(subject: Subject, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """The person's PD stiffness (J,) Nm/rad and damping (J,) Nm·s/rad, HINGE_JOINTS order."""
    kinds = [next(kind for kind in _STIFFNESS if name.startswith(kind)) for name in HINGE_JOINTS]
    kp = np.array([_STIFFNESS[kind] for kind in kinds]) * subject.mass_kg * scale
    return kp, kp * _DAMPING_TIME_S


def support_gains(subject: Subject) -> tuple[np.ndarray, np.ndarray]:
    """Stiffness (6,) N/m and N·m/rad, damping (6,) of the pelvis support (critically damped)."""
    omega = 2 * math.pi * _SUPPORT_FREQUENCY_HZ
    inertia = subject.mass_kg * (_SUPPORT_RADIUS_M_PER_M * subject.height_m) ** 2
    mass = np.array([subject.mass_kg] * 3 + [inertia] * 3)
    return mass * omega**2, mass * 2 * omega


def _ramped_actuator(spec: mujoco.MjSpec, name: str, kp: float, kv: float) -> mujoco.MjsActuator:
    """An integrator actuator (act' = ctrl) with force kp act - kp length - kv velocity."""
    actuator = spec.add_actuator(name=name)
    actuator.dyntype = mujoco.mjtDyn.mjDYN_INTEGRATOR
    actuator.gaintype = mujoco.mjtGain.mjGAIN_FIXED
    actuator.biastype = mujoco.mjtBias.mjBIAS_AFFINE
    actuator.gainprm = [kp] + [0.0] * 9
    actuator.biasprm = [0.0, -kp, -kv] + [0.0] * 7
    return actuator


def pair_slice(indices: list[int] | np.ndarray) -> slice:
    """Two increasing indices (left, right) as a strided slice: a view, cheaper than fancy
    indexing in the loop."""
    first, second = (int(k) for k in indices)
    assert first < second
    return slice(first, second + 1, second - first)


def _plant_spec(config: SimConfig, kp: np.ndarray, kv: np.ndarray) -> mujoco.MjSpec:
    """The run's treadmill model with every actuator and sensor of the plant, uncompiled."""
    spec = build(config.subject, exo=config.exo if config.wears_exo else None,
                 scene="treadmill").spec
    spec.option.timestep = 1.0 / config.physics_rate_hz
    for j, joint in enumerate(HINGE_JOINTS):
        actuator = _ramped_actuator(spec, f"person_{joint}", kp[j], kv[j])
        actuator.trntype = mujoco.mjtTrn.mjTRN_JOINT
        actuator.target = joint
    spec.worldbody.add_site(name=SUPPORT_FRAME)
    support_kp, support_kv = support_gains(config.subject)
    for a, axis in enumerate(SUPPORT_AXES):
        actuator = _ramped_actuator(spec, f"support_{axis}", support_kp[a], support_kv[a])
        actuator.trntype = mujoco.mjtTrn.mjTRN_SITE
        actuator.target = SUPPORT_SITE
        actuator.refsite = SUPPORT_FRAME
        actuator.gear = np.eye(6)[a]
    if config.wears_exo:
        peak, rate = config.exo.peak_torque_nm, config.exo.torque_rate_limit_nm_per_s
        for side in SIDES:
            motor = spec.actuator(f"exo_hip_flexion_{side}")
            motor.dyntype = mujoco.mjtDyn.mjDYN_INTEGRATOR
            motor.ctrlrange = [-rate, rate]
            motor.actrange = [-peak, peak]
            motor.actlimited = mujoco.mjtLimited.mjLIMITED_TRUE
    for side in SIDES:
        spec.add_sensor(name=f"grf_{side}", type=mujoco.mjtSensor.mjSENS_CONTACT,
                        objtype=mujoco.mjtObj.mjOBJ_GEOM, objname="belt",
                        reftype=mujoco.mjtObj.mjOBJ_XBODY, refname=f"foot_{side}",
                        intprm=[_CONTACT_FORCE_DATA, _CONTACT_NET_FORCE_REDUCE, _CONTACT_NUM])
    return spec


@dataclass(frozen=True, eq=False)
class Plant:
    """A run's compiled model and where its parts live in `qpos`, `qvel`, `act`, `ctrl`,
    `actuator_force` and `sensordata`.

    The accessors take one state row or a log of rows (the last axis is MuJoCo's), so the loop
    and its results read the same names.

    Attributes:
        model: the compiled treadmill model.
        kp, kv: (J,) the person's PD stiffness (Nm/rad) and damping (Nm·s/rad), HINGE_JOINTS.
        support_kp, support_kv: (6,) the support's, `SUPPORT_AXES` order.
        hinge_qpos, hinge_dof: (J,) qpos and dof addresses of HINGE_JOINTS.
        person_actuators, support_actuators: actuator ids, HINGE_JOINTS / SUPPORT_AXES order.
        person_act, support_act: their act addresses.
        belt_actuator: the belt's velocity servo; belt_dof its dof.
        exo_act: the exo motors' act (left, right), or None without the exo.
        ramped_ctrl: the slice of ctrl that drives every ramped actuator.
        grf_adr: sensordata address of each foot's contact force (left, right).
    """

    model: mujoco.MjModel
    kp: np.ndarray
    kv: np.ndarray
    support_kp: np.ndarray
    support_kv: np.ndarray
    hinge_qpos: np.ndarray
    hinge_dof: np.ndarray
    person_actuators: np.ndarray
    support_actuators: np.ndarray
    person_act: np.ndarray
    support_act: np.ndarray
    belt_actuator: int
    belt_dof: int
    exo_act: slice | None
    ramped_ctrl: slice
    grf_adr: tuple[int, int]
    root_qpos: int
    root_dof: int

    # --- addresses ----------------------------------------------------------------------------
    @property
    def hip_qpos(self) -> slice:
        """qpos of the hip flexion joints (left, right), a strided slice."""
        return pair_slice(self.hinge_qpos[list(HIP_COLUMNS)])

    @property
    def hip_act(self) -> slice:
        """act of the person's hip flexion actuators (left, right), a strided slice."""
        return pair_slice(self.person_act[list(HIP_COLUMNS)])

    @property
    def pelvis_position_qpos(self) -> slice:
        """qpos of the pelvis origin's world position, m."""
        return slice(self.root_qpos, self.root_qpos + 3)

    @property
    def support_z_actuator(self) -> int:
        """The support's vertical force actuator."""
        return int(self.support_actuators[SUPPORT_AXES.index("z")])

    # --- state, (..., nq) / (..., nv) / (..., nu) / (..., nsensordata) ------------------------
    def joint_angles(self, qpos: np.ndarray) -> np.ndarray:
        """(..., J) hinge angles, rad."""
        return qpos[..., self.hinge_qpos]

    def joint_velocities(self, qvel: np.ndarray) -> np.ndarray:
        """(..., J) hinge angular velocities, rad/s."""
        return qvel[..., self.hinge_dof]

    def pelvis_position(self, qpos: np.ndarray) -> np.ndarray:
        """(..., 3) pelvis origin, world, m."""
        return qpos[..., self.pelvis_position_qpos]

    def pelvis_quaternion(self, qpos: np.ndarray) -> np.ndarray:
        """(..., 4) pelvis orientation (w, x, y, z)."""
        return qpos[..., self.root_qpos + 3:self.root_qpos + 7]

    def pelvis_velocity(self, qvel: np.ndarray) -> np.ndarray:
        """(..., 3) pelvis origin's linear velocity, world, m/s."""
        return qvel[..., self.root_dof:self.root_dof + 3]

    def pelvis_angular_velocity(self, qvel: np.ndarray) -> np.ndarray:
        """(..., 3) pelvis angular velocity in the pelvis frame (MuJoCo's free joint), rad/s."""
        return qvel[..., self.root_dof + 3:self.root_dof + 6]

    def belt_speed(self, qvel: np.ndarray) -> np.ndarray:
        """(...) belt surface speed backwards, m/s (the belt joint moves at -speed)."""
        return -qvel[..., self.belt_dof]

    def person_torques(self, actuator_force: np.ndarray) -> np.ndarray:
        """(..., J) the person's joint torques (feed-forward + PD), Nm."""
        return actuator_force[..., self.person_actuators]

    def support_force(self, actuator_force: np.ndarray) -> np.ndarray:
        """(..., 3) the support's force on the pelvis, world, N."""
        return actuator_force[..., self.support_actuators[:3]]

    def support_moment(self, actuator_force: np.ndarray) -> np.ndarray:
        """(..., 3) the support's moment on the pelvis, world, Nm."""
        return actuator_force[..., self.support_actuators[3:]]

    def grf(self, sensordata: np.ndarray) -> np.ndarray:
        """(..., 2, 3) net contact force of the belt on each foot (left, right), world, N."""
        return np.stack([sensordata[..., a:a + 3] for a in self.grf_adr], -2)


def build_plant(config: SimConfig) -> Plant:
    """The plant of `config`: its subject on the treadmill, with the exo when it is worn."""
    kp, kv = person_gains(config.subject, config.stiffness_scale)
    model = _plant_spec(config, kp, kv).compile()

    def actuators(names: list[str]) -> np.ndarray:
        return np.array([model.actuator(name).id for name in names])

    person = actuators([f"person_{j}" for j in HINGE_JOINTS])
    support = actuators([f"support_{a}" for a in SUPPORT_AXES])
    ramped = np.flatnonzero(model.actuator_actadr >= 0)
    assert np.array_equal(ramped, np.arange(ramped[0], model.nu))
    assert np.array_equal(model.actuator_actadr[ramped], np.arange(model.na))
    exo_act = pair_slice(model.actuator_actadr[actuators([f"exo_hip_flexion_{s}" for s in SIDES])]
                         ) if config.wears_exo else None
    support_kp, support_kv = support_gains(config.subject)
    root = model.joint("root")
    return Plant(
        model=model, kp=kp, kv=kv, support_kp=support_kp, support_kv=support_kv,
        hinge_qpos=np.array([model.joint(j).qposadr[0] for j in HINGE_JOINTS]),
        hinge_dof=np.array([model.joint(j).dofadr[0] for j in HINGE_JOINTS]),
        person_actuators=person, support_actuators=support,
        person_act=model.actuator_actadr[person], support_act=model.actuator_actadr[support],
        belt_actuator=model.actuator("belt").id, belt_dof=int(model.joint("belt").dofadr[0]),
        exo_act=exo_act, ramped_ctrl=slice(int(ramped[0]), model.nu),
        grf_adr=tuple(int(model.sensor_adr[model.sensor(f"grf_{s}").id]) for s in SIDES),
        root_qpos=int(root.qposadr[0]), root_dof=int(root.dofadr[0]))
