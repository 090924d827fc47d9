"""`exosim validate gait`: the simulated person's kinetics against every reference in the
repository, speed by speed.

For each person and speed, the reference gait (`exosim.gait.reference_gait`, a constant-speed
trial) and its inverse dynamics (`exosim.dynamics.inverse_dynamics`) give the left leg's mean
stride (heel strike to heel strike, `exosim.strides`) of each variable of `VARIABLES`: hip, knee and
ankle sagittal moments (Nm/kg, + flexion / dorsiflexion), their powers (W/kg, + generation) and
the vertical and fore-aft ground force (BW). Each is compared with the normative curves of
`exosim.reference.normative_bands`:

- Winter's adults, by cadence group: the group of the speed (`winter_group`: slow below 1.1 m/s,
  fast from 1.55 m/s, natural between, the assignment of the speeds in issue 16's table);
- Schwartz 2008's children, the speed group nearest in dimensionless speed v* (compare shapes:
  children's absolute values differ);
- OpenSim subject01 (one adult treadmill trial, its force plates and OpenSim's inverse dynamics),
  at the speed nearest its belt speed `SUBJECT01_SPEED_M_S`.

Per reference and variable: Pearson r and RMSE of the mean curves at the reference's points, the
maximum and minimum of each with their timing (% of the cycle). Per speed (`SpeedCheck`): the
first and second vertical GRF peaks (the largest values in the first and second halves of
stance), the fore-aft GRF's zero crossing (% of stance, braking to propulsion), the toe-off of
the published timing (`exosim.reference.spatiotemporal`) beside the reference gait's stance mask
and the feet's own contact (the lowest contact sphere within `CONTACT_M` of the belt: physical
heel strike and toe-off, % of the cycle from the mask's heel strike), the pelvis residual force
and moment (RMS) and the hip moment's roughness (`roughness`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.signal import butter, filtfilt
from tqdm import tqdm

from exosim import reference
from exosim.dynamics import inverse_dynamics
from exosim.gait import gait_family, reference_gait
from exosim.gait_tables import gait_columns
from exosim.model import FOOT_CONTACTS, HumanoidModel, build
from exosim.parallel import single_threaded_workers
from exosim.protocols import constant
from exosim.strides import DEFAULT_POINTS, mean_sd, normalise, stride_windows, true_runs
from exosim.subject import Subject

VALIDATION_SPEEDS_M_S = (0.5, 0.75, 0.9, 1.1, 1.25, 1.4, 1.6, 1.85)
"""The default speeds of `exosim validate gait`, m/s: 0.5-1.85 and each of Winter's groups."""
VARIABLES = {
    # normative variable: (left-leg column of `exosim.gait_tables`, unit)
    "hip_flexion_moment": ("hip_flexion_moment_l_nm_per_kg", "Nm/kg"),
    "knee_flexion_moment": ("knee_flexion_moment_l_nm_per_kg", "Nm/kg"),
    "ankle_dorsiflexion_moment": ("ankle_dorsiflexion_moment_l_nm_per_kg", "Nm/kg"),
    "hip_power": ("hip_flexion_power_l_w_per_kg", "W/kg"),
    "knee_power": ("knee_flexion_power_l_w_per_kg", "W/kg"),
    "ankle_power": ("ankle_dorsiflexion_power_l_w_per_kg", "W/kg"),
    "grf_vertical": ("grf_vertical_l_bw", "BW"),
    "grf_fore_aft": ("grf_x_l_bw", "BW"),
}
SUBJECT01_SPEED_M_S = 1.20
"""OpenSim subject01's belt speed, m/s: exosim's estimate from its kinematics
(`exosim.measured`; the trial does not record it)."""
CONTACT_M = 0.005
"""A foot touches the belt while its lowest contact sphere is within this of it, m."""
ROUGHNESS_CUTOFF_HZ = 10.0
"""`roughness` measures what lies above this, Hz (walking moments live below about 6 Hz)."""
PEOPLE = {"short": Subject(height_m=1.50, mass_kg=50.0, sex="female", name="short"),
          "tall": Subject(height_m=1.95, mass_kg=95.0, sex="male", name="tall")}
