"""Offline moment estimation on recorded hip kinematics: `exosim estimate`.

A recording (OpenSim `.mot`/`.sto`, or a CSV with `time_s, hip_flexion_l_rad, hip_flexion_r_rad`,
read by `exosim.io.read_kinematics`) is resampled onto the weights' rate by a cubic spline
(`exosim.io.resample_and_filter`, no extra filter), differentiated exactly as the training inputs
(`exosim.sensors.differentiate`: causal 10 Hz Butterworth, backward differences) and run through
the trained estimator and decoder with q = [mass, height] (`training.export.load_model`; any
estimator and method). The encoder model of the training data (14-bit quantisation, noise) is not
applied: the recording is taken as what the encoders read.

The estimate at sample t uses the window of the `window` samples ending at t, so the first
`window` - 1 samples (1 s at 100 Hz) have none (NaN). When the input also holds true moments,
`hip_flexion_moment_l_nm_per_kg` / `_r_` (the columns of `exosim gait`), RMSE and Pearson
correlation per side are computed over the estimated samples.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.gmf import DEFAULT_WEIGHTS
from controllers.weights import check_body_parameters, load_weights
from exosim.files import write_csv_atomic, write_json_atomic
from exosim.io import Kinematics, resample_and_filter
from exosim.sensors import differentiate
from training.export import load_model
from training.train import predict, rmse
from training.windows import LEFT, Recording, build_windows

SIDES = ("l", "r")
TRUE_COLUMNS = tuple(f"hip_flexion_moment_{side}_nm_per_kg" for side in SIDES)
ESTIMATE_COLUMNS = tuple(f"hip_flexion_moment_{side}_nm_per_kg_est" for side in SIDES)


@dataclass(frozen=True, eq=False)
class Estimate:
    """Estimated hip flexion moments of a recording.

    Attributes:
        time_s: (T,) resampled time, s.
        moment_nm_per_kg: (T, 2) estimate (left, right), Nm/kg; NaN before the first full window.
        true_nm_per_kg: (T, 2) the input's true moments resampled (NaN for a side it lacks), or
            None when it has neither.
        metrics: per side with a true moment, `rmse_<side>_nm_per_kg` and `correlation_<side>`,
            plus `n_samples` (estimated samples compared); empty without true moments.
        weights: the weights file used.
    """

    time_s: np.ndarray
    moment_nm_per_kg: np.ndarray
    true_nm_per_kg: np.ndarray | None
    metrics: dict[str, float]
    weights: Path


def estimate(kinematics: Kinematics, mass_kg: float, height_m: float,
             weights: str | os.PathLike[str] = DEFAULT_WEIGHTS) -> Estimate:
    """Hip moments of `kinematics` for a person of `mass_kg` (kg) and `height_m` (m).

    Raises:
        ValueError: body parameters far outside the trained range (slightly outside: a
            `BodyParameterWarning`), a recording shorter than one window, a bad weights file.
    """
    weights = Path(weights)
    header = load_weights(weights)
    check_body_parameters(header, mass_kg, height_m)
    resampled = resample_and_filter(kinematics, header.rate_hz, cutoff_hz=None)
    n = len(resampled.time_s)
    if n < header.window:
        raise ValueError(f"{kinematics.source}: {n} samples at {header.rate_hz:g} Hz; the "
                         f"estimator needs at least one window of {header.window}")
    angle = np.column_stack([resampled.coordinates[f"hip_flexion_{side}"] for side in SIDES])
    kinematics_6 = np.column_stack(differentiate(angle, header.rate_hz))  # (T, 6), CHANNELS
    true = None
    if any(c in resampled.extras for c in TRUE_COLUMNS):
        true = np.column_stack([resampled.extras.get(c, np.full(n, np.nan))
                                for c in TRUE_COLUMNS])
    recording = Recording(kinematics.source, mass_kg, height_m, np.zeros(n),
                          kinematics_6.astype(np.float32), np.zeros((n, 2), np.float32),
                          header.rate_hz)
    windows = build_windows([recording], header.window)
    prediction = predict(load_model(weights), windows)
    moment = np.full((n, 2), np.nan)
    moment[windows.end, windows.leg] = prediction
    metrics: dict[str, float] = {}
    if true is not None:
        done = np.isfinite(moment[:, LEFT])
        metrics["n_samples"] = int(done.sum())
        for leg, side in enumerate(SIDES):
            if np.isfinite(true[done, leg]).all():
                metrics[f"rmse_{side}_nm_per_kg"] = rmse(moment[done, leg], true[done, leg])
                metrics[f"correlation_{side}"] = float(np.corrcoef(moment[done, leg],
                                                                   true[done, leg])[0, 1])
    return Estimate(resampled.time_s, moment, true, metrics, weights)


def write_estimate(result: Estimate, path: str | os.PathLike[str]) -> Path | None:
    """Writes `time_s` and the `ESTIMATE_COLUMNS` as CSV to `path`; with metrics, also them as
    JSON beside it (`path` with suffix .json, returned)."""
    write_csv_atomic(path, {"time_s": result.time_s,
                            **{c: result.moment_nm_per_kg[:, k]
                               for k, c in enumerate(ESTIMATE_COLUMNS)}}, float_format="%.9g")
    if not result.metrics:
        return None
    metrics_path = Path(path).with_suffix(".json")
    write_json_atomic(metrics_path, {"weights": str(result.weights), **result.metrics})
    return metrics_path

