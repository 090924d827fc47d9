"""The study's experiments on simulated people: `exosim train --experiment NAME --out DIR`.

Experiments (`EXPERIMENTS`), each repeated `repeats` times with seeds `seed + repeat` (the
methods of one repeat share a seed: the same initialisation stream and batch order):
- accuracy: the GRU estimator as b1, b2, gmf and gmf_invertible (`methods` picks a subset).
- generalization: per repeat a GRU gmf model (the base), then FCNN, CNN and TCN each as gmf
  with the base's generator and decoder frozen (`train_estimator_on_frozen_gmf`), b1 and b2.
  gmf_invertible in `methods` adds a GRU gmf_invertible base and its frozen-flow estimators.
- ship: one GRU gmf model with a longer budget (`SHIP`): the shipped default weights.

Data: the study's t-SNE split of the dataset's subjects (`training.splits.study_split`); train +
validation from one group by contiguous time blocks (`split_time_blocks`, 80:20, blocks of a
fifth of a hold, so each hold gives one validation block), test = the other group. Validation and
test RMSEs are over windows ending at every `eval_stride`-th sample (both legs), of the model of
the epoch with the lowest validation RMSE.

Output folder:
- `runs/<estimator>_<method>_r<repeat>.safetensors` and `.json`: one trained model
  (`training.export`) and its record (`RUN_FIELDS`); the record, written last, marks the run as
  finished. A restarted experiment skips every run whose record has the same `key` (SHA-256 of
  dataset hash, split, training config, evaluation stride and frozen base) and the current
  fields, and whose weights file exists.
  A record holds: `name`, `key`, `estimator`, `method`, `repeat`, `frozen_from` (base run or
  null), `train_config`, `best_epoch`, `wall_time_s`, `windows_per_s`, `history` (per epoch
  losses and RMSEs, `training.train.EpochStats`), `train_rmse`, `val_rmse`, `test_rmse`,
  `decode_rmse`, `val_decode_rmse` (null for b1, b2), `collapse` (`CollapseCheck` or null),
  `per_speed_rmse`, `per_subject_rmse` and `trace` (`subject`, `speed_m_s`, `time_s`,
  `true_nm_per_kg`, `estimate_nm_per_kg`: see `TRACE_S`); RMSEs in Nm/kg.
- `results.json` (`results` below), `report.md` and plots (`training.report`).
- `gmf_gru.safetensors`: the GRU gmf repeat with the lowest validation RMSE, when trained.

`results.json`:

| key | holds |
|---|---|
| `format_version` | `RESULTS_VERSION` |
| `experiment`, `config` | the experiment's name and `ExperimentConfig` fields |
| `dataset` | `folder`, `config_hash`, `config`, `train_ids`, `test_ids`, `body_parameter_share` |
| `models` | `<estimator>` → `<method>` → summary (below) |
| `paired_tests` | list of Bonferroni-corrected paired t-tests (below) |
| `runs` | run name → `test_rmse`, `val_rmse`, `best_epoch`, `wall_time_s` |
| `wall_time_s` | this invocation, s (finished runs it skipped cost nothing) |
| `train_wall_time_s` | training of every run, s, summed over the runs (whichever invocation) |
| `shipped_weights` | `file`, `run`: where `gmf_gru.safetensors` came from (when written) |

A model summary (RMSEs in Nm/kg): `n_repeats`; `test_rmse_mean`, `test_rmse_sd` (sample SD over
repeats; null for one repeat); `val_rmse_mean`; `train_rmse_mean` (training mini-batches of the
best epoch); `r_tv` (mean over repeats of (test − val) / val); `decode_rmse`, `decode_rmse_sd`
(D(G(q, M), q) against M on the test windows, mean and SD over repeats; null for b1, b2);
`val_decode_rmse` (the same on the validation windows: the training bodies);
`test_rmse_runs` (per repeat); `per_speed_rmse` (speed m/s as
text, "0.50" → mean over repeats); `per_subject_rmse` (test id → mean over repeats);
`collapsed_runs` (repeats whose GMF collapsed); `frozen_gmf`.

A paired test: `estimator`, `a`, `b` (methods), `unit` ("subject": per-subject test RMSE averaged
over repeats, paired by test subject; "repeat": test RMSE paired by repeat), `n`,
`mean_difference_nm_per_kg` (a − b; negative: a is more accurate), `t`, `p`, `p_bonferroni` (p
times the number of method pairs of that estimator and unit, at most 1), `significant`
(p_bonferroni < `ALPHA`). Pairs with fewer than two units, or no difference at all, are left
out.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import os
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy import stats
from tqdm import tqdm

from controllers.weights import load_weights
from exosim.files import write_bytes_atomic, write_json_atomic
from training.data import Dataset, DatasetConfig, config_hash, generate, load
from training.export import export, load_model
from training.models import METHODS, GMFModel
from training.splits import study_split
from training.train import (
    EVAL_BATCH,
    TrainConfig,
    TrainResult,
    grouped_rmse,
    predict,
    rmse,
    train,
    train_estimator_on_frozen_gmf,
)
from training.windows import (
    LEFT,
    NormStats,
    Recording,
    WindowSet,
    build_windows,
    leave_subjects_out_folds,
    split_time_blocks,
)

EXPERIMENTS = ("accuracy", "generalization", "ship")
RESULTS_VERSION = 1
ALPHA = 0.05
"""Significance level of the Bonferroni-corrected paired tests."""
GENERALIZATION_ESTIMATORS = ("fcnn", "cnn", "tcn")
DEFAULT_METHODS = {"accuracy": METHODS, "generalization": ("b1", "b2", "gmf"), "ship": ("gmf",)}
SHIPPED_WEIGHTS = "gmf_gru.safetensors"
RUNS_DIR = "runs"
MIN_TRAIN_SUBJECTS = 2
"""Fewest people an experiment trains on (one body cannot show a generalisation)."""
TRACE_SPEED_M_S = 1.25
TRACE_S = 3.0
"""The moment trace of a record: the first test subject's hold nearest `TRACE_SPEED_M_S`, its
first `TRACE_S` seconds after the first full window, left leg."""
RUN_FIELDS = ("format_version", "name", "key", "estimator", "method", "repeat", "frozen_from",
              "train_config", "best_epoch", "wall_time_s", "windows_per_s", "history",
              "train_rmse", "val_rmse", "test_rmse", "decode_rmse", "val_decode_rmse", "collapse",
              "per_speed_rmse", "per_subject_rmse", "trace")
CACHE_ENV = "EXOSIM_CACHE"
"""Environment variable naming the cache folder (default `~/.cache/exosim`)."""


@dataclass(frozen=True)
class Budget:
    """Training and evaluation effort of every run of an experiment.

    Attributes:
        epochs, patience: as `TrainConfig` (patience 0 never stops early).
        max_windows: training windows drawn afresh per epoch.
        max_val_windows: validation windows for early stopping (one fixed subset).
        eval_stride: final validation and test RMSEs over windows ending every this many samples.
    """

    epochs: int
    patience: int
    max_windows: int
    max_val_windows: int
    eval_stride: int


FULL = Budget(epochs=40, patience=8, max_windows=32768, max_val_windows=8192, eval_stride=5)
"""accuracy and generalization: 40 epochs of 32768 windows (5120 Adam steps of 256) at most."""
SHIP = Budget(epochs=100, patience=15, max_windows=32768, max_val_windows=8192, eval_stride=5)
QUICK = Budget(epochs=5, patience=0, max_windows=2048, max_val_windows=1024, eval_stride=10)
"""`--quick`: 5 epochs of 2048 windows (40 Adam steps); far from converged (GMF stays on its
initial plateau), it checks the pipeline."""
QUICK_DATASET = DatasetConfig(n_subjects=8, n_male=5, protocol="short")
"""`--quick` data: 8 people (4 train + validation, 4 test), 3 speeds held 10 s each."""
QUICK_REPEATS = 2


@dataclass(frozen=True)
class ExperimentConfig:
    """One experiment.

    Attributes:
        experiment: one of `EXPERIMENTS`.
        repeats: repetitions with different seeds.
        seed: seed of the first repeat (and of the split).
        methods: methods to train (`DEFAULT_METHODS` of the experiment when None).
        budget: training effort per run.
        device: "cpu", "cuda" or "auto".
        num_threads: torch CPU threads (None: torch's default).
        batch_size: windows per Adam step.
        folds: 0 for the study's t-SNE split; K >= 2 for leave-subjects-out K-fold
            (`training.windows.leave_subjects_out_folds`, shuffled by `seed`), testing on the
            subjects of fold `fold` and training + validating on the others.
        fold: which fold is held out, 0 <= fold < folds.
    """

    experiment: str
    repeats: int = 5
    seed: int = 0
    methods: tuple[str, ...] | None = None
    budget: Budget = FULL
    device: str = "auto"
    num_threads: int | None = 1
    batch_size: int = 256
    folds: int = 0
    fold: int = 0

    def __post_init__(self) -> None:
        if self.experiment not in EXPERIMENTS:
            raise ValueError(f"experiment {self.experiment!r} is not one of {EXPERIMENTS}")
        if self.repeats < 1 or self.seed < 0:
            raise ValueError(f"repeats = {self.repeats} must be >= 1 and seed = {self.seed} >= 0")
        if not ((self.folds == 0 and self.fold == 0) or (self.folds >= 2
                                                          and 0 <= self.fold < self.folds)):
            raise ValueError(f"folds = {self.folds}, fold = {self.fold}: give folds = 0 (the "
                             f"study's split) or folds >= 2 with 0 <= fold < folds")
        methods = DEFAULT_METHODS[self.experiment] if self.methods is None else self.methods
        allowed = ("gmf",) if self.experiment == "ship" else METHODS
        bad = [m for m in methods if m not in allowed]
        if bad or not methods or len(set(methods)) != len(methods):
            raise ValueError(f"methods {list(methods)} for experiment {self.experiment!r}: give "
                             f"distinct methods from {list(allowed)}")
        object.__setattr__(self, "methods", tuple(m for m in METHODS if m in methods))


def experiment_config(experiment: str, repeats: int | None = None, quick: bool = False,
                      seed: int = 0, methods: tuple[str, ...] | None = None,
                      device: str = "auto", folds: int = 0, fold: int = 0) -> ExperimentConfig:
    """The configuration `exosim train` runs: `FULL` (`SHIP` for ship) or `QUICK` budget; repeats
    default to 5 (`QUICK_REPEATS` with `quick`, 1 for ship)."""
    if repeats is None:
        repeats = 1 if experiment == "ship" else QUICK_REPEATS if quick else 5
    budget = QUICK if quick else SHIP if experiment == "ship" else FULL
    return ExperimentConfig(experiment, repeats, seed, methods, budget, device, folds=folds,
                            fold=fold)


def default_dataset_config(quick: bool) -> DatasetConfig:
    """The study's cohort and protocol (`QUICK_DATASET` with `quick`)."""
    return QUICK_DATASET if quick else DatasetConfig()


def cache_folder() -> Path:
    """`$EXOSIM_CACHE`, else `~/.cache/exosim`."""
    return Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "exosim")


