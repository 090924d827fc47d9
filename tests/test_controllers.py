"""Tests of the controllers package: mid level, safety layer, walking gate, each controller."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.signal import lfilter

from controllers.dof import DelayedOutputFeedback
from controllers.gmf import GMFController
from controllers.midlevel import AssistanceParams, DelayLine, MidLevel
from controllers.oracle import OracleController
from controllers.phase import AdaptiveOscillator, GaitPhaseController
from controllers.safety import SafetyLayer, WalkingDetector, angles_valid
from controllers.zero import ZeroController
from exosim import reference
from exosim.control import Controller, EncoderSample, make_controller
from exosim.exo import ExoSpec
from exosim.subject import DEFAULT_SUBJECT, Subject

DT_S = 0.01
EPS_NM = 1e-9


def walking_angles(time_s: float | np.ndarray, frequency_hz: float = 1.0) -> np.ndarray:
    """Hip angles (left, right), rad: 20° + 20° sin(2π f t), the right leg half a cycle later."""
    swing = np.radians(20.0) * np.sin(2 * np.pi * frequency_hz * np.asarray(time_s))
    return np.stack([np.radians(20.0) + swing, np.radians(20.0) - swing], axis=-1)


def reference_hip_signal(time_s: np.ndarray, frequency_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Reference-gait hip angles (T, 2), rad, and the left gait phase (T,), cycles."""
    coefficients = reference.joint_coefficients(0.409)["hip_flexion"]
    phase = (time_s * frequency_hz) % 1.0
    angles = np.column_stack([reference.fourier_series(coefficients, phase),
                              reference.fourier_series(coefficients, (phase + 0.5) % 1.0)])
    return angles, phase


def walking_stream(n: int, moment: np.ndarray | None = None) -> list[EncoderSample]:
    return [EncoderSample(i * DT_S, walking_angles(i * DT_S), moment) for i in range(n)]


def run(controller: Controller, samples: list[EncoderSample],
        subject: Subject = DEFAULT_SUBJECT) -> np.ndarray:
    controller.reset(subject, DT_S)
    return np.array([controller.step(s) for s in samples])


# --- mid level ---------------------------------------------------------------------------------

def test_midlevel_equals_lfilter_of_the_delayed_scaled_input() -> None:
    params = AssistanceParams(gain_k=0.15, delay_s=0.3, cutoff_hz=6.0)
    mid = MidLevel(params, DT_S)
    moment = np.random.default_rng(0).normal(scale=40.0, size=(400, 2))
    streamed = np.array([mid.step(*m.tolist()) for m in moment])
    ticks = 30
    delayed = np.vstack([np.zeros((ticks, 2)), moment[:-ticks]])
    expected = lfilter(mid._lowpass.b, mid._lowpass.a, params.gain_k * delayed, axis=0)
    np.testing.assert_array_equal(streamed, expected)


@pytest.mark.parametrize("delay_s", [0.0, 0.01, 0.3, 0.155])
def test_midlevel_delay_is_exact_in_ticks(delay_s: float) -> None:
    mid = MidLevel(AssistanceParams(delay_s=delay_s), DT_S)
    impulse = np.zeros((80, 2))
    impulse[5, 0] = 1.0
    out = np.array([mid.step(*m.tolist()) for m in impulse])
    ticks = round(delay_s / DT_S)
    assert np.flatnonzero(out[:, 0])[0] == 5 + ticks
    assert not out[:, 1].any()


def test_midlevel_dc_gain_is_k_and_reset_forgets() -> None:
    mid = MidLevel(AssistanceParams(gain_k=-0.4, delay_s=0.05), DT_S)
    for _ in range(300):
        tau = mid.step(50.0, -20.0)
    np.testing.assert_allclose(tau, [-20.0, 8.0], rtol=1e-9)
    mid.reset()
    np.testing.assert_array_equal(mid.step(50.0, -20.0), [0.0, 0.0])


def test_delay_line_returns_zeros_before_history() -> None:
    line = DelayLine(3)
    out = [line.step(x, -x) for x in (1.0, 2.0, 3.0, 4.0, 5.0)]
    assert out == [(0.0, 0.0)] * 3 + [(1.0, -1.0), (2.0, -2.0)]
    assert DelayLine(0).step(1.0, 2.0) == (1.0, 2.0)


