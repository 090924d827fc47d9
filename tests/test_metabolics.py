"""Tests of exosim.metabolics against analytic work integrals and OpenSim subject01."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from exosim.io import read_kinematics, read_opensim_table, resample_and_filter
from exosim.metabolics import joint_power, metabolic_proxies, person_moment

DATA = Path(__file__).parent / "data"
SUBJECT01_MASS_KG = 72.6
SUBJECT01_RIGHT_STRIKES_S = (0.6183, 1.8533)  # tests/data/README.md

OMEGA = 2 * np.pi * 1.3  # rad/s of the test velocity, period ~0.77 s
PERIOD = 2 * np.pi / OMEGA


def sine_case(moment: float, amplitude: float, periods: int = 3, phase: float = 0.4,
              samples_per_period: int = 997) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Constant moment, velocity amplitude·sin(ωt + phase); zero crossings fall between samples."""
    time = np.linspace(0.0, periods * PERIOD, periods * samples_per_period + 1)
    velocity = amplitude * np.sin(OMEGA * time + phase)
    return time, np.full((len(time), 1), moment), velocity[:, None]


def test_constant_moment_sine_velocity_matches_analytic_work() -> None:
    moment, amplitude, mass = 30.0, 2.0, 70.0
    time, m, w = sine_case(moment, amplitude)

    proxies = metabolic_proxies(time, m, w, mass)

    # ∫ over one period of max(M A sin, 0) = M A · 2/ω; the same magnitude negative.
    per_period = moment * amplitude * 2 / OMEGA
    np.testing.assert_allclose(proxies.positive_work_j, 3 * per_period, rtol=1e-5)
    np.testing.assert_allclose(proxies.negative_work_j, 3 * per_period, rtol=1e-5)
    np.testing.assert_allclose(proxies.net_work_j, 0.0, atol=1e-9)
    # mean positive power = M A 2/ω / (m 2π/ω) = M A / (π m)
    np.testing.assert_allclose(proxies.positive_power_w_per_kg, moment * amplitude / (np.pi * mass),
                               rtol=1e-5)
    assert np.isnan(proxies.positive_work_j_per_kg_per_stride).all()  # no strides given


def test_purely_negative_power_has_no_positive_work() -> None:
    time = np.linspace(0.0, 2.0, 201)
    moment = 40.0 + 10 * np.sin(3 * time)  # always flexor
    velocity = -(1.0 + 0.5 * np.cos(5 * time))  # always extending: the joint absorbs
    proxies = metabolic_proxies(time, moment[:, None], velocity[:, None], 60.0)
    assert proxies.positive_work_j[0] == 0.0
    expected = np.trapezoid(-moment * velocity, time)
    np.testing.assert_allclose(proxies.negative_work_j, expected, rtol=1e-12)
    np.testing.assert_allclose(proxies.margaria_j_per_kg, expected / 1.2 / 60.0, rtol=1e-12)


def test_work_scales_with_moment_and_per_kg_is_mass_independent() -> None:
    time, m, w = sine_case(1.0, 1.5)
    light = metabolic_proxies(time, 0.8 * 50.0 * m, w, 50.0)  # 0.8 N·m/kg
    heavy = metabolic_proxies(time, 0.8 * 100.0 * m, w, 100.0)
    np.testing.assert_allclose(heavy.positive_work_j, 2 * light.positive_work_j, rtol=1e-12)
    np.testing.assert_allclose(heavy.negative_work_j, 2 * light.negative_work_j, rtol=1e-12)
    np.testing.assert_allclose(heavy.positive_work_j_per_kg, light.positive_work_j_per_kg,
                               rtol=1e-12)
    np.testing.assert_allclose(heavy.margaria_w_per_kg, light.margaria_w_per_kg, rtol=1e-12)
    np.testing.assert_allclose(heavy.torque_squared_n2m2_per_kg2,
                               light.torque_squared_n2m2_per_kg2, rtol=1e-12)


def test_strides_are_cut_exactly_and_sum_to_the_window_total() -> None:
    moment, amplitude, mass = 25.0, 1.0, 80.0
    time, m, w = sine_case(moment, amplitude, periods=5)
    starts = 0.37 + PERIOD * np.arange(4)  # 3 full strides of one period, between samples
    starts = np.concatenate([[-0.5], starts])  # a start before the record is ignored

    proxies = metabolic_proxies(time, m, w, mass, stride_starts_s=starts, joint_names=["hip_l"])

    assert proxies.n_strides == 3
    np.testing.assert_allclose(proxies.window_s, (starts[1], starts[-1]))
    per_stride = moment * amplitude * 2 / OMEGA / mass  # J/kg, any one-period window
    np.testing.assert_allclose(proxies.stride_positive_work_j_per_kg, per_stride, rtol=1e-5)
    np.testing.assert_allclose(proxies.stride_negative_work_j_per_kg, per_stride, rtol=1e-5)
    np.testing.assert_allclose(proxies.stride_positive_work_j_per_kg.sum(axis=0),
                               proxies.positive_work_j_per_kg, rtol=1e-12)
    np.testing.assert_allclose(proxies.positive_work_j_per_kg_per_stride, per_stride, rtol=1e-5)
    np.testing.assert_allclose(proxies.positive_power_w_per_kg, per_stride / PERIOD, rtol=1e-5)