def prepare_dataset(folder: str | os.PathLike[str] | None, quick: bool,
                    progress: bool = True) -> Dataset:
    """The dataset of an experiment. `folder` holding a dataset: loaded as it is (whatever its
    config); an empty or new `folder`: generated there; None: generated once per config in
    `cache_folder()/datasets/gmf-<config hash[:12]>` (`default_dataset_config`)."""
    config = default_dataset_config(quick)
    if folder is None:
        folder = cache_folder() / "datasets" / f"gmf-{config_hash(config)[:12]}"
    elif (Path(folder) / "manifest.json").exists():
        return load(folder)
    return generate(config, folder, progress=progress)


@dataclass(frozen=True)
class RunSpec:
    """One model to train: `frozen_from` names the run whose generator and decoder it keeps."""

    estimator: str
    method: str
    repeat: int
    frozen_from: str | None = None

    @property
    def name(self) -> str:
        return run_name(self.estimator, self.method, self.repeat)


def run_name(estimator: str, method: str, repeat: int) -> str:
    return f"{estimator}_{method}_r{repeat}"


def plan(config: ExperimentConfig) -> list[RunSpec]:
    """The runs of an experiment, each after the run it is frozen from."""
    specs = []
    for repeat in range(config.repeats):
        if config.experiment != "generalization":
            specs += [RunSpec("gru", method, repeat) for method in config.methods]
            continue
        gmf_methods = [m for m in config.methods if m.startswith("gmf")]
        specs += [RunSpec("gru", method, repeat) for method in gmf_methods]
        specs += [RunSpec(estimator, method, repeat,
                          run_name("gru", method, repeat) if method in gmf_methods else None)
                  for estimator in GENERALIZATION_ESTIMATORS for method in config.methods]
    return specs


