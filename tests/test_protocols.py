"""Treadmill speed schedules: study speeds, steady holds, analytic derivatives and travel."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import cumulative_trapezoid

from exosim.protocols import (
    PROTOCOLS,
    SPEED_RANGE_M_S,
    STUDY_SPEEDS_M_S,
    SpeedProfile,
    constant,
    make_protocol,
    start_stop,
    study,
)

PROFILES = {
    "study": study(),
    "start-stop": start_stop(),
    "constant": constant(1.3, 12.0),
    "short-ramps": study(hold_s=4.0, ramp_s=0.5),
}


def _interior_grid(profile: SpeedProfile, h: float, n: int = 20001) -> np.ndarray:
    """Times in [h, duration - h], kept clear (> 2h) of every ramp start and end."""
    t = np.linspace(h, profile.duration_s - h, n)
    edges = np.concatenate((profile.knots_s[1:], profile.knots_s[1:] + profile.ramp_s))
    return t[np.min(np.abs(t[:, None] - edges[None, :]), axis=1, initial=np.inf) > 2 * h]


def test_study_speeds_are_0_50_to_1_85_in_0_05_steps_each_once():
    assert len(STUDY_SPEEDS_M_S) == 28
    centi = np.round(np.array(STUDY_SPEEDS_M_S) * 100.0)
    np.testing.assert_allclose(np.array(STUDY_SPEEDS_M_S) * 100.0, centi, atol=1e-9)
    assert sorted(centi.astype(int).tolist()) == list(range(50, 186, 5))


def test_study_order_is_camargo_trials_each_plus_0_05():
    assert STUDY_SPEEDS_M_S[:4] == (0.50, 1.20, 1.55, 0.85)
    assert STUDY_SPEEDS_M_S[4:8] == (0.55, 1.25, 1.60, 0.90)
    assert STUDY_SPEEDS_M_S[-4:] == (0.80, 1.50, 1.85, 1.15)


def test_study_holds_and_duration_as_documented():
    profile = study()
    holds = profile.holds()
    assert [speed for _, _, speed in holds] == list(STUDY_SPEEDS_M_S)
    np.testing.assert_allclose([end - start for start, end, _ in holds], 30.0, atol=1e-9)
    assert profile.duration_s == pytest.approx(28 * 30.0 + 27 * 3.0)  # ramps added: 921 s
    assert holds[0][0] == 0.0 and holds[-1][1] == profile.duration_s
    gaps = [b[0] - a[1] for a, b in itertools.pairwise(holds)]
    np.testing.assert_allclose(gaps, 3.0, atol=1e-9)


@pytest.mark.parametrize("name", list(PROFILES))
def test_steady_windows_hold_exactly_their_speed(name):
    profile = PROFILES[name]
    for start, end, speed in profile.holds():
        t = np.linspace(start, end, 101)
        assert np.all(profile.speed(t) == speed)
        assert np.all(profile.acceleration(t) == 0.0)
        assert np.all(profile.jerk(t) == 0.0)


@pytest.mark.parametrize("name", list(PROFILES))
def test_acceleration_and_jerk_match_central_differences(name):
    profile, h = PROFILES[name], 1e-4
    t = _interior_grid(profile, h)
    fd_acc = (profile.speed(t + h) - profile.speed(t - h)) / (2 * h)
    fd_jerk = (profile.acceleration(t + h) - profile.acceleration(t - h)) / (2 * h)
    # truncation error h²/6 · max|third derivative| is below 1e-6 here; round-off ~ 1e-12 / h
    np.testing.assert_allclose(profile.acceleration(t), fd_acc, atol=1e-6)
    np.testing.assert_allclose(profile.jerk(t), fd_jerk, atol=1e-5)


@pytest.mark.parametrize("name", list(PROFILES))
def test_distance_matches_trapezoid_integration(name):
    profile = PROFILES[name]
    t = np.linspace(0.0, profile.duration_s, int(profile.duration_s * 1000) + 1)
    numeric = cumulative_trapezoid(profile.speed(t), t, initial=0.0)
    np.testing.assert_allclose(profile.distance(t), numeric, rtol=0, atol=1e-6)


def test_total_travel_by_hand():
    # the quintic is symmetric about its midpoint, so a ramp travels (v_a + v_b) / 2 · ramp_s
    assert start_stop().distance(26.0) == pytest.approx(1.25 * (10.0 + 3.0), abs=1e-12)
    speeds = np.array(STUDY_SPEEDS_M_S)
    by_hand = 30.0 * speeds.sum() + 3.0 * ((speeds[:-1] + speeds[1:]) / 2).sum()
    assert study().distance(study().duration_s) == pytest.approx(by_hand, abs=1e-9)
    assert constant(1.3, 12.0).distance(np.array([0.0, 12.0])).tolist() == [0.0, 1.3 * 12.0]


@pytest.mark.parametrize("name", ["study", "start-stop", "short-ramps"])
def test_speed_and_acceleration_are_continuous_at_ramp_edges(name):
    profile, eps = PROFILES[name], 1e-9
    edges = np.concatenate((profile.knots_s[1:], profile.knots_s[1:] + profile.ramp_s))
    # jerk's slope jumps at an edge by |Δv|·60/ramp³ (≤ 340 m/s⁴ here), so it moves ≤ 3.4e-7
    for quantity, atol in ((profile.speed, 1e-12), (profile.acceleration, 1e-12),
                           (profile.jerk, 1e-6)):
        np.testing.assert_allclose(quantity(edges - eps), quantity(edges + eps), atol=atol)
    np.testing.assert_allclose(profile.acceleration(edges), 0.0, atol=1e-15)
    np.testing.assert_allclose(profile.jerk(edges), 0.0, atol=1e-15)


def test_start_stop_shape():
    profile = start_stop()
    assert profile.duration_s == pytest.approx(5.0 + 3.0 + 10.0 + 3.0 + 5.0)
    ends = np.array([0.0, profile.duration_s])
    assert profile.speed(ends).tolist() == [0.0, 0.0]
    assert profile.acceleration(ends).tolist() == [0.0, 0.0]
    assert profile.holds() == [(0.0, 5.0, 0.0), (8.0, 18.0, 1.25), (21.0, 26.0, 0.0)]


def test_peak_acceleration_is_1_875_dv_over_ramp_at_ramp_middle():
    profile = start_stop(speed_m_s=1.0, ramp_s=2.0)
    assert profile.acceleration(5.0 + 1.0) == pytest.approx(1.875 * 1.0 / 2.0, rel=1e-12)
    assert profile.acceleration(17.0 + 1.0) == pytest.approx(-1.875 * 1.0 / 2.0, rel=1e-12)
    assert profile.speed(6.0) == pytest.approx(0.5, rel=1e-12)


def test_any_time_shape_is_kept_and_matches_scalars():
    profile = study()
    t = np.array([[0.0, 31.2, 32.9], [400.5, 700.0, profile.duration_s]])
    for quantity in (profile.speed, profile.acceleration, profile.jerk, profile.distance):
        values = quantity(t)
        assert values.shape == t.shape
        np.testing.assert_array_equal(values, [[quantity(x) for x in row] for row in t])


def test_make_protocol_builds_each_name():
    assert set(PROTOCOLS) == {"constant", "study", "start-stop", "short"}
    assert make_protocol("constant", speed_m_s=0.9, duration_s=7.0).holds() == [(0.0, 7.0, 0.9)]
    assert make_protocol("start-stop", speed_m_s=1.0, duration_s=4.0).holds()[1] == (
        8.0, 12.0, 1.0)
    assert make_protocol("study").holds() == study().holds()
    assert make_protocol("short").holds() == [(0.0, 10.0, 0.8), (11.0, 21.0, 1.2),
                                              (22.0, 32.0, 1.6)]


def test_profile_arrays_are_read_only():
    profile = study()
    with pytest.raises(ValueError, match="read-only"):
        profile.speeds_m_s[0] = 1.0


NAN = math.nan
BAD_CALLS = [
    (lambda: constant(2.0, 10.0), r"speed_m_s = 2\.0 m/s is outside the allowed range \[0\.5"),
    (lambda: constant(0.0, 10.0), r"speed_m_s = 0\.0 m/s is outside the allowed range"),
    (lambda: constant(NAN, 10.0), r"speed_m_s = nan m/s is outside the allowed range"),
    (lambda: constant(1.0, 0.0), r"duration_s = 0\.0 s must be positive"),
    (lambda: constant(1.0, -3.0), r"duration_s = -3\.0 s must be positive"),
    (lambda: constant(1.0, NAN), r"duration_s = nan s must be positive"),
    (lambda: study(hold_s=0.0), r"hold_s = 0\.0 s must be positive"),
    (lambda: study(hold_s=-30.0), r"hold_s = -30\.0 s must be positive"),
    (lambda: study(ramp_s=0.0), r"ramp_s = 0\.0 s must be positive"),
    (lambda: study(ramp_s=NAN), r"ramp_s = nan s must be positive"),
    (lambda: study(hold_s=2.0, ramp_s=3.0), r"ramp_s = 3\.0 s is longer than the shortest hold"),
    (lambda: start_stop(stand_s=1.0), r"ramp_s = 3\.0 s is longer than the shortest hold, 1\.0"),
    (lambda: start_stop(speed_m_s=0.0), r"speed_m_s = 0\.0 m/s is outside the allowed range"),
    (lambda: start_stop(speed_m_s=2.5), r"speed_m_s = 2\.5 m/s is outside the allowed range"),
    (lambda: start_stop(hold_s=-1.0), r"hold_s = -1\.0 s must be positive"),
    (lambda: start_stop(stand_s=NAN), r"stand_s = nan s must be positive"),
    (lambda: make_protocol("walk"),
     r"unknown protocol 'walk'; allowed: \('constant', 'study', 'start-stop', 'short'\)"),
    (lambda: make_protocol("study", duration_s=60.0), r"duration_s = 60\.0 cannot be set"),
    (lambda: study().speed(-0.1), r"time -0\.1 s is outside \[0, 921\.0\] s"),
    (lambda: study().distance(np.array([1.0, 922.0])), r"time 922\.0 s is outside"),
    (lambda: study().acceleration(NAN), r"time nan s is outside"),
    (lambda: SpeedProfile([1.0], [1.0], 1.0, 5.0, "x"), r"knots_s\[0\] = 1\.0 s must be 0"),
    (lambda: SpeedProfile([0.0, 5.0, 5.0], [1.0] * 3, 1.0, 9.0, "x"),
     r"strictly increasing .* segment 1 runs from 5\.0 s to 5\.0 s"),
    (lambda: SpeedProfile([0.0, 5.0], [1.0, 1.2], 1.0, 5.0, "x"), r"below duration_s = 5\.0"),
    (lambda: SpeedProfile([0.0, 5.0], [1.0, 0.3], 1.0, 9.0, "x"),
     r"speeds_m_s\[1\] = 0\.3 m/s is outside the allowed range"),
    (lambda: SpeedProfile([0.0, 5.0], [1.0, 1.2], 4.0, 9.0, "x"),
     r"ramp_s = 4\.0 s must be shorter .* segment 1 lasts 4\.0 s"),
    (lambda: SpeedProfile([0.0, 5.0], [1.0], 1.0, 9.0, "x"), r"must be 1-D, non-empty"),
]


@pytest.mark.parametrize(("call", "message"), BAD_CALLS)
def test_bad_inputs_raise_naming_the_value(call, message):
    with pytest.raises(ValueError, match=message):
        call()


speeds_st = st.one_of(st.just(0.0), st.floats(*SPEED_RANGE_M_S))


@settings(max_examples=200, deadline=None)
@given(speeds=st.lists(speeds_st, min_size=1, max_size=6),
       ramp_s=st.floats(0.05, 5.0), data=st.data())
def test_acceleration_bounded_by_quintic_peak_and_speed_within_holds(speeds, ramp_s, data):
    holds = data.draw(st.lists(st.floats(ramp_s, 10.0), min_size=len(speeds),
                               max_size=len(speeds)))
    lengths = np.array(holds) + np.where(np.arange(len(speeds)) > 0, ramp_s, 0.0)
    knots = np.concatenate(([0.0], np.cumsum(lengths[:-1])))
    profile = SpeedProfile(knots, speeds, ramp_s, float(lengths.sum()), "random")
    mids = np.minimum(knots[1:] + ramp_s / 2, profile.duration_s)
    t = np.concatenate((np.linspace(0.0, profile.duration_s, 2001), mids))
    bound = np.max(np.abs(np.diff(speeds)), initial=0.0) * 1.875 / ramp_s
    assert np.all(np.abs(profile.acceleration(t)) <= bound * (1 + 1e-12))
    v = profile.speed(t)
    assert np.all(v >= min(speeds) - 1e-12)
    assert np.all(v <= max(speeds) + 1e-12)
