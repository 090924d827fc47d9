"""A person's own recorded kinematics (OpenSim `.mot`/`.sto` or CSV) as a `Trajectory`.

Steps of `trajectory_from_kinematics`:
1. Resample to a uniform rate and low-pass with a zero-lag 4th-order Butterworth
   (`io.resample_and_filter`; default cut-off 6 Hz, as OpenSim subject01's walk_Setup_ID.xml).
   Coordinates the file lacks are 0 (listed in `info["missing"]`): pelvis_x/y, frontal and
   transverse angles of a planar record, subtalar inversion.
2. Velocities and accelerations are the analytic derivatives of a not-a-knot cubic spline
   through the filtered samples (no finite differences).
3. Vertical offset: the file's pelvis height refers to its own model's pelvis origin, so pelvis_z
   is shifted until the lowest contact sphere over the whole record just touches the floor
   (z = 0), by MuJoCo forward kinematics on the subject's model.
4. Stance per foot: its lowest point — the bottoms of its contact spheres or its sole's toe end
   (site `sole_toe_*`) — is within `CONTACT_HEIGHT_M` of that foot's own floor and slides less
   than `CONTACT_SLIP_M_S` against the belt (horizontal velocity minus the belt's, the belt's
   taken as the median backward speed of the feet's lowest points while near their floors: ~0
   overground). A foot's floor is the `FLOOR_PERCENTILE` percentile of its spheres' lowest
   bottom over the record (the toe end is left out: it dips below the floor as the rigid foot
   rolls over it), so that a foot which another model's geometry puts higher or lower than the
   other still finds its stance. Then swing gaps shorter than `MIN_SWING_S` are closed and
   stance runs shorter than `MIN_STANCE_S` dropped (runs touching the record's ends are kept).
5. `belt_speed_m_s`: the mean backward speed of the stance feet's lowest points, constant.
   Phase per leg: 0 at each detected heel strike, rising linearly to 1 at the next; NaN before
   the first and from the last heel strike on (no complete stride there: a single step, one
   foot-off to the next, has phase NaN throughout and still has its stance and moments).
With measured ground forces (`read_ground_forces`, OpenSim's external-loads layout), the
trajectory covers the window they cover and a foot's stance is where its vertical force exceeds
`GRF_STANCE_N` (20 N, the threshold of subject01's force-plate events) in place of step 4.
Columns of the record that are no coordinate of exosim's model (arms, mtp, knee_angle_*_beta,
...) are listed in `info["ignored"]`.

Thresholds, measured on OpenSim subject01 (treadmill walk, force-plate events from its GRF file):
another model's kinematics put this model's stance foot up to ~17 mm above the floor level
that the other foot sets, and the 6 Hz filter rounds off the landing, so the heel is still
~35 mm up at the force-plate heel strike; the toe passes within ~10 mm of the floor in
mid-swing, but moving forward at > 3 m/s. The toe end is included because the rigid model foot
lifts its forefoot spheres ~60 ms before the recorded foot, which bends at the toes, leaves the
ground. With 40 mm and 0.5 m/s heel strikes come 0-25 ms late and toe-offs within 10 ms of the
force plates, stance fraction 0.62-0.64 (force plates 0.64), for modelled heights 1.75-2.0 m.

A planar record (no pelvis_y, obliquity or hip adduction) cannot bring the body over the stance
foot, so its pelvis residual moment about the forward axis is large (~0.4 Nm/kg RMS for
subject01); the sagittal moments do not depend on it.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Mapping
from dataclasses import dataclass, replace

import mujoco
import numpy as np
from scipy.interpolate import CubicSpline

from exosim.io import (
    DEFAULT_CUTOFF_HZ,
    DEFAULT_REQUIRED,
    Kinematics,
    read_opensim_table,
    resample_and_filter,
)
from exosim.model import FOOT_CONTACTS, SIDES, HumanoidModel, build
from exosim.strides import true_runs
from exosim.subject import Subject
from exosim.trajectory import COORDINATES, INDEX, Trajectory

CONTACT_HEIGHT_M = 0.04  # a foot's lowest point at most this far above its floor, m
CONTACT_SLIP_M_S = 0.5  # and sliding at most this fast against the belt, m/s
FLOOR_PERCENTILE = 5.0  # a foot's floor: this percentile of its lowest point's height, %
MIN_STANCE_S = 0.1  # shorter stance runs are dropped, s
MIN_SWING_S = 0.1  # shorter swing gaps are closed, s
GRF_STANCE_N = 20.0  # with measured forces: stance where a foot's vertical force exceeds this, N
# OpenSim's external-loads columns per foot (its Gait10dof18musc example): the prefix of the
# force (`<prefix>vx`...) and point (`<prefix>px`...) columns.
DEFAULT_GRF_MAP = {"l": "1_ground_force_", "r": "ground_force_"}
# OpenSim ground frame (+X anterior, +Y up, +Z right) to exosim's world (x forward, y left,
# z up): x = X, y = -Z, z = Y, a proper rotation, so it turns torques the same way.
_OPENSIM_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True, eq=False)
class GroundForces:
    """Measured ground reaction wrenches on the feet (force plates), exosim's world frame.

    Attributes:
        time_s: (T,) s, strictly increasing.
        force_n: (T, 2, 3) force of the ground on the left / right foot, N.
        point_m: (T, 2, 3) its point of application (centre of pressure), lab position, m.
        torque_nm: (T, 2, 3) torque about that point (the free moment, mostly vertical), Nm.
        source: where they came from (a path).
    """

    time_s: np.ndarray
    force_n: np.ndarray
    point_m: np.ndarray
    torque_nm: np.ndarray
    source: str

    def stance(self) -> np.ndarray:
        """(T, 2) True where a foot's vertical force exceeds `GRF_STANCE_N`."""
        return self.force_n[..., 2] > GRF_STANCE_N

    def at(self, time_s: np.ndarray) -> GroundForces:
        """The wrenches linearly interpolated at `time_s` (inside `time_s` of the record).

        Raises:
            ValueError: for a time outside the record.
        """
        outside = (time_s < self.time_s[0] - 1e-9) | (time_s > self.time_s[-1] + 1e-9)
        if outside.any():
            raise ValueError(f"{self.source}: the forces cover {self.time_s[0]:.4f}-"
                             f"{self.time_s[-1]:.4f} s; asked for {time_s[outside][0]:.4f} s")

        def resampled(values: np.ndarray) -> np.ndarray:
            flat = values.reshape(len(self.time_s), -1)
            return np.stack([np.interp(time_s, self.time_s, column) for column in flat.T],
                            -1).reshape(len(time_s), *values.shape[1:])

        return GroundForces(time_s=np.asarray(time_s, float), force_n=resampled(self.force_n),
                            point_m=resampled(self.point_m),
                            torque_nm=resampled(self.torque_nm), source=self.source)


