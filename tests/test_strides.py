"""Stride cutting and time normalisation (exosim.strides)."""

import itertools

import numpy as np
import pytest

from exosim.strides import mean_sd, normalise, stride_windows, true_runs


def _mask(n: int, strikes: list[int]) -> np.ndarray:
    mask = np.zeros(n, bool)
    mask[strikes] = True
    return mask


@pytest.mark.parametrize("seed", range(5))
def test_true_runs_are_the_groups_of_true(seed):
    mask = np.random.default_rng(seed).random(60) < 0.6  # runs touching both ends included
    expected, i = [], 0
    for value, group in itertools.groupby(mask.tolist()):
        n = len(list(group))
        if value:
            expected.append((i, i + n))
        i += n
    start, stop = true_runs(mask)
    assert list(zip(start.tolist(), stop.tolist(), strict=True)) == expected
    assert [len(r) for r in true_runs(np.zeros(4, bool))] == [0, 0]


def test_partial_strides_at_the_ends_are_dropped():
    strides = stride_windows(_mask(200, [10, 90, 170]))
    assert strides == [slice(10, 91), slice(90, 171)]
    assert stride_windows(_mask(50, [20])) == []
    with pytest.raises(ValueError, match="must be"):
        stride_windows(np.zeros((10, 2), bool))


def test_a_periodic_signal_normalises_to_its_cycle_shape():
    period = 80  # samples per stride, not a divisor of 100: points fall between samples
    t = np.arange(7 * period + 33)
    signal = np.stack([np.sin(2 * np.pi * t / period), np.cos(4 * np.pi * t / period)], 1)
    strides = stride_windows(_mask(len(t), list(range(13, len(t), period))))
    out = normalise(signal[:, :, None] * [1.0, 2.0, 3.0], strides)  # (T, 2, 3)
    assert out.shape == (len(strides), 101, 2, 3) and len(strides) == 7  # head and tail dropped
    cycle = np.linspace(0.0, 1.0, 101)
    expected = np.stack([np.sin(2 * np.pi * (cycle + 13 / period)),
                         np.cos(4 * np.pi * (cycle + 13 / period))], 1)
    # linear interpolation error <= (2 pi f dt)^2 / 8 = 0.025 for the second harmonic
    np.testing.assert_allclose(out[..., 0], np.broadcast_to(expected, out.shape[:3]), atol=0.03)
    np.testing.assert_allclose(out[..., 2], 3 * out[..., 0])
    mean, sd = mean_sd(out)
    assert mean.shape == sd.shape == (101, 2, 3)
    np.testing.assert_allclose(sd, 0.0, atol=1e-12)  # identical strides


def test_ramps_of_unequal_strides_normalise_exactly():
    strikes = [0, 50, 130, 200]
    values = np.interp(np.arange(201), strikes, [0.0, 1.0, 2.0, 3.0])  # stride k: k -> k + 1
    out = normalise(values, stride_windows(_mask(201, strikes)), points=11)
    expected = np.arange(3)[:, None] + np.linspace(0.0, 1.0, 11)
    np.testing.assert_allclose(out, expected, atol=1e-12)


def test_sd_is_over_strides_and_nan_for_one():
    mean, sd = mean_sd(np.array([[1.0, 2.0], [3.0, 6.0]]))
    np.testing.assert_allclose(mean, [2.0, 4.0])
    np.testing.assert_allclose(sd, [np.sqrt(2.0), np.sqrt(8.0)])
    assert np.isnan(mean_sd(np.ones((1, 5)))[1]).all()
    with pytest.raises(ValueError, match="no complete stride"):
        mean_sd(np.empty((0, 101)))


def test_bad_strides_are_refused():
    with pytest.raises(ValueError, match="must span"):
        normalise(np.arange(10.0), [slice(5, 20)])
    with pytest.raises(ValueError, match="must span"):
        normalise(np.arange(10.0), [slice(4, 5)])
    with pytest.raises(ValueError, match="points"):
        normalise(np.arange(10.0), [slice(0, 5)], points=1)
