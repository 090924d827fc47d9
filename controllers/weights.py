"""The weights file of a trained moment estimator: safetensors tensors plus a JSON header.

Runs in the control loop, so it imports no torch. The tensors are float32, named as the torch
model's `state_dict` (the input normalisation goes in the header instead). The header is one JSON
document in the safetensors metadata under the key `HEADER_KEY`:

| field | meaning |
|---|---|
| `format_version` | `FORMAT_VERSION`; other versions are refused |
| `architecture` | estimator kind, method and layer sizes (`expected_shapes` reads them) |
| `rate_hz` | sample rate of the training data, Hz; the control rate must equal it |
| `window` | samples per input window |
| `channels` | input channel order; must equal `CHANNELS` |
| `input_norm` | `mean`, `sd` (6 each) of the input channels, `CHANNELS` units |
| `q_norm` | `mean`, `sd` of q = [mass kg, height m] |
| `body_range` | `mass_kg`, `height_m`: [min, max] seen in training |
| `train_config` | the training configuration, as a JSON object |
| `code_version` | exosim version (and commit) that trained the model |
| `tensors_sha256` | SHA-256 of the tensors (`tensors_sha256`) |
| `header_sha256` | SHA-256 of the canonical JSON of every other header field |

`load_weights` checks all of it and raises `WeightsError` (a ValueError) naming what is wrong.
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np
from safetensors import SafetensorError, safe_open
from safetensors.numpy import save

from exosim.files import write_bytes_atomic

FORMAT_VERSION = 1
HEADER_KEY = "exosim"
CHANNELS = ("hip_angle_l_rad", "hip_angle_r_rad",
            "hip_velocity_l_rad_s", "hip_velocity_r_rad_s",
            "hip_acceleration_l_rad_s2", "hip_acceleration_r_rad_s2")
"""Estimator input channels, in order (units in the names, as in the rest of exosim)."""
RENAMED_CHANNELS = {name.replace("_rad_s", "_rad_per_s"): name
                    for name in CHANNELS if "_rad_s" in name}
"""Old channel name -> `CHANNELS` name: files written before the rename (`_rad_per_s`,
`_rad_per_s2`) are refused with an error that names them."""
MIRROR = np.array([1, 0, 3, 2, 5, 4])
"""Channel permutation that swaps left and right: the right leg's input for the one network."""
MIRROR.setflags(write=False)
FAR_OUTSIDE_FRACTION = 0.2
"""Body parameters more than this fraction of the trained range beyond it are refused."""
REQUIRED_FIELDS = ("format_version", "architecture", "rate_hz", "window", "channels",
                   "input_norm", "q_norm", "body_range", "train_config", "code_version",
                   "tensors_sha256", "header_sha256")


class WeightsError(ValueError):
    """A weights file that is malformed, tampered with or does not fit its use."""


class BodyParameterWarning(UserWarning):
    """Body parameters outside the range seen in training (but not far outside)."""


@dataclass(frozen=True)
class BodyRange:
    """Body parameters seen in training: (min, max) of mass in kg and of height in m."""

    mass_kg: tuple[float, float]
    height_m: tuple[float, float]


@dataclass(frozen=True)
class Weights:
    """A validated weights file.

    Attributes:
        estimator: "gru", "fcnn", "cnn" or "tcn".
        method: "b1", "b2", "gmf" or "gmf_invertible".
        architecture: the header's architecture object (layer sizes).
        rate_hz: sample rate the model was trained at, Hz.
        window: samples per input window.
        x_mean, x_sd: (6,) input normalisation, `CHANNELS` units.
        q_mean, q_sd: (2,) normalisation of q = [mass kg, height m].
        body_range: body parameters seen in training.
        train_config: the training configuration.
        code_version: code that trained the model.
        tensors: name -> float32 array, `state_dict` names.
    """

    estimator: str
    method: str
    architecture: dict[str, Any]
    rate_hz: float
    window: int
    x_mean: np.ndarray
    x_sd: np.ndarray
    q_mean: np.ndarray
    q_sd: np.ndarray
    body_range: BodyRange
    train_config: dict[str, Any]
    code_version: str
    tensors: dict[str, np.ndarray]