def parse_grf_map(text: str) -> dict[str, str]:
    """`l=PREFIX,r=PREFIX` (`exosim id --grf-map`) -> {"l": PREFIX, "r": PREFIX}.

    Raises:
        ValueError: unless both feet, and only they, are given once, each a non-empty prefix.
    """
    pairs = [item.partition("=") for item in text.split(",")]
    found = {side.strip(): prefix.strip() for side, equals, prefix in pairs if equals}
    if (len(pairs) != 2 or len(found) != 2 or set(found) != set(SIDES)
            or not all(found.values())):
        raise ValueError(f"--grf-map {text!r}: give both feet's column prefixes as "
                         f"l=PREFIX,r=PREFIX, e.g. the default "
                         f"l={DEFAULT_GRF_MAP['l']},r={DEFAULT_GRF_MAP['r']}")
    return found


def _torque_prefix(prefix: str) -> str:
    """The torque columns' prefix of a foot whose force columns start with `prefix`: its last
    `force` turned into `torque` (`ground_force_` -> `ground_torque_`, `ground_force_r_` ->
    `ground_torque_r_`), or `prefix` + `torque_` where it has none (`l_` -> `l_torque_`)."""
    head, found, tail = prefix.rpartition("force")
    return f"{head}torque{tail}" if found else f"{prefix}torque_"


