"""Recorded kinematics (OpenSim subject01, tests/data): trajectory, `exosim id`, comparison."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from exosim.dynamics import inverse_dynamics
from exosim.io import DEFAULT_CUTOFF_HZ, Kinematics, read_kinematics, read_opensim_table
from exosim.measured import (
    DEFAULT_GRF_MAP,
    GRF_STANCE_N,
    GroundForces,
    read_ground_forces,
    trajectory_from_kinematics,
)
from exosim.model import FOOT_CONTACTS, SIDES, HumanoidModel, build
from exosim.subject import Subject
from exosim.trajectory import COORDINATES

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data"
IK, ID = DATA / "subject01_walk_IK.mot", DATA / "subject01_walk_ID.sto"
GRF = DATA / "subject01_walk_grf.mot"
SUBJECT = Subject(height_m=1.9, mass_kg=72.6, name="subject01")
RIGHT_STRIKES_S = (0.6183, 1.8533)  # force plates, tests/data/README.md


@pytest.fixture(scope="module")
def trajectory():
    return trajectory_from_kinematics(read_kinematics(IK), SUBJECT)


def write_mot(path: Path, columns: dict[str, np.ndarray]) -> Path:
    names = list(columns)
    rows = np.column_stack([columns[name] for name in names])
    header = (f"Coordinates\nversion=1\nnRows={len(rows)}\nnColumns={len(names)}\ninDegrees=yes\n"
              f"endheader\n")
    body = "\n".join("\t".join(f"{v:.8f}" for v in row) for row in rows)
    path.write_text(header + "\t".join(names) + "\n" + body + "\n")
    return path


def test_stance_detection_finds_the_strides_of_the_force_plates(trajectory):
    for k, side in enumerate(SIDES):
        assert 1 <= trajectory.info["strides"][side] <= 3
        assert 0.55 <= trajectory.info["stance_fraction"][side] <= 0.7
        phase = trajectory.phase[:, k]
        covered = ~np.isnan(phase)
        assert covered.any() and (phase[covered] >= 0).all() and (phase[covered] < 1).all()
    strikes = trajectory.time_s[trajectory.heel_strikes()[:, 1]]
    np.testing.assert_allclose(strikes, RIGHT_STRIKES_S, atol=0.05)
    assert 0.9 < trajectory.info["belt_speed_m_s"] < 1.5  # a treadmill walk
    assert "pelvis_y" in trajectory.info["missing"]  # planar record


def test_lowest_contact_sphere_touches_the_floor(trajectory):
    model = build(SUBJECT, exo=None, scene="none").model
    data = mujoco.MjData(model)
    qpos, _, _ = trajectory.mujoco_state(model)
    spheres = [model.geom(f"{c}_{s}").id for c in FOOT_CONTACTS for s in SIDES]
    lowest = np.inf
    for row in qpos:
        data.qpos[:] = row
        mujoco.mj_kinematics(model, data)
        lowest = min(lowest, np.min(data.geom_xpos[spheres, 2] - model.geom_size[spheres, 0]))
    assert abs(lowest) < 1e-3


def test_spline_derivatives_agree_with_finite_differences(trajectory):
    dt = 1.0 / trajectory.rate_hz
    q = trajectory.q  # the filtered samples (pelvis_z shifted by a constant)
    first = (q[2:] - q[:-2]) / (2 * dt)
    second = (q[2:] - 2 * q[1:-1] + q[:-2]) / dt**2
    for differences, analytic in ((first, trajectory.qd[1:-1]), (second, trajectory.qdd[1:-1])):
        error = np.abs(differences - analytic).max(axis=0) / (np.abs(analytic).max(axis=0) + 1e-9)
        assert error.max() < 0.05, COORDINATES[int(np.argmax(error))]


def test_missing_hips_or_no_stance_is_a_clear_error():
    kin = read_kinematics(IK)
    # The whole body shaken fore and aft at 2 Hz, +-0.5 m: the feet slide at up to 6 m/s and
    # never stay slow for the shortest stance.
    shaken = {**kin.coordinates,
              "pelvis_x": kin.coordinates["pelvis_x"] + 0.5 * np.sin(4 * np.pi * kin.time_s)}
    with pytest.raises(ValueError, match="no stance detected: neither foot's lowest point"):
        trajectory_from_kinematics(Kinematics(kin.time_s, shaken, {}, "shaken"), SUBJECT)
    hipless = Kinematics(kin.time_s, {k: v for k, v in kin.coordinates.items()
                                      if not k.startswith("hip")}, {}, "hipless")
    with pytest.raises(ValueError, match=r"missing coordinates .*hip_flexion_l"):
        trajectory_from_kinematics(hipless, SUBJECT)


def test_malformed_mot_is_a_clear_error(tmp_path):
    columns = read_opensim_table(IK).columns
    no_hips = {k: v for k, v in columns.items() if not k.startswith("hip_flexion")}
    with pytest.raises(ValueError, match=r"missing required columns.*hip_flexion_l"):
        read_kinematics(write_mot(tmp_path / "no_hips.mot", no_hips))
    with_nan = {**columns, "knee_angle_r": np.where(np.arange(151) == 40, np.nan,
                                                    columns["knee_angle_r"])}
    with pytest.raises(ValueError, match="'knee_angle_r' is not finite"):
        read_kinematics(write_mot(tmp_path / "nan.mot", with_nan))


def run_id(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "exosim", "id", "--mass", "72.6",
                           "--height", "1.9", *args], capture_output=True, text=True,
                          check=False)


def test_id_cli_writes_the_gait_columns(tmp_path):
    out = tmp_path / "id.csv"
    result = run_id("--kinematics", str(IK), "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert "hip moment peaks" in result.stdout and "residual moment RMS" in result.stdout
    lines = out.read_text().splitlines()
    header = lines[0].split(",")
    assert len(lines) == 1 + 251  # 2.5 s at 100 Hz
    for column in ("time_s", "hip_flexion_moment_l_nm_per_kg", "grf_vertical_r_bw",
                   "heel_strike_l", "residual_force_bw"):
        assert column in header


@pytest.mark.parametrize(("make", "message"), [
    (lambda tmp: tmp / "absent.mot", "No such file or directory"),
    (lambda tmp: write_mot(tmp / "nan.mot", {**read_opensim_table(IK).columns,
                                              "pelvis_ty": np.full(151, np.nan)}),
     "'pelvis_ty' is not finite"),
])
def test_id_cli_bad_input_exits_2_without_output(tmp_path, make, message):
    out = tmp_path / "id.csv"
    result = run_id("--kinematics", str(make(tmp_path)), "--out", str(out))
    assert result.returncode == 2
    assert message in result.stderr
    assert not out.exists()


def compare_module():
    spec = importlib.util.spec_from_file_location(
        "compare_opensim_subject01", REPO / "scripts" / "compare_opensim_subject01.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_comparison_with_opensim_inverse_dynamics():
    comparison = compare_module().compare(IK, ID, mass_kg=72.6, height_m=1.9)
    assert len(comparison["time_s"]) >= 140
    for side in SIDES:
        # Kinematics only, hip: measured r 0.92 (l) / 0.95 (r), RMSE 0.14 / 0.10 Nm/kg.
        assert comparison[f"correlation_hip_{side}"] > 0.7
        assert comparison[f"rmse_hip_{side}_nm_per_kg"] < 0.6


def test_measured_forces_reproduce_opensim_inverse_dynamics():
    """The same kinematics and force plates as OpenSim's ID. Measured (1.9 m): r hip 0.983 /
    0.980, knee 0.997 / 0.997, ankle 0.998 / 0.999 (l / r); RMSE hip 0.08 / 0.09, knee 0.03 /
    0.04, ankle 0.10 / 0.12 Nm/kg. The hip is held to 0.97, not 0.98: exosim's segments come from
    height and mass tables, not subject01.osim (torso 35.7 vs 33.1 kg, pelvis 8.1 vs 11.4 kg,
    thigh 10.3 vs 9.0 kg), the height is uncertain (hip r 0.985 at 1.8 m, 0.96-0.97 at 2.0 m),
    and the one registration shift balances the whole body, trunk included, leaving the
    stance hip moment 0.07 Nm/kg more extensor than OpenSim's."""
    comparison = compare_module().compare(IK, ID, mass_kg=72.6, height_m=1.9, grf_path=GRF)
    assert len(comparison["time_s"]) >= 140
    for side in SIDES:
        assert comparison[f"correlation_hip_{side}"] > 0.97
        assert comparison[f"rmse_hip_{side}_nm_per_kg"] < 0.15
        for joint in ("knee", "ankle"):
            assert comparison[f"correlation_{joint}_{side}"] > 0.98
            assert comparison[f"rmse_{joint}_{side}_nm_per_kg"] < 0.2
    # gait2392's hip joints lie 70.7 mm behind its pelvis origin (unscaled), exosim's under it.
    assert 0.05 < comparison["cop_shift_m"][0] < 0.09
    # What the measured forces leave unbalanced: OpenSim's own pelvis residual is 0.046 BW RMS.
    assert comparison["residual_force_rms_bw"] < 0.1


