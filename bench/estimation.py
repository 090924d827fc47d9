"""GMF estimation: training throughput (windows per second, GRU + joint loss, one CPU thread)
and the latency of one numpy estimator step as the controller runs it (streaming and exact)."""

import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import torch

from controllers.gru_numpy import GRUEstimator
from controllers.weights import Weights, load_weights
from training.export import export
from training.train import TrainConfig, TrainResult, train
from training.windows import Recording, split_time_blocks

_RATE_HZ = 100.0


def _recordings(n_subjects: int, seconds: float) -> list[Recording]:
    """Random signals of the right shapes: throughput does not depend on their content."""
    rng = np.random.default_rng(0)
    n = round(seconds * _RATE_HZ)
    return [Recording(f"s{i}", 60.0 + 5 * i, 1.65 + 0.05 * i, np.full(n, 1.25),
                      rng.standard_normal((n, 6)).astype(np.float32),
                      rng.standard_normal((n, 2)).astype(np.float32), _RATE_HZ)
            for i in range(n_subjects)]


def train_quick(quick: bool) -> TrainResult:
    """A GRU GMF model trained for two epochs on random signals, one CPU thread (the caller sets
    torch's threads): real weights of the real shapes, for timing."""
    split = split_time_blocks(_recordings(3, 60.0 if quick else 300.0), block_s=10.0)
    config = TrainConfig(estimator="gru", method="gmf", epochs=2, batch_size=256,
                         max_windows=8192 if quick else 65536, max_val_windows=512,
                         patience=0, num_threads=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # an untrained generator is reported as collapsed
        return train(config, *split)


def exported(result: TrainResult) -> Weights:
    """`result`'s weights through a weights file, as a controller loads them."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "gmf.safetensors"
        export(result, path)
        return load_weights(path, expected_rate_hz=_RATE_HZ)


def _tick_us(estimator: GRUEstimator, ticks: int) -> float:
    sample = np.random.default_rng(1).standard_normal((ticks, 6))
    estimator.reset()
    start = time.perf_counter()
    for row in sample:
        estimator.tick(row)
    return (time.perf_counter() - start) / ticks * 1e6


def run(quick: bool) -> dict[str, float]:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        result = train_quick(quick)
        weights = exported(result)
        ticks = 2000 if quick else 20000
        return {
            "train_windows_per_s": result.windows_per_s,
            "stream_step_us": _tick_us(GRUEstimator(weights, mode="streaming"), ticks),
            "stream_step_exact_us": _tick_us(GRUEstimator(weights, mode="exact"), ticks),
        }
    finally:
        torch.set_num_threads(threads)
