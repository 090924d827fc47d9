"""The closed loop: the person walks the reference gait on the driven belt, the exo's controller
acts at each control tick (`Simulation`, `simulate`).

One run: the subject walks the reference gait of a speed protocol (`exosim.gait.reference_gait`,
sampled at the control rate) on the plant (`exosim.sim.plant`) in one of the conditions of
`exosim.sim.config`. The person's feed-forward is the inverse-dynamics moment of the reference
motion (`exosim.dynamics.inverse_dynamics` on the model actually simulated: with the exo's masses,
rotor inertia and damping when it is worn); each control tick sets the ramped actuators' ctrl so
that their act reaches the next sample's target at the tick's end. Three models are built per run
(the person for the gait, person + exo for the inverse dynamics, person + exo on the treadmill
with the plant's actuators), about 3-6 ms each, against 1-2 s for a run.

- Adaptation: the hip flexion feed-forward is the ID moment minus `adaptation` times the torque the
  exo applies, so with full adaptation the kinematics stay on reference while the person's effort
  changes by what the exo gives. Limits: the person never changes the motion (no kinematic
  adaptation, no reflexes, no learning time course), has no muscles (effort is joint mechanical
  work, `exosim.metabolics`) and exactly cancels the exo torque as it is applied, with no delay;
  assistance that is badly timed costs the person work rather than changing their gait.
- The support's forces are the outside help the simulation needs, reported as
  `support_force_rms_bw`.
- Where the reference is not a gait the feet can do, the model shows it: in start-stop ramps the
  reference below its slowest synthesised cycle is a kinematic blend toward standing
  (`exosim.gait.GaitFamily`), the stance feet cannot follow it on the belt, and tracking errors
  (about 4° RMS) and support (about 0.3 BW RMS) grow over the ramps; the final stand keeps the
  feet where the last steps put them, a few degrees off the reference pose.
- The exo motors: each tick the applied torque ramps linearly from its value toward the command
  clipped to ±peak, at most at `torque_rate_limit_nm_per_s`. Rotor inertia (armature), damping
  and Coulomb friction (frictionloss) act on the hip flexion joints whether or not the motors
  push. Encoders (`exosim.sensors.Encoder`) are read at each tick with the resolution, noise and
  delay of `ExoSpec`; the oracle's privileged sample carries the true total hip flexion moment
  at that time (ID of the reference, Nm per kg of the subject's mass).

Timing: physics at `physics_rate_hz`, `mj_step(nstep=...)` between control ticks (one step, to
log the tick's start, then the rest): no Python loop per physics step. Row i of a `SimResult`
holds the state at t_i = i / control_rate_hz, the encoder sample read then, the command computed
from it, and the actuator and contact forces of the first physics step of tick i. The loop's
cost on top of the physics is measured by `bench/closed_loop.py` (assist-off against raw
`mj_step` of the same ticks): logs preallocated and written a row at a time from views of
`MjData` bound once, encoder noise drawn in blocks (`exosim.sensors`), the failure check on
floats, the true hip moment handed to the controller as a read-only row rather than a copy, and no
`Tick` built unless asked for (`Simulation.step`; `simulate` runs on `advance`).

Faults (`SimConfig.faults`, `exosim.sim.faults`): encoder faults wrap the sample handed to the
controller and saturation the motor's torque, each bound at set-up only for runs that have them.

Failure: NaN, MuJoCo warnings (`data.warning`), a pelvis more than `_FALL_M` from its
reference or a person held up by the support (a fall: `_HELD_UP_BW`) stop the run; the result has
status "failed" and the reason, and its metrics (`exosim.sim.metrics`) are all NaN.
"""

from __future__ import annotations

import inspect
import math
import time
from typing import Protocol, runtime_checkable

import mujoco
import numpy as np
from tqdm import tqdm

from exosim.control import Controller, EncoderSample, controller_factory, make_controller
from exosim.dynamics import inverse_dynamics
from exosim.gait import GaitFamily, family_speeds, reference_gait
from exosim.metabolics import PROXY_JOINTS
from exosim.model import HINGE_JOINTS, HIP_COLUMNS, G, build
from exosim.protocols import FIXED_PROTOCOLS, SpeedProfile, make_protocol
from exosim.sensors import Encoder
from exosim.sim.config import ASSIST_OFF, SimConfig
from exosim.sim.faults import ENCODER_FAULTS, MotorFaults, SampleFaults, fault_metrics
from exosim.sim.metrics import METRIC_KEYS, run_metrics
from exosim.sim.plant import build_plant
from exosim.sim.result import SimResult, Tick
from exosim.trajectory import INDEX, PELVIS_ROTATION, pelvis_matrix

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
_PROGRESS_TICKS = 100
"""Ticks per progress-bar update (an update per tick would cost more than the loop)."""
_PROXY_COLUMNS = np.array([HINGE_JOINTS.index(j) for j in PROXY_JOINTS])
_HIPS = list(HIP_COLUMNS)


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


