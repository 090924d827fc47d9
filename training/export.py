"""Writing a trained model to the weights file of `controllers.weights`, and reading it back into
torch (for evaluating an exported model offline)."""

from __future__ import annotations

import dataclasses
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import torch

from controllers.weights import load_weights, save_weights
from training.models import build_model
from training.train import TrainResult
from training.windows import NormStats

_REPO = Path(__file__).resolve().parents[1]


def _git_commit() -> str | None:
    """The checked-out commit, read from .git without running git; None outside a checkout."""
    git = _REPO / ".git"
    try:
        head = (git / "HEAD").read_text().strip()
        if not head.startswith("ref: "):
            return head
        ref = head[5:]
        if (git / ref).is_file():
            return (git / ref).read_text().strip()
        for line in (git / "packed-refs").read_text().splitlines():
            if line.endswith(" " + ref):
                return line.split()[0]
    except OSError:
        return None
    return None


def code_version() -> str:
    """exosim's package version, plus `+g<commit>` when run from a git checkout (uncommitted
    changes are not detected)."""
    try:
        package = version("exosim")
    except PackageNotFoundError:
        package = "unknown"
    commit = _git_commit()
    return f"{package}+g{commit[:12]}" if commit else package


def export(result: TrainResult, path: str | Path) -> None:
    """Writes `result` (its best state, configuration, normalisation, body range and rate) to
    the weights file `path`; the normalisation buffers go into the header, not the tensors."""
    tensors = {k: v.detach().cpu().numpy() for k, v in result.state.items()
               if not k.startswith("norm.")}
    config = dataclasses.asdict(result.config) | {"frozen_gmf": result.frozen_gmf}
    save_weights(path, tensors, result.architecture, result.rate_hz, result.config.window,
                 result.norm.x_mean, result.norm.x_sd, result.norm.q_mean, result.norm.q_sd,
                 result.body_range, config, code_version())


def load_model(path: str | Path, expected_rate_hz: float | None = None) -> torch.nn.Module:
    """The torch model of a (validated) weights file, CPU, eval mode."""
    weights = load_weights(path, expected_rate_hz)
    norm = NormStats(weights.x_mean, weights.x_sd, weights.q_mean, weights.q_sd)
    model = build_model(weights.estimator, weights.method, weights.window, norm)
    state = {k: torch.from_numpy(v) for k, v in weights.tensors.items()}
    state |= {f"norm.{k}": torch.as_tensor(getattr(norm, k), dtype=torch.float32)
              for k in ("x_mean", "x_sd", "q_mean", "q_sd")}
    model.load_state_dict(state)
    return model.eval()
