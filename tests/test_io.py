"""Tests of exosim.io: OpenSim/CSV parsing, unit and sign conversion, filtering, atomic writes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from exosim.files import write_csv_atomic
from exosim.io import (
    Kinematics,
    read_csv_table,
    read_kinematics,
    read_opensim_table,
    resample_and_filter,
)

DATA = Path(__file__).parent / "data"
IK_MOT = DATA / "subject01_walk_IK.mot"
ID_STO = DATA / "subject01_walk_ID.sto"
RIGHT_FOOT_OFF_S, RIGHT_FOOT_STRIKE_S = 0.165, 0.6183  # subject01 right swing (tests/data/README)

# humanoid coordinate -> (OpenSim column, sign, angular), written out independently of exosim.io
OPENSIM_OF = {
    "pelvis_x": ("pelvis_tx", 1, False), "pelvis_y": ("pelvis_tz", -1, False),
    "pelvis_z": ("pelvis_ty", 1, False), "pelvis_tilt": ("pelvis_tilt", -1, True),
    "pelvis_obliquity": ("pelvis_list", 1, True), "pelvis_rotation": ("pelvis_rotation", 1, True),
    "hip_flexion_r": ("hip_flexion_r", 1, True), "hip_adduction_l": ("hip_adduction_l", 1, True),
    "hip_rotation_r": ("hip_rotation_r", 1, True), "hip_flexion_l": ("hip_flexion_l", 1, True),
    "knee_flexion_r": ("knee_angle_r", -1, True), "knee_flexion_l": ("knee_angle_l", -1, True),
    "ankle_dorsiflexion_l": ("ankle_angle_l", 1, True),
    "lumbar_extension": ("lumbar_extension", 1, True),
    "lumbar_bending": ("lumbar_bending", 1, True),
}


def write_mot(path: Path, columns: dict[str, np.ndarray], in_degrees: bool,
              header: str | None = None) -> Path:
    """Write OpenSim columns (first one `time`) as a tab-separated .mot."""
    n = len(next(iter(columns.values())))
    head = header if header is not None else (
        f"Coordinates\nversion=1\nnRows={n}\nnColumns={len(columns)}\n"
        f"inDegrees={'yes' if in_degrees else 'no'}\nendheader\n")
    rows = "\n".join("\t".join(f"{v:.12g}" for v in row) for row in zip(*columns.values(),
                                                                          strict=True))
    path.write_text(head + "\t".join(columns) + "\n" + rows + "\n")
    return path


def humanoid_motion() -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """A smooth made-up motion in humanoid conventions (rad, m)."""
    time = np.linspace(0.0, 1.0, 51)
    phase = 2 * np.pi * time
    motion = {name: 0.1 * (k + 1) * np.sin(phase + k) for k, name in enumerate(OPENSIM_OF)}
    motion["pelvis_z"] = 0.95 + 0.02 * np.cos(2 * phase)
    motion["knee_flexion_r"] = 0.6 + 0.5 * np.sin(phase)  # flexed: OpenSim knee_angle negative
    return time, motion


def to_opensim(time: np.ndarray, motion: dict[str, np.ndarray],
               in_degrees: bool) -> dict[str, np.ndarray]:
    columns = {"time": time}
    for name, values in motion.items():
        os_name, sign, angular = OPENSIM_OF[name]
        columns[os_name] = sign * (np.rad2deg(values) if angular and in_degrees else values)
    return columns


@pytest.mark.parametrize("in_degrees", [True, False])
def test_mot_round_trip_converts_units_and_signs(tmp_path: Path, in_degrees: bool) -> None:
    time, motion = humanoid_motion()
    columns = to_opensim(time, motion, in_degrees)
    columns["mtp_angle_r"] = np.full_like(time, 7.0)  # no humanoid coordinate: kept as extra
    path = write_mot(tmp_path / "walk.mot", columns, in_degrees)

    kin = read_kinematics(path)

    np.testing.assert_allclose(kin.time_s, time)
    assert set(kin.coordinates) == set(motion)
    for name, expected in motion.items():
        np.testing.assert_allclose(kin.coordinates[name], expected, atol=1e-10, err_msg=name)
    assert (kin.coordinates["knee_flexion_r"] > 0).all()  # OpenSim knee_angle < 0 = flexion
    np.testing.assert_allclose(kin.extras["mtp_angle_r"], 7.0)  # extras unconverted
    assert kin.source == str(path)


def test_degrees_change_angles_but_not_translations(tmp_path: Path) -> None:
    time = np.array([0.0, 0.01, 0.02])
    columns = {"time": time, "pelvis_ty": np.full(3, 0.95), "hip_flexion_l": np.full(3, 30.0),
               "hip_flexion_r": np.full(3, -10.0)}
    kin = read_kinematics(write_mot(tmp_path / "a.mot", columns, in_degrees=True))
    np.testing.assert_allclose(kin.coordinates["pelvis_z"], 0.95)
    np.testing.assert_allclose(kin.coordinates["hip_flexion_l"], np.pi / 6)
    np.testing.assert_allclose(kin.coordinates["hip_flexion_r"], -np.pi / 18)


def test_subject01_ik_parses_with_knee_flexion_positive_in_swing() -> None:
    kin = read_kinematics(IK_MOT)
    assert len(kin.time_s) == 151
    np.testing.assert_allclose(np.diff(kin.time_s), 1 / 60, atol=1e-7)
    swing = (kin.time_s > RIGHT_FOOT_OFF_S) & (kin.time_s < RIGHT_FOOT_STRIKE_S)
    knee_swing_deg = np.rad2deg(kin.coordinates["knee_flexion_r"][swing])
    assert knee_swing_deg.max() > 50  # swing-phase knee flexion peak, about 60-70 deg in walking
    assert knee_swing_deg.mean() > 20  # flexed through swing, not extended
    assert knee_swing_deg.min() > -10  # straight (within ~5 deg) at terminal swing, no more
    np.testing.assert_allclose(kin.coordinates["pelvis_z"], 1.02, atol=0.03)  # m, not converted
    assert "pelvis_y" not in kin.coordinates  # planar model: absent, not zero


def test_subject01_id_table_keeps_header_and_moments() -> None:
    table = read_opensim_table(ID_STO)
    assert not table.in_degrees
    assert table.header["nRows"] == "151"
    assert len(table.time_s) == 151
    assert table.columns["hip_flexion_r_moment"][0] == pytest.approx(16.77513537)


def test_csv_round_trip_keeps_extras(tmp_path: Path) -> None:
    time, motion = humanoid_motion()
    units = {"pelvis_x": "m", "pelvis_y": "m", "pelvis_z": "m"}
    columns = {"time_s": time,
               **{f"{name}_{units.get(name, 'rad')}": values for name, values in motion.items()},
               "hip_flexion_moment_l_nm_per_kg": np.cos(time)}
    path = tmp_path / "walk.csv"
    write_csv_atomic(path, columns, float_format="%.12g")

    kin = read_kinematics(path, required=("hip_flexion_l", "knee_flexion_r", "pelvis_z"))

    for name, expected in motion.items():
        np.testing.assert_allclose(kin.coordinates[name], expected, atol=1e-11)
    np.testing.assert_allclose(kin.extras["hip_flexion_moment_l_nm_per_kg"], np.cos(time))
    assert read_csv_table(path).header == {}


GOOD_HEADER = "Coordinates\nversion=1\ninDegrees=yes\nendheader\n"
GOOD_NAMES = "time\thip_flexion_l\thip_flexion_r\n"


@pytest.mark.parametrize(("name", "text", "match"), [
    ("empty", "", "empty"),
    ("blank", "\n  \n", "empty"),
    ("no_endheader", "version=1\ninDegrees=yes\n" + GOOD_NAMES + "0\t1\t2\n", "no 'endheader'"),
    ("no_names", GOOD_HEADER, "no column-name line"),
    ("bad_degrees", GOOD_HEADER.replace("yes", "maybe") + GOOD_NAMES + "0 1 2\n0.1 1 2\n",
     "inDegrees='maybe'; allowed: yes, no"),
    ("few_fields", GOOD_HEADER + GOOD_NAMES + "0\t1\t2\n0.1\t1\n",
     "line 7 has 2 fields; expected 3"),
    ("text_value", GOOD_HEADER + GOOD_NAMES + "0\t1\t2\n0.1\tabc\t2\n",
     "line 7, column 'hip_flexion_l': 'abc' is not a number"),
    ("nan", GOOD_HEADER + GOOD_NAMES + "0\t1\t2\n0.1\t1\tnan\n",
     r"column 'hip_flexion_r' is not finite \(nan\) at row index 1, time = 0.1"),
    ("inf", GOOD_HEADER + GOOD_NAMES + "0\t1\t2\n0.1\t-inf\t2\n",
     r"column 'hip_flexion_l' is not finite \(-inf\) at row index 1"),
    ("time_back", GOOD_HEADER + GOOD_NAMES + "0\t1\t2\n0.2\t1\t2\n0.1\t1\t2\n",
     "'time' is not strictly increasing at row index 2: 0.2 then 0.1"),
    ("time_repeat", GOOD_HEADER + GOOD_NAMES + "0\t1\t2\n0\t1\t2\n",
     "'time' is not strictly increasing at row index 1"),
    ("one_row", GOOD_HEADER + GOOD_NAMES + "0\t1\t2\n", "1 data row.*at least 2"),
    ("nrows", GOOD_HEADER.replace("version=1", "nRows=3") + GOOD_NAMES + "0 1 2\n0.1 1 2\n",
     "nRows='3' but the file has 2 data rows"),
    ("duplicate", GOOD_HEADER + "time\thip_flexion_l\thip_flexion_l\n0 1 2\n0.1 1 2\n",
     r"duplicate column names \['hip_flexion_l'\]"),
    ("no_time", GOOD_HEADER + "t\thip_flexion_l\thip_flexion_r\n0 1 2\n0.1 1 2\n",
     "first column is 't'"),
    ("missing_required", GOOD_HEADER + "time\thip_flexion_l\n0 1\n0.1 1\n",
     r"missing required columns \['hip_flexion_r'\]"),
])
def test_malformed_opensim_files_are_rejected(tmp_path: Path, name: str, text: str,
                                              match: str) -> None:
    path = tmp_path / f"{name}.mot"
    path.write_text(text)
    with pytest.raises(ValueError, match=match) as error:
        read_kinematics(path)
    assert str(path) in str(error.value)


def test_missing_extras_are_kept_as_nan_but_coordinates_must_be_finite(tmp_path: Path) -> None:
    path = tmp_path / "gait.csv"  # as `exosim gait` writes: no centre of pressure in swing
    path.write_text("time_s,hip_flexion_l_rad,hip_flexion_r_rad,cop_x_l_m\n"
                    "0,0.1,0.2,0.05\n0.01,0.1,0.2,nan\n")
    kin = read_kinematics(path)
    assert np.isnan(kin.extras["cop_x_l_m"][1]) and kin.coordinates["hip_flexion_r"][1] == 0.2
    assert resample_and_filter(kin, 200.0, None).extras == {}  # not a signal: left out
    path.write_text("time_s,hip_flexion_l_rad,hip_flexion_r_rad\n0,0.1,0.2\n0.01,nan,0.2\n")
    with pytest.raises(ValueError, match=r"column 'hip_flexion_l_rad' is not finite \(nan\)"):
        read_kinematics(path)
    path.write_text("time_s,hip_flexion_l_rad,hip_flexion_r_rad,x\n0,0.1,0.2,1\n0.01,0.1,0.2,inf\n")
    with pytest.raises(ValueError, match=r"column 'x' is not finite \(inf\)"):
        read_kinematics(path)


@pytest.mark.parametrize(("text", "match"), [
    ("hip_flexion_l_rad,hip_flexion_r_rad\n1,2\n1,2\n", "no 'time_s' column"),
    ("time_s,hip_flexion_l_deg,hip_flexion_r_rad\n0,1,2\n1,1,2\n",
     "'hip_flexion_l_deg': coordinate 'hip_flexion_l' must be given as hip_flexion_l_rad"),
    ("time_s,hip_flexion_l_rad,hip_flexion_r_rad,pelvis_x_rad\n0,1,2,3\n1,1,2,3\n",
     "must be given as pelvis_x_m"),
    ("time_s,hip_flexion_l_rad,hip_flexion_r_rad\n0,1,2\n1,1\n", "line 3 has 2 fields"),
    ("time_s,hip_flexion_l_rad\n0,1\n1,1\n", r"missing required columns \['hip_flexion_r_rad'\]"),
])
def test_malformed_csv_files_are_rejected(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "walk.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        read_kinematics(path)


def test_unknown_suffix_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "walk.txt"
    path.write_text("time_s,hip_flexion_l_rad\n0,1\n1,1\n")
    allowed = r"unsupported suffix '\.txt'; allowed: \.mot, \.sto, \.csv"
    with pytest.raises(ValueError, match=allowed):
        read_kinematics(path)


def test_required_must_name_humanoid_coordinates() -> None:
    with pytest.raises(ValueError, match="knee_angle_r"):
        read_kinematics(IK_MOT, required=("knee_angle_r",))


def sine_kinematics(rate_hz: float, duration_s: float, freqs_hz: dict[str, float],
                    jitter: float = 0.0) -> Kinematics:
    rng = np.random.default_rng(0)
    time = np.arange(0.0, duration_s, 1 / rate_hz)
    time[1:-1] += jitter / rate_hz * rng.uniform(-1, 1, len(time) - 2)
    coordinates = {name: np.sin(2 * np.pi * f * time) for name, f in freqs_hz.items()}
    return Kinematics(time_s=time, coordinates=coordinates, extras={}, source="synthetic")


def test_filter_keeps_1hz_and_removes_20hz() -> None:
    kin = sine_kinematics(500.0, 6.0, {"hip_flexion_l": 1.0, "hip_flexion_r": 20.0}, jitter=0.3)

    out = resample_and_filter(kin, rate_hz=200.0)  # default 6 Hz cut-off, 4th order zero lag

    np.testing.assert_allclose(np.diff(out.time_s), 1 / 200)
    slow, fast = out.coordinates["hip_flexion_l"], out.coordinates["hip_flexion_r"]
    inner = (out.time_s > 0.5) & (out.time_s < out.time_s[-1] - 0.5)  # away from the end effects
    ideal = np.sin(2 * np.pi * out.time_s)
    assert np.abs(slow - ideal)[inner].max() < 0.01  # amplitude and phase kept within 1 %
    assert np.abs(fast[inner]).max() < 0.05  # 20 Hz attenuated by more than 95 %
    assert np.abs(slow - ideal).max() < 0.02  # the whole record, ends included


def test_resample_without_filter_interpolates_smoothly() -> None:
    kin = sine_kinematics(60.0, 2.0, {"hip_flexion_l": 1.0, "hip_flexion_r": 0.5})
    out = resample_and_filter(kin, rate_hz=100.0, cutoff_hz=None)
    assert out.time_s[0] == kin.time_s[0]
    assert out.time_s[-1] <= kin.time_s[-1]
    np.testing.assert_allclose(out.coordinates["hip_flexion_l"], np.sin(2 * np.pi * out.time_s),
                               atol=1e-4)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"rate_hz": 0.0}, "rate_hz = 0.0"),
    ({"rate_hz": 100.0, "cutoff_hz": 50.0}, "below the Nyquist"),
    ({"rate_hz": 100.0, "cutoff_hz": 0.0}, "cutoff_hz = 0.0"),
    ({"rate_hz": 100.0, "order": 3}, "positive even integer"),
])
def test_resample_rejects_bad_arguments(kwargs: dict, match: str) -> None:
    kin = sine_kinematics(60.0, 2.0, {"hip_flexion_l": 1.0, "hip_flexion_r": 0.5})
    with pytest.raises(ValueError, match=match):
        resample_and_filter(kin, **kwargs)
