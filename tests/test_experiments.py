"""The experiments pipeline (training.experiments, training.report) on a tiny simulated dataset."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import stats
from test_training import one_torch_thread  # noqa: F401

from controllers.weights import load_weights
from exosim.cli import main
from exosim.subject import Subject
from training.data import Dataset, DatasetConfig, SubjectData, generate
from training.experiments import (
    RUN_FIELDS,
    SHIPPED_WEIGHTS,
    Budget,
    ExperimentConfig,
    make_splits,
    paired_tests,
    plan,
    run_experiment,
)
from training.report import PLOTS, body_parameter_share

TINY = Budget(epochs=2, patience=0, max_windows=512, max_val_windows=256, eval_stride=20)
SUMMARY_KEYS = {"n_repeats", "test_rmse_mean", "test_rmse_sd", "val_rmse_mean",
                "train_rmse_mean", "r_tv", "decode_rmse", "decode_rmse_sd", "val_decode_rmse",
                "test_rmse_runs",
                "per_speed_rmse", "per_subject_rmse", "collapsed_runs", "frozen_gmf"}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Dataset:
    config = DatasetConfig(n_subjects=4, n_male=2, protocol="short")
    return generate(config, tmp_path_factory.mktemp("data"), progress=False)


@pytest.fixture(scope="module")
def accuracy(dataset: Dataset, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("accuracy")
    config = ExperimentConfig("accuracy", repeats=2, budget=TINY, device="cpu")
    return out, run_experiment(config, dataset, out, progress=False)


def _records(out: Path) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))}


def test_every_file_with_the_documented_schema(accuracy, dataset: Dataset) -> None:
    out, results = accuracy
    for name in ("results.json", "report.md", SHIPPED_WEIGHTS, *PLOTS):
        assert (out / name).stat().st_size > 0, name
    assert json.loads((out / "results.json").read_text()) == results
    records = _records(out)
    assert sorted(records) == sorted(f"gru_{m}_r{k}" for m in ("b1", "b2", "gmf", "gmf_invertible")
                                     for k in (0, 1))
    for name, record in records.items():
        assert set(record) == set(RUN_FIELDS)
        load_weights(out / "runs" / f"{name}.safetensors")  # validated export
    data = results["dataset"]
    assert sorted(data["train_ids"] + data["test_ids"]) == list(dataset.subject_ids)
    assert not set(data["train_ids"]) & set(data["test_ids"])
    speeds = {"0.80", "1.20", "1.60"}
    for method, summary in results["models"]["gru"].items():
        assert set(summary) == SUMMARY_KEYS
        runs = [records[f"gru_{method}_r{k}"] for k in (0, 1)]
        test = [r["test_rmse"] for r in runs]
        assert summary["test_rmse_runs"] == test
        assert summary["test_rmse_sd"] == pytest.approx(np.std(test, ddof=1))
        assert summary["r_tv"] == pytest.approx(np.mean([(r["test_rmse"] - r["val_rmse"])
                                                         / r["val_rmse"] for r in runs]))
        assert set(summary["per_speed_rmse"]) == speeds
        assert sorted(summary["per_subject_rmse"]) == data["test_ids"]
        assert (summary["decode_rmse"] is None) == (method in ("b1", "b2"))
    assert results["models"]["gru"]["gmf_invertible"]["decode_rmse"] < 1e-5
    assert results["models"]["gru"]["gmf_invertible"]["val_decode_rmse"] < 1e-5
    report = (out / "report.md").read_text()
    assert "0.1262 ± 0.0021" in report and "R_tv" in report  # the study's figures beside ours


def test_per_subject_rmse_recombines_into_the_test_rmse(accuracy) -> None:
    """Every test subject contributes the same number of windows, so the test MSE is the mean of
    the per-subject MSEs (and of the per-speed MSEs: every hold has the same length)."""
    out, _ = accuracy
    for record in _records(out).values():
        for per_group in (record["per_subject_rmse"], record["per_speed_rmse"]):
            mse = np.mean(np.square(list(per_group.values())))
            assert np.sqrt(mse) == pytest.approx(record["test_rmse"], rel=1e-6)


def test_restart_skips_finished_runs(accuracy, dataset: Dataset) -> None:
    out, results = accuracy
    config = ExperimentConfig("accuracy", repeats=2, budget=TINY, device="cpu")
    stamps = {p.name: p.stat().st_mtime_ns for p in (out / "runs").iterdir()}
    (out / "runs" / "gru_b2_r1.json").unlink()  # as if killed before this run finished
    again = run_experiment(config, dataset, out, progress=False)
    changed = {p.name for p in (out / "runs").iterdir() if stamps.get(p.name) !=
               p.stat().st_mtime_ns}
    assert changed == {"gru_b2_r1.json", "gru_b2_r1.safetensors"}
    assert again["models"] == results["models"]  # seeded: the same run again


def test_generalization_keeps_the_gru_generator_and_decoder(dataset: Dataset, tmp_path) -> None:
    config = ExperimentConfig("generalization", repeats=1, methods=("b1", "gmf"), budget=TINY,
                              device="cpu")
    assert [s.name for s in plan(config)] == ["gru_gmf_r0", "fcnn_b1_r0", "fcnn_gmf_r0",
                                              "cnn_b1_r0", "cnn_gmf_r0", "tcn_b1_r0", "tcn_gmf_r0"]
    results = run_experiment(config, dataset, tmp_path, progress=False)
    base = load_weights(tmp_path / "runs" / "gru_gmf_r0.safetensors").tensors
    for estimator in ("fcnn", "cnn", "tcn"):
        frozen = load_weights(tmp_path / "runs" / f"{estimator}_gmf_r0.safetensors").tensors
        shared = [k for k in base if not k.startswith("estimator.")]
        assert shared and all(np.array_equal(base[k], frozen[k]) for k in shared)
        assert results["models"][estimator]["gmf"]["frozen_gmf"]
        assert not results["models"][estimator]["b1"]["frozen_gmf"]


def _record(estimator: str, method: str, repeat: int, per_subject: dict[str, float]) -> dict:
    return {"estimator": estimator, "method": method, "repeat": repeat,
            "test_rmse": float(np.sqrt(np.mean(np.square(list(per_subject.values()))))),
            "per_subject_rmse": per_subject}


def test_paired_tests_are_bonferroni_corrected() -> None:
    rng = np.random.default_rng(0)
    subjects = [f"S{i}" for i in range(8)]
    records = [_record("gru", method, k, {s: 0.1 + shift + 0.01 * rng.standard_normal()
                                          for s in subjects})
               for k in range(3) for method, shift in (("b1", 0.02), ("b2", 0.0), ("gmf", 0.0))]
    tests = paired_tests(records)
    by_subject = [t for t in tests if t["unit"] == "subject"]
    assert [(t["a"], t["b"]) for t in by_subject] == [("b1", "b2"), ("b1", "gmf"), ("b2", "gmf")]
    b1 = np.array([np.mean([r["per_subject_rmse"][s] for r in records if r["method"] == "b1"])
                   for s in subjects])
    b2 = np.array([np.mean([r["per_subject_rmse"][s] for r in records if r["method"] == "b2"])
                   for s in subjects])
    expected = stats.ttest_rel(b1, b2)
    first = by_subject[0]
    assert first["n"] == 8 and first["t"] == pytest.approx(expected.statistic)
    assert first["p_bonferroni"] == pytest.approx(min(1.0, 3 * expected.pvalue))
    assert first["significant"] and first["mean_difference_nm_per_kg"] > 0.015
    assert all(0 <= t["p"] <= t["p_bonferroni"] <= 1 for t in tests)


def _synthetic_dataset(mass_effect: float, noise_sd: float, n: int = 12) -> Dataset:
    """Subjects whose moment cycle is a fixed shape times (1 + mass_effect (m − 70 kg) / 10 kg)
    plus a per-subject offset of SD `noise_sd` that has nothing to do with q."""
    rng = np.random.default_rng(1)
    rate, stride_s, seconds = 100.0, 1.0, 6.0
    t = np.arange(int(seconds * rate)) / rate
    subjects = []
    for i in range(n):
        mass, height = 55.0 + 30.0 * rng.uniform(), 1.6 + 0.2 * rng.uniform()
        moment = np.sin(2 * np.pi * t / stride_s) * (1 + mass_effect * (mass - 70) / 10)
        moment += noise_sd * rng.standard_normal()
        heel = np.zeros((len(t), 2), bool)
        heel[::int(stride_s * rate), :] = True
        subjects.append(SubjectData(
            subject=Subject(height_m=height, mass_kg=mass, sex="male", name=f"S{i:02d}"),
            time_s=t, speed_m_s=np.full(len(t), 1.2),
            kinematics=np.zeros((len(t), 6), np.float32),
            moment_nm_per_kg=np.column_stack([moment, moment]).astype(np.float32),
            heel_strike=heel, segments=np.array([[0, len(t)]]),
            segment_speeds_m_s=np.array([1.2])))
    return Dataset(Path("."), DatasetConfig(), "", tuple(subjects))


def test_body_parameter_share_separates_q_driven_from_idiosyncratic_moments() -> None:
    driven = body_parameter_share(_synthetic_dataset(mass_effect=0.2, noise_sd=0.0))
    assert driven["q_r2_in_sample"] == pytest.approx(1.0, abs=1e-6)
    assert driven["q_r2_leave_one_out"] == pytest.approx(1.0, abs=1e-6)
    idiosyncratic = body_parameter_share(_synthetic_dataset(mass_effect=0.0, noise_sd=0.1))
    assert idiosyncratic["q_r2_in_sample"] < 0.6  # two regressors on 12 subjects: chance level
    assert idiosyncratic["q_r2_leave_one_out"] < idiosyncratic["q_r2_in_sample"]
    # the offset of SD 0.1 against a unit sine (variance 0.5): between share 0.01 / 0.51
    assert 0.002 < idiosyncratic["between_subject_share"] < 0.06


def test_leave_subjects_out_folds_hold_out_each_subject_once(dataset: Dataset) -> None:
    held_out = []
    for fold in range(2):
        splits = make_splits(dataset, seed=3, window=100, eval_stride=20, folds=2, fold=fold)
        assert not set(splits.train_ids) & set(splits.test_ids)
        assert set(splits.train_ids) | set(splits.test_ids) == set(dataset.subject_ids)
        assert set(np.unique(splits.test.subjects)) == set(splits.test_ids)
        held_out += splits.test_ids
    assert sorted(held_out) == sorted(dataset.subject_ids)


@pytest.mark.parametrize("bad", [{"experiment": "speed"}, {"repeats": 0},
                                 {"experiment": "ship", "methods": ("b1",)},
                                 {"methods": ("gmf", "gmf")}, {"methods": ()},
                                 {"folds": 1}, {"folds": 3, "fold": 3}, {"fold": 1}])
def test_bad_experiment_config_is_refused(bad: dict) -> None:
    with pytest.raises(ValueError, match=r"experiment|repeats|methods|folds"):
        ExperimentConfig(**({"experiment": "accuracy"} | bad))


def test_train_command_refuses_bad_arguments_before_any_work(tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--experiment", "ship", "--methods", "b1", "--data", str(tmp_path / "d"),
              "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    assert "methods ['b1'] for experiment 'ship'" in capsys.readouterr().err
    assert not (tmp_path / "d").exists() and not (tmp_path / "out").exists()
