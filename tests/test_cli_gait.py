"""`exosim gait`: the CSV contract, stride timing, the plot, and bad input (exit 2, no file).

One 3 s run at 1.25 m/s and 200 Hz (a few seconds) is shared by the tests of its output.
"""

import subprocess
import sys

import numpy as np
import pytest

REQUIRED = (
    "time_s", "speed_m_s", "hip_flexion_l_rad", "hip_flexion_r_rad", "knee_flexion_l_rad",
    "knee_flexion_r_rad", "ankle_dorsiflexion_l_rad", "ankle_dorsiflexion_r_rad",
    "hip_flexion_moment_l_nm_per_kg", "hip_flexion_moment_r_nm_per_kg",
    "knee_flexion_moment_l_nm_per_kg", "knee_flexion_moment_r_nm_per_kg",
    "ankle_dorsiflexion_moment_l_nm_per_kg", "ankle_dorsiflexion_moment_r_nm_per_kg",
    "grf_vertical_l_bw", "grf_vertical_r_bw", "heel_strike_l", "heel_strike_r",
    "residual_force_bw",
)
SECONDS, RATE_HZ = 3.0, 200.0
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _exosim(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "exosim", *args], capture_output=True,
                          text=True, check=False)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("gait")
    result = _exosim("gait", "--speed", "1.25", "--height", "1.70", "--mass", "67", "--sex",
                     "male", "--seconds", str(SECONDS), "--rate", str(RATE_HZ),
                     "--out", str(folder / "gait.csv"), "--plot", str(folder / "gait.png"))
    assert result.returncode == 0, result.stderr
    with open(folder / "gait.csv") as handle:
        names = handle.readline().strip().split(",")
        data = np.loadtxt(handle, delimiter=",", ndmin=2)
    return folder, result, dict(zip(names, data.T, strict=True))


def _times(columns: dict, name: str) -> np.ndarray:
    return columns["time_s"][columns[name] == 1]


def test_csv_has_the_required_columns_one_row_per_sample(run):
    folder, result, columns = run
    assert set(REQUIRED) <= set(columns)
    assert len(columns["time_s"]) == round(SECONDS * RATE_HZ)
    np.testing.assert_allclose(np.diff(columns["time_s"]), 1 / RATE_HZ, atol=1e-9)
    np.testing.assert_allclose(columns["speed_m_s"], 1.25)
    assert all(np.isfinite(columns[name]).all() for name in REQUIRED)
    assert sorted(p.name for p in folder.iterdir()) == ["gait.csv", "gait.png"]  # no temp files
    assert "synthesising 1 gait cycle" in result.stderr
    assert "complete left strides" in result.stdout and "metabolic proxy" in result.stdout


def test_heel_strikes_come_at_the_stride_frequency(run):
    _, _, columns = run
    left = _times(columns, "heel_strike_l")
    assert len(left) >= 2
    intervals = np.diff(left)
    # Adult stride time at 1.25 m/s is about 1.0-1.15 s (Bovi 2011: ~105-115 steps/min).
    assert 0.95 < intervals.mean() < 1.2
    assert np.ptp(intervals) <= 1.01 / RATE_HZ  # steady speed: one stride time


def test_left_and_right_are_half_a_cycle_apart(run):
    _, _, columns = run
    left, right = _times(columns, "heel_strike_l"), _times(columns, "heel_strike_r")
    stride = np.diff(left).mean()
    between = right[(right > left[0]) & (right < left[1])]
    assert len(between) == 1
    assert (between[0] - left[0]) / stride == pytest.approx(0.5, abs=0.02)
    # Independently of the events: the right hip angle is the left one shifted by half a stride.
    hip_l, hip_r = columns["hip_flexion_l_rad"], columns["hip_flexion_r_rad"]
    lags = np.arange(1, round(stride * RATE_HZ))
    misfit = [np.mean((hip_l[:-lag] - hip_r[lag:]) ** 2) for lag in lags]
    assert lags[int(np.argmin(misfit))] / RATE_HZ / stride == pytest.approx(0.5, abs=0.02)


def test_forces_only_on_the_stance_foot_and_cop_nan_when_unloaded(run):
    _, _, columns = run
    for side in ("l", "r"):
        swing = columns[f"stance_{side}"] == 0
        assert swing.any() and (columns[f"grf_vertical_{side}_bw"][swing] == 0).all()
        loaded = columns[f"grf_vertical_{side}_bw"] > 0
        np.testing.assert_array_equal(np.isnan(columns[f"cop_x_{side}_m"]), ~loaded)
    total = columns["grf_vertical_l_bw"] + columns["grf_vertical_r_bw"]
    assert 0.9 < total.mean() < 1.1  # the feet carry the body weight on average


def test_plot_is_a_png(run):
    folder, _, _ = run
    data = (folder / "gait.png").read_bytes()
    assert data.startswith(PNG_SIGNATURE) and len(data) > 10_000


@pytest.mark.parametrize(("args", "message"), [
    (["--speed", "0.3"], "--speed 0.3 m/s is outside the allowed range [0.5, 1.85]"),
    (["--speed", "2.0"], "--speed 2 m/s is outside the allowed range"),
    (["--protocol", "jog"], "invalid choice: 'jog'"),
    (["--seconds", "0"], "--seconds 0 must be positive"),
    (["--seconds", "-5"], "--seconds -5 must be positive"),
    (["--rate", "50"], "--rate 50 Hz is outside the allowed range [100, 2000]"),
    (["--mass", "500"], "Subject.mass_kg = 500.0 kg is outside the allowed range"),
])
def test_bad_input_exits_2_and_leaves_no_file(tmp_path, args, message):
    result = _exosim("gait", *args, "--out", str(tmp_path / "gait.csv"),
                     "--plot", str(tmp_path / "gait.png"))
    assert result.returncode == 2
    assert message in result.stderr
    assert list(tmp_path.iterdir()) == []