"""The short and tall people of issue 16 (`--subjects extremes`)."""
_SOURCES = ("winter_adults", "schwartz2008_children", "opensim_subject01")
_STANCE_BW = 0.05
"""A reference's mean vertical GRF above this, BW, counts as stance."""


@dataclass(frozen=True)
class SpeedCheck:
    """One person at one speed: the simulated mean left stride and its events.

    Attributes:
        subject, speed_m_s: who walked, how fast (m/s); speed_star: v* (leg length 0.53 H).
        n_strides: complete left strides averaged.
        curves: variable -> (mean, SD) over the strides, (`DEFAULT_POINTS`,) each, units of
            `VARIABLES`.
        toe_off_published_pct, toe_off_mask_pct: the published toe-off and the reference gait's
            stance mask's, % of the cycle.
        heel_strike_contact_pct, toe_off_contact_pct: when the left foot's contact spheres reach
            and leave the belt (`CONTACT_M`), % of the cycle from the mask's heel strike (a
            late heel strike is > 0).
        residual_force_rms_bw, residual_moment_rms_nm_per_kg: pelvis residuals, RMS over the trial.
        roughness_rms_nm_per_kg, roughness_max_nm_per_kg: `roughness` of the left hip moment.
    """

    subject: Subject
    speed_m_s: float
    speed_star: float
    n_strides: int
    curves: dict[str, tuple[np.ndarray, np.ndarray]]
    toe_off_published_pct: float
    toe_off_mask_pct: float
    heel_strike_contact_pct: float
    toe_off_contact_pct: float
    residual_force_rms_bw: float
    residual_moment_rms_nm_per_kg: float
    roughness_rms_nm_per_kg: float
    roughness_max_nm_per_kg: float


@dataclass(frozen=True)
class CurveMatch:
    """A simulated mean curve against one reference curve (`SpeedCheck` against a `Band`).

    Attributes:
        source, label: the reference (`reference.Band.source`, its speed group).
        variable: the normative variable; unit its unit.
        r: Pearson correlation; rmse: root-mean-square difference, in `unit`.
        sim_max, sim_max_pct, ref_max, ref_max_pct: the curves' maxima and their timing (%).
        sim_min, sim_min_pct, ref_min, ref_min_pct: their minima and timing (%).
    """

    source: str
    label: str
    variable: str
    unit: str
    r: float
    rmse: float
    sim_max: float
    sim_max_pct: float
    ref_max: float
    ref_max_pct: float
    sim_min: float
    sim_min_pct: float
    ref_min: float
    ref_min_pct: float


def winter_group(speed_m_s: float) -> str:
    """Winter's cadence group ("slow", "natural", "fast") compared at `speed_m_s`."""
    return "slow" if speed_m_s < 1.1 else "fast" if speed_m_s >= 1.55 else "natural"


def roughness(moment: np.ndarray, rate_hz: float) -> np.ndarray:
    """(T,) what a moment series holds above `ROUGHNESS_CUTOFF_HZ`: the series minus its zero-lag
    low-pass (4th-order Butterworth), same unit. Spikes at contact events show here."""
    b, a = butter(4, ROUGHNESS_CUTOFF_HZ / (rate_hz / 2))
    return moment - filtfilt(b, a, moment)


def foot_heights(built: HumanoidModel, qpos: np.ndarray) -> np.ndarray:
    """(T, 2) height of each foot's (left, right) lowest contact sphere above the belt, m, for
    poses `qpos` (T, nq) of `built` (MuJoCo forward kinematics)."""
    model, data = built.model, mujoco.MjData(built.model)
    geoms = np.array([[model.geom(f"{c}_{s}").id for c in FOOT_CONTACTS] for s in ("l", "r")])
    radii = model.geom_size[geoms, 0]
    heights = np.empty((len(qpos), 2))
    for i, pose in enumerate(qpos):
        data.qpos[:] = pose
        mujoco.mj_kinematics(model, data)
        heights[i] = (data.geom_xpos[geoms, 2] - radii).min(axis=1)
    return heights


