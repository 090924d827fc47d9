"""Closed-loop treadmill simulation: tracking, support, the three conditions, limits, failures."""

import copy
import json
import math

import numpy as np
import pytest

from exosim.cli import main
from exosim.exo import ExoSpec
from exosim.model import SIDES, G
from exosim.sim import METRIC_KEYS, SimConfig, Simulation, build_controller, simulate
from exosim.subject import DEFAULT_SUBJECT

SECONDS = 4.0
SETTLE_S = 1.0


def _config(condition: str, **overrides) -> SimConfig:
    return SimConfig(condition=condition, seconds=SECONDS, settle_s=SETTLE_S,
                     controller="oracle", **overrides)


@pytest.fixture(scope="module")
def runs(family):
    """no-exo, assist-off, and the oracle without delay (k = 0.15)."""
    oracle = (("gain_k", 0.15), ("delay_s", 0.0))
    return {"no-exo": simulate(_config("no-exo"), family=family),
            "assist-off": simulate(_config("assist-off"), family=family),
            "assist-on": simulate(_config("assist-on", controller_params=oracle),
                                  family=family)}


@pytest.mark.parametrize("condition", ["no-exo", "assist-off"])
def test_exo_off_tracks_the_reference_with_little_support(runs, condition):
    result = runs[condition]
    assert result.status == "ok", result.error
    keep = result.time_s >= SETTLE_S
    error_deg = np.degrees(result.joint_angle_rad - result.joint_angle_ref_rad)[keep]
    per_joint = np.sqrt(np.mean(error_deg**2, axis=0))
    assert per_joint.max() < 2.0, dict(zip(result.joint_names, per_joint.round(2), strict=True))
    assert result.metrics["tracking_rms_deg"] == pytest.approx(np.sqrt(np.mean(error_deg**2)))
    # Measured: 0.37° RMS over all joints, support 6.7 % BW RMS.
    assert result.metrics["support_force_rms_bw"] < 0.10


@pytest.mark.parametrize("condition", ["no-exo", "assist-off"])
def test_vertical_forces_carry_the_body_weight(runs, condition):
    """Over whole strides the pelvis returns to where it was, so the mean vertical ground force
    plus support equals the weight of the person and what they wear (momentum balance)."""
    result = runs[condition]
    mass = DEFAULT_SUBJECT.mass_kg + (ExoSpec().total_mass_kg if condition != "no-exo" else 0)
    strikes = np.flatnonzero(result.stance[:, 0] & ~np.roll(result.stance[:, 0], 1))
    strikes = strikes[result.time_s[strikes] >= SETTLE_S]
    window = slice(strikes[0], strikes[-1])
    vertical = result.grf_n[window, :, 2].sum(1) + result.support_force_n[window, 2]
    assert vertical.mean() == pytest.approx(mass * G, rel=0.01)
    assert result.metrics["support_force_mean_z_bw"] == pytest.approx(0.0, abs=0.02)


def test_belt_follows_the_protocol(runs):
    result = runs["no-exo"]
    assert np.abs(result.belt_speed_m_s - 1.25).max() < 0.01


def test_assist_off_costs_more_than_no_exo(runs):
    """The exo's mass, rotor inertia, damping and friction make the person work harder."""
    assert (runs["assist-off"].metrics["metabolic_proxy_w_per_kg"]
            > runs["no-exo"].metrics["metabolic_proxy_w_per_kg"])


def test_oracle_without_delay_lowers_hip_positive_work(runs):
    on, off = runs["assist-on"].metrics, runs["assist-off"].metrics
    assert runs["assist-on"].status == "ok"
    key = "hip_positive_work_j_per_kg_per_stride"
    assert on[key] < off[key]
    assert on["exo_positive_work_j_per_stride"] > on["exo_negative_work_j_per_stride"] > 0
    assert 0 < on["peak_assist_swing_nm"] and 0 < on["peak_assist_stance_nm"] <= 20.0


def test_full_adaptation_keeps_the_kinematics_and_moves_effort_to_the_exo(runs):
    """adaptation = 1: the person's hip torque plus the exo's equals the assist-off person's
    torque, and the motion is the same."""
    on, off = runs["assist-on"], runs["assist-off"]
    assert np.abs(on.joint_angle_rad - off.joint_angle_rad).max() < np.radians(0.05)
    hips = [on.joint_names.index(f"hip_flexion_{s}") for s in SIDES]
    total = on.person_torque_nm[:, hips] + on.exo_torque_nm
    assert np.abs(total - off.person_torque_nm[:, hips]).max() < 0.5
    assert np.abs(on.exo_torque_nm).max() > 5.0


