"""Training the estimators: one loop for every method, the frozen-GMF stage, prediction, RMSE.

`train` fits a fresh model of `TrainConfig.method` with Adam on mini-batches of windows and keeps
the parameters of the epoch with the lowest validation RMSE (of the deployed output, Nm/kg),
stopping after `patience` epochs without a new best. `train_estimator_on_frozen_gmf` is the study's
generalisation stage: G and D come from a trained GMF model and stay fixed; a new estimator learns
their feature. Seeds are set in `seed_everything` only.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from controllers.weights import BodyRange
from training.models import ESTIMATORS, METHODS, GMFModel, architecture, build_model
from training.windows import NormStats, WindowSet, body_range, norm_stats

COLLAPSE_SD_RATIO = 1e-3
"""A GMF whose SD over validation windows is below this fraction of the moment's SD is collapsed
(near-constant: a few float32 rounding steps of resolution left)."""
COLLAPSE_DECODED_R2 = 0.5
"""A GMF from which the decoder recovers less than this share of the moment's variance,
R² = 1 − mse(D(G(q, M), q), M) / var(M), is collapsed (it no longer carries M)."""
EVAL_BATCH = 4096
"""Windows per forward pass when evaluating."""


@dataclass(frozen=True)
class TrainConfig:
    """How to train one model.

    Attributes:
        estimator: "gru", "fcnn", "cnn" or "tcn".
        method: "b1", "b2", "gmf" or "gmf_invertible" (training.models).
        window: samples per input window; must equal the windows' own.
        epochs: most passes over the (subsampled) training windows.
        batch_size: windows per optimiser step.
        lr: Adam learning rate.
        w1: weight of L1 = mse(E(X), G(q, M)) (GMF methods).
        w2: weight of L2 = mse(D(G(q, M), q), M) (GMF methods).
        patience: stop after this many epochs without a lower validation RMSE; 0 never stops.
        seed: seeds torch (initialisation) and numpy (batch order, subsets).
        device: "cpu", "cuda" or "auto" (CUDA when available).
        max_windows: training windows drawn afresh each epoch; None uses all.
        max_val_windows: validation windows (one fixed random subset); None uses all.
        num_threads: torch CPU threads; None leaves torch's default.
    """

    estimator: str = "gru"
    method: str = "gmf"
    window: int = 100
    epochs: int = 200
    batch_size: int = 256
    lr: float = 1e-3
    w1: float = 1.0
    w2: float = 0.05
    patience: int = 20
    seed: int = 0
    device: str = "cpu"
    max_windows: int | None = None
    max_val_windows: int | None = None
    num_threads: int | None = None

    def __post_init__(self) -> None:
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator {self.estimator!r} is not one of {ESTIMATORS}")
        if self.method not in METHODS:
            raise ValueError(f"method {self.method!r} is not one of {METHODS}")
        if self.device not in ("cpu", "cuda", "auto"):
            raise ValueError(f"device {self.device!r} is not 'cpu', 'cuda' or 'auto'")
        for name in ("window", "epochs", "batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} = {getattr(self, name)} must be >= 1")
        for name in ("max_windows", "max_val_windows", "num_threads"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} = {getattr(self, name)} must be >= 1")
        if not (self.lr > 0 and self.w1 >= 0 and self.w2 >= 0 and self.patience >= 0):
            raise ValueError("TrainConfig: lr must be > 0; w1, w2 and patience >= 0")


@dataclass(frozen=True)
class EpochStats:
    """One epoch. Losses as minimised; RMSEs of the deployed output M_hat, Nm/kg."""

    epoch: int
    train_loss: float
    train_rmse_nm_per_kg: float
    val_loss: float
    val_rmse_nm_per_kg: float


@dataclass(frozen=True)
class CollapseCheck:
    """Whether the GMF still carries the moment, over validation windows.

    A small `sd_ratio` alone is not collapse: the study's loss shrinks the GMF (L1 falls with its
    scale while the decoder's gain makes up for it), e.g. to 0.02 of SD(M) within a few short
    epochs on synthetic data. Collapse is a GMF the decoder cannot read back, or one so small
    that float32 rounding is all that is left.

    Attributes:
        sd_ratio: SD of G(q, M) / SD of M.
        correlation: Pearson correlation of G(q, M) with M (for information).
        decoded_r2: 1 − mse(D(G(q, M), q), M) / var(M).
        collapsed: sd_ratio < `COLLAPSE_SD_RATIO` or decoded_r2 < `COLLAPSE_DECODED_R2`.
    """

    sd_ratio: float
    correlation: float
    decoded_r2: float
    collapsed: bool


@dataclass(frozen=True)
class TrainResult:
    """A trained model and how it got there.

    Attributes:
        config: the configuration (w2 = 0 after the frozen-GMF stage).
        architecture: layer sizes (training.models.architecture).
        state: the best epoch's parameters and buffers (CPU tensors, `state_dict` names).
        norm: normalisation statistics of the training windows (also in `state`).
        body_range: body parameters seen in training.
        rate_hz: sample rate of the windows, Hz.
        history: per-epoch losses and RMSEs.
        best_epoch: epoch whose parameters `state` holds.
        wall_time_s: whole run, s.
        windows_per_s: training windows per second of optimiser steps (gather, forward,
            backward, update; no validation).
        collapse: GMF collapse check of the best state; None for b1 and b2.
        frozen_gmf: True when G and D were taken from another model and kept fixed.
    """

    config: TrainConfig
    architecture: dict[str, Any]
    state: dict[str, torch.Tensor]
    norm: NormStats
    body_range: BodyRange
    rate_hz: float
    history: tuple[EpochStats, ...]
    best_epoch: int
    wall_time_s: float
    windows_per_s: float
    collapse: CollapseCheck | None
    frozen_gmf: bool = False

    def model(self) -> torch.nn.Module:
        """The trained model (CPU, eval mode)."""
        model = build_model(self.config.estimator, self.config.method, self.config.window,
                            self.norm)
        model.load_state_dict(self.state)
        return model.eval()


def seed_everything(seed: int) -> np.random.Generator:
    """Seeds torch (CPU and CUDA) and returns the numpy generator for batch order and subsets."""
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


def resolve_device(device: str) -> torch.device:
    """"auto" -> CUDA when available, else CPU."""
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    return torch.device(device)


def _tensors(windows: WindowSet, index: np.ndarray,
             device: torch.device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    x, q, m = windows.batch(index)  # (b, time, 6), (b, 2), (b,)
    return (torch.from_numpy(x).to(device), torch.from_numpy(q).to(device),
            torch.from_numpy(m).to(device))


def predict(model: torch.nn.Module, windows: WindowSet, device: str = "cpu") -> np.ndarray:
    """M_hat (n,) in Nm/kg of every window, in order (eval mode, no gradient)."""
    target = resolve_device(device)
    model = model.to(target).eval()
    out = []
    with torch.no_grad():
        for start in range(0, len(windows), EVAL_BATCH):
            x, q, _ = _tensors(windows, np.arange(start, min(start + EVAL_BATCH, len(windows))),
                               target)
            out.append(model(x, q).cpu().numpy())
    return np.concatenate(out) if out else np.zeros(0, np.float32)


def rmse(prediction: np.ndarray, target: np.ndarray) -> float:
    """Root-mean-square error, in the inputs' unit."""
    return float(np.sqrt(np.mean((np.asarray(prediction, float) - target) ** 2)))