def test_measured_forces_set_the_stance_of_the_force_plates():
    grf = read_ground_forces(GRF)
    trajectory = trajectory_from_kinematics(read_kinematics(IK), SUBJECT, grf=grf)
    assert trajectory.info["stance_from"] == "forces"
    strikes = trajectory.time_s[trajectory.heel_strikes()[:, 1]]
    np.testing.assert_allclose(strikes, RIGHT_STRIKES_S, atol=0.011)  # one sample at 100 Hz
    # The frame: OpenSim's +Y up is z, +Z right is -y; the right foot stands right of the left.
    loaded = grf.stance().all(1)
    assert (grf.force_n[..., 2][grf.stance()] > 0).all()
    assert (grf.point_m[loaded, 1, 1] < grf.point_m[loaded, 0, 1]).all()


def test_the_estimate_s_own_wrenches_applied_as_measured_give_its_moments():
    """Feeding the kinematics-only estimate's foot wrenches back as measured forces applies them
    at the same feet: the same joint moments, no registration shift (they already balance the
    motion) and the same residuals."""
    trajectory = trajectory_from_kinematics(read_kinematics(IK), SUBJECT)
    built = build(SUBJECT, exo=None, scene="none")
    estimate = inverse_dynamics(built, trajectory)
    cop = np.nan_to_num(estimate.cop_m)
    torque = np.zeros_like(estimate.grf_n)
    torque[..., 2] = estimate.free_moment_nm
    forces = GroundForces(time_s=trajectory.time_s, force_n=estimate.grf_n, point_m=cop,
                          torque_nm=torque, source="estimate")
    measured = inverse_dynamics(built, trajectory, forces)
    assert np.abs(measured.cop_shift_m).max() < 2e-3  # m
    np.testing.assert_allclose(measured.moment_nm, estimate.moment_nm, atol=0.2)  # Nm
    np.testing.assert_allclose(measured.residual_moment_nm, estimate.residual_moment_nm,
                               atol=0.2)