def read_ground_forces(path: str | os.PathLike[str],
                       grf_map: Mapping[str, str] = DEFAULT_GRF_MAP) -> GroundForces:
    """Read measured ground forces in OpenSim's external-loads layout (`.mot`/`.sto`).

    Per foot, with `p` its prefix in `grf_map` and `q` its torque prefix (`_torque_prefix`):
    force `p`vx, `p`vy, `p`vz (N), point of application `p`px, `p`py, `p`pz (m) and torque
    `q`x, `q`y, `q`z (Nm), in OpenSim's ground frame (+X anterior, +Y up, +Z right), turned into
    exosim's world frame. A missing value (NaN) is allowed only where the foot is unloaded (its
    vertical force under `GRF_STANCE_N`, or itself missing); that foot's wrench is 0 there.

    Raises:
        ValueError: a malformed file (`io.read_opensim_table`), missing columns (named, with
            the prefixes tried), or a missing value while the foot is loaded.
    """
    table = read_opensim_table(path)
    columns = {}
    for side, prefix in grf_map.items():
        torque = _torque_prefix(prefix)
        names = [f"{prefix}{kind}{axis}" for kind in ("v", "p") for axis in "xyz"]
        names += [f"{torque}{axis}" for axis in "xyz"]
        absent = [name for name in names if name not in table.columns]
        if absent:
            raise ValueError(f"{table.path}: no columns {absent} for foot_{side} (prefix "
                             f"{prefix!r}; say which prefix is which foot with --grf-map "
                             f"l=PREFIX,r=PREFIX); the file has {list(table.columns)}")
        columns[side] = np.stack([table.columns[name] for name in names], -1).reshape(-1, 3, 3)
    wrench = np.stack([columns[side] for side in SIDES], 1)  # (T, 2, force/point/torque, 3)
    unloaded = ~(wrench[:, :, 0, 1] > GRF_STANCE_N)  # OpenSim's vertical is Y; NaN: unloaded
    missing = np.isnan(wrench).any((2, 3))  # (T, 2)
    bad = missing & ~unloaded
    if bad.any():
        i, k = np.argwhere(bad)[0]
        raise ValueError(f"{table.path}: a missing value (NaN) for foot_{SIDES[k]} at time "
                         f"{table.time_s[i]:.4f} s while it carries "
                         f"{wrench[i, k, 0, 1]:.1f} N; only an unloaded foot (under "
                         f"{GRF_STANCE_N:g} N) may miss values")
    wrench[missing] = 0.0
    world = wrench @ _OPENSIM_TO_WORLD.T
    return GroundForces(time_s=table.time_s, force_n=world[:, :, 0], point_m=world[:, :, 1],
                        torque_nm=world[:, :, 2], source=table.path)


