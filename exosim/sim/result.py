"""What a closed-loop run gives: `Tick` (one control tick, the envs' per-step info) and
`SimResult` (a whole run at the control rate, with its metrics)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from exosim.control import EncoderSample
from exosim.model import SIDES
from exosim.sim.config import SimConfig


def _finite(metrics: dict[str, float]) -> dict[str, float | None]:
    """`metrics` with NaN (and infinities) as None."""
    return {k: (v if math.isfinite(v) else None) for k, v in metrics.items()}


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
        metrics: the per-run results, `exosim.sim.metrics.METRIC_KEYS` (NaN where undefined).
        fault_metrics: per fault of `config.faults`, its span's metrics
            (`exosim.sim.faults.FAULT_METRIC_KEYS`).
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
    fault_metrics: tuple[dict[str, float], ...] = ()
    wall_s: float = 0.0

    def summary(self) -> dict[str, Any]:
        """JSON-ready: config, status, error, metrics and fault metrics (NaN as None) and wall
        time."""
        return {"config": self.config.to_dict(), "status": self.status, "error": self.error,
                "metrics": _finite(self.metrics),
                "faults": [{"kind": fault.kind, **_finite(metrics)} for fault, metrics
                           in zip(self.config.faults, self.fault_metrics, strict=True)],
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

