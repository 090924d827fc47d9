"""Closed-loop treadmill simulation: the person, the exoskeleton, a controller.

One run: the subject walks the reference gait of a speed protocol (`exosim.gait.reference_gait`,
sampled at the control rate) on the driven belt, in one of three conditions: `no-exo` (the model
without the exo), `assist-off` (exo worn, zero command: its mass, rotor inertia, damping and
friction act) or `assist-on` (a controller found by name, `exosim.control.make_controller`).

The human model (a tracking controller, not a neuromuscular one):
- Every hinge joint j is driven by one MuJoCo actuator whose torque is feed-forward plus PD,
  tau_j = tau_ff,j + kp_j (q_ref,j - q_j) + kv_j (qd_ref,j - qd_j). The feed-forward is the
  inverse-dynamics moment of the reference motion (`exosim.dynamics.inverse_dynamics` on the model
  actually simulated: with the exo's masses, rotor inertia and damping when it is worn). The
  actuator is an integrator (act' = ctrl) with force kp act - kp q - kv qd, and each control tick
  sets ctrl so that act ramps linearly to tau_ff / kp + q_ref + kv / kp qd_ref at the tick's end:
  the PD runs at every physics step inside MuJoCo and its targets are the reference linearly
  interpolated between control samples. Stiffness is per kg of body mass (`_STIFFNESS`), damping
  kv = kp * `_DAMPING_TIME_S`.
- Adaptation: the hip flexion feed-forward is the ID moment minus `adaptation` times the torque the
  exo applies, so with full adaptation the kinematics stay on reference while the person's effort
  changes by what the exo gives. Limits: the person never changes the motion (no kinematic
  adaptation, no reflexes, no learning time course), has no muscles (effort is joint mechanical
  work, `exosim.metabolics`) and exactly cancels the exo torque as it is applied, with no delay;
  assistance that is badly timed costs the person work rather than changing their gait.
- Pelvis support: six Cartesian PD actuators (site transmission on `pelvis_origin` relative to a
  world site: x, y, z position and the rotation vector, world frame), built like the joints',
  hold the pelvis near its reference where contact and joint torques do not. Their forces are the
  outside help the simulation needs, reported as `support_force_rms_bw`; the springs are soft (a
  1 Hz natural frequency of the whole body, critically damped: a stiffer support holds the
  reference harder but then carries more of the errors) and replace the balance control that the
  tracking model lacks (it controls joint angles, not where the body is over its feet).
- Ground contact is MuJoCo's own: the feet's spheres on the belt, with the humanoid's contact
  parameters untouched (`solref` 10 ms time constant: a few mm of penetration under body weight,
  as the reference gait assumes; friction 1). The belt's velocity servo follows the protocol.
- Where the reference is not a gait the feet can do, the model shows it: in start-stop ramps the
  reference below its slowest synthesised cycle is a kinematic blend toward standing
  (`exosim.gait.GaitFamily`), the stance feet cannot follow it on the belt, and tracking errors
  (about 4° RMS) and support (about 0.3 BW RMS) grow over the ramps; the final stand keeps the
  feet where the last steps put them, a few degrees off the reference pose.

The exo motors: an integrator actuator per hip (force = act, actrange = ±peak torque); each tick
its ctrl is the slope that takes the torque from its value to the command clipped to ±peak, at most
`torque_rate_limit_nm_per_s`: the applied torque ramps linearly within the tick, rate limited.
Rotor inertia (armature), damping and Coulomb friction (frictionloss) act on the hip flexion
joints whether or not the motors push. Encoders (`exosim.sensors.Encoder`) are read at each tick
with the resolution, noise and delay of `ExoSpec`; the oracle's privileged sample carries the true
total hip flexion moment at that time (ID of the reference, Nm per kg of the subject's mass).

Timing: physics at `physics_rate_hz`, `mj_step(nstep=...)` between control ticks (one step, to
log the tick's start, then the rest): no Python loop per physics step. Row i of a `SimResult`
holds the state at t_i = i / control_rate_hz, the encoder sample read then, the command computed
from it, and the actuator and contact forces of the first physics step of tick i. The loop costs
about 15 µs per tick on top of the physics (assist-off against raw `mj_step` of the same ticks, as
`bench/closed_loop.py` replays them): logs preallocated and written a row at a time from views of
`MjData` bound once, encoder noise drawn in blocks (`exosim.sensors`), the failure check on
floats, the true hip moment handed to the controller as a read-only row rather than a copy, and no
`Tick` built unless asked for (`Simulation.step`; `simulate` runs on `advance`).

Failure: NaN, MuJoCo warnings (`data.warning`), a pelvis more than `_FALL_M` from its
reference or a person held up by the support (a fall: `_HELD_UP_BW`) stop the run; the result has
status "failed" and the reason. Metrics (`METRIC_KEYS`,
units in the names, per kg = per kg of the subject's mass, BW = the subject's weight) leave out
the first `settle_s`; a failed run's metrics are all NaN.
"""

from __future__ import annotations

import inspect
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol, runtime_checkable

import mujoco
import numpy as np