def test_motor_applies_commands_within_torque_and_rate_limits(family):
    exo = ExoSpec(peak_torque_nm=12.0, torque_rate_limit_nm_per_s=200.0)
    simulation = Simulation(SimConfig(condition="assist-off", seconds=1.5, settle_s=0.5, exo=exo),
                            family)
    simulation.reset()
    rng = np.random.default_rng(1)
    while not simulation.done:
        tick = simulation.step(rng.uniform(-100.0, 100.0, 2))
        assert np.all(np.abs(tick.exo_torque_nm) <= 12.0)
    result = simulation.result()
    applied = result.exo_torque_nm
    assert np.abs(applied).max() == pytest.approx(12.0)
    assert np.abs(np.diff(applied, axis=0)).max() <= 200.0 / 100.0 + 1e-9
    # The motor follows a constant command at the rate limit: 0 -> 12 Nm in 60 ms.
    simulation.reset()
    for _ in range(10):
        simulation.step(np.array([12.0, -12.0]))
    ramp = simulation.result().exo_torque_nm[:, 0]
    assert ramp[:7] == pytest.approx(np.minimum(2.0 * np.arange(7), 12.0))


def test_runs_are_deterministic_for_a_seed(family):
    noisy = ExoSpec(encoder_noise_rad=0.01)
    first, second, other = (simulate(SimConfig(condition="assist-on", controller="oracle",
                                               seconds=1.5, settle_s=0.5, exo=noisy, seed=seed),
                                     family=family) for seed in (3, 3, 4))
    assert np.array_equal(first.qpos, second.qpos)
    assert np.array_equal(first.encoder_rad, second.encoder_rad)
    assert first.metrics == pytest.approx(second.metrics, nan_ok=True)
    assert not np.array_equal(first.encoder_rad, other.encoder_rad)


@pytest.mark.parametrize(("overrides", "message"), [
    ({"condition": "walking"}, "condition"),
    ({"controller": "nonesuch"}, "not registered"),
    ({"physics_rate_hz": 100.0}, "physics_rate_hz"),
    ({"physics_rate_hz": 1050.0}, "multiple"),
    ({"adaptation": 1.5}, "adaptation"),
    ({"stiffness_scale": 0.0}, "stiffness_scale"),
])
def test_bad_configuration_is_refused(overrides, message):
    with pytest.raises(ValueError, match=message):
        SimConfig(**{"condition": "assist-on", "controller": "oracle", **overrides})


@pytest.mark.parametrize(("params", "message"), [
    ((("delay_s", -0.1),), "delay_s"),
    ((("gain_k", 1.5),), "gain_k"),
    ((("kappa_nm", 3.0),), "does not take"),
])
def test_bad_controller_parameters_are_refused(params, message):
    with pytest.raises(ValueError, match=message):
        simulate(SimConfig(condition="assist-on", controller="oracle", controller_params=params))


def test_gmf_without_weights_is_refused(tmp_path):
    missing = str(tmp_path / "gmf_gru.safetensors")
    with pytest.raises(ValueError, match=r"gmf_gru\.safetensors"):
        simulate(SimConfig(condition="assist-on", controller="gmf",
                           controller_params=(("weights", missing),)))


def test_settle_longer_than_the_run_is_refused(family):
    with pytest.raises(ValueError, match="settle_s"):
        Simulation(SimConfig(condition="no-exo", seconds=1.0, settle_s=2.0), family)


@pytest.mark.parametrize(("stiffness_scale", "reason"), [
    (1e5, "pelvis left its reference"),  # absurdly stiff joints: the state explodes
    (0.003, "held the person up"),  # joints too weak to carry the body: a fall onto the support
])
def test_unstable_run_is_marked_failed_with_a_reason(family, stiffness_scale, reason):
    result = simulate(SimConfig(condition="no-exo", seconds=3.0, settle_s=0.5,
                                stiffness_scale=stiffness_scale), family=family)
    assert result.status == "failed"
    assert reason in result.error
    assert len(result.time_s) < 250
    assert all(math.isnan(value) for value in result.metrics.values())