def _contact_timing(touching: np.ndarray, strides: list[slice]) -> tuple[float, float]:
    """Mean (heel strike, toe-off) of the runs of `touching` (T,) nearest each stride's start,
    % of the stride from its start."""
    starts, stops = true_runs(touching)
    if not len(starts):
        return math.nan, math.nan
    strikes, offs = [], []
    for stride in strides:
        length = stride.stop - 1 - stride.start
        run = int(np.argmin(np.abs(starts - stride.start)))
        strikes.append(100 * (starts[run] - stride.start) / length)
        offs.append(100 * (stops[run] - stride.start) / length)
    return float(np.mean(strikes)), float(np.mean(offs))


def check_speed(subject: Subject, speed_m_s: float, seconds: float = 6.0,
                rate_hz: float = 200.0) -> SpeedCheck:
    """`subject` walking `seconds` at `speed_m_s` (m/s), sampled at `rate_hz` (Hz), measured.

    Raises:
        ValueError: too short a trial for one complete left stride.
    """
    family = gait_family(subject, (speed_m_s,))
    trajectory = reference_gait(subject, constant(speed_m_s, seconds), rate_hz=rate_hz,
                                family=family)
    built = build(subject, scene="none")
    result = inverse_dynamics(built, trajectory)
    columns = gait_columns(trajectory, result)
    strides = stride_windows(columns["heel_strike_l"])
    if not strides:
        raise ValueError(f"seconds = {seconds!r} s at {speed_m_s} m/s holds no complete left "
                         "stride; use a longer trial")
    curves = {name: mean_sd(normalise(columns[column], strides))
              for name, (column, _) in VARIABLES.items()}
    qpos, _, _ = trajectory.mujoco_state(built.model)
    touching = foot_heights(built, qpos)[:, 0] <= CONTACT_M
    heel_strike, toe_off = _contact_timing(touching, strides)
    leg_m = reference.LEG_LENGTH_OVER_HEIGHT * subject.height_m
    speed_star = reference.dimensionless_speed(speed_m_s, leg_m)
    rough = roughness(columns["hip_flexion_moment_l_nm_per_kg"], rate_hz)

    def rms(values: np.ndarray) -> float:
        return float(np.sqrt(np.mean(values**2)))

    return SpeedCheck(
        subject=subject, speed_m_s=speed_m_s, speed_star=speed_star, n_strides=len(strides),
        curves=curves,
        toe_off_published_pct=100 * reference.spatiotemporal(speed_star).stance_fraction,
        toe_off_mask_pct=100 * float(np.mean([columns["stance_l"][s][:-1].mean()
                                              for s in strides])),
        heel_strike_contact_pct=heel_strike, toe_off_contact_pct=toe_off,
        residual_force_rms_bw=rms(columns["residual_force_bw"]),
        residual_moment_rms_nm_per_kg=rms(columns["residual_moment_nm_per_kg"]),
        roughness_rms_nm_per_kg=rms(rough), roughness_max_nm_per_kg=float(np.abs(rough).max()))


def _check_job(job: tuple[Subject, float, float, float]) -> SpeedCheck:
    return check_speed(*job)


def check_speeds(subjects: Iterable[Subject], speeds_m_s: Iterable[float],
                 seconds: float = 6.0, rate_hz: float = 200.0, workers: int | None = None,
                 progress: bool = False) -> list[SpeedCheck]:
    """`check_speed` of every person at every speed, in worker processes (one per core by
    default), in the order person by person, speed by speed."""
    jobs = [(subject, float(speed), seconds, rate_hz) for subject in subjects
            for speed in speeds_m_s]
    workers = min(workers or os.cpu_count() or 1, len(jobs))
    if workers == 1:
        return [_check_job(job) for job in tqdm(jobs, disable=not progress, unit="trial")]
    with ProcessPoolExecutor(workers, mp_context=single_threaded_workers()) as pool:
        return list(tqdm(pool.map(_check_job, jobs), total=len(jobs), disable=not progress,
                         unit="trial", desc="validate gait"))