def _foot_points(built: HumanoidModel, trajectory: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """World positions and velocities (T, 2, 4, 3) of each foot's (left, right) candidate contact
    points: the bottoms of its `FOOT_CONTACTS` spheres, then its sole's toe end; m, m/s."""
    model = built.model
    data = mujoco.MjData(model)
    qpos, qvel, _ = trajectory.mujoco_state(model)
    spheres = [[model.geom(f"{c}_{s}").id for c in FOOT_CONTACTS] for s in SIDES]
    toes = [model.site(f"sole_toe_{s}").id for s in SIDES]
    n = len(trajectory)
    points, velocities = np.empty((n, 2, 4, 3)), np.empty((n, 2, 4, 3))
    jacobian = np.empty((3, model.nv))
    for i in range(n):
        data.qpos[:] = qpos[i]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        for k in range(2):
            points[i, k, :3] = data.geom_xpos[spheres[k]]
            points[i, k, :3, 2] -= model.geom_size[spheres[k], 0]
            points[i, k, 3] = data.site_xpos[toes[k]]
            bodies = [*model.geom_bodyid[spheres[k]], model.site_bodyid[toes[k]]]
            for j, body in enumerate(bodies):
                mujoco.mj_jac(model, data, jacobian, None, points[i, k, j], body)
                velocities[i, k, j] = jacobian @ qvel[i]
    return points, velocities


def _debounce(mask: np.ndarray, min_on: int, min_off: int) -> np.ndarray:
    """Close interior False gaps shorter than `min_off` samples, then drop interior True runs
    shorter than `min_on`; runs touching either end of the record are kept."""
    out = mask.copy()
    for value, shortest in ((False, min_off), (True, min_on)):
        starts, ends = true_runs(out == value)
        for start, end in zip(starts, ends, strict=True):
            if start > 0 and end < len(out) and end - start < shortest:
                out[start:end] = not value
    return out


def _stance_from_motion(height_m: np.ndarray, velocity_m_s: np.ndarray, rate_hz: float,
                        ) -> tuple[np.ndarray, float]:
    """(T, 2) stance of each foot from its lowest point's height above its own floor (T, 2), m,
    and velocity (T, 2, 3), m/s (step 4 of the module docstring), and the belt speed the slip is
    measured against, m/s."""
    near = height_m < CONTACT_HEIGHT_M
    belt = float(np.median(-velocity_m_s[..., 0][near]))
    slip = np.hypot(velocity_m_s[..., 0] + belt, velocity_m_s[..., 1])
    return _debounced(near & (slip < CONTACT_SLIP_M_S), rate_hz), belt


def _debounced(contact: np.ndarray, rate_hz: float) -> np.ndarray:
    """(T, 2) `contact` with swing gaps under `MIN_SWING_S` closed and stance runs under
    `MIN_STANCE_S` dropped, per foot (`_debounce`)."""
    min_on, min_off = (round(s * rate_hz) for s in (MIN_STANCE_S, MIN_SWING_S))
    return np.stack([_debounce(contact[:, k], min_on, min_off) for k in range(2)], axis=1)


def _common_window(time_s: np.ndarray, grf: GroundForces, source: str) -> np.ndarray:
    """The samples of `time_s` that the forces cover.

    Raises:
        ValueError: where fewer than 2 are.
    """
    inside = time_s[(time_s >= grf.time_s[0] - 1e-9) & (time_s <= grf.time_s[-1] + 1e-9)]
    if len(inside) < 2:
        raise ValueError(f"{grf.source}: the forces cover {grf.time_s[0]:.3f}-"
                         f"{grf.time_s[-1]:.3f} s, the kinematics {source} "
                         f"{time_s[0]:.3f}-{time_s[-1]:.3f} s: no common window")
    return inside


def _heel_strikes(stance: np.ndarray) -> np.ndarray:
    """Indices of the first samples of one foot's stance runs (not one at the record's start)."""
    return np.flatnonzero(stance[1:] & ~stance[:-1]) + 1


def _phase(strikes: np.ndarray, n: int) -> np.ndarray:
    """(n,) phase of one leg: linear 0 -> 1 between successive heel strikes, NaN elsewhere."""
    phase = np.full(n, np.nan)
    for start, end in itertools.pairwise(strikes):
        phase[start:end] = np.arange(end - start) / (end - start)
    return phase


def trajectory_from_kinematics(kin: Kinematics, subject: Subject, rate_hz: float = 100.0,
                               cutoff_hz: float | None = DEFAULT_CUTOFF_HZ,
                               built: HumanoidModel | None = None,
                               grf: GroundForces | None = None) -> Trajectory:
    """The `Trajectory` of recorded kinematics on `subject`'s model (see the module docstring).

    Args:
        kin: the record (`io.read_kinematics`), humanoid coordinates in rad and m.
        subject: the person whose model carries the motion.
        rate_hz: sampling rate of the result, Hz.
        cutoff_hz: low-pass cut-off of the zero-lag Butterworth filter, Hz; None: no filter.
        built: the model the feet are posed on; default `build(subject, exo=None,
            scene="none")`.
        grf: measured ground forces: the trajectory is cut to the window they cover (after
            filtering the whole record) and a foot is in stance where its vertical force
            exceeds `GRF_STANCE_N` (debounced as in step 4), in place of step 4.

    Returns:
        The trajectory; `info` holds `source`, `missing` (coordinates set to 0), `ignored` (the
        record's other columns, e.g. arms, mtp, knee_angle_*_beta), `cutoff_hz`,
        `vertical_offset_m` (added to pelvis_z), `floor_m` (per leg, the floor level of step 4),
        `belt_speed_m_s`, `stance_from` (`motion` or `forces`), `strides` (complete strides per
        leg, 0 in a single step) and `stance_fraction` (per leg, over its complete strides; None
        without one).

    Raises:
        ValueError: the sagittal hip angles are missing, a bad rate or cut-off, no common window
            of kinematics and forces, or neither foot ever touches its floor (or, with forces,
            is loaded).
    """
    absent = [name for name in DEFAULT_REQUIRED if name not in kin.coordinates]
    if absent:
        raise ValueError(f"{kin.source}: missing coordinates {absent}; inverse dynamics of a "
                         f"record needs at least {list(DEFAULT_REQUIRED)}")
    filtered = resample_and_filter(kin, rate_hz, cutoff_hz)
    time = filtered.time_s
    q = np.zeros((len(time), len(COORDINATES)))
    for name, values in filtered.coordinates.items():
        q[:, INDEX[name]] = values
    spline = CubicSpline(time, q, axis=0)
    if grf is not None:
        time = _common_window(time, grf, kin.source)
        q = spline(time)
    n = len(time)
    trajectory = Trajectory(time_s=time, q=q, qd=spline(time, 1), qdd=spline(time, 2),
                            belt_speed_m_s=np.zeros(n), phase=np.full((n, 2), np.nan),
                            stance=np.zeros((n, 2), bool), subject=subject, rate_hz=rate_hz)

    built = build(subject, exo=None, scene="none") if built is None else built
    points, velocities = _foot_points(built, trajectory)
    offset = -float(points[:, :, :3, 2].min())
    q[:, INDEX["pelvis_z"]] += offset
    points[..., 2] += offset
    lowest = points[..., 2].argmin(axis=2)[..., None, None]  # (T, 2, 1, 1)
    height = np.take_along_axis(points, lowest, axis=2)[:, :, 0, 2]  # (T, 2)
    velocity = np.take_along_axis(velocities, lowest, axis=2)[:, :, 0]  # (T, 2, 3)
    # The floor from the spheres only: the toe end dips below it as the rigid foot rolls over.
    floor = np.percentile(points[:, :, :3, 2].min(axis=2), FLOOR_PERCENTILE, axis=0)  # (2,)
    if grf is not None:
        stance = _debounced(grf.at(time).stance(), rate_hz)
        if not stance.any():
            raise ValueError(f"{grf.source}: neither foot's vertical force exceeds "
                             f"{GRF_STANCE_N:g} N in {time[0]:.3f}-{time[-1]:.3f} s")
    else:
        stance, belt = _stance_from_motion(height - floor, velocity, rate_hz)
    if not stance.any():
        raise ValueError(f"{kin.source}: no stance detected: neither foot's lowest point comes "
                         f"within {CONTACT_HEIGHT_M * 1000:.0f} mm of its floor (its "
                         f"{FLOOR_PERCENTILE:g}th-percentile height) sliding under "
                         f"{CONTACT_SLIP_M_S} m/s against the belt ({belt:.2f} m/s)")
    strikes = [_heel_strikes(stance[:, k]) for k in range(2)]
    strides = {side: max(len(strikes[k]) - 1, 0) for k, side in enumerate(SIDES)}
    phase = np.stack([_phase(strikes[k], n) for k in range(2)], axis=1)
    belt_speed = float(np.mean(-velocity[..., 0][stance]))
    covered = ~np.isnan(phase)
    info = {"protocol": "recorded", "source": kin.source,
            "missing": [name for name in COORDINATES if name not in kin.coordinates],
            "ignored": list(kin.extras), "cutoff_hz": cutoff_hz, "vertical_offset_m": offset,
            "floor_m": dict(zip(SIDES, floor.tolist(), strict=True)),
            "belt_speed_m_s": belt_speed, "stance_from": "motion" if grf is None else "forces",
            "strides": strides,
            "stance_fraction": {side: float(stance[covered[:, k], k].mean())
                                if covered[:, k].any() else None
                                for k, side in enumerate(SIDES)}}
    return replace(trajectory, q=q, belt_speed_m_s=np.full(n, belt_speed), phase=phase,
                   stance=stance, info=info)