def test_metrics_and_summary(runs):
    result = runs["assist-on"]
    assert tuple(result.metrics) == METRIC_KEYS
    summary = json.loads(json.dumps(result.summary(), allow_nan=False))
    assert summary["status"] == "ok"
    assert summary["config"]["controller_params"] == {"gain_k": 0.15, "delay_s": 0.0}
    assert summary["metrics"]["n_strides"] == result.metrics["n_strides"] >= 2
    assert runs["no-exo"].metrics["exo_torque_rms_nm"] == 0.0


class _BiasedEstimator:
    """Zero torque; its estimate is the true moment + 0.1 Nm/kg (MomentEstimator protocol)."""

    last_estimate_nm_per_kg = None

    def reset(self, subject, dt):
        pass

    def step(self, sample):
        self.last_estimate_nm_per_kg = sample.hip_moment_true_nm_per_kg + 0.1
        return np.zeros(2)


def test_moment_rmse_of_an_estimating_controller(family):
    result = simulate(SimConfig(condition="assist-on", controller="oracle", seconds=1.5,
                                settle_s=0.5), controller=_BiasedEstimator(), family=family)
    assert result.metrics["moment_rmse_nm_per_kg"] == pytest.approx(0.1)
    assert result.hip_moment_est_nm_per_kg is not None
    assert result.metrics["exo_torque_rms_nm"] == 0.0


def test_simulate_command_writes_json_and_csv(tmp_path, capsys, monkeypatch, family):
    import exosim.sim.simulation

    # The command's own gait synthesis is not under test here: reuse the shared cycle.
    reference = exosim.sim.simulation.reference_gait
    monkeypatch.setattr(exosim.sim.simulation, "reference_gait",
                        lambda *args, **kwargs: reference(*args, **{**kwargs, "family": family}))
    out, csv = tmp_path / "run.json", tmp_path / "run.csv"
    main(["simulate", "--condition", "no-exo", "--seconds", "2", "--settle", "0.5",
          "--out", str(out), "--csv", str(csv)])
    printed = capsys.readouterr().out
    assert "metabolic_proxy_w_per_kg" in printed and "support_force_rms_bw" in printed
    written = json.loads(out.read_text())
    assert written["status"] == "ok" and written["config"]["condition"] == "no-exo"
    header = csv.read_text().splitlines()[0].split(",")
    assert {"time_s", "hip_flexion_l_rad", "exo_torque_r_nm", "grf_z_l_n"} <= set(header)


def test_simulate_command_refuses_options_that_do_not_apply(tmp_path):
    with pytest.raises(SystemExit):
        main(["simulate", "--controller", "phase", "--k", "0.2", "--out",
              str(tmp_path / "x.json")])


def test_step_and_advance_give_the_same_run_and_a_copy_continues_it(family):
    """`simulate` (on `advance`) and a loop of `step` give the same result bit for bit, and a
    deep copy taken mid-run (its views rebound to its own MjData) finishes the same run."""
    config = SimConfig(condition="assist-on", controller="oracle", seconds=1.5, settle_s=0.5,
                       exo=ExoSpec(encoder_noise_rad=0.01))
    expected = simulate(config, family=family)
    simulation = Simulation(config, family)
    controller = build_controller(config)
    controller.reset(config.subject, 1.0 / config.control_rate_hz)
    sample = simulation.reset()
    for _ in range(60):
        sample = simulation.step(controller.step(sample), controller.last_estimate_nm_per_kg).sample
    clone, clone_controller = copy.deepcopy(simulation), copy.deepcopy(controller)
    results = []
    for sim, ctrl, first in ((simulation, controller, sample), (clone, clone_controller, sample)):
        while not sim.done:
            first = sim.step(ctrl.step(first), ctrl.last_estimate_nm_per_kg).sample
        results.append(sim.result())
    for result in results:
        for name in ("qpos", "encoder_rad", "exo_torque_nm", "person_torque_nm", "grf_n",
                     "hip_moment_est_nm_per_kg"):
            np.testing.assert_array_equal(getattr(result, name), getattr(expected, name))
        assert result.metrics == pytest.approx(expected.metrics, nan_ok=True, rel=0, abs=0)


def test_gmf_weights_of_another_rate_are_refused():
    """The shipped weights were trained at 100 Hz; a 200 Hz control loop must not use them."""
    with pytest.raises(ValueError, match=r"trained at 100(\.0)? Hz, used at 200(\.0)? Hz"):
        simulate(SimConfig(condition="assist-on", controller="gmf", control_rate_hz=200.0,
                           seconds=3.0))
