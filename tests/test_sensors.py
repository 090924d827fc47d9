"""Tests of exosim.sensors: encoder model (quantisation, noise, delay, dropout) and derivatives."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from exosim.exo import ExoSpec
from exosim.sensors import _BLOCK_READINGS, Differentiator, Encoder, LowPass, differentiate, encode

RATE_HZ = 100.0
DT_S = 1 / RATE_HZ


def hip_curve(n: int, frequency_hz: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Times (n,), s, and a walking-like (left, right) hip angle (n, 2), rad."""
    time = np.arange(n) * DT_S
    swing = 0.35 * np.sin(2 * np.pi * frequency_hz * time)
    return time, np.column_stack([0.1 + swing, 0.1 - swing])


def read_all(encoder: Encoder, time: np.ndarray, angle: np.ndarray) -> np.ndarray:
    return np.array([encoder.read(float(t), a) for t, a in zip(time, angle, strict=True)])


def test_quantisation_error_is_at_most_half_a_count() -> None:
    spec = ExoSpec(encoder_bits=10)
    time, angle = hip_curve(500)
    reading = encode(time, angle, spec, np.random.default_rng(0))
    error = np.abs(reading - angle)
    assert error.max() <= spec.encoder_resolution_rad / 2 + 1e-12
    assert error.max() > spec.encoder_resolution_rad / 4  # really quantised
    counts = reading / spec.encoder_resolution_rad
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)


def test_delay_is_exact_and_starts_from_the_oldest_value() -> None:
    spec = ExoSpec(encoder_delay_s=0.03, encoder_bits=24)
    time, angle = hip_curve(300)
    reading = encode(time, angle, spec, np.random.default_rng(0))
    undelayed = encode(time, angle, ExoSpec(encoder_bits=24), np.random.default_rng(0))
    np.testing.assert_array_equal(reading[3:], undelayed[:-3])
    np.testing.assert_array_equal(reading[:3], np.repeat(undelayed[:1], 3, axis=0))


@pytest.mark.parametrize("dropout", [0.0, 0.2])
def test_encode_equals_read_sample_by_sample(dropout: float) -> None:
    spec = ExoSpec(encoder_bits=12, encoder_noise_rad=2e-3, encoder_delay_s=0.025)
    time, angle = hip_curve(400)
    time[100:103] = time[99]  # repeated time stamps are allowed
    streamed = read_all(Encoder(spec, np.random.default_rng(7), dropout), time, angle)
    offline = encode(time, angle, spec, np.random.default_rng(7), dropout)
    np.testing.assert_array_equal(streamed, offline)


def test_read_equals_encode_across_the_encoders_noise_blocks() -> None:
    """`Encoder` draws its normals a block of readings ahead; the stream stays `encode`'s."""
    spec = ExoSpec(encoder_noise_rad=1e-3, encoder_delay_s=0.02)
    time, angle = hip_curve(2 * _BLOCK_READINGS + 37)
    streamed = read_all(Encoder(spec, np.random.default_rng(11), 0.1), time, angle)
    offline = encode(time, angle, spec, np.random.default_rng(11), 0.1)
    np.testing.assert_array_equal(streamed, offline)
    assert np.isnan(offline[_BLOCK_READINGS:]).any() and np.isfinite(offline[-1]).any()


def test_noise_has_the_given_standard_deviation() -> None:
    spec = ExoSpec(encoder_bits=24, encoder_noise_rad=0.01)
    time, angle = hip_curve(20_000)
    error = encode(time, angle, spec, np.random.default_rng(1)) - angle
    assert abs(error.std() / 0.01 - 1) < 0.02
    assert abs(error.mean()) < 5e-4


def test_dropout_gives_nan_at_the_expected_rate() -> None:
    time, angle = hip_curve(20_000)
    reading = encode(time, angle, ExoSpec(), np.random.default_rng(3), dropout=0.1)
    rate = np.isnan(reading).mean()
    assert abs(rate - 0.1) < 4 * np.sqrt(0.1 * 0.9 / reading.size)
    assert not np.isnan(encode(time, angle, ExoSpec(), np.random.default_rng(3))).any()
    assert np.isnan(encode(time, angle, ExoSpec(), np.random.default_rng(3), dropout=1.0)).all()


def test_bad_arguments_raise() -> None:
    encoder = Encoder(ExoSpec(), np.random.default_rng(0))
    encoder.read(1.0, np.zeros(2))
    with pytest.raises(ValueError, match="went back"):
        encoder.read(0.5, np.zeros(2))
    with pytest.raises(ValueError, match="dropout"):
        Encoder(ExoSpec(), np.random.default_rng(0), dropout=1.5)
    with pytest.raises(ValueError, match="non-decreasing"):
        encode(np.array([0.0, 1.0, 0.5]), np.zeros((3, 2)), ExoSpec(), np.random.default_rng(0))
    with pytest.raises(ValueError, match="Nyquist"):
        LowPass(60.0, RATE_HZ)


def test_lowpass_equals_lfilter() -> None:
    x = np.random.default_rng(0).normal(size=(500, 2))
    lowpass = LowPass(6.0, RATE_HZ)
    streamed = np.array([lowpass.step(*row.tolist()) for row in x])
    np.testing.assert_array_equal(streamed, lfilter(lowpass.b, lowpass.a, x, axis=0))


def test_differentiator_equals_differentiate_with_dropouts() -> None:
    spec = ExoSpec(encoder_noise_rad=1e-3)
    time, angle = hip_curve(600)
    reading = encode(time, angle, spec, np.random.default_rng(5), dropout=0.05)
    reading[:7, 1] = np.nan  # the right encoder starts late
    reading[50, 0] = np.inf
    held, velocity, acceleration = differentiate(reading, RATE_HZ)
    differentiator = Differentiator(RATE_HZ)
    streamed = np.array([differentiator.step(*row.tolist()) for row in reading])  # (T, 6)
    np.testing.assert_array_equal(streamed[:, 2:4], velocity)
    np.testing.assert_array_equal(streamed[:, 4:6], acceleration)
    np.testing.assert_array_equal(differentiator.angle, held[-1])
    assert np.isnan(velocity[:7, 1]).all() and np.isfinite(velocity[7:]).all()
    assert np.isfinite(held[7:]).all() and held[50, 0] == held[49, 0]


def test_derivatives_of_a_sine_have_the_right_amplitude_and_a_small_lag() -> None:
    frequency_hz = 1.0
    time, angle = hip_curve(1000, frequency_hz)
    _, velocity, acceleration = differentiate(angle, RATE_HZ)
    omega = 2 * np.pi * frequency_hz
    steady = slice(200, None)
    true_velocity = 0.35 * omega * np.cos(omega * time)
    assert abs(np.abs(velocity[steady, 0]).max() / (0.35 * omega) - 1) < 0.02
    assert abs(np.abs(acceleration[steady, 0]).max() / (0.35 * omega**2) - 1) < 0.03
    lag = np.argmax([np.dot(velocity[steady, 0], np.roll(true_velocity, k)[steady])
                     for k in range(10)])
    assert 1 <= lag <= 4  # 22 ms Butterworth delay + half a tick of backward difference