def opensim_grf_columns(prefixes: dict[str, tuple[str, str]]) -> dict[str, np.ndarray]:
    """subject01's force-plate columns renamed to other (force, torque) prefixes per foot."""
    columns = read_opensim_table(GRF).columns
    renamed = {"time": columns["time"]}
    for side, (force, torque) in prefixes.items():
        default = DEFAULT_GRF_MAP[side]
        default_torque = default.replace("force", "torque")
        for name, values in columns.items():
            if name.startswith(default):
                renamed[force + name.removeprefix(default)] = values
            elif name.startswith(default_torque):
                renamed[torque + name.removeprefix(default_torque)] = values
    return renamed


def test_grf_map_names_other_labs_columns_and_a_window_of_forces_is_enough(tmp_path, plain):
    """Rajagopal-style columns (ground_force_l_vx, ground_torque_l_x) read with --grf-map give
    the default reading; forces covering 0.5-1.5 s only cut the record to that window, with the
    moments of the whole record there."""
    prefixes = {"l": "ground_force_l_", "r": "ground_force_r_"}
    path = write_mot(tmp_path / "grf.mot", opensim_grf_columns(
        {side: (prefix, f"ground_torque_{side}_") for side, prefix in prefixes.items()}))
    renamed, default = read_ground_forces(path, prefixes), read_ground_forces(GRF)
    for field in ("force_n", "point_m", "torque_nm"):
        np.testing.assert_allclose(getattr(renamed, field), getattr(default, field), atol=1e-6)
    with pytest.raises(ValueError, match=r"no columns \['1_ground_force_vx'.*--grf-map"):
        read_ground_forces(path)
    columns = read_opensim_table(GRF).columns
    window = (columns["time"] >= 0.5) & (columns["time"] <= 1.5)
    part = write_mot(tmp_path / "part.mot", {k: v[window] for k, v in columns.items()})
    whole = trajectory_from_kinematics(read_kinematics(IK), SUBJECT, grf=default)
    cut = trajectory_from_kinematics(read_kinematics(IK), SUBJECT, grf=read_ground_forces(part))
    assert cut.time_s[0] >= 0.5 and cut.time_s[-1] <= 1.5 and len(cut) >= 99
    built = build(SUBJECT, exo=None, scene="none")
    ours = inverse_dynamics(built, cut, read_ground_forces(part))
    theirs = inverse_dynamics(built, whole, default)
    at = np.searchsorted(whole.time_s, cut.time_s - 1e-9)
    np.testing.assert_array_equal(cut.stance, whole.stance[at])
    # Nm/kg; the registration shift is fitted on the window (the sagittal moments measured
    # within 0.031; the frontal ones, of a planar record that cannot balance, within 0.16).
    gap = max(np.abs(ours.moment(joint) - theirs.moment(joint)[at]).max() for joint in SAGITTAL)
    assert gap / ours.mass_kg < 0.05