from exosim.control import (
    Controller,
    EncoderSample,
    available_controllers,
    controller_factory,
    make_controller,
)
from exosim.exo import ExoSpec
from exosim.gait import GaitFamily, family_speeds, reference_gait
from exosim.metabolics import metabolic_proxies
from exosim.model import HINGE_JOINTS, SIDES, build
from exosim.strides import stride_windows
from exosim.subject import DEFAULT_SUBJECT, Subject
from exosim.tables import PROXY_JOINTS
from exosim.trajectory import INDEX, PELVIS_ROTATION, Trajectory, pelvis_matrix

CONDITIONS = ("no-exo", "assist-off", "assist-on")
PHYSICS_RATE_RANGE_HZ = (500.0, 20000.0)
CONTROL_RATE_RANGE_HZ = (50.0, 1000.0)
G = 9.81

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
_FALL_M = 0.3
"""A pelvis this far from its reference, m, fails the run."""
_HELD_UP_BW = 0.25
_HELD_UP_S = 1.0
"""A vertical support force averaging more than `_HELD_UP_BW` body weights over `_HELD_UP_S`
fails the run: the person no longer walks but is held up (walking needs a few per cent)."""
_WARNINGS = tuple(name.removeprefix("mjWARN_") for name in sorted(
    (n for n in dir(mujoco.mjtWarning) if n.startswith("mjWARN_")),
    key=lambda n: int(getattr(mujoco.mjtWarning, n))))
"""MuJoCo's warnings, in the order of `MjData.warning`."""
_SUPPORT_SITE = "pelvis_origin"
_SUPPORT_FRAME = "support_origin"
_SUPPORT_AXES = ("x", "y", "z", "rx", "ry", "rz")
_PROXY_GROUPS = ("hip", "knee", "ankle", "total")
_PROXY_FIELDS = ("positive_work_j_per_kg_per_stride", "negative_work_j_per_kg_per_stride",
                 "margaria_j_per_kg_per_stride", "positive_power_w_per_kg",
                 "negative_power_w_per_kg", "margaria_w_per_kg", "torque_squared_n2m2_per_kg2")

METRIC_KEYS = (
    "metabolic_proxy_w_per_kg",
    *(f"{group}_{name}" for group in _PROXY_GROUPS for name in _PROXY_FIELDS),
    "n_strides", "tracking_rms_deg", "hip_tracking_rms_deg",
    "support_force_rms_bw", "support_force_mean_z_bw", "support_moment_rms_nm_per_kg",
    "exo_command_rms_nm", "exo_torque_rms_nm", "exo_torque_peak_nm",
    "peak_assist_stance_nm", "peak_assist_swing_nm",
    "exo_positive_work_j_per_stride", "exo_negative_work_j_per_stride",
    "exo_positive_power_w", "exo_net_power_w", "moment_rmse_nm_per_kg",
)
"""Keys of `SimResult.metrics`. Proxies (`exosim.metabolics`) are the person's, over the sagittal
hips, knees and ankles, per joint (both legs summed) and in total; exo work and power are both
motors together; stance and swing peaks are means over strides and legs of the largest |torque|."""


