"""training.data and training.splits: cohort, generation, storage, validation, labels, split.

One small dataset (3 subjects, the 32 s "short" protocol, a coarse noisy encoder) is generated
once for the module; tests that change files work on copies of it.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure
from scipy.signal import butter, filtfilt, welch

from exosim import provenance
from exosim.dynamics import inverse_dynamics
from exosim.gait import reference_gait
from exosim.model import build
from exosim.protocols import SHORT_SPEEDS_M_S, make_protocol
from exosim.sensors import differentiate
from exosim.subject import BMI_RANGE_KG_PER_M2
from training import splits, windows
from training.data import (
    FORMAT_VERSION,
    HIP_JOINTS,
    MANIFEST,
    DatasetConfig,
    cohort,
    config_hash,
    generate,
    load,
)

SMALL = DatasetConfig(n_subjects=3, n_male=2, seed=1, protocol="short", encoder_bits=12,
                      encoder_noise_rad=0.002)
HOLD_SAMPLES = 1000  # 10 s at 100 Hz


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("dataset")
    generate(SMALL, folder, workers=2, progress=False)
    return folder


@pytest.fixture
def copy(small: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(small, tmp_path / "copy"))


@pytest.fixture(scope="module")
def s01_reference() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """S01's true hip angles (T, 2), raw inverse-dynamics hip moments (T, 2), and times (T,)
    over the whole short protocol, computed here independently of training.data."""
    subject = cohort(SMALL)[0]
    trajectory = reference_gait(subject, make_protocol("short"), SMALL.rate_hz)
    result = inverse_dynamics(build(subject, scene="none"), trajectory)
    hips = [result.joint_names.index(joint) for joint in HIP_JOINTS]
    angle = np.column_stack([trajectory.coordinate(joint) for joint in HIP_JOINTS])
    return angle, result.moment_nm_per_kg[:, hips], trajectory.time_s


def _mtimes(folder: Path) -> dict[Path, int]:
    return {path: path.stat().st_mtime_ns for path in folder.rglob("*")}


def test_cohort_matches_the_study() -> None:
    subjects = cohort(DatasetConfig())
    height = np.array([s.height_m for s in subjects])
    mass = np.array([s.mass_kg for s in subjects])
    assert [s.name for s in subjects] == [f"S{i:02d}" for i in range(1, 21)]
    assert sum(s.sex == "male" for s in subjects) == 12
    assert len({s.seed for s in subjects}) == 20
    assert abs(height.mean() - 1.70) < 1e-3 and abs(height.std(ddof=1) - 0.07) < 1e-3
    assert abs(mass.mean() - 67.8) < 0.05 and abs(mass.std(ddof=1) - 11.6) < 0.05
    assert cohort(DatasetConfig()) == subjects
    assert cohort(DatasetConfig(seed=1)) != subjects


def test_cohort_distribution_over_a_large_draw() -> None:
    subjects = cohort(DatasetConfig(n_subjects=4000, n_male=2400, seed=7))
    height = np.array([s.height_m for s in subjects])
    mass = np.array([s.mass_kg for s in subjects])
    male = np.array([s.sex == "male" for s in subjects])
    assert abs(height.mean() - 1.70) < 0.02 and abs(height.std() - 0.07) < 0.005
    assert abs(mass.mean() - 67.8) < 1.0 and abs(mass.std() - 11.6) < 0.5
    assert 0.08 < height[male].mean() - height[~male].mean() < 0.12
    assert np.corrcoef(height, mass)[0, 1] > 0.3  # taller people are heavier
    bmi = mass / height**2
    assert bmi.min() >= BMI_RANGE_KG_PER_M2[0] and bmi.max() <= BMI_RANGE_KG_PER_M2[1]


@pytest.mark.parametrize("bad", [{"protocol": "treadmill"}, {"n_male": 4}, {"n_subjects": 0},
                                 {"label_cutoff_hz": 50.0}, {"encoder_bits": 4},
                                 {"rate_hz": 10.0}, {"hold_only": "yes"}, {"seed": 1.5},
                                 {"mass_sd_kg": float("inf")}])
def test_bad_config_is_refused(bad: dict) -> None:
    with pytest.raises(ValueError):
        replace(SMALL, **bad)


def test_config_hash_ignores_int_for_float() -> None:
    assert config_hash(replace(SMALL, rate_hz=100, encoder_noise_rad=0)) == config_hash(
        replace(SMALL, encoder_noise_rad=0.0))


def test_config_hash_follows_the_code_that_makes_the_labels(monkeypatch: pytest.MonkeyPatch,
                                                            ) -> None:
    """Labels made by another inverse dynamics or model get another hash; a comment, or an edit
    to code the dataset does not use (the sweep), keeps it."""
    before = config_hash(SMALL)
    read = Path.read_bytes
    statement, comment = b"\nEDITED = 1\n", b"\n# a comment\n"
    for edited, added, changes in (("dynamics.py", statement, True),
                                   ("humanoid.xml", comment, True),
                                   ("dynamics.py", comment, False),
                                   ("sweep.py", statement, False)):
        monkeypatch.setattr(Path, "read_bytes", lambda path, edited=edited, added=added: read(
            path) + (added if path.name == edited else b""))
        provenance.digest.cache_clear()
        assert (config_hash(SMALL) != before) == changes, (edited, added)
    monkeypatch.setattr(Path, "read_bytes", read)
    provenance.digest.cache_clear()
    assert config_hash(SMALL) == before


def test_generate_then_load_round_trip(small: Path) -> None:
    manifest = json.loads((small / MANIFEST).read_text())
    assert manifest["format_version"] == FORMAT_VERSION
    assert manifest["config_hash"] == config_hash(SMALL)
    dataset = load(small, SMALL)
    assert dataset.config == SMALL and dataset.subject_ids == ("S01", "S02", "S03")
    for data, subject in zip(dataset.subjects, cohort(SMALL), strict=True):
        assert data.subject == subject
        assert data.kinematics.shape == (3 * HOLD_SAMPLES, 6)
        assert data.kinematics.dtype == data.moment_nm_per_kg.dtype == np.float32
        assert data.moment_nm_per_kg.shape == data.heel_strike.shape == (3 * HOLD_SAMPLES, 2)
        assert data.segments.tolist() == [[k * HOLD_SAMPLES, (k + 1) * HOLD_SAMPLES]
                                          for k in range(3)]
    recordings = dataset.recordings()
    assert len(recordings) == 9
    for k, recording in enumerate(recordings):
        assert len(recording.kinematics) == HOLD_SAMPLES
        np.testing.assert_array_equal(recording.speed_m_s, SHORT_SPEEDS_M_S[k % 3])
    assert [r.subject_id for r in dataset.recordings(["S02"])] == ["S02"] * 3
    with pytest.raises(ValueError, match="S09"):
        dataset.recordings(["S09"])


def test_second_generate_does_no_work(small: Path) -> None:
    before = _mtimes(small)
    generate(SMALL, small, progress=False)
    assert _mtimes(small) == before


def test_killed_generation_resumes(copy: Path) -> None:
    original = (copy / "subjects" / "S02.npz").read_bytes()
    for name in (MANIFEST, "subjects/S02.npz", "subjects/S02.json"):
        (copy / name).unlink()
    kept = {name: (copy / "subjects" / name).stat().st_mtime_ns for name in ("S01.npz", "S03.npz")}
    generate(SMALL, copy, workers=1, progress=False)
    assert {name: (copy / "subjects" / name).stat().st_mtime_ns for name in kept} == kept
    assert (copy / "subjects" / "S02.npz").read_bytes() == original  # deterministic


def test_changed_config_regenerates(copy: Path) -> None:
    other = replace(SMALL, n_subjects=1, n_male=1, hold_only=False)
    dataset = generate(other, copy, workers=1, progress=False)
    assert dataset.config == other and dataset.subject_ids == ("S01",)
    assert sorted(p.name for p in (copy / "subjects").iterdir()) == ["S01.json", "S01.npz"]
    (recording,) = dataset.recordings()  # the whole walk, ramps included
    assert len(recording.kinematics) == round(make_protocol("short").duration_s * other.rate_hz)
    assert recording.speed_m_s.min() == SHORT_SPEEDS_M_S[0]
    assert recording.speed_m_s.max() == SHORT_SPEEDS_M_S[-1]
    with pytest.raises(ValueError, match=f"{config_hash(other)}.*{config_hash(SMALL)}"):
        load(copy, SMALL)


def test_corrupted_or_missing_file_is_named(copy: Path) -> None:
    path = copy / "subjects" / "S02.npz"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"S02\.npz: dataset file corrupted"):
        load(copy)
    path.unlink()
    with pytest.raises(ValueError, match=r"S02\.npz: dataset file missing"):
        load(copy)


def _edit(key: str, value: object):
    def edit(manifest: dict) -> None:
        *parents, last = key.split(".")
        target = manifest
        for part in parents:
            target = target[int(part)] if part.isdigit() else target[part]
        target[last] = value
    return edit


@pytest.mark.parametrize(("edit", "message"), [
    (_edit("config.encoder_noise_rad", 0.0), "manifest was edited"),
    (_edit("subjects.1.mass_kg", 99.0), "manifest was edited"),
    (_edit("subjects.1.sha256", "0" * 64), "S02.npz: dataset file corrupted"),
    (_edit("subjects.0.segments", []), "S01.npz: segments"),
    (_edit("format_version", 99), "format version 99"),
    (_edit("subjects", []), "expected 3 subject entries"),
])
def test_tampered_manifest_is_refused(copy: Path, edit, message: str) -> None:
    manifest = json.loads((copy / MANIFEST).read_text())
    edit(manifest)
    (copy / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=message):
        load(copy)


def test_missing_or_unreadable_manifest_is_refused(copy: Path) -> None:
    (copy / MANIFEST).write_text("{")
    with pytest.raises(ValueError, match="not valid JSON"):
        load(copy)
    (copy / MANIFEST).unlink()
    with pytest.raises(ValueError, match="no dataset manifest"):
        load(copy)


def _high_frequency_share(x: np.ndarray, rate_hz: float, above_hz: float = 10.0) -> np.ndarray:
    frequency, power = welch(x, fs=rate_hz, nperseg=256, axis=0)
    return power[frequency > above_hz].sum(0) / power.sum(0)


def test_labels_are_smoothed_inverse_dynamics(small: Path, s01_reference) -> None:
    _, raw, time_s = s01_reference
    data = load(small).subjects[0]
    rows = np.round(data.time_s * SMALL.rate_hz).astype(int)
    np.testing.assert_allclose(time_s[rows], data.time_s)
    stored = data.moment_nm_per_kg
    # The filter passes ~1 % of the power at 10 Hz and less above; Welch leakage of the
    # low-frequency power floors the measured ratio, hence 10 %.
    assert np.all(_high_frequency_share(stored, SMALL.rate_hz)
                  < 0.1 * _high_frequency_share(raw[rows], SMALL.rate_hz))
    b, a = butter(2, SMALL.label_cutoff_hz, fs=SMALL.rate_hz)  # 4th-order zero-lag in all
    interior = (data.time_s > 1.0) & (data.time_s < time_s[-1] - 1.0)  # end padding differs
    np.testing.assert_allclose(stored[interior], filtfilt(b, a, raw, axis=0)[rows][interior],
                               atol=1e-4)


def test_kinematics_are_encoder_readings(small: Path, s01_reference) -> None:
    true_angle, _, _ = s01_reference
    data = load(small).subjects[0]
    resolution = SMALL.exo_spec.encoder_resolution_rad
    angle = data.kinematics[:, :2].astype(float)
    counts = angle / resolution
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-3)  # quantised
    error = angle - true_angle[np.round(data.time_s * SMALL.rate_hz).astype(int)]
    expected_sd = np.hypot(SMALL.encoder_noise_rad, resolution / np.sqrt(12))
    assert abs(error.mean()) < 2e-4 and abs(error.std() / expected_sd - 1) < 0.1
    start, stop = data.segments[0]  # the first hold starts the protocol, and the causal filter
    _, velocity, acceleration = differentiate(np.round(counts[start:stop]) * resolution,
                                              SMALL.rate_hz)
    np.testing.assert_allclose(data.kinematics[start:stop, 2:4], velocity, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(data.kinematics[start:stop, 4:6], acceleration, rtol=1e-5,
                               atol=1e-3)


def test_study_split_is_deterministic_and_covers_everyone(small: Path) -> None:
    dataset = load(small)
    first, second = splits.study_split(dataset, seed=3), splits.study_split(dataset, seed=3)
    assert (first.train_ids, first.test_ids) == (second.train_ids, second.test_ids)
    np.testing.assert_array_equal(first.embedding, second.embedding)
    assert not set(first.train_ids) & set(first.test_ids)
    assert sorted(first.train_ids + first.test_ids) == list(dataset.subject_ids)
    assert sorted([len(first.train_ids), len(first.test_ids)]) == [1, 2]  # as even as 3 allow
    assert "S01" in first.train_ids


@pytest.mark.parametrize("sizes", [(10, 10), (14, 6)])
def test_tsne_split_finds_two_groups_of_ten(sizes: tuple[int, int]) -> None:
    rng = np.random.default_rng(0)
    features = np.concatenate([rng.normal(0.0, 1.0, (sizes[0], 30)),
                               rng.normal(6.0, 1.0, (sizes[1], 30))])
    ids = [f"S{i + 1:02d}" for i in range(20)]
    order = rng.permutation(20)
    split = splits.tsne_split(features[order], [ids[i] for i in order], seed=0)
    assert len(split.train_ids) == len(split.test_ids) == 10
    assert sorted(split.train_ids + split.test_ids) == ids
    if sizes == (10, 10):
        assert split.train_ids == tuple(ids[:10])  # exactly the first blob


def test_embedding_figure_is_saved_atomically(tmp_path: Path) -> None:
    split = splits.tsne_split(np.arange(40.0).reshape(4, 10) ** 1.5, ["A", "B", "C", "D"])
    figure = splits.embedding_figure(split, tmp_path / "plots" / "embedding.png")
    assert isinstance(figure, Figure)
    assert [p.name for p in (tmp_path / "plots").iterdir()] == ["embedding.png"]
    assert (tmp_path / "plots" / "embedding.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_leave_subjects_out_folds_is_reexported() -> None:
    assert splits.leave_subjects_out_folds is windows.leave_subjects_out_folds


def test_dataset_command_writes_the_dataset_and_the_split(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "ds"
    result = subprocess.run([sys.executable, "-m", "exosim", "dataset", "--out", str(out),
                             "--subjects", "2", "--protocol", "short", "--workers", "1"],
                            capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    assert (out / "manifest.json").is_file()
    assert (out / "split.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "train" in result.stdout and "test" in result.stdout
