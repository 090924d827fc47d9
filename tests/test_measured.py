"""Recorded kinematics (OpenSim subject01, tests/data): trajectory, `exosim id`, comparison."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from exosim.io import Kinematics, read_kinematics, read_opensim_table
from exosim.measured import trajectory_from_kinematics
from exosim.model import FOOT_CONTACTS, SIDES, build
from exosim.subject import Subject
from exosim.trajectory import COORDINATES

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data"
IK, ID = DATA / "subject01_walk_IK.mot", DATA / "subject01_walk_ID.sto"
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


def test_short_record_or_missing_hips_is_a_clear_error():
    kin = read_kinematics(IK)
    head = kin.time_s < 0.8
    short = Kinematics(kin.time_s[head], {k: v[head] for k, v in kin.coordinates.items()}, {},
                       "short")
    with pytest.raises(ValueError, match="no complete stride"):
        trajectory_from_kinematics(short, SUBJECT)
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


def test_comparison_with_opensim_inverse_dynamics():
    spec = importlib.util.spec_from_file_location(
        "compare_opensim_subject01", REPO / "scripts" / "compare_opensim_subject01.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    comparison = module.compare(IK, ID, mass_kg=72.6, height_m=1.9)
    assert len(comparison["time_s"]) >= 140
    for side in SIDES:
        # Measured 0.82 (l) / 0.86 (r), RMSE 0.45 / 0.38 Nm/kg; outside double support the
        # agreement is far closer (r 0.92 / 0.98).
        assert comparison[f"correlation_{side}"] > 0.7
        assert comparison[f"rmse_{side}_nm_per_kg"] < 0.6