def grouped_rmse(prediction: np.ndarray, target: np.ndarray,
                 groups: np.ndarray) -> dict[Any, float]:
    """RMSE per distinct value of `groups` (n,), e.g. `WindowSet.subjects` or rounded speeds."""
    return {g: rmse(prediction[groups == g], target[groups == g]) for g in np.unique(groups)}


def _evaluate(model: torch.nn.Module, windows: WindowSet, config: TrainConfig,
              device: torch.device) -> tuple[float, float]:
    """(mean loss, RMSE of M_hat in Nm/kg) over `windows`, eval mode."""
    model.eval()
    loss_sum, sq_sum = 0.0, 0.0
    with torch.no_grad():
        for start in range(0, len(windows), EVAL_BATCH):
            index = np.arange(start, min(start + EVAL_BATCH, len(windows)))
            x, q, m = _tensors(windows, index, device)
            loss, prediction, _ = model.losses(x, q, m, config.w1, config.w2)
            loss_sum += float(loss) * len(index)
            sq_sum += float(((prediction - m) ** 2).sum())
    return loss_sum / len(windows), math.sqrt(sq_sum / len(windows))


def check_collapse(model: GMFModel, windows: WindowSet, device: str = "cpu") -> CollapseCheck:
    """`CollapseCheck` of the model's generator over `EVAL_BATCH` windows spread evenly over
    `windows` (all recordings, both legs)."""
    target = resolve_device(device)
    model = model.to(target).eval()
    index = np.unique(np.linspace(0, len(windows) - 1, EVAL_BATCH).astype(np.int64))
    _, q, m = _tensors(windows, index, target)
    with torch.no_grad():
        gmf_t = model.generate(q, m)
        decoded = model.decode(gmf_t, q).double().cpu().numpy()
    gmf, m = gmf_t.double().cpu().numpy(), m.double().cpu().numpy()
    sd_ratio = float(gmf.std() / m.std())
    correlation = float(np.corrcoef(gmf, m)[0, 1]) if gmf.std() > 0 else 0.0
    decoded_r2 = float(1.0 - np.mean((decoded - m) ** 2) / m.var())
    collapsed = sd_ratio < COLLAPSE_SD_RATIO or decoded_r2 < COLLAPSE_DECODED_R2
    return CollapseCheck(sd_ratio, correlation, decoded_r2, collapsed)