@dataclass(frozen=True, eq=False)
class Splits:
    """Windows of one experiment: training (stride 1), validation (stride 1, for early stopping;
    and at `eval_stride`) and test (at `eval_stride`), plus the trace recording."""

    train_ids: tuple[str, ...]
    test_ids: tuple[str, ...]
    train: WindowSet
    val: WindowSet
    val_eval: WindowSet
    test: WindowSet
    trace: Recording


def make_splits(dataset: Dataset, seed: int, window: int, eval_stride: int, folds: int = 0,
                fold: int = 0) -> Splits:
    """The study's split of `dataset` (module docstring), or with `folds` >= 2 fold `fold` of a
    leave-subjects-out K-fold (`ExperimentConfig.folds`)."""
    if folds:
        train_ids, test_ids = leave_subjects_out_folds(list(dataset.subject_ids), folds,
                                                       seed)[fold]
    else:
        split = study_split(dataset, seed=seed)
        train_ids, test_ids = split.train_ids, split.test_ids
    if len(train_ids) < MIN_TRAIN_SUBJECTS:
        raise ValueError(f"the split of the dataset's {len(dataset.subject_ids)} people leaves "
                         f"{len(train_ids)} to train on ({', '.join(train_ids)}); an experiment "
                         f"needs at least {MIN_TRAIN_SUBJECTS}: give a dataset of at least "
                         f"{2 * MIN_TRAIN_SUBJECTS} people (exosim dataset --subjects)")
    train_recordings = dataset.recordings(train_ids)
    block_s = min(len(r.kinematics) for r in train_recordings) / dataset.config.rate_hz / 5
    train_set, val_set = split_time_blocks(train_recordings, 0.2, block_s, window)
    _, val_eval = split_time_blocks(train_recordings, 0.2, block_s, window, stride=eval_stride)
    test_recordings = dataset.recordings(test_ids)
    first = [r for r in test_recordings if r.subject_id == test_ids[0]]
    trace = min(first, key=lambda r: abs(float(np.median(r.speed_m_s)) - TRACE_SPEED_M_S))
    return Splits(tuple(train_ids), tuple(test_ids), train_set, val_set, val_eval,
                  build_windows(test_recordings, window, eval_stride), trace)