def _linear_stack(prefix: str, sizes: list[int]) -> dict[str, tuple[int, ...]]:
    """Shapes of an nn.Sequential of Linear layers sizes[0] -> ... -> sizes[-1] with one
    activation between each pair (Linear layers at indices 0, 2, 4, ...)."""
    shapes = {}
    for i, (n_in, n_out) in enumerate(pairwise(sizes)):
        shapes[f"{prefix}.{2 * i}.weight"] = (n_out, n_in)
        shapes[f"{prefix}.{2 * i}.bias"] = (n_out,)
    return shapes


def _conv(prefix: str, n_out: int, n_in: int, kernel: int) -> dict[str, tuple[int, ...]]:
    return {f"{prefix}.weight": (n_out, n_in, kernel), f"{prefix}.bias": (n_out,)}


def _body_shapes(prefix: str, kind: str, sizes: dict[str, Any],
                 window: int) -> tuple[dict[str, tuple[int, ...]], int]:
    """Shapes of an estimator body and its number of output features."""
    c = len(CHANNELS)
    if kind == "gru":
        h = sizes["hidden"]
        return {f"{prefix}.gru.weight_ih_l0": (3 * h, c), f"{prefix}.gru.weight_hh_l0": (3 * h, h),
                f"{prefix}.gru.bias_ih_l0": (3 * h,), f"{prefix}.gru.bias_hh_l0": (3 * h,)}, h
    if kind == "fcnn":
        hidden = list(sizes["hidden"])
        return _linear_stack(f"{prefix}.layers", [window * c, *hidden]), hidden[-1]
    if kind == "cnn":
        channels = [c, *sizes["channels"]]
        shapes = {}
        for i, (n_in, n_out) in enumerate(pairwise(channels)):
            shapes |= _conv(f"{prefix}.layers.{2 * i}", n_out, n_in, sizes["kernel"])
        return shapes, channels[-1]
    if kind == "tcn":
        width, kernel = sizes["channels"], sizes["kernel"]
        shapes, n_in = {}, c
        for b in range(len(sizes["dilations"])):
            block = f"{prefix}.blocks.{b}"
            shapes |= _conv(f"{block}.conv1", width, n_in, kernel)
            shapes |= _conv(f"{block}.conv2", width, width, kernel)
            if n_in != width:
                shapes |= _conv(f"{block}.skip", width, n_in, 1)
            n_in = width
        return shapes, width
    raise WeightsError(f"unknown estimator kind {kind!r}")


def expected_shapes(architecture: dict[str, Any], window: int) -> dict[str, tuple[int, ...]]:
    """Tensor name -> shape that `architecture` implies (torch `state_dict` names)."""
    kind, method = architecture["estimator"], architecture["method"]
    if method == "b2":
        fusion = architecture["fusion"]
        shapes, features = _body_shapes("body", kind, architecture["estimator_sizes"], window)
        return (shapes | _linear_stack("q_branch", [2, fusion["q_hidden"]])
                | _linear_stack("head", [features + fusion["q_hidden"], fusion["head_hidden"], 1]))
    shapes, features = _body_shapes("estimator.body", kind, architecture["estimator_sizes"],
                                    window)
    shapes |= {"estimator.head.weight": (1, features), "estimator.head.bias": (1,)}
    if method == "b1":
        return shapes
    if method == "gmf":
        hidden = list(architecture["gmf_hidden"])
        return (shapes | _linear_stack("generator.layers", [3, *hidden, 1])
                | _linear_stack("decoder.layers", [3, *hidden, 1]))
    if method == "gmf_invertible":
        flow = architecture["flow"]
        return shapes | _linear_stack("flow.conditioner", [2, *flow["conditioner_hidden"],
                                                           3 * flow["layers"] + 2])
    raise WeightsError(f"unknown method {method!r}")


def tensors_sha256(tensors: dict[str, np.ndarray]) -> str:
    """SHA-256 over every tensor's name, dtype, shape and little-endian bytes, in name order."""
    digest = hashlib.sha256()
    for name in sorted(tensors):
        array = np.ascontiguousarray(tensors[name])
        digest.update(json.dumps([name, array.dtype.str, list(array.shape)]).encode())
        digest.update(array.astype(array.dtype.newbyteorder("<"), copy=False).tobytes())
    return digest.hexdigest()