def test_unequal_strides_sum_to_the_work_of_the_clipped_record() -> None:
    rng = np.random.default_rng(1)
    time = np.sort(rng.uniform(0, 3, 400))
    moment, velocity = rng.normal(size=(400, 2)), rng.normal(size=(400, 2))
    proxies = metabolic_proxies(time, moment, velocity, 70.0, [0.2, 0.9, 1.05, 2.4])

    # The same power curve cut to [0.2, 2.4] s (linear interpolation at the ends), as one record.
    grid = np.concatenate([[0.2], time[(time > 0.2) & (time < 2.4)], [2.4]])
    power = np.column_stack([np.interp(grid, time, p) for p in (moment * velocity).T])
    clipped = metabolic_proxies(grid, power, np.ones_like(power), 70.0)

    assert proxies.n_strides == 3
    np.testing.assert_allclose(proxies.stride_positive_work_j_per_kg.sum(axis=0),
                               clipped.positive_work_j_per_kg, rtol=1e-9)
    np.testing.assert_allclose(proxies.stride_negative_work_j_per_kg.sum(axis=0),
                               clipped.negative_work_j_per_kg, rtol=1e-9)


def test_margaria_weights_known_positive_and_negative_work() -> None:
    # Piecewise-linear power 0 → 2 → 0 → -3 → 0 W at 1 s steps: 2 J positive, 3 J negative.
    time = np.arange(5.0)
    power = np.array([0.0, 2.0, 0.0, -3.0, 0.0])[:, None]
    proxies = metabolic_proxies(time, power, np.ones_like(power), 10.0)
    np.testing.assert_allclose(proxies.positive_work_j, 2.0)
    np.testing.assert_allclose(proxies.negative_work_j, 3.0)
    margaria_j = 2.0 / 0.25 + 3.0 / 1.2  # 10.5 J
    np.testing.assert_allclose(proxies.margaria_j_per_kg, margaria_j / 10.0)
    np.testing.assert_allclose(proxies.margaria_w_per_kg, margaria_j / 10.0 / 4.0)


def test_torque_squared_effort() -> None:
    b, mass, duration = 50.0, 70.0, 2 * PERIOD
    time = np.linspace(0.0, duration, 2001)
    moment = np.column_stack([np.full(len(time), b), b * np.sin(OMEGA * time)])
    proxies = metabolic_proxies(time, moment, np.zeros_like(moment), mass)
    # ∫ b² dt = b² D; ∫ b² sin² dt over whole periods = b² D / 2
    np.testing.assert_allclose(proxies.torque_squared_n2m2s, [b**2 * duration, b**2 * duration / 2],
                               rtol=1e-5)
    np.testing.assert_allclose(proxies.torque_squared_n2m2_per_kg2,
                               [(b / mass) ** 2, (b / mass) ** 2 / 2], rtol=1e-5)
    assert (proxies.positive_work_j == 0).all()


def test_exo_taking_half_the_moment_halves_the_persons_work() -> None:
    time, m, w = sine_case(30.0, 2.0)
    person = person_moment(m, 0.5 * m)
    alone = metabolic_proxies(time, m, w, 70.0)
    assisted = metabolic_proxies(time, person, w, 70.0)
    np.testing.assert_allclose(assisted.positive_work_j, alone.positive_work_j / 2, rtol=1e-12)
    np.testing.assert_allclose(person_moment(m, m), 0.0)
    np.testing.assert_allclose(joint_power(m, w), m * w)


@settings(max_examples=200, deadline=None)
@given(data=st.data(), n=st.integers(2, 40), joints=st.integers(1, 3))
def test_positive_minus_negative_is_net_work(data: st.DataObject, n: int, joints: int) -> None:
    steps = data.draw(arrays(float, n - 1, elements=st.floats(1e-3, 1.0)))
    time = np.concatenate([[0.0], np.cumsum(steps)])
    values = st.floats(-100.0, 100.0)
    moment = data.draw(arrays(float, (n, joints), elements=values))
    velocity = data.draw(arrays(float, (n, joints), elements=values))

    proxies = metabolic_proxies(time, moment, velocity, 70.0)

    net = np.trapezoid(moment * velocity, time, axis=0)
    scale = np.trapezoid(np.abs(moment * velocity), time, axis=0) + 1e-12
    assert (proxies.positive_work_j >= 0).all() and (proxies.negative_work_j >= 0).all()
    np.testing.assert_allclose(proxies.positive_work_j - proxies.negative_work_j, net,
                               atol=1e-9 * scale.max())
    assert (proxies.positive_work_j + proxies.negative_work_j <= scale * (1 + 1e-9)).all()


