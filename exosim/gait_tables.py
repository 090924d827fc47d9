"""Gait results as named columns (the CSV of `exosim gait` and `exosim id`) and a run summary.

Columns (`gait_columns`), one value per sample, unit at the end of each name. A side `_l`/`_r`
follows the quantity: `hip_flexion_moment_l_nm_per_kg`. Frame: treadmill, x forward, y left,
z up (`exosim.trajectory`).

- `time_s` (s), `speed_m_s` (belt speed, m/s).
- `gait_phase_{l,r}`: fraction of the leg's cycle since its heel strike, 0-1.
- `stance_{l,r}`, `heel_strike_{l,r}`, `toe_off_{l,r}`: 1 on the belt / at the first sample of
  a stance / of a swing, else 0.
- `<coordinate>_{m,rad}`: every coordinate of `COORDINATES` (pelvis translation m, angles rad),
  e.g. `pelvis_x_m`, `pelvis_tilt_rad`, `hip_flexion_l_rad`.
- `<coordinate>_velocity_{m_s,rad_s}`: their time derivatives (pelvis angles: Euler-angle rates).
- `<joint>_moment_nm_per_kg`: internal joint moment / body mass, + in the joint's + direction.
- `<joint>_power_w_per_kg`: joint power / body mass, + generation.
- `grf_{x,y}_{l,r}_bw`, `grf_vertical_{l,r}_bw`: ground reaction force on each foot (z is
  vertical), body weights.
- `cop_{x,y}_{l,r}_m`: centre of pressure on the belt plane, m; `nan` while the foot carries no
  load (the CSV stays numeric).
- `free_moment_{l,r}_nm_per_kg`: each foot's moment about the vertical / body mass.
- `residual_force_{x,y,z}_bw` and its magnitude `residual_force_bw`; `residual_moment_{x,y,z}
  _nm_per_kg` (about the pelvis origin) and its magnitude `residual_moment_nm_per_kg`: what the
  feet could not supply (`exosim.dynamics`).
"""

from __future__ import annotations

import numpy as np

from exosim.dynamics import IDResult
from exosim.metabolics import PROXY_JOINTS, metabolic_proxies
from exosim.model import SIDES
from exosim.strides import DEFAULT_POINTS, mean_sd, normalise, stride_windows
from exosim.trajectory import COORDINATES, PELVIS_TRANSLATION, Trajectory


def _name(coordinate: str, quantity: str, unit: str) -> str:
    """E.g. (`hip_flexion_l`, `moment`, `nm_per_kg`) -> `hip_flexion_moment_l_nm_per_kg`."""
    base, _, side = coordinate.rpartition("_")
    if side in SIDES:
        return f"{base}_{quantity}_{side}_{unit}"
    return f"{coordinate}_{quantity}_{unit}"


def gait_columns(trajectory: Trajectory, id_result: IDResult) -> dict[str, np.ndarray]:
    """Column name -> (T,) values, in the order of the module docstring."""
    if len(id_result.time_s) != len(trajectory):
        raise ValueError(f"id_result has {len(id_result.time_s)} samples but the trajectory "
                         f"{len(trajectory)}; they must come from the same motion")
    mass = id_result.mass_kg
    columns = {"time_s": trajectory.time_s, "speed_m_s": trajectory.belt_speed_m_s}
    events = {"gait_phase": trajectory.phase, "stance": trajectory.stance,
              "heel_strike": trajectory.heel_strikes(), "toe_off": trajectory.toe_offs()}
    for event, values in events.items():
        for k, side in enumerate(SIDES):
            columns[f"{event}_{side}"] = values[:, k].astype(float)
    for k, name in enumerate(COORDINATES):
        unit = "m" if name in PELVIS_TRANSLATION else "rad"
        columns[f"{name}_{unit}"] = trajectory.q[:, k]
    for k, name in enumerate(COORDINATES):
        unit = "m_s" if name in PELVIS_TRANSLATION else "rad_s"
        columns[_name(name, "velocity", unit)] = trajectory.qd[:, k]
    for quantity, values in (("moment", id_result.moment_nm), ("power", id_result.power_w)):
        unit = "nm_per_kg" if quantity == "moment" else "w_per_kg"
        for k, joint in enumerate(id_result.joint_names):
            columns[_name(joint, quantity, unit)] = values[:, k] / mass
    grf = id_result.grf_bw
    for axis, label in enumerate(("x", "y", "vertical")):
        for k, side in enumerate(SIDES):
            columns[f"grf_{label}_{side}_bw"] = grf[:, k, axis]
    for axis, label in enumerate(("x", "y")):
        for k, side in enumerate(SIDES):
            columns[f"cop_{label}_{side}_m"] = id_result.cop_m[:, k, axis]
    for k, side in enumerate(SIDES):
        columns[f"free_moment_{side}_nm_per_kg"] = id_result.free_moment_nm[:, k] / mass
    residuals = (("force", id_result.residual_force_bw, "bw"),
                 ("moment", id_result.residual_moment_nm / mass, "nm_per_kg"))
    for quantity, values, unit in residuals:
        for axis, label in enumerate("xyz"):
            columns[f"residual_{quantity}_{label}_{unit}"] = values[:, axis]
        columns[f"residual_{quantity}_{unit}"] = np.linalg.norm(values, axis=1)
    return columns