def _fit(model: torch.nn.Module, rng: np.random.Generator, config: TrainConfig,
         train_windows: WindowSet, val_windows: WindowSet, norm: NormStats,
         trained_body_range: BodyRange, frozen_gmf: bool) -> TrainResult:
    """The training loop shared by `train` and `train_estimator_on_frozen_gmf`: `model` comes
    initialised after `seed_everything`, which gave `rng`; parameters with requires_grad False
    stay fixed."""
    start_time = time.perf_counter()
    if len(train_windows) == 0 or len(val_windows) == 0:
        raise ValueError("need at least one training and one validation window")
    for windows in (train_windows, val_windows):
        if windows.window != config.window:
            raise ValueError(f"windows of {windows.window} samples, config.window = "
                             f"{config.window}")
    if train_windows.rate_hz != val_windows.rate_hz:
        raise ValueError("training and validation windows have different sample rates")
    if config.num_threads is not None:
        torch.set_num_threads(config.num_threads)
    device = resolve_device(config.device)
    model = model.to(device)
    if config.max_val_windows is not None and config.max_val_windows < len(val_windows):
        val_windows = val_windows.subset(np.sort(rng.choice(len(val_windows),
                                                            config.max_val_windows, False)))
    optimiser = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=config.lr)
    history: list[EpochStats] = []
    best_rmse, best_epoch, best_state = math.inf, -1, None
    step_time, stepped = 0.0, 0
    for epoch in range(config.epochs):
        model.train()
        order = rng.permutation(len(train_windows))[:config.max_windows]
        loss_sum = sq_sum = torch.zeros((), device=device)  # summed on the device: no sync per step
        epoch_start = time.perf_counter()
        for start in range(0, len(order), config.batch_size):
            index = order[start:start + config.batch_size]
            x, q, m = _tensors(train_windows, index, device)
            loss, prediction, _ = model.losses(x, q, m, config.w1, config.w2)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            loss_sum = loss_sum + loss.detach() * len(index)
            sq_sum = sq_sum + ((prediction.detach() - m) ** 2).sum()
        loss_sum, sq_sum = float(loss_sum), float(sq_sum)
        step_time += time.perf_counter() - epoch_start
        stepped += len(order)
        val_loss, val_rmse = _evaluate(model, val_windows, config, device)
        history.append(EpochStats(epoch, loss_sum / len(order), math.sqrt(sq_sum / len(order)),
                                  val_loss, val_rmse))
        if val_rmse < best_rmse:
            best_rmse, best_epoch = val_rmse, epoch
            best_state = copy.deepcopy({k: v.detach().cpu() for k, v in
                                        model.state_dict().items()})
        elif config.patience and epoch - best_epoch >= config.patience:
            break
    if best_state is None:
        raise RuntimeError(f"training diverged: validation RMSE {history[-1].val_rmse_nm_per_kg}")
    model.load_state_dict(best_state)
    collapse = None
    if isinstance(model, GMFModel):
        collapse = check_collapse(model, val_windows, config.device)
        if collapse.collapsed:
            warnings.warn(f"the GMF generator collapsed: SD(GMF)/SD(M) = {collapse.sd_ratio:.3g}, "
                          f"decoded R² = {collapse.decoded_r2:.3g}", RuntimeWarning, stacklevel=3)
    return TrainResult(
        config=config, architecture=architecture(config.estimator, config.method),
        state=best_state, norm=norm, body_range=trained_body_range,
        rate_hz=train_windows.rate_hz, history=tuple(history), best_epoch=best_epoch,
        wall_time_s=time.perf_counter() - start_time, windows_per_s=stepped / step_time,
        collapse=collapse, frozen_gmf=frozen_gmf)