def _header_sha256(header: dict[str, Any]) -> str:
    rest = {k: v for k, v in header.items() if k != "header_sha256"}
    return hashlib.sha256(json.dumps(rest, sort_keys=True).encode()).hexdigest()


def save_weights(path: str | Path, tensors: dict[str, np.ndarray], architecture: dict[str, Any],
                 rate_hz: float, window: int, x_mean: np.ndarray, x_sd: np.ndarray,
                 q_mean: np.ndarray, q_sd: np.ndarray, body_range: BodyRange,
                 train_config: dict[str, Any], code_version: str) -> None:
    """Writes a weights file (tensors cast to float32) atomically; `load_weights` reads it
    back."""
    tensors = {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in tensors.items()}
    header = {
        "format_version": FORMAT_VERSION,
        "architecture": architecture,
        "rate_hz": float(rate_hz),
        "window": int(window),
        "channels": list(CHANNELS),
        "input_norm": {"mean": np.asarray(x_mean, float).tolist(),
                       "sd": np.asarray(x_sd, float).tolist()},
        "q_norm": {"mean": np.asarray(q_mean, float).tolist(),
                   "sd": np.asarray(q_sd, float).tolist()},
        "body_range": {"mass_kg": list(body_range.mass_kg),
                       "height_m": list(body_range.height_m)},
        "train_config": train_config,
        "code_version": code_version,
        "tensors_sha256": tensors_sha256(tensors),
    }
    header["header_sha256"] = _header_sha256(header)
    write_bytes_atomic(path, save(tensors, metadata={HEADER_KEY: json.dumps(header)}))