def test_to_dict_is_flat_json_with_units() -> None:
    time, m, w = sine_case(30.0, 2.0)
    moments = np.hstack([m, 2 * m])
    velocities = np.hstack([w, w])
    proxies = metabolic_proxies(time, moments, velocities, 70.0, [0.1, 0.1 + PERIOD],
                                ["hip_l", "hip_r"])
    summary = proxies.to_dict()
    json.dumps(summary, allow_nan=False)
    assert summary["n_strides"] == 1
    assert summary["metabolic_proxy_w_per_kg"] == pytest.approx(
        summary["hip_l_positive_power_w_per_kg"] + summary["hip_r_positive_power_w_per_kg"])
    assert summary["hip_r_positive_work_j_per_kg_per_stride"] == pytest.approx(
        2 * summary["hip_l_positive_work_j_per_kg_per_stride"])
    assert proxies.per_joint["hip_r"]["margaria_w_per_kg"] == summary["hip_r_margaria_w_per_kg"]
    no_strides = metabolic_proxies(time, m, w, 70.0, joint_names=["hip"]).to_dict()
    assert no_strides["hip_positive_work_j_per_kg_per_stride"] is None
    json.dumps(no_strides, allow_nan=False)


@pytest.mark.parametrize(("change", "match"), [
    ({"mass_kg": 0.0}, "mass_kg = 0.0"),
    ({"mass_kg": float("nan")}, "mass_kg"),
    ({"time_s": np.array([0.0, 0.2, 0.1])}, "time_s is not strictly increasing at index 2"),
    ({"time_s": np.array([0.0])}, "at least 2"),
    ({"moment_nm": np.ones((3, 2))}, r"moment_nm has shape \(3, 2\) but velocity_rad_s"),
    ({"moment_nm": np.ones(3)}, r"must be \(T, J\)"),
    ({"velocity_rad_s": np.array([[1.0], [np.nan], [1.0]])}, "velocity_rad_s is not finite"),
    ({"stride_starts_s": [0.2, 0.1]}, "stride_starts_s is not strictly increasing"),
    ({"joint_names": ["a", "b"]}, "joint_names"),
])
def test_invalid_inputs_are_rejected(change: dict, match: str) -> None:
    kwargs = {"time_s": np.array([0.0, 0.1, 0.2]), "moment_nm": np.ones((3, 1)),
              "velocity_rad_s": np.ones((3, 1)), "mass_kg": 70.0, **change}
    with pytest.raises(ValueError, match=match):
        metabolic_proxies(**kwargs)


def test_subject01_hip_generates_and_knee_absorbs() -> None:
    """Sagittal joint work over subject01's right stride: the hip is a net generator and the knee a
    net absorber in level walking (Winter), with hip positive work of the order 0.1-1 J/kg."""
    kin = resample_and_filter(read_kinematics(DATA / "subject01_walk_IK.mot"), rate_hz=60.0)
    inverse_dynamics = read_opensim_table(DATA / "subject01_walk_ID.sto")
    joints = ("hip_flexion_r", "knee_flexion_r", "hip_flexion_l", "knee_flexion_l")
    velocity = np.column_stack([np.gradient(kin.coordinates[j], kin.time_s) for j in joints])
    # ID moments are + in OpenSim's coordinate direction: knee + extensor = - humanoid knee_flexion
    moment = np.column_stack([inverse_dynamics.columns["hip_flexion_r_moment"],
                              -inverse_dynamics.columns["knee_angle_r_moment"],
                              inverse_dynamics.columns["hip_flexion_l_moment"],
                              -inverse_dynamics.columns["knee_angle_l_moment"]])

    proxies = metabolic_proxies(kin.time_s, moment, velocity, SUBJECT01_MASS_KG,
                                SUBJECT01_RIGHT_STRIKES_S, joints)

    assert proxies.n_strides == 1
    hip, knee = proxies.per_joint["hip_flexion_r"], proxies.per_joint["knee_flexion_r"]
    assert 0.1 < hip["positive_work_j_per_kg_per_stride"] < 1.0
    assert hip["net_work_j"] > 0
    assert knee["net_work_j"] < 0
    assert proxies.per_joint["knee_flexion_l"]["net_work_j"] < 0
