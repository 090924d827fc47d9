"""The metrics of a finished closed-loop run (`METRIC_KEYS`, units in the names).

Per kg = per kg of the subject's mass, BW = the subject's weight. Metrics leave out the first
`settle_s`; proxies (`exosim.metabolics`) are the person's, over the sagittal hips, knees and
ankles (`PROXY_JOINTS`), per joint kind (both legs summed) and in total.
"""

from __future__ import annotations

import math

import numpy as np

from exosim.metabolics import PROXY_JOINTS, metabolic_proxies
from exosim.model import HIP_COLUMNS, G
from exosim.sim.result import SimResult
from exosim.strides import stride_windows
from exosim.trajectory import Trajectory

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


def run_metrics(result: SimResult, trajectory: Trajectory) -> dict[str, float]:
    """`METRIC_KEYS` of a finished run over t >= settle_s; `trajectory` is its reference (for
    the gait events), NaN for every key where fewer than 2 samples are measured."""
    config = result.config
    mass = config.subject.mass_kg
    keep = result.time_s >= config.settle_s
    if np.count_nonzero(keep) < 2:
        return dict.fromkeys(METRIC_KEYS, math.nan)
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
    out["tracking_rms_deg"] = _rms(error_deg)
    out["hip_tracking_rms_deg"] = _rms(error_deg[:, HIP_COLUMNS])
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
    exo = metabolic_proxies(time_s, torque, velocity[:, HIP_COLUMNS], mass, strikes_s)
    out["exo_positive_work_j_per_stride"] = float(exo.positive_work_j_per_stride.sum())
    out["exo_negative_work_j_per_stride"] = float(exo.negative_work_j_per_stride.sum())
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