def _hash(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


def _train_config(config: ExperimentConfig, spec: RunSpec) -> TrainConfig:
    b = config.budget
    return TrainConfig(estimator=spec.estimator, method=spec.method, epochs=b.epochs,
                       batch_size=config.batch_size, patience=b.patience,
                       seed=config.seed + spec.repeat, device=config.device,
                       max_windows=b.max_windows, max_val_windows=b.max_val_windows,
                       num_threads=config.num_threads)


def _load_result(path: Path) -> TrainResult:
    """A frozen base run's model from its weights file, as `train_estimator_on_frozen_gmf`
    takes it (no history)."""
    weights = load_weights(path)
    norm = NormStats(weights.x_mean, weights.x_sd, weights.q_mean, weights.q_sd)
    state = {k: v.detach() for k, v in load_model(path).state_dict().items()}
    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    train_config = TrainConfig(**{k: v for k, v in weights.train_config.items() if k in fields})
    return TrainResult(config=train_config, architecture=weights.architecture, state=state,
                       norm=norm, body_range=weights.body_range, rate_hz=weights.rate_hz,
                       history=(), best_epoch=-1, wall_time_s=0.0, windows_per_s=0.0,
                       collapse=None, frozen_gmf=bool(weights.train_config.get("frozen_gmf")))


def _decode_rmse(model: GMFModel, windows: WindowSet) -> float:
    """RMSE of D(G(q, M), q) against M over `windows`, Nm/kg."""
    q_all = torch.from_numpy(windows.body[windows.recording])  # (n, 2)
    m_all = torch.from_numpy(windows.targets)  # (n,)
    model = model.cpu().eval()
    with torch.no_grad():
        decoded = torch.cat([model.decode(model.generate(q, m), q) for q, m in
                             zip(q_all.split(EVAL_BATCH), m_all.split(EVAL_BATCH), strict=True)])
    return rmse(decoded.numpy(), windows.targets)


def _trace(model: torch.nn.Module, recording: Recording, window: int) -> dict[str, Any]:
    windows = build_windows([recording], window)
    left = windows.subset(np.flatnonzero(windows.leg == LEFT)[:round(TRACE_S * recording.rate_hz)])
    return {"subject": recording.subject_id, "speed_m_s": float(np.median(recording.speed_m_s)),
            "time_s": (left.end / recording.rate_hz).tolist(),
            "true_nm_per_kg": left.targets.tolist(),
            "estimate_nm_per_kg": predict(model, left).tolist()}


def _evaluate(result: TrainResult, splits: Splits) -> dict[str, Any]:
    """The record fields that come from evaluating the trained model."""
    model = result.model()
    is_gmf = isinstance(model, GMFModel)
    test_prediction = predict(model, splits.test)
    val_prediction = predict(model, splits.val_eval)
    test, speeds = splits.test.targets, np.round(splits.test.speeds, 2)
    collapse = None if result.collapse is None else asdict(result.collapse)
    return {
        "train_rmse": result.history[result.best_epoch].train_rmse_nm_per_kg,
        "val_rmse": rmse(val_prediction, splits.val_eval.targets),
        "test_rmse": rmse(test_prediction, test),
        "decode_rmse": _decode_rmse(model, splits.test) if is_gmf else None,
        "val_decode_rmse": _decode_rmse(model, splits.val_eval) if is_gmf else None,
        "collapse": collapse,
        "per_speed_rmse": {f"{v:.2f}": e for v, e in
                           grouped_rmse(test_prediction, test, speeds).items()},
        "per_subject_rmse": {str(s): e for s, e in
                             grouped_rmse(test_prediction, test, splits.test.subjects).items()},
        "trace": _trace(model, splits.trace, result.config.window),
    }


def _finished_record(folder: Path, spec: RunSpec, key: str) -> dict | None:
    try:
        record = json.loads((folder / f"{spec.name}.json").read_text())
    except (OSError, ValueError):
        return None
    done = (isinstance(record, dict) and record.get("key") == key
            and set(record) == set(RUN_FIELDS) and (folder / f"{spec.name}.safetensors").exists())
    return record if done else None


def _run(spec: RunSpec, config: ExperimentConfig, splits: Splits, key: str,
         folder: Path, trained: dict[str, TrainResult]) -> dict:
    """Trains, exports and evaluates one run; its record. `trained` holds the runs trained in
    this call by name (a frozen run's base comes from there, or from its file when the base
    finished in an earlier call); the new run is added."""
    train_config = _train_config(config, spec)
    with warnings.catch_warnings():  # a collapse is reported in the record and the report
        warnings.filterwarnings("ignore", "the GMF generator collapsed", RuntimeWarning)
        if spec.frozen_from is None:
            result = train(train_config, splits.train, splits.val)
        else:
            base = trained.get(spec.frozen_from) or _load_result(
                folder / f"{spec.frozen_from}.safetensors")
            result = train_estimator_on_frozen_gmf(train_config, base, splits.train, splits.val)
    export(result, folder / f"{spec.name}.safetensors")  # written atomically
    trained[spec.name] = result
    record = {"format_version": RESULTS_VERSION, "name": spec.name, "key": key,
              "estimator": spec.estimator, "method": spec.method, "repeat": spec.repeat,
              "frozen_from": spec.frozen_from, "train_config": asdict(result.config),
              "best_epoch": result.best_epoch, "wall_time_s": result.wall_time_s,
              "windows_per_s": result.windows_per_s,
              "history": [asdict(e) for e in result.history], **_evaluate(result, splits)}
    write_json_atomic(folder / f"{spec.name}.json", record)
    return record


def _mean(values: list[float]) -> float:
    return float(np.mean(values))


def _mean_dicts(dicts: list[dict[str, float]]) -> dict[str, float]:
    return {k: _mean([d[k] for d in dicts]) for k in dicts[0]}


def summarise(records: list[dict]) -> dict[str, Any]:
    """A model summary (module docstring) of the records of one estimator × method."""
    test = [r["test_rmse"] for r in records]
    decode = [r["decode_rmse"] for r in records if r["decode_rmse"] is not None]
    val_decode = [r["val_decode_rmse"] for r in records if r["val_decode_rmse"] is not None]
    return {
        "n_repeats": len(records),
        "test_rmse_mean": _mean(test),
        "test_rmse_sd": float(np.std(test, ddof=1)) if len(test) > 1 else None,
        "val_rmse_mean": _mean([r["val_rmse"] for r in records]),
        "train_rmse_mean": _mean([r["train_rmse"] for r in records]),
        "r_tv": _mean([(r["test_rmse"] - r["val_rmse"]) / r["val_rmse"] for r in records]),
        "decode_rmse": _mean(decode) if decode else None,
        "decode_rmse_sd": float(np.std(decode, ddof=1)) if len(decode) > 1 else None,
        "val_decode_rmse": _mean(val_decode) if val_decode else None,
        "test_rmse_runs": test,
        "per_speed_rmse": _mean_dicts([r["per_speed_rmse"] for r in records]),
        "per_subject_rmse": _mean_dicts([r["per_subject_rmse"] for r in records]),
        "collapsed_runs": [r["repeat"] for r in records
                           if r["collapse"] is not None and r["collapse"]["collapsed"]],
        "frozen_gmf": any(r["frozen_from"] is not None for r in records),
    }


def paired_tests(records: list[dict]) -> list[dict[str, Any]]:
    """Bonferroni-corrected paired t-tests between the methods of each estimator (module doc)."""
    tests = []
    by_model: dict[tuple[str, str], dict[int, dict]] = {}
    for r in records:
        by_model.setdefault((r["estimator"], r["method"]), {})[r["repeat"]] = r
    estimators = dict.fromkeys(estimator for estimator, _ in by_model)
    for estimator in estimators:
        methods = [m for m in METHODS if (estimator, m) in by_model]
        for unit in ("subject", "repeat"):
            found = []
            for a, b in itertools.combinations(methods, 2):
                x, y = _paired_values(by_model[estimator, a], by_model[estimator, b], unit)
                if len(x) < 2 or np.allclose(x, y, rtol=0, atol=1e-12):
                    continue
                t, p = stats.ttest_rel(x, y)
                found.append({"estimator": estimator, "a": a, "b": b, "unit": unit, "n": len(x),
                              "mean_difference_nm_per_kg": float(np.mean(x - y)), "t": float(t),
                              "p": float(p)})
            for test in found:
                test["p_bonferroni"] = min(1.0, test["p"] * len(found))
                test["significant"] = test["p_bonferroni"] < ALPHA
            tests += found
    return tests


def _paired_values(a: dict[int, dict], b: dict[int, dict],
                   unit: str) -> tuple[np.ndarray, np.ndarray]:
    """Paired RMSEs of two models: per test subject (mean over common repeats) or per repeat."""
    repeats = sorted(set(a) & set(b))
    if unit == "repeat":
        return (np.array([a[k]["test_rmse"] for k in repeats]),
                np.array([b[k]["test_rmse"] for k in repeats]))
    subjects = sorted(a[repeats[0]]["per_subject_rmse"]) if repeats else []
    return tuple(np.array([_mean([m[k]["per_subject_rmse"][s] for k in repeats])
                           for s in subjects]) for m in (a, b))


def run_experiment(config: ExperimentConfig, dataset: Dataset, out: str | os.PathLike[str],
                   progress: bool = True) -> dict[str, Any]:
    """Runs (or resumes) `config` on `dataset`, writes everything into `out`; the results.

    Raises:
        ValueError: a split with fewer than `MIN_TRAIN_SUBJECTS` training people, or a dataset
            whose window count leaves no training or validation windows (nothing is written).
    """
    from training.report import body_parameter_share, write_report

    out = Path(out)
    start = time.perf_counter()
    window = TrainConfig().window
    splits = make_splits(dataset, config.seed, window, config.budget.eval_stride, config.folds,
                         config.fold)
    runs = out / RUNS_DIR
    runs.mkdir(parents=True, exist_ok=True)
    base = {"dataset": dataset.config_hash, "train_ids": splits.train_ids,
            "test_ids": splits.test_ids, "eval_stride": config.budget.eval_stride}
    records: dict[str, dict] = {}
    keys: dict[str, str] = {}
    trained: dict[str, TrainResult] = {}
    specs = plan(config)
    with tqdm(specs, desc=f"{config.experiment} runs", unit="run", disable=not progress) as bar:
        for spec in bar:
            bar.set_postfix_str(spec.name)
            keys[spec.name] = _hash(base | {
                "train_config": asdict(_train_config(config, spec)),
                "frozen_from": keys.get(spec.frozen_from)})
            record = _finished_record(runs, spec, keys[spec.name])
            records[spec.name] = record or _run(spec, config, splits, keys[spec.name], runs,
                                                trained)
    all_records = list(records.values())
    grouped: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for r in all_records:
        grouped.setdefault(r["estimator"], {}).setdefault(r["method"], []).append(r)
    models = {estimator: {method: summarise(runs_of) for method, runs_of in methods.items()}
              for estimator, methods in grouped.items()}
    results = {
        "format_version": RESULTS_VERSION,
        "experiment": config.experiment,
        "config": asdict(config) | {"methods": list(config.methods)},
        "dataset": {"folder": str(dataset.folder), "config_hash": dataset.config_hash,
                    "config": asdict(dataset.config), "train_ids": list(splits.train_ids),
                    "test_ids": list(splits.test_ids),
                    "body_parameter_share": body_parameter_share(dataset)},
        "models": models,
        "paired_tests": paired_tests(all_records),
        "runs": {name: {k: r[k] for k in ("test_rmse", "val_rmse", "best_epoch", "wall_time_s")}
                 for name, r in records.items()},
        "wall_time_s": time.perf_counter() - start,
        "train_wall_time_s": sum(r["wall_time_s"] for r in all_records),
    }
    gmf_gru = [r for r in all_records if (r["estimator"], r["method"]) == ("gru", "gmf")]
    if gmf_gru:
        best = min(gmf_gru, key=lambda r: r["val_rmse"])
        write_bytes_atomic(out / SHIPPED_WEIGHTS,
                           (runs / f"{best['name']}.safetensors").read_bytes())
        results["shipped_weights"] = {"file": SHIPPED_WEIGHTS, "run": best["name"]}
    write_json_atomic(out / "results.json", results)
    write_report(results, all_records, out)
    return results