@dataclass(frozen=True)
class SimConfig:
    """One closed-loop run.

    Attributes:
        subject: the person (its seed also picks the gait style).
        protocol: "constant", "study" or "start-stop" (`exosim.protocols.make_protocol`).
        speed_m_s: belt speed of "constant" and the held speed of "start-stop", m/s.
        seconds: duration of "constant" (and the hold of "start-stop"), s.
        condition: "no-exo", "assist-off" (exo worn, zero command) or "assist-on".
        controller: registered controller name (`exosim.control.make_controller`) for assist-on.
        controller_params: keyword parameters of the controller, as (name, value) pairs.
        exo: the device worn in assist-off and assist-on.
        physics_rate_hz: MuJoCo step rate, Hz, in [500, 20000], a multiple of the control rate.
        control_rate_hz: encoder sampling and torque command rate, Hz, in [50, 1000].
        adaptation: share of the exo torque the person takes off their own hip torque, in [0, 1]
            (1: full adaptation, the kinematics stay on reference while the effort changes).
        settle_s: initial time left out of the metrics, s.
        seed: seeds encoder noise and every other random choice of the run.
        stiffness_scale: multiplies the person's PD gains (1: the model's), > 0.
    """

    subject: Subject = DEFAULT_SUBJECT
    protocol: str = "constant"
    speed_m_s: float = 1.25
    seconds: float = 20.0
    condition: str = "assist-on"
    controller: str = "gmf"
    controller_params: tuple[tuple[str, Any], ...] = ()
    exo: ExoSpec = field(default_factory=ExoSpec)
    physics_rate_hz: float = 1000.0
    control_rate_hz: float = 100.0
    adaptation: float = 1.0
    settle_s: float = 2.0
    seed: int = 0
    stiffness_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.condition not in CONDITIONS:
            raise ValueError(f"SimConfig.condition = {self.condition!r}; allowed: {CONDITIONS}")
        if self.condition == "assist-on" and self.controller not in available_controllers():
            raise ValueError(f"SimConfig.controller = {self.controller!r} is not registered; "
                             f"available: {available_controllers()}")
        _check_range("physics_rate_hz", self.physics_rate_hz, PHYSICS_RATE_RANGE_HZ, "Hz")
        _check_range("control_rate_hz", self.control_rate_hz, CONTROL_RATE_RANGE_HZ, "Hz")
        ratio = self.physics_rate_hz / self.control_rate_hz
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"SimConfig.physics_rate_hz = {self.physics_rate_hz!r} Hz must be a "
                             f"whole multiple of control_rate_hz = {self.control_rate_hz!r} Hz")
        _check_range("adaptation", self.adaptation, (0.0, 1.0), "")
        _check_range("seconds", self.seconds, (0.0, math.inf), "s")
        _check_range("settle_s", self.settle_s, (0.0, math.inf), "s")
        _check_range("stiffness_scale", self.stiffness_scale, (0.0, math.inf), "")
        if self.stiffness_scale == 0:
            raise ValueError("SimConfig.stiffness_scale = 0 must be > 0")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"SimConfig.seed = {self.seed!r} must be an integer")

    @property
    def params(self) -> dict[str, Any]:
        """`controller_params` as a dict."""
        return dict(self.controller_params)

    @property
    def physics_steps_per_tick(self) -> int:
        """Physics steps in one control tick."""
        return round(self.physics_rate_hz / self.control_rate_hz)

    @property
    def wears_exo(self) -> bool:
        """True in assist-off and assist-on."""
        return self.condition != "no-exo"

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly copy (subject and exo as dicts, params as a dict)."""
        out = asdict(self)
        out["controller_params"] = self.params
        return out


def _check_range(name: str, value: float, allowed: tuple[float, float], unit: str) -> None:
    low, high = allowed
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not low <= value <= high:  # also rejects NaN
        raise ValueError(f"SimConfig.{name} = {value!r} {unit} must lie in [{low}, {high}] {unit}")


@dataclass(frozen=True)
class Tick:
    """What one control tick produced (the envs' per-step info).

    Attributes:
        time_s: time at the end of the tick, s.
        sample: the encoder sample the next command is computed from.
        exo_torque_nm: (2,) mean torque the exo applied over the tick (left, right), Nm.
        person_hip_power_w: (2,) hip power of the person at the tick's first physics step, W.
        person_positive_power_w: positive mechanical power of the person's sagittal hips, knees
            and ankles (the joints of `metabolic_proxy_w_per_kg`), at the
            tick's first physics step, W.
        support_force_n: (3,) pelvis support force at the tick's first physics step, world, N.
        unstable: True when the physics went bad (NaN, MuJoCo warnings); `reason` says why.
        reason: empty unless unstable.
    """

    time_s: float
    sample: EncoderSample
    exo_torque_nm: np.ndarray
    person_hip_power_w: np.ndarray
    person_positive_power_w: float
    support_force_n: np.ndarray
    unstable: bool = False
    reason: str = ""


@dataclass(frozen=True, eq=False)
class SimResult:
    """A finished run, sampled at the control rate (N ticks).

    Attributes:
        config: what was run.
        status: "ok" or "failed".
        error: why it failed ("" when ok).
        time_s: (N,) s.
        qpos: (N, nq) MuJoCo positions of the run's model (for recordings).
        joint_names: the person's hinge joints, columns of the joint arrays.
        joint_angle_rad, joint_angle_ref_rad: (N, J) simulated and reference angles, rad.
        joint_velocity_rad_s: (N, J) simulated joint angular velocities, rad/s.
        person_torque_nm: (N, J) the person's joint torques (feed-forward + PD), Nm.
        exo_command_nm, exo_torque_nm: (N, 2) commanded and applied exo torque (left, right), Nm.
        encoder_rad: (N, 2) encoder readings, rad (NaN where dropped).
        hip_moment_true_nm_per_kg: (N, 2) total hip flexion moment the motion needs, Nm/kg.
        hip_moment_est_nm_per_kg: (N, 2) the controller's estimate, or None.
        grf_n: (N, 2, 3) contact force on each foot, world frame, N.
        support_force_n, support_moment_nm: (N, 3) pelvis support, world frame, N and Nm.
        phase: (N, 2) reference gait phase, cycles; stance: (N, 2) reference stance.
        belt_speed_m_s: (N,) m/s.
        metrics: the per-run results, `METRIC_KEYS` (NaN where undefined).
        wall_s: wall-clock time of the run, s (not part of the results' equality).
    """

    config: SimConfig
    status: str
    error: str
    time_s: np.ndarray
    qpos: np.ndarray
    joint_names: tuple[str, ...]
    joint_angle_rad: np.ndarray
    joint_angle_ref_rad: np.ndarray
    joint_velocity_rad_s: np.ndarray
    person_torque_nm: np.ndarray
    exo_command_nm: np.ndarray
    exo_torque_nm: np.ndarray
    encoder_rad: np.ndarray
    hip_moment_true_nm_per_kg: np.ndarray
    hip_moment_est_nm_per_kg: np.ndarray | None
    grf_n: np.ndarray
    support_force_n: np.ndarray
    support_moment_nm: np.ndarray
    phase: np.ndarray
    stance: np.ndarray
    belt_speed_m_s: np.ndarray
    metrics: dict[str, float]
    wall_s: float = 0.0

    def summary(self) -> dict[str, Any]:
        """JSON-ready: config, status, error, metrics (NaN as None) and wall time."""
        return {"config": self.config.to_dict(), "status": self.status, "error": self.error,
                "metrics": {k: (v if math.isfinite(v) else None) for k, v in self.metrics.items()},
                "simulated_s": float(len(self.time_s) / self.config.control_rate_hz),
                "wall_s": self.wall_s}

    def columns(self) -> dict[str, np.ndarray]:
        """The time series as named CSV columns, units in the names."""
        out = {"time_s": self.time_s, "belt_speed_m_s": self.belt_speed_m_s}
        for j, name in enumerate(self.joint_names):
            out[f"{name}_rad"] = self.joint_angle_rad[:, j]
            out[f"{name}_ref_rad"] = self.joint_angle_ref_rad[:, j]
            out[f"{name}_person_torque_nm"] = self.person_torque_nm[:, j]
        for k, side in enumerate(SIDES):
            out[f"gait_phase_{side}"] = self.phase[:, k]
            out[f"stance_{side}"] = self.stance[:, k].astype(float)
            out[f"exo_command_{side}_nm"] = self.exo_command_nm[:, k]
            out[f"exo_torque_{side}_nm"] = self.exo_torque_nm[:, k]
            out[f"encoder_{side}_rad"] = self.encoder_rad[:, k]
            out[f"hip_moment_true_{side}_nm_per_kg"] = self.hip_moment_true_nm_per_kg[:, k]
            if self.hip_moment_est_nm_per_kg is not None:
                out[f"hip_moment_est_{side}_nm_per_kg"] = self.hip_moment_est_nm_per_kg[:, k]
            for a, axis in enumerate("xyz"):
                out[f"grf_{axis}_{side}_n"] = self.grf_n[:, k, a]
        for a, axis in enumerate("xyz"):
            out[f"support_force_{axis}_n"] = self.support_force_n[:, a]
            out[f"support_moment_{axis}_nm"] = self.support_moment_nm[:, a]
        return out


@runtime_checkable
class MomentEstimator(Protocol):
    """A controller that exposes its last hip moment estimate (left, right), Nm/kg."""

    last_estimate_nm_per_kg: np.ndarray | None


def _rotation_vectors(quaternions: np.ndarray) -> np.ndarray:
    """(T, 3) axis × angle, rad, of unit quaternions (T, 4) (w, x, y, z)."""
    q = quaternions * np.where(quaternions[:, :1] < 0, -1.0, 1.0)
    sine = np.linalg.norm(q[:, 1:], axis=1)
    angle = 2 * np.arctan2(sine, q[:, 0])
    scale = np.where(sine > 1e-12, angle / np.maximum(sine, 1e-12), 2.0)
    return q[:, 1:] * scale[:, None]


def _gains(subject: Subject, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """The person's PD stiffness (J,) Nm/rad and damping (J,) Nm·s/rad, HINGE_JOINTS order."""
    kinds = [next(kind for kind in _STIFFNESS if name.startswith(kind)) for name in HINGE_JOINTS]
    kp = np.array([_STIFFNESS[kind] for kind in kinds]) * subject.mass_kg * scale
    return kp, kp * _DAMPING_TIME_S


def _support_gains(subject: Subject) -> tuple[np.ndarray, np.ndarray]:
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


def _pair_slice(indices: list[int] | np.ndarray) -> slice:
    """Two increasing indices (left, right) as a strided slice: a view, cheaper than fancy
    indexing in the loop."""
    first, second = (int(k) for k in indices)
    assert first < second
    return slice(first, second + 1, second - first)


def _simulation_model(config: SimConfig) -> tuple[mujoco.MjModel, np.ndarray, np.ndarray]:
    """The treadmill model of the run with the person's, the support's and the exo's ramped
    actuators and the foot contact sensors; also the person's (kp, kv) per hinge."""
    built = build(config.subject, exo=config.exo if config.wears_exo else None, scene="treadmill")
    spec = built.spec
    spec.option.timestep = 1.0 / config.physics_rate_hz
    kp, kv = _gains(config.subject, config.stiffness_scale)
    for j, joint in enumerate(HINGE_JOINTS):
        actuator = _ramped_actuator(spec, f"person_{joint}", kp[j], kv[j])
        actuator.trntype = mujoco.mjtTrn.mjTRN_JOINT
        actuator.target = joint
    spec.worldbody.add_site(name=_SUPPORT_FRAME)
    support_kp, support_kv = _support_gains(config.subject)
    for a, axis in enumerate(_SUPPORT_AXES):
        actuator = _ramped_actuator(spec, f"support_{axis}", support_kp[a], support_kv[a])
        actuator.trntype = mujoco.mjtTrn.mjTRN_SITE
        actuator.target = _SUPPORT_SITE
        actuator.refsite = _SUPPORT_FRAME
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
                        intprm=[2, 3, 1])  # data "force", reduce "netforce", num 1
    return spec.compile(), kp, kv


class Simulation:
    """A run advanced one control tick at a time (the envs drive it with their actions).

    `reset()` returns the first encoder sample; `step(command_nm)` applies a (2,) exo torque
    command (Nm, then torque and rate limited by the motor) for one control period and returns
    the `Tick`; `advance(command_nm)` is the same tick without the `Tick` (it returns the next
    encoder sample: `simulate` runs on it); `result()` gathers everything so far into a
    `SimResult`. Building one synthesises
    the reference gait (about 1 s per speed; `family`, the subject's cycles from
    `exosim.gait.gait_family` at the protocol's `family_speeds`, skips that) and its inverse
    dynamics.

    Attributes:
        config: the run.
        model, data: the MuJoCo model and data simulated.
        trajectory: the reference gait at the control rate; `moments`: its inverse dynamics.
    """

    def __init__(self, config: SimConfig, family: GaitFamily | None = None) -> None:
        from exosim.dynamics import inverse_dynamics
        from exosim.protocols import make_protocol

        self.config = config
        protocol = make_protocol(config.protocol, speed_m_s=config.speed_m_s,
                                 duration_s=config.seconds) if config.protocol != "study" \
            else make_protocol("study")
        if config.settle_s >= protocol.duration_s:
            raise ValueError(f"SimConfig.settle_s = {config.settle_s!r} s must be shorter than "
                             f"the protocol ({protocol.duration_s:g} s)")
        if family is not None and tuple(family.speeds_m_s) != family_speeds(protocol):
            raise ValueError(f"family has cycles at {tuple(family.speeds_m_s)} m/s; the protocol "
                             f"needs {family_speeds(protocol)} m/s")
        self.trajectory = reference_gait(config.subject, protocol, rate_hz=config.control_rate_hz,
                                         family=family)
        exo = config.exo if config.wears_exo else None
        self.moments = inverse_dynamics(build(config.subject, exo=exo, scene="none"),
                                        self.trajectory)
        self.model, kp, kv = _simulation_model(config)
        self.data = mujoco.MjData(self.model)
        self._substeps = config.physics_steps_per_tick
        self._dt = 1.0 / config.control_rate_hz
        self._ticks = len(self.trajectory) - 1
        self._wears_exo = config.wears_exo
        self._encoder = None
        self._prepare_targets(kp, kv)
        self._bind_views()

    # --- set-up -------------------------------------------------------------------------------
    def _prepare_targets(self, kp: np.ndarray, kv: np.ndarray) -> None:
        """Per-sample act targets of every ramped actuator, indices, the initial state."""
        model, traj, config = self.model, self.trajectory, self.config
        mass = config.subject.mass_kg
        qpos, qvel, _ = traj.mujoco_state(model)
        belt = model.joint("belt")
        qvel[:, belt.dofadr[0]] = -traj.belt_speed_m_s
        self._qpos0, self._qvel0 = qpos[0], qvel[0]
        self._hinge_qpos = np.array([model.joint(j).qposadr[0] for j in HINGE_JOINTS])
        self._hinge_dof = np.array([model.joint(j).dofadr[0] for j in HINGE_JOINTS])
        hips = [HINGE_JOINTS.index(f"hip_flexion_{s}") for s in SIDES]
        self._hip_qpos = _pair_slice(self._hinge_qpos[hips])
        self._hip_columns = np.array(hips)
        self._proxy_columns = np.array([HINGE_JOINTS.index(j) for j in PROXY_JOINTS])
        assert self.moments.joint_names == HINGE_JOINTS
        self._true_hip = self.moments.moment_nm[:, hips] / mass  # (T, 2) Nm/kg
        self._true_hip.setflags(write=False)  # its rows go to the controllers uncopied

        def act_of(name: str) -> int:
            return int(model.actuator_actadr[model.actuator(name).id])

        person = [model.actuator(f"person_{j}").id for j in HINGE_JOINTS]
        support = [model.actuator(f"support_{a}").id for a in _SUPPORT_AXES]
        self._person_actuators = np.array(person)
        self._support_actuators = np.array(support)
        self._belt_actuator = model.actuator("belt").id
        targets = np.zeros((len(traj), model.na))
        person_act = [act_of(f"person_{j}") for j in HINGE_JOINTS]
        targets[:, person_act] = (self.moments.moment_nm / kp + qpos[:, self._hinge_qpos]
                                  + kv / kp * qvel[:, self._hinge_dof])
        root = model.joint("root")
        position = qpos[:, root.qposadr[0]:root.qposadr[0] + 3]
        velocity = qvel[:, root.dofadr[0]:root.dofadr[0] + 3]
        rotation = _rotation_vectors(qpos[:, root.qposadr[0] + 3:root.qposadr[0] + 7])
        tilt_obliquity_rotation = traj.q[:, [INDEX[name] for name in PELVIS_ROTATION]]
        world_omega = np.einsum("tij,tj->ti", pelvis_matrix(*tilt_obliquity_rotation.T),
                                qvel[:, root.dofadr[0] + 3:root.dofadr[0] + 6])
        support_kp, support_kv = _support_gains(config.subject)
        support_act = [act_of(f"support_{a}") for a in _SUPPORT_AXES]
        targets[:, support_act] = (np.hstack([position, rotation])
                                   + support_kv / support_kp * np.hstack([velocity, world_omega]))
        self._pelvis_ref = position
        self._pelvis_qpos = slice(root.qposadr[0], root.qposadr[0] + 3)
        self._support_z = model.actuator("support_z").id
        self._held_up_limit_n = _HELD_UP_BW * mass * G
        self._targets = targets
        # Every actuator but the belt's is ramped, in the order of their act: one slice of ctrl.
        ramped = np.flatnonzero(model.actuator_actadr >= 0)
        assert np.array_equal(ramped, np.arange(ramped[0], model.nu))
        assert np.array_equal(model.actuator_actadr[ramped], np.arange(model.na))
        self._ramp_ctrl = slice(int(ramped[0]), model.nu)
        if config.wears_exo:
            self._exo_act = _pair_slice([act_of(f"exo_hip_flexion_{s}") for s in SIDES])
        self._hip_act = _pair_slice(np.array(person_act)[hips])
        self._adaptation_per_kp = config.adaptation / kp[hips]
        self._exo_peak_nm = config.exo.peak_torque_nm
        self._exo_step_nm = config.exo.torque_rate_limit_nm_per_s / config.control_rate_hz
        self._belt_ctrl = -0.5 * (traj.belt_speed_m_s[:-1] + traj.belt_speed_m_s[1:])
        self._grf_adr = [model.sensor_adr[model.sensor(f"grf_{s}").id] for s in SIDES]

    def __setstate__(self, state: dict[str, Any]) -> None:
        """A copy (`copy.deepcopy`, pickle) binds its views to its own `data`."""
        self.__dict__.update(state)
        self._bind_views()

    def _bind_views(self) -> None:
        """Views of `data`'s arrays that the loop reads and writes (MjData never moves them), and
        the buffer of one tick's act targets."""
        data = self.data
        self._qpos, self._qvel, self._act = data.qpos, data.qvel, data.act
        self._actuator_force, self._sensordata = data.actuator_force, data.sensordata
        self._ctrl, self._ramped_ctrl = data.ctrl, data.ctrl[self._ramp_ctrl]
        self._pelvis = data.qpos[self._pelvis_qpos]
        self._warnings = data.warning.number
        self._target = np.empty(self.model.na)

    # --- the loop -----------------------------------------------------------------------------
    def reset(self) -> EncoderSample:
        """Back to t = 0 on the reference; returns the first encoder sample."""
        from exosim.sensors import Encoder

        model, data = self.model, self.data
        mujoco.mj_resetData(model, data)
        data.qpos[:] = self._qpos0
        data.qvel[:] = self._qvel0
        data.act[:] = self._targets[0]
        mujoco.mj_forward(model, data)
        n = self._ticks
        self._tick = 0
        self._failure = ""
        self._applied = np.zeros(2)
        self._encoder = Encoder(self.config.exo, np.random.default_rng(self.config.seed))
        self._log_qpos = np.zeros((n, model.nq))
        self._log_qvel = np.zeros((n, model.nv))
        self._log_force = np.zeros((n, model.nu))
        self._log_sensor = np.zeros((n, model.nsensordata))
        self._log_command = np.zeros((n, 2))
        self._log_applied = np.zeros((n, 2))
        self._log_encoder = np.zeros((n, 2))
        self._log_estimate = np.full((n, 2), np.nan)
        self._estimated = False
        self._held_up = [0.0] * max(1, round(_HELD_UP_S * self.config.control_rate_hz))
        self._held_up_sum = 0.0
        self._start_wall = time.perf_counter()
        self._sample = self._read_encoder(0)
        return self._sample

    def _read_encoder(self, i: int) -> EncoderSample:
        time_s = i / self.config.control_rate_hz
        reading = self._encoder.read(time_s, self._qpos[self._hip_qpos])
        return EncoderSample(time_s, reading, self._true_hip[i])

    @property
    def done(self) -> bool:
        """True once the protocol's end is reached (or the run failed)."""
        return self._tick >= self._ticks or bool(self._failure)

    def step(self, command_nm: np.ndarray, estimate_nm_per_kg: np.ndarray | None = None,
             ) -> Tick:
        """One control tick with the exo command (left, right), Nm; `estimate_nm_per_kg`, the
        controller's hip moment estimate for this tick's sample, is logged when given."""
        self.advance(command_nm, estimate_nm_per_kg)
        i = self._tick - 1
        torque = self._log_force[i, self._person_actuators]
        power = torque * self._log_qvel[i, self._hinge_dof]
        return Tick(time_s=self._tick / self.config.control_rate_hz, sample=self._sample,
                    exo_torque_nm=0.5 * (self._log_applied[i] + self._applied),
                    person_hip_power_w=power[self._hip_columns],
                    person_positive_power_w=float(np.maximum(power[self._proxy_columns],
                                                             0.0).sum()),
                    support_force_n=self._log_force[i, self._support_actuators[:3]],
                    unstable=bool(self._failure), reason=self._failure)

    def advance(self, command_nm: np.ndarray, estimate_nm_per_kg: np.ndarray | None = None,
                ) -> EncoderSample:
        """`step` without building its `Tick` (what `simulate` runs on): returns the encoder
        sample the next command is computed from (the last one again once the run failed)."""
        if self._encoder is None:
            raise RuntimeError("call reset() before step() or advance()")
        if self.done:
            raise RuntimeError("the run is over (done); call reset() to start again")
        command = np.asarray(command_nm, dtype=float)
        if command.shape != (2,) or not all(map(math.isfinite, command.tolist())):
            raise ValueError(f"command_nm = {command_nm!r} must be 2 finite torques (left, "
                             "right), Nm")
        i, previous, target = self._tick, self._applied, self._target
        target[:] = self._targets[i + 1]
        if self._wears_exo:
            applied = self._motor_torque(command)
            target[self._exo_act] = applied
            target[self._hip_act] -= self._adaptation_per_kp * applied
            self._log_command[i] = command
            self._applied = applied
        np.subtract(target, self._act, out=self._ramped_ctrl)
        self._ramped_ctrl *= self.config.control_rate_hz
        self._ctrl[self._belt_actuator] = self._belt_ctrl[i]
        self._log_qpos[i] = self._qpos
        self._log_qvel[i] = self._qvel
        self._log_applied[i] = previous
        self._log_encoder[i] = self._sample.hip_angle_rad
        if estimate_nm_per_kg is not None:
            self._log_estimate[i] = estimate_nm_per_kg
            self._estimated = True
        mujoco.mj_step(self.model, self.data)
        self._log_force[i] = self._actuator_force
        self._log_sensor[i] = self._sensordata
        if self._substeps > 1:
            mujoco.mj_step(self.model, self.data, self._substeps - 1)
        self._tick = i + 1
        self._failure = self._check(i + 1)
        if not self._failure:
            self._sample = self._read_encoder(i + 1)
        return self._sample

    def _motor_torque(self, command_nm: np.ndarray) -> np.ndarray:
        """Exo torque (2,) at the end of this tick, Nm: the command clipped to the peak torque,
        approached at most at the rate limit."""
        peak, step = self._exo_peak_nm, self._exo_step_nm
        change = np.minimum(np.maximum(command_nm, -peak), peak) - self._applied
        return self._applied + np.minimum(np.maximum(change, -step), step)

    def _check(self, i: int) -> str:
        """Why the state at the start of tick i is bad, or "". MuJoCo itself checks every
        physics step for NaN and huge positions, velocities and accelerations (a warning, then
        it resets the state), so a warning count and the pelvis drift catch every failure."""
        if np.count_nonzero(self._warnings):
            names = [name for name, count in zip(_WARNINGS, self._warnings, strict=True) if count]
            return f"MuJoCo warning(s) {', '.join(names)} before t = {i * self._dt:.3f} s"
        x, y, z = (self._pelvis - self._pelvis_ref[i]).tolist()
        if not (abs(x) <= _FALL_M and abs(y) <= _FALL_M and abs(z) <= _FALL_M):  # also NaN
            drift = np.abs([x, y, z]).max()
            return (f"the pelvis left its reference by {drift:.2f} m (> {_FALL_M} m) at "
                    f"t = {i * self._dt:.3f} s")
        window, slot = self._held_up, i % len(self._held_up)
        lift = float(self._log_force[i - 1, self._support_z])
        self._held_up_sum += lift - window[slot]
        window[slot] = lift
        if self._held_up_sum > self._held_up_limit_n * len(window):
            return (f"the support held the person up with more than {_HELD_UP_BW} body weights "
                    f"over {_HELD_UP_S:g} s before t = {i * self._dt:.3f} s (a fall)")
        return ""

    def result(self) -> SimResult:
        """Everything logged so far (the ticks stepped), with metrics."""
        n = self._tick
        traj, config = self.trajectory, self.config
        force = self._log_force[:n]
        sensor = self._log_sensor[:n]
        grf = np.stack([sensor[:, a:a + 3] for a in self._grf_adr], 1)
        support = force[:, self._support_actuators]
        exo_torque = self._log_applied[:n]
        result = SimResult(
            config=config, status="failed" if self._failure else "ok", error=self._failure,
            time_s=traj.time_s[:n].copy(), qpos=self._log_qpos[:n].copy(),
            joint_names=HINGE_JOINTS,
            joint_angle_rad=self._log_qpos[:n, self._hinge_qpos].copy(),
            joint_angle_ref_rad=traj.q[:n, [INDEX[name] for name in HINGE_JOINTS]],
            joint_velocity_rad_s=self._log_qvel[:n, self._hinge_dof].copy(),
            person_torque_nm=force[:, self._person_actuators].copy(),
            exo_command_nm=self._log_command[:n].copy(), exo_torque_nm=exo_torque.copy(),
            encoder_rad=self._log_encoder[:n].copy(),
            hip_moment_true_nm_per_kg=self._true_hip[:n].copy(),
            hip_moment_est_nm_per_kg=self._log_estimate[:n].copy() if self._estimated else None,
            grf_n=grf, support_force_n=support[:, :3].copy(),
            support_moment_nm=support[:, 3:].copy(),
            phase=traj.phase[:n].copy(), stance=traj.stance[:n].copy(),
            belt_speed_m_s=-self._log_qvel[:n, self.model.joint("belt").dofadr[0]],
            metrics={}, wall_s=time.perf_counter() - self._start_wall)
        measured = np.count_nonzero(result.time_s >= config.settle_s) >= 2
        metrics = _metrics(result, traj) if measured and not self._failure \
            else dict.fromkeys(METRIC_KEYS, math.nan)
        object.__setattr__(result, "metrics", metrics)
        return result


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else math.nan


def _peak_assist(torque: np.ndarray, stance: np.ndarray, heel_strikes: np.ndarray,
                 ) -> tuple[float, float]:
    """Mean over full strides of both legs of the largest |torque| (T, 2), Nm, in stance and in
    swing (`stance` and `heel_strikes` (T, 2) masks)."""
    peaks: dict[bool, list[float]] = {True: [], False: []}
    for k in range(2):
        for stride in stride_windows(heel_strikes[:, k]):
            magnitude, on = np.abs(torque[stride, k]), stance[stride, k]
            for phase in (True, False):
                if (on == phase).any():
                    peaks[phase].append(float(magnitude[on == phase].max()))
    return (float(np.mean(peaks[True])) if peaks[True] else math.nan,
            float(np.mean(peaks[False])) if peaks[False] else math.nan)


def _metrics(result: SimResult, trajectory: Trajectory) -> dict[str, float]:
    """`METRIC_KEYS` of a finished run, over t >= settle_s."""
    config = result.config
    mass = config.subject.mass_kg
    keep = result.time_s >= config.settle_s
    time_s = result.time_s[keep]
    heel_strikes = trajectory.heel_strikes()[:len(result.time_s)][keep]
    strikes_s = time_s[heel_strikes[:, 0]]
    columns = [result.joint_names.index(j) for j in PROXY_JOINTS]
    velocity = result.joint_velocity_rad_s[keep]
    proxies = metabolic_proxies(time_s, result.person_torque_nm[keep][:, columns],
                                velocity[:, columns], mass, strikes_s, PROXY_JOINTS)
    out: dict[str, float] = {"metabolic_proxy_w_per_kg": proxies.metabolic_proxy_w_per_kg}
    for group in _PROXY_GROUPS:
        members = np.array([group == "total" or j.startswith(group) for j in PROXY_JOINTS])
        for name in _PROXY_FIELDS:
            out[f"{group}_{name}"] = float(getattr(proxies, name)[members].sum())
    out["n_strides"] = float(proxies.n_strides)

    error_deg = np.degrees(result.joint_angle_rad[keep] - result.joint_angle_ref_rad[keep])
    hips = [result.joint_names.index(f"hip_flexion_{s}") for s in SIDES]
    out["tracking_rms_deg"] = _rms(error_deg)
    out["hip_tracking_rms_deg"] = _rms(error_deg[:, hips])
    weight = mass * G
    support = result.support_force_n[keep]
    out["support_force_rms_bw"] = _rms(np.linalg.norm(support, axis=1)) / weight
    out["support_force_mean_z_bw"] = float(support[:, 2].mean()) / weight
    out["support_moment_rms_nm_per_kg"] = _rms(
        np.linalg.norm(result.support_moment_nm[keep], axis=1)) / mass

    command, torque = result.exo_command_nm[keep], result.exo_torque_nm[keep]
    out["exo_command_rms_nm"] = _rms(command)
    out["exo_torque_rms_nm"] = _rms(torque)
    out["exo_torque_peak_nm"] = float(np.abs(torque).max())
    out["peak_assist_stance_nm"], out["peak_assist_swing_nm"] = _peak_assist(
        torque, trajectory.stance[:len(result.time_s)][keep], heel_strikes)
    exo = metabolic_proxies(time_s, torque, velocity[:, hips], 1.0, strikes_s)
    out["exo_positive_work_j_per_stride"] = float(exo.positive_work_j_per_kg_per_stride.sum())
    out["exo_negative_work_j_per_stride"] = float(exo.negative_work_j_per_kg_per_stride.sum())
    out["exo_positive_power_w"] = float(exo.positive_work_j.sum() / exo.duration_s)
    out["exo_net_power_w"] = float(exo.net_work_j.sum() / exo.duration_s)
    estimate = result.hip_moment_est_nm_per_kg
    if estimate is None:
        out["moment_rmse_nm_per_kg"] = math.nan
    else:
        error = (estimate - result.hip_moment_true_nm_per_kg)[keep]
        out["moment_rmse_nm_per_kg"] = _rms(error[np.isfinite(error)])
    assert tuple(out) == METRIC_KEYS
    return out


def build_controller(config: SimConfig) -> Controller | None:
    """The run's controller: `config.controller` with `config.params` in assist-on (and the run's
    `ExoSpec` when the controller takes `exo`), "zero" in assist-off, None without the exo.

    Raises:
        ValueError: an unknown controller, or parameters it refuses or does not take.
    """
    if not config.wears_exo:
        return None
    if config.condition == "assist-off":
        return make_controller("zero")
    params = config.params
    factory = controller_factory(config.controller)
    if "exo" in inspect.signature(factory).parameters:
        params.setdefault("exo", config.exo)
    try:
        return factory(**params)
    except TypeError as error:
        raise ValueError(f"controller {config.controller!r} does not take the parameters "
                         f"{sorted(config.params)}: {error}") from error


def simulate(config: SimConfig, controller: Controller | None = None,
             progress: bool = False, family: GaitFamily | None = None) -> SimResult:
    """Runs `config` to the end with `controller` (default: `build_controller(config)`); `family`
    as `Simulation`. A physics failure gives status "failed"; bad configuration raises
    ValueError."""
    from tqdm import tqdm

    if controller is None:
        controller = build_controller(config)
    simulation = Simulation(config, family)
    if controller is not None:
        controller.reset(config.subject, 1.0 / config.control_rate_hz)
    sample = simulation.reset()
    estimates = isinstance(controller, MomentEstimator)
    zero = np.zeros(2)
    with tqdm(total=len(simulation.trajectory) - 1, disable=not progress, unit="tick",
              desc=f"simulate {config.condition}") as bar:
        while not simulation.done:
            command = controller.step(sample) if controller is not None else zero
            estimate = controller.last_estimate_nm_per_kg if estimates else None
            sample = simulation.advance(command, estimate)
            bar.update()
    return simulation.result()
