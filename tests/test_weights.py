"""The weights file (export, load, refusals), numpy inference and the GMF controller."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.numpy import load_file, save_file
from test_training import RATE_HZ, WINDOW, one_torch_thread, synthetic_recordings  # noqa: F401

from controllers.gmf import GMFController
from controllers.gru_numpy import Decoder, GRUEstimator, streaming_deviation
from controllers.weights import (
    CHANNELS,
    HEADER_KEY,
    MIRROR,
    RENAMED_CHANNELS,
    BodyParameterWarning,
    WeightsError,
    _header_sha256,
    check_body_parameters,
    load_weights,
)
from exosim.control import Controller, EncoderSample
from exosim.subject import Subject
from training.export import export, load_model
from training.models import ESTIMATORS, METHODS
from training.train import TrainConfig, TrainResult, train
from training.windows import build_windows, split_time_blocks


@pytest.fixture(scope="module")
def split():
    return split_time_blocks(synthetic_recordings(n_subjects=3, seconds=20.0, seed=5),
                             block_s=5.0, window=WINDOW)


def _train(split, estimator: str = "gru", method: str = "gmf") -> TrainResult:
    config = TrainConfig(estimator=estimator, method=method, epochs=1, batch_size=64,
                         max_windows=64, max_val_windows=64, patience=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # one short epoch: G may look collapsed
        return train(config, *split)


@pytest.fixture(scope="module")
def gru_files(split, tmp_path_factory) -> dict[str, Path]:
    """Exported GRU models of the methods numpy inference covers."""
    folder = tmp_path_factory.mktemp("weights")
    files = {}
    for method in ("b1", "gmf", "gmf_invertible"):
        files[method] = folder / f"gru_{method}.safetensors"
        export(_train(split, "gru", method), files[method])
    return files


def _rewrite(source: Path, target: Path, edit_header=None, edit_tensors=None) -> Path:
    """Copy of a weights file with its header and/or tensors changed."""
    tensors = load_file(str(source))
    with open(source, "rb") as f:
        size = int.from_bytes(f.read(8), "little")
        header = json.loads(json.loads(f.read(size))["__metadata__"][HEADER_KEY])
    if edit_header:
        edit_header(header)
    if edit_tensors:
        edit_tensors(tensors)
    save_file(tensors, str(target), metadata={HEADER_KEY: json.dumps(header)})
    return target


# ---- export and load -------------------------------------------------------------------------

@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_export_load_reproduces_torch(estimator: str, method: str, split, tmp_path) -> None:
    result = _train(split, estimator, method)
    path = tmp_path / "w.safetensors"
    export(result, path)
    weights = load_weights(path, expected_rate_hz=RATE_HZ)
    assert (weights.estimator, weights.method, weights.window) == (estimator, method, WINDOW)
    assert weights.train_config["method"] == method and weights.code_version
    x, q, _ = split[1].batch(np.arange(64))
    with torch.no_grad():
        expected = result.model()(torch.from_numpy(x), torch.from_numpy(q))
        loaded = load_model(path)(torch.from_numpy(x), torch.from_numpy(q))
    assert (loaded - expected).abs().max() < 1e-6


@pytest.mark.parametrize("method", ["b1", "gmf", "gmf_invertible"])
def test_numpy_windowed_equals_torch(method: str, gru_files, split) -> None:
    weights = load_weights(gru_files[method])
    x, q, _ = split[1].batch(np.arange(0, len(split[1]), 7))
    model = load_model(gru_files[method])
    with torch.no_grad():
        expected = model(torch.from_numpy(x), torch.from_numpy(q)).double().numpy()
    estimate = GRUEstimator(weights).windowed(x)
    got = Decoder(weights).decode(estimate, q)
    assert np.abs(got - expected).max() < 1e-5


# ---- refusals --------------------------------------------------------------------------------

def test_tampered_tensor_bytes_refused(gru_files, tmp_path) -> None:
    data = bytearray(gru_files["gmf"].read_bytes())
    data[-3] ^= 0x01  # a bit of the last tensor's data
    tampered = tmp_path / "tampered.safetensors"
    tampered.write_bytes(bytes(data))
    with pytest.raises(WeightsError, match="tensor hash mismatch"):
        load_weights(tampered)


def test_changed_header_refused(gru_files, tmp_path) -> None:
    def shift_mean(header):
        header["input_norm"]["mean"][0] += 0.1

    path = _rewrite(gru_files["gmf"], tmp_path / "h.safetensors", edit_header=shift_mean)
    with pytest.raises(WeightsError, match="header hash mismatch"):
        load_weights(path)


def test_mismatched_rate_refused(gru_files) -> None:
    with pytest.raises(WeightsError, match=r"trained at 100\.0 Hz, used at 200"):
        load_weights(gru_files["gmf"], expected_rate_hz=200.0)


@pytest.mark.parametrize("field", ["rate_hz", "body_range", "tensors_sha256", "code_version"])
def test_missing_header_field_refused(field: str, gru_files, tmp_path) -> None:
    path = _rewrite(gru_files["gmf"], tmp_path / "m.safetensors",
                    edit_header=lambda header: header.pop(field))
    with pytest.raises(WeightsError, match=f"lacks field.*{field}"):
        load_weights(path)


def test_other_format_version_refused(gru_files, tmp_path) -> None:
    path = _rewrite(gru_files["gmf"], tmp_path / "v.safetensors",
                    edit_header=lambda header: header.update(format_version=2))
    with pytest.raises(WeightsError, match="format version 2"):
        load_weights(path)


def test_channels_from_before_the_rename_refused_by_name(gru_files, tmp_path) -> None:
    """A file written when the channels were `_rad_per_s` (its header hash intact) is refused
    with the old and the new names; other channel lists with both lists."""
    old_names = {new: old for old, new in RENAMED_CHANNELS.items()}
    assert len(old_names) == 4 and all("_rad_s" in name for name in old_names)

    def channels(names):
        def edit(header):
            header["channels"] = names
            header["header_sha256"] = _header_sha256(header)
        return edit

    path = _rewrite(gru_files["gmf"], tmp_path / "old.safetensors",
                    edit_header=channels([old_names.get(c, c) for c in CHANNELS]))
    with pytest.raises(WeightsError, match=r"hip_velocity_l_rad_per_s, .*now named "
                                           r"hip_velocity_l_rad_s, .*predates the rename"):
        load_weights(path)
    path = _rewrite(gru_files["gmf"], tmp_path / "swapped.safetensors",
                    edit_header=channels(list(CHANNELS[::-1])))
    with pytest.raises(WeightsError, match=r"channels \[.*\] differ from \["):
        load_weights(path)


def test_shapes_not_matching_architecture_refused(gru_files, tmp_path) -> None:
    def drop_row(tensors):
        tensors["estimator.head.weight"] = tensors["estimator.head.weight"][:, :8].copy()

    path = _rewrite(gru_files["gmf"], tmp_path / "s.safetensors", edit_tensors=drop_row)
    with pytest.raises(WeightsError, match=r"estimator\.head\.weight"):
        load_weights(path)
    path = _rewrite(gru_files["gmf"], tmp_path / "t.safetensors",
                    edit_tensors=lambda tensors: tensors.pop("decoder.layers.0.bias"))
    with pytest.raises(WeightsError, match=r"missing.*decoder\.layers\.0\.bias"):
        load_weights(path)


def test_not_a_weights_file_refused(tmp_path) -> None:
    path = tmp_path / "junk.safetensors"
    path.write_bytes(b"not a safetensors file")
    with pytest.raises(WeightsError, match="not a readable safetensors"):
        load_weights(path)


def test_body_parameters(gru_files) -> None:
    weights = load_weights(gru_files["gmf"])
    (m_low, m_high), (h_low, h_high) = weights.body_range.mass_kg, weights.body_range.height_m
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_body_parameters(weights, (m_low + m_high) / 2, (h_low + h_high) / 2)
    with pytest.warns(BodyParameterWarning, match="mass"):
        check_body_parameters(weights, m_high + 0.1 * (m_high - m_low), h_high)
    with pytest.raises(ValueError, match=r"height .* far outside"):
        check_body_parameters(weights, m_low, h_low - 0.3 * (h_high - h_low))
    with pytest.raises(ValueError):
        check_body_parameters(weights, math.nan, h_low)


# ---- streaming versus windowed ---------------------------------------------------------------

def test_exact_mode_is_windowed_and_streaming_is_the_whole_history(gru_files) -> None:
    """The documented relation (controllers.gru_numpy): "exact" at tick t is the GRU over the
    last `window` samples from h = 0 (the windowed model); "streaming" is the GRU over every
    sample since reset; the two agree for the first `window` ticks."""
    weights = load_weights(gru_files["gmf"])
    kinematics = synthetic_recordings(n_subjects=1, seconds=2.5, seed=9)[0].kinematics
    exact, streaming = GRUEstimator(weights, "exact"), GRUEstimator(weights, "streaming")
    out = np.array([[exact.tick(k), streaming.tick(k)] for k in kinematics])  # (T, mode, leg)
    t = np.arange(WINDOW - 1, len(kinematics))
    last_window = kinematics[t[:, None] + np.arange(1 - WINDOW, 1)]  # (n, window, 6)
    for leg, channels in ((0, slice(None)), (1, MIRROR)):
        np.testing.assert_allclose(out[t, 0, leg], exact.windowed(last_window[..., channels]),
                                   rtol=0, atol=1e-12)
        history = [exact.windowed(kinematics[None, :i + 1, channels])[0] for i in t[::50]]
        np.testing.assert_allclose(out[t[::50], 1, leg], history, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out[:WINDOW, 0], out[:WINDOW, 1], rtol=0, atol=1e-12)
    assert streaming_deviation(weights, kinematics) == np.abs(out[:, 0] - out[:, 1]).max()
    assert streaming_deviation(weights, kinematics[:WINDOW]) < 1e-12
    exact.reset()
    np.testing.assert_array_equal(exact.tick(kinematics[0]), out[0, 0])


# ---- controller ------------------------------------------------------------------------------

def test_gmf_controller(gru_files) -> None:
    controller = GMFController(gru_files["gmf"], gain_k=0.2)
    assert isinstance(controller, Controller) and controller.params.gain_k == 0.2
    recording = synthetic_recordings(n_subjects=1, seconds=3.0, seed=4)[0]
    low, high = controller.weights.body_range.height_m
    height = (low + high) / 2
    mass = float(np.mean(controller.weights.body_range.mass_kg))
    subject = Subject(height_m=height, mass_kg=mass)
    with pytest.raises(ValueError, match=r"trained at 100\.0 Hz"):
        controller.reset(subject, 1 / 200)
    with pytest.raises(ValueError, match="far outside"):
        controller.reset(Subject(height_m=height, mass_kg=mass * 1.8), 1 / RATE_HZ)
    controller.reset(subject, 1 / RATE_HZ)
    stepped = GMFController(gru_files["gmf"])
    stepped.reset(subject, 1 / RATE_HZ)
    angles = recording.kinematics[:, :2].astype(np.float64)
    samples = [EncoderSample(time_s=i / RATE_HZ, hip_angle_rad=a) for i, a in enumerate(angles)]
    estimates = np.array([controller.estimate(sample) for sample in samples])  # (T, 2)
    torques = np.array([stepped.step(sample) for sample in samples])  # (T, 2)
    assert np.all(np.isfinite(estimates)) and np.all(np.isfinite(torques))
    # the controller's differentiation and estimator give the training pipeline's windowed model
    windows = build_windows([recording], WINDOW)
    x, _, _ = windows.batch(np.arange(len(windows)))
    weights = controller.weights
    expected = Decoder(weights).decode(GRUEstimator(weights).windowed(x), [mass, height])
    got = estimates[WINDOW - 1:].T.ravel()  # left then right, as build_windows orders them
    np.testing.assert_allclose(got, expected, atol=1e-5)
    controller.reset(subject, 1 / RATE_HZ)
    nan_sample = EncoderSample(time_s=0.0, hip_angle_rad=np.array([np.nan, 0.1]))
    assert np.all(np.isnan(controller.estimate(nan_sample)))