def _protocol(config: SimConfig) -> SpeedProfile:
    """The belt-speed schedule of `config` (`exosim.protocols.make_protocol`)."""
    if config.protocol in FIXED_PROTOCOLS:
        return make_protocol(config.protocol)
    return make_protocol(config.protocol, speed_m_s=config.speed_m_s, duration_s=config.seconds)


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
        self.config = config
        protocol = _protocol(config)
        if config.settle_s >= protocol.duration_s:
            raise ValueError(f"SimConfig.settle_s = {config.settle_s!r} s must be shorter than "
                             f"the protocol ({protocol.duration_s:g} s)")
        if family is not None and tuple(family.speeds_m_s) != family_speeds(protocol):
            raise ValueError(f"family has cycles at {tuple(family.speeds_m_s)} m/s; the protocol "
                             f"needs {family_speeds(protocol)} m/s")
        for fault in config.faults:
            if fault.start_s >= protocol.duration_s:
                raise ValueError(f"the {fault.kind} fault starts at {fault.start_s:g} s, after "
                                 f"the protocol's end ({protocol.duration_s:g} s)")
        self.trajectory = reference_gait(config.subject, protocol, rate_hz=config.control_rate_hz,
                                         family=family)
        exo = config.exo if config.wears_exo else None
        self.moments = inverse_dynamics(build(config.subject, exo=exo, scene="none"),
                                        self.trajectory)
        assert self.moments.joint_names == HINGE_JOINTS
        self.plant = build_plant(config)
        self.model = self.plant.model
        self.data = mujoco.MjData(self.model)
        self._substeps = config.physics_steps_per_tick
        self._dt = 1.0 / config.control_rate_hz
        self._ticks = len(self.trajectory) - 1
        self._wears_exo = config.wears_exo
        self._encoder = None
        self._prepare_targets()
        self._motor_faults = MotorFaults(config.faults, config.control_rate_hz,
                                         config.exo.peak_torque_nm)
        saturates = any(fault.kind == "saturation" for fault in config.faults)
        self._motor = self._saturated_motor_torque if saturates else self._motor_torque
        self._bind_views()

    # --- set-up -------------------------------------------------------------------------------
    def _prepare_targets(self) -> None:
        """Per-sample act targets of every ramped actuator, the initial state and the constants
        of the loop."""
        plant, traj, config = self.plant, self.trajectory, self.config
        mass = config.subject.mass_kg
        qpos, qvel, _ = traj.mujoco_state(self.model)
        qvel[:, plant.belt_dof] = -traj.belt_speed_m_s
        self._qpos0, self._qvel0 = qpos[0], qvel[0]
        self._true_hip = self.moments.moment_nm[:, _HIPS] / mass  # (T, 2) Nm/kg
        self._true_hip.setflags(write=False)  # its rows go to the controllers uncopied
        kp, kv = plant.kp, plant.kv
        targets = np.zeros((len(traj), self.model.na))
        targets[:, plant.person_act] = (self.moments.moment_nm / kp + plant.joint_angles(qpos)
                                        + kv / kp * plant.joint_velocities(qvel))
        position = plant.pelvis_position(qpos)
        rotation = _rotation_vectors(plant.pelvis_quaternion(qpos))
        tilt_obliquity_rotation = traj.q[:, [INDEX[name] for name in PELVIS_ROTATION]]
        world_omega = np.einsum("tij,tj->ti", pelvis_matrix(*tilt_obliquity_rotation.T),
                                plant.pelvis_angular_velocity(qvel))
        targets[:, plant.support_act] = (
            np.hstack([position, rotation]) + plant.support_kv / plant.support_kp
            * np.hstack([plant.pelvis_velocity(qvel), world_omega]))
        self._targets = targets
        self._pelvis_ref_rows = position.tolist()  # the loop compares floats
        self._hip_qpos = plant.hip_qpos
        self._held_up_limit_n = _HELD_UP_BW * mass * G
        self._adaptation_per_kp = (config.adaptation / kp[_HIPS]).tolist()
        self._exo_peak_nm = config.exo.peak_torque_nm
        self._exo_step_nm = config.exo.torque_rate_limit_nm_per_s / config.control_rate_hz
        self._belt_ctrl = -0.5 * (traj.belt_speed_m_s[:-1] + traj.belt_speed_m_s[1:])

    def __setstate__(self, state: dict[str, object]) -> None:
        """A copy (`copy.deepcopy`, pickle) binds its views to its own `data`."""
        self.__dict__.update(state)
        self._bind_views()

    def _bind_views(self) -> None:
        """Views of `data`'s arrays that the loop reads and writes (MjData never moves them), and
        the buffer of one tick's act targets."""
        data = self.data
        self._qpos, self._qvel, self._act = data.qpos, data.qvel, data.act
        self._actuator_force, self._sensordata = data.actuator_force, data.sensordata
        self._ctrl, self._ramped_ctrl = data.ctrl, data.ctrl[self.plant.ramped_ctrl]
        self._pelvis = data.qpos[self.plant.pelvis_position_qpos]
        self._warnings = data.warning.number
        self._target = np.empty(self.model.na)
        self._exo_act = self.plant.exo_act
        self._hip_act_pair = tuple(int(a) for a in self.plant.person_act[_HIPS])
        self._belt_actuator = self.plant.belt_actuator
        self._support_z = self.plant.support_z_actuator

    # --- the loop -----------------------------------------------------------------------------
    def reset(self) -> EncoderSample:
        """Back to t = 0 on the reference; returns the first encoder sample."""
        model, data = self.model, self.data
        mujoco.mj_resetData(model, data)
        data.qpos[:] = self._qpos0
        data.qvel[:] = self._qvel0
        data.act[:] = self._targets[0]
        mujoco.mj_forward(model, data)
        n = self._ticks
        self._tick = 0
        self._failure = ""
        self._applied = (0.0, 0.0)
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
        config = self.config
        self._read = (SampleFaults(config.faults, config.control_rate_hz, config.seed,
                                   self._read_encoder)
                      if any(fault.kind in ENCODER_FAULTS for fault in config.faults)
                      else self._read_encoder)  # a run without faults reads the encoder itself
        self._sample = self._read(0)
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
        plant = self.plant
        power = (plant.person_torques(self._log_force[i])
                 * plant.joint_velocities(self._log_qvel[i]))
        mean_applied = [0.5 * (before + after) for before, after in  # floats: 2 values
                        zip(self._log_applied[i].tolist(), self._applied, strict=True)]
        positive = sum((p for p in power[_PROXY_COLUMNS].tolist() if p > 0.0), 0.0)
        return Tick(time_s=self._tick / self.config.control_rate_hz, sample=self._sample,
                    exo_torque_nm=np.array(mean_applied), person_hip_power_w=power[_HIPS],
                    person_positive_power_w=positive,
                    support_force_n=plant.support_force(self._log_force[i]),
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
        if command.shape != (2,) or not all(map(math.isfinite, pair := command.tolist())):
            raise ValueError(f"command_nm = {command_nm!r} must be 2 finite torques (left, "
                             "right), Nm")
        i, previous, target = self._tick, self._applied, self._target
        target[:] = self._targets[i + 1]
        if self._wears_exo:
            applied = self._motor(pair)
            target[self._exo_act] = applied
            for act, per_kp, torque in zip(self._hip_act_pair, self._adaptation_per_kp, applied,
                                           strict=True):
                target[act] -= per_kp * torque
            self._log_command[i] = pair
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
            self._sample = self._read(i + 1)
        return self._sample

    def _motor_torque(self, command_nm: list[float]) -> tuple[float, float]:
        """Exo torque (left, right) at the end of this tick, Nm: the command clipped to the peak
        torque, approached at most at the rate limit (floats: cheaper than numpy on two)."""
        peak, step = self._exo_peak_nm, self._exo_step_nm
        left, right = (now + min(max(min(max(command, -peak), peak) - now, -step), step)
                       for command, now in zip(command_nm, self._applied, strict=True))
        return left, right

    def _saturated_motor_torque(self, command_nm: list[float]) -> tuple[float, float]:
        """`_motor_torque` clipped at once to the peak of this tick's saturation faults (runs
        with them only): a current limit, not a ramp."""
        limit = self._motor_faults.peak_nm(self._tick)
        left, right = self._motor_torque(command_nm)
        return min(max(left, -limit), limit), min(max(right, -limit), limit)

    def _check(self, i: int) -> str:
        """Why the state at the start of tick i is bad, or "". MuJoCo itself checks every
        physics step for NaN and huge positions, velocities and accelerations (a warning, then
        it resets the state), so a warning count and the pelvis drift catch every failure."""
        if self._warnings.any():
            names = [name for name, count in zip(_WARNINGS, self._warnings, strict=True) if count]
            return f"MuJoCo warning(s) {', '.join(names)} before t = {i * self._dt:.3f} s"
        (x, y, z), (x_ref, y_ref, z_ref) = self._pelvis.tolist(), self._pelvis_ref_rows[i]
        x, y, z = x - x_ref, y - y_ref, z - z_ref
        if not (abs(x) <= _FALL_M and abs(y) <= _FALL_M and abs(z) <= _FALL_M):  # also NaN
            drift = max(abs(x), abs(y), abs(z))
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
        n, plant = self._tick, self.plant
        traj, config = self.trajectory, self.config
        qpos, qvel, force = self._log_qpos[:n], self._log_qvel[:n], self._log_force[:n]
        result = SimResult(
            config=config, status="failed" if self._failure else "ok", error=self._failure,
            time_s=traj.time_s[:n].copy(), qpos=qpos.copy(), joint_names=HINGE_JOINTS,
            joint_angle_rad=plant.joint_angles(qpos),
            joint_angle_ref_rad=traj.q[:n, [INDEX[name] for name in HINGE_JOINTS]],
            joint_velocity_rad_s=plant.joint_velocities(qvel),
            person_torque_nm=plant.person_torques(force),
            exo_command_nm=self._log_command[:n].copy(),
            exo_torque_nm=self._log_applied[:n].copy(), encoder_rad=self._log_encoder[:n].copy(),
            hip_moment_true_nm_per_kg=self._true_hip[:n].copy(),
            hip_moment_est_nm_per_kg=self._log_estimate[:n].copy() if self._estimated else None,
            grf_n=plant.grf(self._log_sensor[:n]), support_force_n=plant.support_force(force),
            support_moment_nm=plant.support_moment(force),
            phase=traj.phase[:n].copy(), stance=traj.stance[:n].copy(),
            belt_speed_m_s=plant.belt_speed(qvel), metrics={},
            wall_s=time.perf_counter() - self._start_wall)
        metrics = dict.fromkeys(METRIC_KEYS, math.nan) if self._failure \
            else run_metrics(result, traj)
        object.__setattr__(result, "metrics", metrics)
        if config.faults:
            drift_m = np.abs(plant.pelvis_position(qpos)
                             - np.array(self._pelvis_ref_rows[:n])).max(axis=1)
            object.__setattr__(result, "fault_metrics", tuple(
                fault_metrics(fault, config.control_rate_hz, result.exo_command_nm,
                              result.exo_torque_nm, drift_m, bool(self._failure))
                for fault in config.faults))
        return result


def build_controller(config: SimConfig) -> Controller | None:
    """The run's controller: `config.controller` with `config.params` in assist-on (and the run's
    `ExoSpec` when the controller takes `exo`), "zero" in assist-off, None without the exo.

    Raises:
        ValueError: an unknown controller, or parameters it refuses or does not take.
    """
    if not config.wears_exo:
        return None
    if config.condition == ASSIST_OFF:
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

    if controller is None:
        controller = build_controller(config)
    simulation = Simulation(config, family)
    if controller is not None:
        controller.reset(config.subject, 1.0 / config.control_rate_hz)
    sample = simulation.reset()
    estimates = isinstance(controller, MomentEstimator)
    zero = np.zeros(2)
    ticks = len(simulation.trajectory) - 1
    with tqdm(total=ticks, disable=not progress, unit="tick",
              desc=f"simulate {config.condition}") as bar:
        for tick in range(ticks):
            if simulation.done:  # failed
                break
            command = controller.step(sample) if controller is not None else zero
            estimate = controller.last_estimate_nm_per_kg if estimates else None
            sample = simulation.advance(command, estimate)
            if progress and tick % _PROGRESS_TICKS == 0:
                bar.update(min(_PROGRESS_TICKS, ticks - tick))
    return simulation.result()
