"""Windows, split, networks, losses and the training loop, on a small synthetic gait dataset."""

from __future__ import annotations

import inspect
import warnings

import numpy as np
import pytest
import torch

from controllers.weights import MIRROR
from exosim import reference
from exosim.sensors import differentiate
from training import models
from training.models import (
    ESTIMATORS,
    METHODS,
    ConditionalMonotoneFlow,
    Estimator,
    GMFModel,
    build_model,
)
from training.train import (
    TrainConfig,
    check_collapse,
    grouped_rmse,
    predict,
    rmse,
    train,
    train_estimator_on_frozen_gmf,
)
from training.windows import (
    LEFT,
    RIGHT,
    Recording,
    build_windows,
    leave_subjects_out_folds,
    norm_stats,
    split_time_blocks,
)

RATE_HZ = 100.0
WINDOW = 100


def synthetic_recordings(n_subjects: int = 4, seconds: float = 30.0, seed: int = 0,
                         rate_hz: float = RATE_HZ) -> list[Recording]:
    """Gait-like recordings: reference hip angles (exosim.reference) at each subject's stride
    frequency, differentiated as the controller does (exosim.sensors.differentiate); moment =
    Winter's natural-cadence hip moment scaled by (height / 1.7 m)^1.5 and a per-subject style
    factor, plus noise. Right leg half a cycle later."""
    rng = np.random.default_rng(seed)
    band = next(b for b in reference.normative_bands("hip_flexion_moment", "winter_adults")
                if b.speed_label == "natural")
    n = round(seconds * rate_hz)
    t = np.arange(n) / rate_hz
    recordings = []
    for i in range(n_subjects):
        height = rng.uniform(1.6, 1.85)
        mass = 22.0 * height**2 * rng.uniform(0.85, 1.15)
        speed = rng.uniform(0.8, 1.5)
        leg = reference.LEG_LENGTH_OVER_HEIGHT * height
        phase = reference.stride_frequency_hz(speed, leg) * t + rng.uniform()
        v_star = reference.dimensionless_speed(speed, leg)
        angle = np.column_stack([reference.joint_angles(v_star, (phase + s) % 1.0)["hip_flexion"]
                                 for s in (0.0, 0.5)])  # (T, 2)
        scale = (height / 1.7) ** 1.5 * rng.uniform(0.9, 1.1)
        moment = np.column_stack([scale * np.interp((phase + s) % 1.0, band.pct / 100, band.mean,
                                                    period=1.0) for s in (0.0, 0.5)])
        moment += 0.02 * rng.standard_normal(moment.shape)
        held, velocity, acceleration = differentiate(angle, rate_hz)
        kinematics = np.column_stack([held, velocity, acceleration]).astype(np.float32)
        recordings.append(Recording(f"s{i:02d}", mass, height, np.full(n, speed), kinematics,
                                    moment.astype(np.float32), rate_hz))
    return recordings


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    """One torch thread: on the 2-core test machines two threads ran up to 10x slower."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def recordings() -> list[Recording]:
    return synthetic_recordings()


@pytest.fixture(scope="module")
def split(recordings: list[Recording]):
    return split_time_blocks(recordings, val_fraction=0.2, block_s=5.0, window=WINDOW)


def _norm(recordings: list[Recording]):
    return norm_stats(build_windows(recordings, WINDOW, stride=10))


# ---- windows ---------------------------------------------------------------------------------

def test_batch_shapes_and_mirroring(recordings: list[Recording]) -> None:
    windows = build_windows(recordings, WINDOW, stride=7)
    n_ends = sum(len(range(WINDOW - 1, len(r.kinematics), 7)) for r in recordings)
    assert len(windows) == 2 * n_ends
    left = np.flatnonzero(windows.leg == LEFT)[:5]
    right = np.flatnonzero(windows.leg == RIGHT)[:5]
    xl, ql, ml = windows.batch(left)
    xr, qr, mr = windows.batch(right)
    np.testing.assert_array_equal(qr, ql)
    assert xl.shape == (5, WINDOW, 6) and ql.shape == (5, 2) and ml.shape == (5,)
    np.testing.assert_array_equal(windows.end[left], windows.end[right])
    np.testing.assert_array_equal(xr, xl[..., MIRROR])
    first = recordings[0]
    np.testing.assert_array_equal(xl[0], first.kinematics[:WINDOW])
    assert ml[0] == first.moment_nm_per_kg[WINDOW - 1, 0]
    assert mr[0] == first.moment_nm_per_kg[WINDOW - 1, 1]
    np.testing.assert_allclose(ql[0], [first.mass_kg, first.height_m], rtol=1e-6)


def test_windows_stay_inside_their_recording(recordings: list[Recording]) -> None:
    windows = build_windows(recordings, WINDOW)
    starts = np.cumsum([0] + [len(r.kinematics) for r in recordings])[windows.recording]
    assert np.all(windows.end - WINDOW + 1 >= starts)


def test_time_block_split_leaks_no_sample(recordings: list[Recording], split) -> None:
    train_w, val_w = split

    def covered(w) -> set[int]:
        return set((w.end[:, None] + np.arange(1 - WINDOW, 1)).ravel().tolist())

    assert not covered(train_w) & covered(val_w)
    share = len(val_w) / (len(train_w) + len(val_w))
    assert 0.1 < share < 0.25  # 20 % of the samples; windows at block edges are dropped
    assert set(val_w.recording.tolist()) == set(range(len(recordings)))


def test_leave_subjects_out_folds() -> None:
    ids = [f"s{i}" for i in range(10)] * 3
    folds = leave_subjects_out_folds(ids, k=3, seed=1)
    held = [s for _, out in folds for s in out]
    assert sorted(held) == sorted(set(ids))
    for train_ids, out in folds:
        assert not set(train_ids) & set(out) and len(train_ids) + len(out) == 10
    assert folds == leave_subjects_out_folds(ids, k=3, seed=1)
    with pytest.raises(ValueError):
        leave_subjects_out_folds(ids, k=11, seed=0)


# ---- networks --------------------------------------------------------------------------------

@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_output_shapes(estimator: str, method: str, recordings: list[Recording]) -> None:
    model = build_model(estimator, method, WINDOW, _norm(recordings))
    x, q = torch.randn(5, WINDOW, 6), torch.tensor([[70.0, 1.7]] * 5)
    assert model(x, q).shape == (5,)
    loss, prediction, parts = model.losses(x, q, torch.randn(5), 1.0, 0.05)
    assert loss.shape == () and prediction.shape == (5,)
    assert all(torch.isfinite(term) for term in parts.values())


def test_parameter_table_matches_the_code(recordings: list[Recording]) -> None:
    norm = _norm(recordings)

    def count(module: torch.nn.Module) -> int:
        return sum(p.numel() for p in module.parameters())

    rows = [cells for cells in (line.split("|")[1:-1] for line in models.__doc__.splitlines())
            if len(cells) == 1 + len(METHODS) and cells[0].strip() in ESTIMATORS]
    assert len(rows) == len(ESTIMATORS)
    for kind, *counts in rows:
        kind = kind.strip()
        expected = [count(build_model(kind, m, WINDOW, norm)) for m in METHODS]
        assert [int(c) for c in counts] == expected, kind
    gmf = build_model("gru", "gmf", WINDOW, norm)
    assert count(gmf.estimator) == 3 * (6 * 16 + 16 * 16 + 2 * 16) + 17
    assert count(gmf.generator) == count(gmf.decoder) == 3 * 32 + 32 + 4 * (32 * 32 + 32) + 33
    flow = build_model("gru", "gmf_invertible", WINDOW, norm).flow
    assert count(flow) < count(gmf.generator) + count(gmf.decoder)


def test_gmf_losses_and_gradient_flow(recordings: list[Recording]) -> None:
    model = build_model("gru", "gmf", WINDOW, _norm(recordings))
    windows = build_windows(recordings, WINDOW, stride=50)
    x, q, m = (torch.from_numpy(a) for a in windows.batch(np.arange(32)))
    loss, _, parts = model.losses(x, q, m, 1.0, 0.05)
    torch.testing.assert_close(loss, parts["l1"] + 0.05 * parts["l2"])

    def grads(w1: float, w2: float) -> dict[str, bool]:
        model.zero_grad()
        model.losses(x, q, m, w1, w2)[0].backward()
        return {name: any(p.grad is not None and p.grad.abs().sum() > 0 for p in
                          getattr(model, name).parameters())
                for name in ("estimator", "generator", "decoder")}

    assert grads(1.0, 0.0) == {"estimator": True, "generator": True, "decoder": False}
    assert grads(0.0, 1.0) == {"estimator": False, "generator": True, "decoder": True}


def test_estimator_never_sees_q_and_decoder_does(recordings: list[Recording]) -> None:
    assert list(inspect.signature(Estimator.forward).parameters) == ["self", "x"]
    model = build_model("gru", "gmf", WINDOW, _norm(recordings))
    x = torch.randn(4, WINDOW, 6)
    q1, q2 = torch.tensor([[60.0, 1.6]] * 4), torch.tensor([[90.0, 1.85]] * 4)
    gmf = model.estimator(model.norm.x(x))
    assert not torch.equal(model.decode(gmf, q1), model.decode(gmf, q2))
    assert not torch.equal(model(x, q1), model(x, q2))
    b1 = build_model("gru", "b1", WINDOW, _norm(recordings))
    assert torch.equal(b1(x, q1), b1(x, q2))


def test_invertible_gmf_decodes_exactly() -> None:
    torch.manual_seed(3)
    flow = ConditionalMonotoneFlow()
    q = torch.randn(10_000, 2) * 2  # normalised body parameters, up to ~7 SD from the mean
    m = torch.randn(10_000) * 1.5  # Nm/kg
    for std in (0.1, 1.0):  # a trained-like map; one saturating every bound
        torch.nn.init.normal_(flow.conditioner[-1].weight, std=std)
        torch.nn.init.normal_(flow.conditioner[-1].bias, std=std)
        with torch.no_grad():
            gmf = flow.generate(m.double(), q)
            assert (flow.decode(gmf, q) - m.double()).abs().max() < 1e-12
            assert not torch.allclose(gmf.float(), m, atol=1e-2)  # a real transform
            assert torch.all(flow.generate(m.double() + 1e-3, q) > gmf)  # increasing in M
    torch.nn.init.normal_(flow.conditioner[-1].weight, std=0.1)
    with torch.no_grad():
        gmf = flow.generate(m, q)  # float32 throughout, as in training
        assert gmf.dtype == torch.float32
        assert (flow.decode(gmf, q) - m).abs().max() < 1e-6
        torch.testing.assert_close(flow.generate(m, torch.zeros_like(q)), m)  # pinned: mean body


def test_collapsed_generator_is_detected(recordings: list[Recording], split) -> None:
    torch.manual_seed(0)
    model = build_model("gru", "gmf", WINDOW, _norm(recordings))
    # torch's default initialisation gives a near-constant G that D cannot read back yet
    assert check_collapse(model, split[1]).collapsed
    _, q, m = (torch.from_numpy(a) for a in split[0].batch(np.arange(0, len(split[0]), 12)))
    maps = [*model.generator.parameters(), *model.decoder.parameters()]
    optimiser = torch.optim.Adam(maps, lr=3e-3)
    for _ in range(300):  # fit G and D on L2 alone: a decodable feature
        optimiser.zero_grad()
        torch.nn.functional.mse_loss(model.decode(model.generate(q, m), q), m).backward()
        optimiser.step()
    check = check_collapse(model, split[1])
    assert not check.collapsed and check.decoded_r2 > 0.9
    with torch.no_grad():
        model.generator.layers[-1].weight.zero_()  # constant GMF whatever M
    check = check_collapse(model, split[1])
    assert check.collapsed and check.sd_ratio == 0.0


# ---- training --------------------------------------------------------------------------------

def test_smoke_train_reduces_loss(split) -> None:
    train_w, val_w = split
    config = TrainConfig(method="gmf", epochs=3, batch_size=128, max_windows=2048,
                         max_val_windows=1024, patience=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # 48 steps: G may not be decodable yet
        result = train(config, train_w, val_w)
    assert len(result.history) == 3
    assert result.history[-1].train_loss < result.history[0].train_loss
    assert result.collapse is not None
    assert result.windows_per_s > 0 and result.best_epoch == int(np.argmin(
        [h.val_rmse_nm_per_kg for h in result.history]))
    np.testing.assert_array_equal(result.norm.x_mean, norm_stats(train_w).x_mean)
    model = result.model()
    prediction = predict(model, val_w.subset(np.arange(500)))
    target = val_w.targets[:500]
    assert prediction.shape == (500,)
    assert rmse(prediction, target) == pytest.approx(rmse(prediction.astype(float), target))
    per_subject = grouped_rmse(prediction, target, val_w.subjects[:500])
    assert set(per_subject) <= set(val_w.subject_ids)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        again = train(config, train_w, val_w)  # seeded: reproducible
    assert again.history == result.history

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        frozen = train_estimator_on_frozen_gmf(
            TrainConfig(estimator="cnn", method="gmf", epochs=1, max_windows=512, patience=0),
            result, train_w, val_w)
    assert frozen.frozen_gmf and frozen.config.w2 == 0.0
    for name, value in frozen.state.items():
        if not name.startswith("estimator."):
            torch.testing.assert_close(value, result.state[name], rtol=0, atol=0)


@pytest.mark.parametrize("method", ["b1", "b2", "gmf_invertible"])
def test_other_methods_train(method: str, split) -> None:
    config = TrainConfig(method=method, epochs=2, max_windows=1024, max_val_windows=512,
                         patience=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no collapse warning
        result = train(config, *split)
    assert result.history[-1].train_loss < result.history[0].train_loss
    assert (result.collapse is None) == (method in ("b1", "b2"))


def test_train_config_validates() -> None:
    with pytest.raises(ValueError):
        TrainConfig(method="gmf2")
    with pytest.raises(ValueError):
        TrainConfig(device="tpu")
    with pytest.raises(ValueError):
        TrainConfig(max_windows=0)


def test_gmf_model_is_deployed_through_the_decoder(recordings: list[Recording]) -> None:
    model = build_model("gru", "gmf", WINDOW, _norm(recordings))
    assert isinstance(model, GMFModel)
    x, q = torch.randn(3, WINDOW, 6), torch.tensor([[70.0, 1.7]] * 3)
    torch.testing.assert_close(model(x, q), model.decode(model.estimator(model.norm.x(x)), q))