def train(config: TrainConfig, train_windows: WindowSet, val_windows: WindowSet) -> TrainResult:
    """Trains a fresh model; normalisation and body range come from `train_windows` only."""
    rng = seed_everything(config.seed)
    norm = norm_stats(train_windows)
    model = build_model(config.estimator, config.method, config.window, norm)
    return _fit(model, rng, config, train_windows, val_windows, norm, body_range(train_windows),
                frozen_gmf=False)


def train_estimator_on_frozen_gmf(config: TrainConfig, gmf: TrainResult, train_windows: WindowSet,
                                  val_windows: WindowSet) -> TrainResult:
    """The generalisation stage: a new `config.estimator` learns the feature of `gmf`'s frozen
    generator and is deployed with its frozen decoder.

    `gmf` is a GMF model (the study takes the GRU one); its normalisation (which G and D depend
    on) and body range are kept. The loss is L1 only (the result's config has w2 = 0: with the
    map fixed, L2 trains nothing); for gmf_invertible L1 is in moment units, through the frozen
    exact decoder (`GMFModel.losses`).
    """
    if gmf.config.method not in ("gmf", "gmf_invertible"):
        raise ValueError(f"the frozen stage needs a GMF model, got method {gmf.config.method!r}")
    if config.method != gmf.config.method:
        raise ValueError(f"config.method {config.method!r} differs from the GMF model's "
                         f"{gmf.config.method!r}")
    config = dataclasses.replace(config, w2=0.0)
    rng = seed_everything(config.seed)
    model = build_model(config.estimator, config.method, config.window, gmf.norm)
    map_state = {k: v for k, v in gmf.state.items() if not k.startswith("estimator.")}
    missing = model.load_state_dict(map_state, strict=False).missing_keys
    assert all(k.startswith("estimator.") for k in missing), missing
    for p in model.map_parameters():
        p.requires_grad_(False)
    return _fit(model, rng, config, train_windows, val_windows, gmf.norm, gmf.body_range,
                frozen_gmf=True)