def _read(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    try:
        with safe_open(str(path), framework="numpy") as f:
            metadata = f.metadata() or {}
            tensors = {name: f.get_tensor(name) for name in f.keys()}
    except (SafetensorError, OSError) as e:
        raise WeightsError(f"{path}: not a readable safetensors file ({e})") from e
    if HEADER_KEY not in metadata:
        raise WeightsError(f"{path}: no '{HEADER_KEY}' header in the safetensors metadata")
    try:
        header = json.loads(metadata[HEADER_KEY])
    except json.JSONDecodeError as e:
        raise WeightsError(f"{path}: header is not valid JSON ({e})") from e
    if not isinstance(header, dict):
        raise WeightsError(f"{path}: header is not a JSON object")
    return header, tensors


def _check_channels(path: Path, channels: Any) -> None:
    """WeightsError unless the header's `channels` equal `CHANNELS`, naming any channel that
    goes by its name from before the rename (`RENAMED_CHANNELS`)."""
    if tuple(channels) == CHANNELS:
        return
    old = [name for name in channels if isinstance(name, str) and name in RENAMED_CHANNELS]
    if old:
        raise WeightsError(f"{path}: channel(s) {', '.join(old)} now named "
                           f"{', '.join(RENAMED_CHANNELS[name] for name in old)}: the file "
                           "predates the rename; export it again")
    raise WeightsError(f"{path}: channels {channels} differ from {list(CHANNELS)}")


def _vector(path: Path, field: str, value: Any, n: int, positive: bool = False) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.shape != (n,) or not np.all(np.isfinite(array)) or (positive and np.any(array <= 0)):
        raise WeightsError(f"{path}: {field} = {value!r} must be {n} finite"
                           f"{' positive' if positive else ''} numbers")
    return array


def _range(path: Path, field: str, value: Any) -> tuple[float, float]:
    low, high = _vector(path, f"body_range.{field}", value, 2)
    if not 0 < low <= high:
        raise WeightsError(f"{path}: body_range.{field} = {value!r} must be 0 < min <= max")
    return float(low), float(high)


def load_weights(path: str | Path, expected_rate_hz: float | None = None) -> Weights:
    """Reads and validates a weights file.

    Args:
        path: the .safetensors file.
        expected_rate_hz: the control rate, Hz; refused unless equal to the training rate.

    Raises:
        WeightsError: unreadable file, other format version, missing field, channel order, bad
            normalisation, tensor names or shapes not those of the architecture, hash mismatch
            (tampered file) or rate mismatch.
    """
    path = Path(path)
    header, tensors = _read(path)
    if header.get("format_version") != FORMAT_VERSION:
        raise WeightsError(f"{path}: format version {header.get('format_version')!r}; this code "
                           f"reads version {FORMAT_VERSION}")
    missing = [k for k in REQUIRED_FIELDS if k not in header]
    if missing:
        raise WeightsError(f"{path}: header lacks field(s) {', '.join(missing)}")
    if header["header_sha256"] != _header_sha256(header):
        raise WeightsError(f"{path}: header hash mismatch: the header was changed after export")
    _check_channels(path, header["channels"])
    try:
        shapes = expected_shapes(header["architecture"], int(header["window"]))
    except (KeyError, TypeError) as e:
        raise WeightsError(f"{path}: architecture lacks or misstates a size ({e!r})") from e
    if set(shapes) != set(tensors):
        raise WeightsError(f"{path}: tensors do not match the architecture: missing "
                           f"{sorted(set(shapes) - set(tensors))}, unexpected "
                           f"{sorted(set(tensors) - set(shapes))}")
    for name, shape in shapes.items():
        if tensors[name].shape != shape or tensors[name].dtype != np.float32:
            raise WeightsError(f"{path}: tensor {name} is {tensors[name].dtype} "
                               f"{tensors[name].shape}; the architecture needs float32 {shape}")
    if header["tensors_sha256"] != tensors_sha256(tensors):
        raise WeightsError(f"{path}: tensor hash mismatch: the tensors were changed after export")
    n = len(CHANNELS)
    weights = Weights(
        estimator=header["architecture"]["estimator"],
        method=header["architecture"]["method"],
        architecture=header["architecture"],
        rate_hz=float(header["rate_hz"]),
        window=int(header["window"]),
        x_mean=_vector(path, "input_norm.mean", header["input_norm"].get("mean"), n),
        x_sd=_vector(path, "input_norm.sd", header["input_norm"].get("sd"), n, positive=True),
        q_mean=_vector(path, "q_norm.mean", header["q_norm"].get("mean"), 2),
        q_sd=_vector(path, "q_norm.sd", header["q_norm"].get("sd"), 2, positive=True),
        body_range=BodyRange(mass_kg=_range(path, "mass_kg", header["body_range"].get("mass_kg")),
                             height_m=_range(path, "height_m",
                                             header["body_range"].get("height_m"))),
        train_config=header["train_config"],
        code_version=str(header["code_version"]),
        tensors=tensors,
    )
    if expected_rate_hz is not None:
        check_rate(weights, expected_rate_hz)
    return weights


def check_rate(weights: Weights, rate_hz: float) -> None:
    """WeightsError unless `rate_hz` (the control rate, Hz) equals the training rate."""
    if not math.isclose(weights.rate_hz, rate_hz, rel_tol=1e-9):
        raise WeightsError(f"weights trained at {weights.rate_hz} Hz, used at {rate_hz} Hz; the "
                           f"estimator only works at its training rate")


def check_body_parameters(weights: Weights, mass_kg: float, height_m: float) -> None:
    """Warns (`BodyParameterWarning`) when mass or height lies outside the trained range; raises
    ValueError when it lies more than `FAR_OUTSIDE_FRACTION` of the range's width beyond it."""
    for name, value, (low, high), unit in (
            ("mass", mass_kg, weights.body_range.mass_kg, "kg"),
            ("height", height_m, weights.body_range.height_m, "m")):
        if low <= value <= high:
            continue
        beyond = low - value if value < low else value - high  # NaN fails `low <= value` above
        if not beyond <= FAR_OUTSIDE_FRACTION * (high - low):
            raise ValueError(f"{name} {value} {unit} is far outside the trained range "
                             f"[{low}, {high}] {unit} (more than {FAR_OUTSIDE_FRACTION:.0%} of "
                             f"its width beyond it); the estimate would be an extrapolation")
        warnings.warn(f"{name} {value} {unit} is outside the trained range [{low}, {high}] {unit}",
                      BodyParameterWarning, stacklevel=2)