def test_missing_force_values_only_where_the_foot_is_unloaded(tmp_path):
    columns = read_opensim_table(GRF).columns
    swing = columns["1_ground_force_vy"] < GRF_STANCE_N  # left foot unloaded
    gaps = {**columns, "1_ground_force_px": np.where(swing, np.nan, columns["1_ground_force_px"])}
    forces = read_ground_forces(write_mot(tmp_path / "gaps.mot", gaps))
    assert np.isfinite(forces.point_m).all() and (forces.force_n[swing, 0] == 0).all()
    loaded = np.flatnonzero(~swing)[10]
    bad = {**columns, "ground_force_vx": columns["ground_force_vx"].copy(),
           "1_ground_force_vx": np.where(np.arange(len(swing)) == loaded, np.nan,
                                         columns["1_ground_force_vx"])}
    with pytest.raises(ValueError, match=r"missing value \(NaN\) for foot_l at time"):
        read_ground_forces(write_mot(tmp_path / "bad.mot", bad))


def test_id_cli_with_measured_forces(tmp_path):
    out = tmp_path / "id.csv"
    result = run_id("--kinematics", str(IK), "--grf", str(GRF), "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert "measured" in result.stdout and "CoPs shifted" in result.stdout
    mapped = write_mot(tmp_path / "grf.mot", opensim_grf_columns(
        {side: (f"{side}_", f"{side}_torque_") for side in SIDES}))
    result = run_id("--kinematics", str(IK), "--grf", str(mapped), "--grf-map", "l=l_,r=r_")
    assert result.returncode == 0, result.stderr
    for args, message in ((("--grf-map", "l=l_,r=r_"), "names the columns of a --grf file"),
                          (("--grf", str(GRF), "--grf-map", "l=l_"), "give both feet's"),
                          (("--grf", str(mapped)), "say which prefix is which foot")):
        result = run_id("--kinematics", str(IK), *args)
        assert result.returncode == 2 and message in result.stderr, result.stderr


# Records of other labs' models, made from subject01 (generated here, not measured).
SAGITTAL = tuple(f"{joint}_{side}" for joint in ("hip_flexion", "knee_flexion",
                                                  "ankle_dorsiflexion") for side in SIDES)
# Rajagopal-2016-style columns exosim has no coordinate for (moving, so that using them shows).
FULL_BODY_EXTRAS = ("knee_angle_r_beta", "knee_angle_l_beta", "mtp_angle_r", "mtp_angle_l",
                    "arm_flex_r", "arm_add_r", "elbow_flex_r", "pro_sup_r", "arm_flex_l",
                    "elbow_flex_l")


@pytest.fixture(scope="module")
def plain(trajectory):
    """subject01's trajectory and inverse dynamics."""
    return trajectory, inverse_dynamics(build(SUBJECT, exo=None, scene="none"), trajectory)


def run_record(path: Path, built: HumanoidModel | None = None):
    built = build(SUBJECT, exo=None, scene="none") if built is None else built
    trajectory = trajectory_from_kinematics(read_kinematics(path), SUBJECT, built=built)
    return trajectory, inverse_dynamics(built, trajectory)


def moment_gap(trajectory, result, plain, where=None) -> dict[str, float]:
    """Per sagittal joint, the largest |moment - plain's| (Nm/kg) over `where` (default all),
    plain's moments taken at the same times."""
    base, base_result = plain
    where = np.ones(len(trajectory), bool) if where is None else where
    return {joint: float(np.abs(
        result.moment(joint)[where] - np.interp(trajectory.time_s[where], base.time_s,
                                                base_result.moment(joint)))
        .max() / result.mass_kg) for joint in SAGITTAL}


def away_from_events(trajectory, base, margin_s: float) -> np.ndarray:
    """(T,) samples of `trajectory` more than `margin_s` from a stance change in it or `base`."""
    events = np.concatenate([x.time_s[1:][np.diff(x.stance, axis=0).any(1)]
                             for x in (trajectory, base)])
    return (np.abs(trajectory.time_s[:, None] - events) > margin_s).all(1)


def test_full_body_record_imports_and_lists_what_it_ignores(tmp_path, plain):
    columns = read_opensim_table(IK).columns
    time = columns["time"]
    zero = np.zeros_like(time)
    unused = {"pelvis_list": zero, "pelvis_rotation": zero, "pelvis_tz": zero,
              "lumbar_bending": zero, "lumbar_rotation": zero,
              **{f"{joint}_{side}": zero for joint in ("hip_adduction", "hip_rotation",
                                                       "subtalar_angle") for side in SIDES}}
    extras = {name: 20 * np.sin(3 * time + k) for k, name in enumerate(FULL_BODY_EXTRAS)}
    extras |= {f"knee_angle_{side}_beta": columns[f"knee_angle_{side}"] for side in SIDES}
    trajectory, result = run_record(write_mot(tmp_path / "full.mot",
                                              {**columns, **unused, **extras}))
    assert trajectory.info["ignored"] == list(FULL_BODY_EXTRAS)
    assert trajectory.info["missing"] == []
    np.testing.assert_array_equal(trajectory.stance, plain[0].stance)
    assert max(moment_gap(trajectory, result, plain).values()) < 1e-9
    cli = run_id("--kinematics", str(tmp_path / "full.mot"))
    assert cli.returncode == 0, cli.stderr
    assert f"ignored columns (no coordinate of exosim's model): " \
           f"{', '.join(FULL_BODY_EXTRAS)}" in cli.stdout


def test_turned_and_overground_records_give_the_same_moments(tmp_path, plain):
    """The walk turned by 180 deg about the vertical (pelvis_rotation, pelvis_tx negated), and
    carried forward at the belt's speed (overground: pelvis_tx advancing, feet still in stance):
    neither changes the physics, so stance and moments are the plain record's."""
    columns = read_opensim_table(IK).columns
    time = columns["time"]
    belt = plain[0].info["belt_speed_m_s"]
    turned = {**columns, "pelvis_tx": -columns["pelvis_tx"],
              "pelvis_rotation": np.full_like(time, 180.0)}
    overground = {**columns, "pelvis_tx": columns["pelvis_tx"] + belt * (time - time[0])}
    for name, record, expected_belt in (("turned", turned, -belt), ("overground", overground, 0)):
        trajectory, result = run_record(write_mot(tmp_path / f"{name}.mot", record))
        assert trajectory.info["belt_speed_m_s"] == pytest.approx(expected_belt, abs=0.01)
        np.testing.assert_array_equal(trajectory.stance, plain[0].stance)
        # .mot values carry 8 decimals: 1e-8 m of pelvis_tx is ~1e-4 m/s^2 at 100 Hz.
        assert max(moment_gap(trajectory, result, plain).values()) < 1e-3, name


@pytest.mark.parametrize(("start_s", "stop_s"), [(0.16, 0.79), (0.79, 1.41)])
def test_single_step_imports_with_the_moments_of_the_whole_record(tmp_path, plain, start_s,
                                                                  stop_s):
    """One step, one foot-off to the other's (force plates: right off 0.165 s, left off 0.788 s,
    right off 1.41 s), as overground labs record it: the stance and, in single support away
    from the filter's edges, the moments of the whole record."""
    columns = read_opensim_table(IK).columns
    window = (columns["time"] >= start_s) & (columns["time"] <= stop_s)
    path = write_mot(tmp_path / "step.mot", {k: v[window] for k, v in columns.items()})
    trajectory, result = run_record(path)
    assert trajectory.info["strides"] == {"l": 0, "r": 0}
    assert np.isnan(trajectory.phase).all()
    assert trajectory.stance.any(0).all()  # both feet down in a step
    base = plain[0]
    base_stance = base.stance[np.searchsorted(base.time_s, trajectory.time_s - 1e-9)]
    assert (trajectory.stance != base_stance).sum(0).max() <= 2
    edge = 1 / DEFAULT_CUTOFF_HZ  # s: the filter's start-up differs from the whole record's
    single = ((trajectory.stance.sum(1) == 1) & away_from_events(trajectory, base, 0.03)
              & (trajectory.time_s > start_s + edge) & (trajectory.time_s < stop_s - edge))
    assert single.sum() >= 20
    assert max(moment_gap(trajectory, result, plain, single).values()) < 0.04
    cli = run_id("--kinematics", str(path))
    assert cli.returncode == 0, cli.stderr
    assert "0 (peaks over the whole record)" in cli.stdout


def test_a_foot_that_another_geometry_puts_higher_still_finds_its_stance(plain):
    """The right shank 45 mm shorter, as another model's kinematics may place a foot: a single
    floor level for both feet would see the right foot never within 40 mm of it."""
    built = build(SUBJECT, exo=None, scene="none")
    spec = built.spec.copy()
    spec.body("foot_r").pos = [0.0, 0.0, -built.dims.shank_m + 0.045]
    higher = HumanoidModel(spec.compile(), spec, built.subject, None, built.dims, built.scene)
    trajectory, result = run_record(IK, higher)
    floor = trajectory.info["floor_m"]
    assert floor["r"] - floor["l"] == pytest.approx(0.045 + plain[0].info["floor_m"]["r"]
                                                    - plain[0].info["floor_m"]["l"], abs=0.005)
    assert (trajectory.stance != plain[0].stance).sum(0).max() <= 4  # 1 sample per event
    away = away_from_events(trajectory, plain[0], 0.03)
    gap = moment_gap(trajectory, result, plain, away)
    assert max(gap[f"hip_flexion_{side}"] for side in SIDES) < 0.1