def gait_summary(trajectory: Trajectory, id_result: IDResult) -> dict[str, float]:
    """Headline numbers of a run (NaN where no complete left stride exists):

    - `n_strides`: complete left strides (heel strike to heel strike).
    - From the mean left stride: `hip_extension_moment_peak_nm_per_kg` (the most negative hip
      flexion moment) and `hip_flexion_moment_peak_nm_per_kg` (most positive), each with its
      `_pct` of the cycle; `grf_vertical_peak1_bw` / `grf_vertical_peak2_bw`, the largest vertical
      GRF in the first / second half of stance, and `grf_vertical_valley_bw`, the least between.
    - Over the record: `residual_force_rms_bw` and `residual_moment_rms_nm_per_kg`, the RMS of
      the residual magnitudes.
    - `metabolic_proxy_w_per_kg`: positive work rate of `PROXY_JOINTS` over the full strides
      (`exosim.metabolics`; the whole record without two left heel strikes).
    """
    columns = gait_columns(trajectory, id_result)
    strikes = trajectory.heel_strikes()[:, 0]
    strides = stride_windows(strikes)
    summary = {"n_strides": float(len(strides))}
    keys = ("hip_extension_moment_peak_nm_per_kg", "hip_extension_moment_peak_pct",
            "hip_flexion_moment_peak_nm_per_kg", "hip_flexion_moment_peak_pct",
            "grf_vertical_peak1_bw", "grf_vertical_valley_bw", "grf_vertical_peak2_bw")
    summary.update(dict.fromkeys(keys, np.nan))
    if strides:
        pct = np.linspace(0.0, 100.0, DEFAULT_POINTS)
        hip, _ = mean_sd(normalise(columns["hip_flexion_moment_l_nm_per_kg"], strides))
        low, high = int(np.argmin(hip)), int(np.argmax(hip))
        grf, _ = mean_sd(normalise(columns["grf_vertical_l_bw"], strides))
        loaded = np.flatnonzero(grf > 0)
        middle = (loaded[0] + loaded[-1]) // 2
        first = int(np.argmax(grf[:middle]))
        second = middle + int(np.argmax(grf[middle:]))
        summary.update(zip(keys, (hip[low], pct[low], hip[high], pct[high], grf[first],
                                  grf[first:second + 1].min(), grf[second]), strict=True))
    proxies = metabolic_proxies(
        trajectory.time_s,
        np.stack([id_result.moment(joint) for joint in PROXY_JOINTS], 1),
        np.stack([trajectory.coordinate(joint, 1) for joint in PROXY_JOINTS], 1),
        id_result.mass_kg, stride_starts_s=trajectory.time_s[strikes], joint_names=PROXY_JOINTS)

    def rms(name: str) -> float:
        return float(np.sqrt(np.mean(columns[name] ** 2)))

    summary["residual_force_rms_bw"] = rms("residual_force_bw")
    summary["residual_moment_rms_nm_per_kg"] = rms("residual_moment_nm_per_kg")
    summary["metabolic_proxy_w_per_kg"] = proxies.metabolic_proxy_w_per_kg
    return {key: float(value) for key, value in summary.items()}
