"""Offline estimation on recorded kinematics (training.estimate, `exosim estimate`) with the
shipped weights."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from test_training import one_torch_thread  # noqa: F401

from controllers.gmf import DEFAULT_WEIGHTS
from controllers.weights import BodyParameterWarning, load_weights
from exosim.cli import main
from exosim.io import read_kinematics, read_opensim_table
from training.estimate import ESTIMATE_COLUMNS, TRUE_COLUMNS, estimate

DATA = Path(__file__).parent / "data"
SUBJECT01_MASS_KG = 72.6
HIP_COLUMNS = ("time_s", "hip_flexion_l_rad", "hip_flexion_r_rad", *TRUE_COLUMNS)


def _write_columns(source: Path, target: Path, names: tuple[str, ...], step: int = 1) -> Path:
    """Copy of the CSV `source` with only the columns `names` and every `step`-th row."""
    header = source.read_text().splitlines()[0].split(",")
    data = np.loadtxt(source, delimiter=",", skiprows=1, usecols=[header.index(n) for n in names])
    np.savetxt(target, data[::step], delimiter=",", header=",".join(names), comments="",
               fmt="%.9g")
    return target


@pytest.fixture(scope="module")
def gait_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Hip angles and moments of `exosim gait` (default person, 1.25 m/s, 8 s)."""
    folder = tmp_path_factory.mktemp("gait")
    main(["gait", "--speed", "1.25", "--seconds", "8", "--out", str(folder / "gait.csv")])
    return _write_columns(folder / "gait.csv", folder / "hips.csv", HIP_COLUMNS)


def test_shipped_weights_estimate_the_reference_gait(gait_csv: Path) -> None:
    """The default person (1.70 m, 67 kg, not in the training cohort) at 1.25 m/s."""
    result = estimate(read_kinematics(gait_csv), 67.0, 1.70)
    window = load_weights(DEFAULT_WEIGHTS).window
    assert np.isnan(result.moment_nm_per_kg[:window - 1]).all()
    assert np.isfinite(result.moment_nm_per_kg[window - 1:]).all()
    assert result.metrics["n_samples"] == len(result.time_s) - window + 1
    for side in ("l", "r"):
        assert result.metrics[f"correlation_{side}"] > 0.85
        assert result.metrics[f"rmse_{side}_nm_per_kg"] < 0.3
    # one network, mirrored: the legs' estimates share their spread as the true moments do
    spread = np.nanstd(result.moment_nm_per_kg, axis=0)
    assert spread[0] == pytest.approx(spread[1], rel=0.1)


def test_resampling_a_coarser_recording_changes_little(gait_csv: Path, tmp_path: Path) -> None:
    """The same walk at 50 Hz is resampled to the weights' 100 Hz by a cubic spline."""
    full = estimate(read_kinematics(gait_csv), 67.0, 1.70)
    coarse_csv = _write_columns(gait_csv, tmp_path / "coarse.csv", HIP_COLUMNS, step=2)
    coarse = estimate(read_kinematics(coarse_csv), 67.0, 1.70)
    assert np.allclose(np.diff(coarse.time_s), 0.01)
    n = len(coarse.time_s)
    assert np.allclose(coarse.time_s, full.time_s[:n])
    difference = coarse.moment_nm_per_kg - full.moment_nm_per_kg[:n]
    assert np.sqrt(np.nanmean(difference**2)) < 0.25 * full.metrics["rmse_l_nm_per_kg"]


def test_opensim_subject01(tmp_path: Path) -> None:
    """OpenSim's subject01 walk (60 Hz, degrees) against its own inverse dynamics with force
    plates, Nm / 72.6 kg. Its height is not recorded (about 1.9 m, above the simulated cohort):
    the test takes a height 10 % of the trained range above it, which warns but runs."""
    low, high = load_weights(DEFAULT_WEIGHTS).body_range.height_m
    out = tmp_path / "subject01.csv"
    with pytest.warns(BodyParameterWarning, match="height"):
        main(["estimate", "--kinematics", str(DATA / "subject01_walk_IK.mot"), "--mass",
              str(SUBJECT01_MASS_KG), "--height", f"{high + 0.1 * (high - low):.4f}",
              "--out", str(out)])
    names = out.read_text().splitlines()[0].split(",")
    assert names == ["time_s", *ESTIMATE_COLUMNS]
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    assert not out.with_suffix(".json").exists()  # no true moments in a .mot
    inverse = read_opensim_table(DATA / "subject01_walk_ID.sto")
    done = np.isfinite(table[:, 1])
    assert done.sum() == len(table) - load_weights(DEFAULT_WEIGHTS).window + 1
    for k, side in enumerate(("l", "r")):
        truth = np.interp(table[done, 0], inverse.time_s,
                          inverse.columns[f"hip_flexion_{side}_moment"]) / SUBJECT01_MASS_KG
        assert np.corrcoef(table[done, 1 + k], truth)[0, 1] > 0.5
    with pytest.raises(ValueError, match="far outside the trained range"):
        estimate(read_kinematics(DATA / "subject01_walk_IK.mot"), SUBJECT01_MASS_KG,
                 high + 0.3 * (high - low))


def test_command_writes_estimate_and_metrics(gait_csv: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "estimate.csv"
    main(["estimate", "--kinematics", str(gait_csv), "--mass", "67", "--height", "1.70",
          "--out", str(out)])
    assert "rmse_l_nm_per_kg" in capsys.readouterr().out
    metrics = json.loads(out.with_suffix(".json").read_text())
    expected = estimate(read_kinematics(gait_csv), 67.0, 1.70).metrics
    assert metrics == {"weights": str(DEFAULT_WEIGHTS), **expected}


def test_bad_input_is_named(gait_csv: Path, tmp_path: Path, capsys) -> None:
    one_hip = _write_columns(gait_csv, tmp_path / "one_hip.csv", ("time_s", "hip_flexion_l_rad"))
    with pytest.raises(SystemExit) as exit_info:
        main(["estimate", "--kinematics", str(one_hip), "--mass", "67", "--height", "1.7",
              "--out", str(tmp_path / "x.csv")])
    assert exit_info.value.code == 2
    assert "hip_flexion_r_rad" in capsys.readouterr().err
    kinematics = read_kinematics(gait_csv)
    with pytest.raises(ValueError, match=r"mass 200\.0 kg is far outside"):
        estimate(kinematics, 200.0, 1.70)
    low, high = load_weights(DEFAULT_WEIGHTS).body_range.mass_kg
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        estimate(kinematics, (low + high) / 2, 1.70)
    with pytest.warns(BodyParameterWarning, match="mass"):
        estimate(kinematics, high + 0.05 * (high - low), 1.70)
    short = _write_columns(gait_csv, tmp_path / "short.csv", HIP_COLUMNS[:3])
    lines = short.read_text().splitlines()[:51]  # 0.5 s, half a window
    short.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match="at least one window"):
        estimate(read_kinematics(short), 67.0, 1.70)