@pytest.mark.parametrize(("field", "value", "match"), [
    ("gain_k", 1.5, r"gain_k = 1.5 must lie in \[-1.0, 1.0\]"),
    ("gain_k", math.nan, "gain_k"),
    ("delay_s", -0.1, r"delay_s = -0.1 s must lie in \[0.0, 1.0\] s"),
    ("delay_s", 2.0, "delay_s"),
    ("cutoff_hz", 0.0, r"cutoff_hz = 0.0 Hz must lie in \(0, Nyquist\)"),
])
def test_assistance_params_validate(field: str, value: float, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        AssistanceParams(**{field: value})


def test_cutoff_above_nyquist_is_refused_when_used() -> None:
    with pytest.raises(ValueError, match=r"cutoff_hz = 60.0 Hz must lie in \(0, 50.0\) Hz"):
        MidLevel(AssistanceParams(cutoff_hz=60.0), DT_S)


# --- safety layer ------------------------------------------------------------------------------

def safe(safety: SafetyLayer, command: np.ndarray, sample: EncoderSample) -> np.ndarray:
    """The safety layer's output for a command and an encoder sample, as a controller feeds it."""
    angles = sample.hip_angle_rad.tolist()
    return np.array(safety.step(*command.tolist(), sample.time_s, angles_valid(*angles)))


def test_watchdog_holds_then_ramps_to_zero_and_recovers() -> None:
    safety = SafetyLayer(peak_torque_nm=20.0, rate_limit_nm_per_s=300.0, dt_s=DT_S)
    command = np.array([12.0, -6.0])
    time = 0.0
    for _ in range(20):
        time += DT_S
        out = safe(safety, command, EncoderSample(time, walking_angles(time)))
    np.testing.assert_array_equal(out, command)
    frozen = EncoderSample(time, walking_angles(time))  # time does not advance
    outs = np.array([safe(safety, command, frozen) for _ in range(40)])
    np.testing.assert_array_equal(outs[:5], np.repeat(command[None], 5, axis=0))  # grace 0.05 s
    ramp = outs[5:]
    assert np.all(np.diff(np.abs(ramp), axis=0) <= 0)
    np.testing.assert_allclose(ramp[24], [0.0, 0.0], atol=1e-9)  # 0.25 s ramp
    np.testing.assert_allclose(ramp[0], command * (1 - DT_S / 0.25))
    assert safety.tripped
    recovered = []
    for _ in range(10):
        time += DT_S
        recovered.append(safe(safety, command, EncoderSample(time, walking_angles(time))))
    assert not safety.tripped
    np.testing.assert_allclose(recovered[0], [3.0, -3.0])  # back within the rate limit
    np.testing.assert_array_equal(recovered[-1], command)


@pytest.mark.parametrize("bad_angle", [[math.nan, 0.1], [0.1, math.inf], [0.1, 2.5], [-1.0, 0.0]])
def test_watchdog_trips_on_invalid_angles(bad_angle: list[float]) -> None:
    safety = SafetyLayer(20.0, 300.0, DT_S)
    time = 0.0
    for _ in range(20):
        time += DT_S
        safe(safety, np.array([5.0, 5.0]), EncoderSample(time, np.array([0.2, 0.1])))
    for _ in range(40):
        time += DT_S
        out = safe(safety, np.array([5.0, 5.0]), EncoderSample(time, np.array(bad_angle)))
    assert safety.tripped
    np.testing.assert_array_equal(out, [0.0, 0.0])


def test_non_finite_command_holds_the_last_safe_value() -> None:
    safety = SafetyLayer(20.0, 300.0, DT_S)
    for i in range(10):
        out = safe(safety, np.array([4.0, -2.0]), EncoderSample(i * DT_S, np.array([0.2, 0.1])))
    out = safe(safety, np.array([math.nan, 1e300]), EncoderSample(0.1, np.array([0.2, 0.1])))
    np.testing.assert_array_equal(out, [4.0, 1.0])  # held; clipped and rate limited (-2 + 3)


# --- walking detector ---------------------------------------------------------------------------

def difference(angle_rad: np.ndarray) -> float:
    """(left − right) hip angle, rad: the walking detector's input."""
    return float(angle_rad[0] - angle_rad[1])


def test_walking_detector_standing_with_noise_and_walking_on_a_hip_curve() -> None:
    rng = np.random.default_rng(0)
    standing = WalkingDetector(DT_S)
    noise = np.radians(1.0) * rng.standard_normal((1000, 2))
    assert not any(standing.step(difference(np.radians(5.0) + n)) for n in noise)
    walking = WalkingDetector(DT_S)
    decisions = [walking.step(difference(walking_angles(i * DT_S))) for i in range(1000)]
    assert all(decisions[30:])
    stopped = [walking.step(difference(np.radians([20.0, 20.0]) + n)) for n in noise[:200]]
    assert stopped[50] and not stopped[-1]  # standing again after at most one window


# --- controllers -------------------------------------------------------------------------------

CONTROLLERS = {
    "zero": ZeroController,
    "oracle": OracleController,
    "dof": DelayedOutputFeedback,
    "phase": GaitPhaseController,
}


@pytest.mark.parametrize("name", CONTROLLERS)
def test_registry_builds_working_controllers(name: str) -> None:
    controller = make_controller(name)
    assert isinstance(controller, CONTROLLERS[name]) and isinstance(controller, Controller)
    out = run(controller, walking_stream(300, np.array([0.5, -0.5])))
    assert out.shape == (300, 2) and np.isfinite(out).all()
    assert (name == "zero") == (not out.any())


def test_flat_keyword_params_reach_the_mid_level() -> None:
    controller = make_controller("oracle", gain_k=0.2, delay_s=0.0)
    assert controller.params == AssistanceParams(gain_k=0.2, delay_s=0.0)
    base = AssistanceParams(cutoff_hz=4.0)
    assert OracleController(params=base, gain_k=0.1).params == AssistanceParams(0.1, 0.3, 4.0)
    with pytest.raises(ValueError, match="gain_k"):
        make_controller("oracle", gain_k=3.0)


def test_oracle_settles_to_k_moment_mass() -> None:
    moment = np.array([0.8, -0.3])
    out = run(OracleController(delay_s=0.0), walking_stream(400, moment))
    np.testing.assert_allclose(out[-1], 0.15 * moment * DEFAULT_SUBJECT.mass_kg, rtol=1e-9)


def test_oracle_without_truth_raises() -> None:
    controller = OracleController()
    controller.reset(DEFAULT_SUBJECT, DT_S)
    with pytest.raises(ValueError, match="hip_moment_true_nm_per_kg"):
        controller.step(EncoderSample(0.0, np.zeros(2)))


def test_controllers_are_off_while_standing() -> None:
    samples = [EncoderSample(i * DT_S, np.radians([10.0, 12.0]), np.array([1.0, 1.0]))
               for i in range(300)]
    for name in CONTROLLERS:
        assert not run(make_controller(name), samples).any(), name


def test_dof_sign_assists_the_swinging_leg() -> None:
    time = np.arange(600) * DT_S
    angles = walking_angles(time)
    samples = [EncoderSample(t, a) for t, a in zip(time, angles, strict=True)]
    undelayed = run(DelayedOutputFeedback(kappa_nm=5.0, delay_s=0.0), samples)
    steady = slice(100, None)
    # The leg behind (left more extended than right) gets flexion torque, the other extension.
    behind = angles[steady, 0] < angles[steady, 1] - 0.1
    assert np.all(undelayed[steady][behind, 0] > 0) and np.all(undelayed[steady][behind, 1] < 0)
    # A quarter-stride delay puts the torque in phase with hip velocity: positive power.
    quarter = run(DelayedOutputFeedback(kappa_nm=5.0, delay_s=0.25), samples)
    velocity = np.gradient(angles, DT_S, axis=0)
    power = np.mean(quarter[steady] * velocity[steady], axis=0)
    assert np.all(power > 0.5 * 5.0 * np.radians(20) * 2 * np.pi / 2)


@pytest.mark.parametrize("frequency_hz", [0.6, 0.8, 1.0, 1.2])
def test_adaptive_oscillator_locks_within_two_percent_in_ten_seconds(frequency_hz: float) -> None:
    time = np.arange(0.0, 10.0, DT_S)
    angles, _ = reference_hip_signal(time, frequency_hz)
    oscillator = AdaptiveOscillator(DT_S, frequency_hz=0.9)
    for left, right in angles:
        oscillator.step(left - right)
    assert abs(oscillator.frequency_hz / frequency_hz - 1) < 0.02


def test_phase_controller_tracks_gait_phase_and_times_the_profile() -> None:
    time = np.arange(0.0, 15.0, DT_S)
    angles, phase = reference_hip_signal(time, 1.1)
    controller = GaitPhaseController()
    controller.reset(DEFAULT_SUBJECT, DT_S)
    estimates, torques = [], []
    for t, a in zip(time, angles, strict=True):
        torques.append(controller.step(EncoderSample(t, a)))
        estimates.append(controller.gait_phase()[0])
    steady = time > 10.0
    error = (np.array(estimates)[steady] - phase[steady] + 0.5) % 1.0 - 0.5
    assert np.abs(error).max() < 0.03
    left = np.array(torques)[steady, 0]
    assert abs(phase[steady][np.argmin(left)] - 0.10) < 0.03  # extension peak, early stance
    assert left.min() == pytest.approx(-8.0, abs=0.1) and left.max() == pytest.approx(4.0, abs=0.1)
    np.testing.assert_allclose(controller.profile(np.array([0.1, 0.6])), [-8.0, 4.0], atol=1e-3)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_same_inputs_give_identical_outputs_after_reset(name: str) -> None:
    rng = np.random.default_rng(1)
    samples = [EncoderSample(s.time_s, s.hip_angle_rad + 0.01 * rng.standard_normal(2),
                             rng.normal(size=2)) for s in walking_stream(500)]
    samples[200] = EncoderSample(samples[199].time_s, np.array([math.nan, 0.1]),
                                 np.array([math.nan, 0.0]))
    controller = make_controller(name)
    first = run(controller, samples)
    second = run(controller, samples)
    np.testing.assert_array_equal(first, second)
    np.testing.assert_array_equal(first, run(make_controller(name), samples))


# --- safety of every controller under any encoder stream ---------------------------------------

KINDS = ("walk", "nan", "inf", "huge", "frozen", "back", "dropped", "random", "time_nan")
SPECIAL = np.array([math.nan, math.inf, -math.inf, 1e300, -1e300, 0.0, -0.8, 1.8])


def garbage(rng: np.random.Generator, size: int) -> np.ndarray:
    """Values in [-3, 3] with, at random, NaN, ±inf, ±1e300 or range edges among them."""
    values = rng.uniform(-3.0, 3.0, size)
    special = rng.random(size) < 0.3
    values[special] = rng.choice(SPECIAL, special.sum())
    return values


@st.composite
def encoder_streams(draw: st.DrawFn) -> list[EncoderSample]:
    """Walking, then runs of random, NaN, inf, huge, frozen, backward, dropped or walking samples
    (runs long enough to trip the watchdog and to recover). Hypothesis picks the structure, a
    seeded generator the values."""
    kinds = ["walk"] * draw(st.integers(0, 80))
    for kind, length in draw(st.lists(st.tuples(st.sampled_from(KINDS), st.integers(1, 20)),
                                      min_size=1, max_size=5)):
        kinds += [kind] * length
    amplitude = draw(st.floats(0.0, 5.0))  # true moment amplitude when walking, Nm/kg
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = len(kinds)
    kind = np.array(kinds)
    time = np.arange(n) * DT_S
    angle = walking_angles(time)  # (n, 2)
    moment = np.where((kind == "walk")[:, None],
                      amplitude * np.sin(2 * np.pi * time)[:, None] * [1.0, -1.0],
                      garbage(rng, 2 * n).reshape(n, 2))
    angle[np.isin(kind, ("nan", "time_nan"))] = math.nan
    angle[kind == "inf"] = (math.inf, -math.inf)
    angle[kind == "huge"] = (1e300, -1e300)
    dropped = np.flatnonzero(kind == "dropped")
    angle[dropped, rng.integers(0, 2, len(dropped))] = math.nan
    angle[kind == "random"] = garbage(rng, 2 * int(np.sum(kind == "random"))).reshape(-1, 2)
    stamps = time.tolist()
    back = rng.uniform(0.0, 10.0, n).tolist()
    for i in range(1, n):
        if kinds[i] == "frozen":
            stamps[i] = stamps[i - 1]
        elif kinds[i] == "back":
            stamps[i] = stamps[i - 1] - back[i]
    for i in np.flatnonzero(kind == "time_nan"):
        stamps[i] = math.nan
    return [EncoderSample(t, a, m) for t, a, m in zip(stamps, angle, moment, strict=True)]


def build(name: str, data: st.DataObject) -> Controller:
    exo = ExoSpec(peak_torque_nm=data.draw(st.floats(0.5, 60.0), label="peak"),
                  torque_rate_limit_nm_per_s=data.draw(st.floats(5.0, 3000.0), label="rate"))
    if name == "oracle":
        return OracleController(exo=exo, gain_k=data.draw(st.floats(-1.0, 1.0)),
                                delay_s=data.draw(st.sampled_from([0.0, 0.02, 0.3])))
    if name == "dof":
        return DelayedOutputFeedback(kappa_nm=data.draw(st.floats(0.0, 200.0)),
                                     delay_s=data.draw(st.sampled_from([0.0, 0.03, 0.25])),
                                     exo=exo)
    if name == "phase":
        return GaitPhaseController(extension_nm=data.draw(st.floats(0.0, 200.0)),
                                   flexion_nm=data.draw(st.floats(0.0, 200.0)), exo=exo)
    if name == "gmf":  # the shipped weights
        return GMFController(exo=exo, gain_k=data.draw(st.floats(-1.0, 1.0)),
                             delay_s=data.draw(st.sampled_from([0.0, 0.02, 0.3])))
    return ZeroController()


@pytest.mark.parametrize("name", [*CONTROLLERS, "gmf"])
@settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_commands_are_finite_bounded_and_rate_limited(name: str, data: st.DataObject) -> None:
    """5 controllers × the hypothesis profile's examples: 12 500 cases in a full run
    (tests/conftest.py), 500 in a plain `pytest`."""
    controller = build(name, data)
    samples = data.draw(encoder_streams(), label="stream")
    heaviest = 80.0 if name == "gmf" else 120.0  # GMF refuses bodies far outside its training
    subject = Subject(height_m=1.75, mass_kg=data.draw(st.floats(50.0, heaviest)))
    controller.reset(subject, DT_S)
    exo = getattr(controller, "exo", ExoSpec())
    max_step = exo.torque_rate_limit_nm_per_s * DT_S
    out = np.array([controller.step(sample) for sample in samples])
    assert out.shape == (len(samples), 2) and np.isfinite(out).all()
    assert np.all(np.abs(out) <= exo.peak_torque_nm)
    assert np.all(np.abs(np.diff(out, axis=0, prepend=0.0)) <= max_step + EPS_NM)


def test_shipped_gmf_streaming_estimate_equals_the_windowed_model() -> None:
    """The default (streaming, O(1)) GMF controller against its exact mode, which equals the
    windowed model of training by construction (test_weights), over 12 s of 14-bit encoder
    readings of the reference walk at 1.25 m/s: within 1e-4 Nm/kg at every tick (2.4e-5 for the
    weights shipped on 2026-12-13: how much the GRU remembers from before the window)."""
    time_s = np.arange(1200) * DT_S
    angles, _ = reference_hip_signal(time_s, 0.95)
    readings = np.round(angles / (2 * np.pi / 2**14)) * (2 * np.pi / 2**14)
    estimates = []
    for mode in ("streaming", "exact"):
        controller = GMFController(mode=mode)
        controller.reset(DEFAULT_SUBJECT, DT_S)
        trace = []
        for t, angle in zip(time_s, readings, strict=True):
            controller.step(EncoderSample(float(t), angle))
            trace.append(controller.last_estimate_nm_per_kg)
        estimates.append(np.array(trace))
    streaming, exact = estimates
    assert np.isfinite(exact[5:]).all() and np.ptp(exact[200:], axis=0).min() > 0.3  # it walks
    np.testing.assert_allclose(streaming[5:], exact[5:], rtol=0, atol=1e-4)