def references(check: SpeedCheck, variable: str, speeds_m_s: Iterable[float]
               ) -> list[reference.Band]:
    """The bands `check` is compared with for `variable` (module docstring); `speeds_m_s`, the
    speeds validated, decide where subject01 is compared."""
    bands = []
    for source in _SOURCES:
        candidates = [b for b in reference.normative_bands(variable)
                      if b.source == source]
        if not candidates:
            continue
        if source == "winter_adults":
            bands += [b for b in candidates if b.speed_label == winter_group(check.speed_m_s)]
        elif source == "schwartz2008_children":
            bands.append(min(candidates, key=lambda b: abs(b.speed_star - check.speed_star)))
        elif check.speed_m_s == min(speeds_m_s, key=lambda v: abs(v - SUBJECT01_SPEED_M_S)):
            bands += candidates
    return bands


def _extreme(values: np.ndarray, pct: np.ndarray, largest: bool) -> tuple[float, float]:
    k = int(np.argmax(values) if largest else np.argmin(values))
    return float(values[k]), float(pct[k])


def match(check: SpeedCheck, band: reference.Band) -> CurveMatch:
    """`check`'s mean curve of `band.variable` against the band's mean, at the band's points."""
    mean, _ = check.curves[band.variable]
    sim = np.interp(band.pct, np.linspace(0.0, 100.0, DEFAULT_POINTS), mean)
    ref = band.mean
    r = float(np.corrcoef(sim, ref)[0, 1])
    return CurveMatch(band.source, band.speed_label, band.variable, band.unit, r,
                      float(np.sqrt(np.mean((sim - ref) ** 2))),
                      *_extreme(sim, band.pct, True), *_extreme(ref, band.pct, True),
                      *_extreme(sim, band.pct, False), *_extreme(ref, band.pct, False))


@dataclass(frozen=True)
class ForceShape:
    """A vertical and fore-aft GRF curve pair's landmarks.

    Attributes:
        peak1_bw, peak2_bw: largest vertical force in the first / second half of stance, BW.
        stance_pct: stance share of the cycle (vertical force above 0.05 BW), %.
        crossing_pct_of_stance: where the fore-aft force turns from braking to propulsion, % of
            stance (NaN without a crossing).
    """

    peak1_bw: float
    peak2_bw: float
    stance_pct: float
    crossing_pct_of_stance: float


def force_shape(pct: np.ndarray, vertical_bw: np.ndarray, fore_aft_bw: np.ndarray) -> ForceShape:
    """The landmarks of the vertical and fore-aft curves over one cycle (`pct`, %)."""
    starts, stops = true_runs(vertical_bw > _STANCE_BW)
    longest = int(np.argmax(stops - starts))  # stance; the next heel strike's point is a run too
    first, last = int(starts[longest]), int(stops[longest]) - 1
    middle = (first + last) // 2
    peak1 = float(vertical_bw[first:middle + 1].max())
    peak2 = float(vertical_bw[middle:last + 1].max())
    stance_pct = float(pct[last] - pct[first])
    # the last braking-to-propulsion crossing before the propulsion peak
    push = first + int(np.argmax(fore_aft_bw[first:last + 1]))
    sign = np.sign(fore_aft_bw[first:push + 1])
    turns = np.flatnonzero((sign[:-1] < 0) & (sign[1:] >= 0))
    if not len(turns):
        return ForceShape(peak1, peak2, stance_pct, math.nan)
    k = first + int(turns[-1])
    f0, f1 = fore_aft_bw[k], fore_aft_bw[k + 1]
    crossing = pct[k] + (pct[k + 1] - pct[k]) * f0 / (f0 - f1)
    return ForceShape(peak1, peak2, stance_pct,
                      float(100 * (crossing - pct[first]) / stance_pct))


def simulated_force_shape(check: SpeedCheck) -> ForceShape:
    """`force_shape` of `check`'s mean curves."""
    pct = np.linspace(0.0, 100.0, DEFAULT_POINTS)
    return force_shape(pct, check.curves["grf_vertical"][0], check.curves["grf_fore_aft"][0])


def reference_force_shape(vertical: reference.Band, fore_aft: reference.Band) -> ForceShape:
    """`force_shape` of a reference's mean curves (the same points)."""
    return force_shape(vertical.pct, vertical.mean, np.interp(vertical.pct, fore_aft.pct,
                                                              fore_aft.mean))
