"""Closed-loop treadmill simulation: the person, the exoskeleton, a controller.

INTERFACE DRAFT (being implemented): the names and fields below are the contract that
`exosim.sweep`, `exosim.recording` and `exosim.envs` code against.

One run: the subject's reference gait along a protocol; the person's joints driven by feed-forward
inverse-dynamics torque plus PD feedback (MuJoCo-native actuators); pelvis support forces where
contact cannot hold the motion (reported); MuJoCo's own ground contact on the driven belt; the
exo's motors applying the controller's command within torque and rate limits; encoders sampled at
the control rate. Physics steps between control ticks run inside MuJoCo (`mj_step` with nstep).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from exosim.control import Controller, EncoderSample
from exosim.exo import ExoSpec
from exosim.subject import DEFAULT_SUBJECT, Subject

CONDITIONS = ("no-exo", "assist-off", "assist-on")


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
        physics_rate_hz: MuJoCo step rate, Hz (>= 500).
        control_rate_hz: encoder sampling and torque command rate, Hz.
        adaptation: share of the exo torque the person takes off their own hip torque, in [0, 1]
            (1: full adaptation, the kinematics stay on reference while the effort changes).
        settle_s: initial time left out of the metrics, s.
        seed: seeds encoder noise and every other random choice of the run.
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

    @property
    def params(self) -> dict[str, Any]:
        """`controller_params` as a dict."""
        return dict(self.controller_params)


@dataclass(frozen=True)
class Tick:
    """What one control tick produced (the envs' per-step info).

    Attributes:
        time_s: time at the end of the tick, s.
        sample: the encoder sample the next command is computed from.
        exo_torque_nm: (2,) mean torque the exo applied over the tick (left, right), Nm.
        person_hip_power_w: (2,) mean hip power of the person over the tick, W.
        person_positive_power_w: mean positive mechanical power of the person, all joints, W.
        support_force_n: (3,) mean pelvis support force over the tick, world frame, N.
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
        person_torque_nm: (N, J) the person's joint torques (feed-forward + PD), Nm.
        exo_command_nm, exo_torque_nm: (N, 2) commanded and applied exo torque (left, right), Nm.
        encoder_rad: (N, 2) encoder readings, rad (NaN where dropped).
        hip_moment_true_nm_per_kg: (N, 2) total hip flexion moment the motion needs, Nm/kg.
        hip_moment_est_nm_per_kg: (N, 2) the controller's estimate, or None.
        grf_n: (N, 2, 3) contact force on each foot, world frame, N.
        support_force_n, support_moment_nm: (N, 3) pelvis support, world frame, N and Nm.
        phase: (N, 2) reference gait phase, cycles; stance: (N, 2) reference stance.
        belt_speed_m_s: (N,) m/s.
        metrics: the per-run results, keys with units (`metabolic_proxy_w_per_kg`,
            `hip_positive_work_j_per_kg_per_stride`, `peak_assist_stance_nm`,
            `peak_assist_swing_nm`, `moment_rmse_nm_per_kg`, `support_force_rms_bw`,
            `tracking_rms_deg`, ...).
    """

    config: SimConfig
    status: str
    error: str
    time_s: np.ndarray
    qpos: np.ndarray
    joint_names: tuple[str, ...]
    joint_angle_rad: np.ndarray
    joint_angle_ref_rad: np.ndarray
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


class Simulation:
    """A run advanced one control tick at a time (the envs drive it with their actions).

    `reset()` returns the first encoder sample; `step(command_nm)` applies a (2,) exo torque
    command (Nm, then torque and rate limited by the motor) for one control period and returns
    the `Tick`; `result()` gathers everything so far into a `SimResult`.
    """

    def __init__(self, config: SimConfig) -> None:
        raise NotImplementedError

    def reset(self) -> EncoderSample:
        raise NotImplementedError

    def step(self, command_nm: np.ndarray) -> Tick:
        raise NotImplementedError

    @property
    def done(self) -> bool:
        """True once the protocol's end is reached."""
        raise NotImplementedError

    def result(self) -> SimResult:
        raise NotImplementedError


def simulate(config: SimConfig, controller: Controller | None = None,
             progress: bool = False) -> SimResult:
    """Runs `config` to the end with `controller` (default: built from the config by name)."""
    raise NotImplementedError
