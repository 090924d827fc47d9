"""The Gymnasium and dm_control environments (exosim.envs) over the closed-loop simulation."""

import copy
import os
import re
import subprocess
import sys
import warnings

import dm_env
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils import seeding
from gymnasium.utils.env_checker import check_env

import exosim.envs  # noqa: F401  (registers the env ids)
from controllers.oracle import OracleController
from exosim.control import EncoderSample
from exosim.envs import dm_control_env
from exosim.envs import task as hip_task
from exosim.envs.hip_exo import HipExoEnv
from exosim.envs.policy import run_controller
from exosim.sensors import differentiate
from exosim.sim import SimConfig, Simulation, simulate
from exosim.subject import Subject

CONFIG = SimConfig(seconds=1.5, settle_s=0.5, controller="oracle")
"""Short episodes: 149 control ticks."""
TICKS = round(CONFIG.seconds * CONFIG.control_rate_hz) - 1
_BUILT: dict[SimConfig, Simulation] = {}


@pytest.fixture(autouse=True)
def one_build_per_config(monkeypatch: pytest.MonkeyPatch) -> None:
    """Envs get deep copies of one `Simulation` per config (building one takes seconds)."""
    def copied(config: SimConfig) -> Simulation:
        if config not in _BUILT:
            _BUILT[config] = Simulation(config)
        return copy.deepcopy(_BUILT[config])

    monkeypatch.setattr(hip_task, "Simulation", copied)
    monkeypatch.setattr(dm_control_env, "Simulation", copied)


def _episode(env: HipExoEnv, actions: np.ndarray) -> tuple[np.ndarray, list[float], list[dict]]:
    """Observations (T + 1, n), rewards and infos of one episode under `actions` (T, 2)."""
    observation, _ = env.reset(seed=0)
    observations, rewards, infos = [observation], [], []
    for t, action in enumerate(actions):
        observation, reward, terminated, truncated, info = env.step(action)
        observations.append(observation)
        rewards.append(reward)
        infos.append(info)
        assert not terminated
        assert truncated == (t == len(actions) - 1)
    return np.array(observations), rewards, infos


def test_docstring_tables_match_the_code():
    history = 3
    env = HipExoEnv(CONFIG, history_ticks=history)
    names = env.observation_names
    assert env.observation_space.shape == (len(names),) == (4 * history + 4,)
    rows = re.findall(r"^\s*\| ([0-9Hks+ ]+) \| (\S+) \| (.+?) \|$", HipExoEnv.__doc__, re.M)
    observation_rows = [row for row in rows if "torque_command" not in row[1]]
    action_rows = [row for row in rows if "torque_command" in row[1]]
    covered = set()
    for index, template, unit in observation_rows:
        for k in range(history if "k" in index else 1):
            for s in range(2 if "s" in index else 1):
                formula = re.sub(r"(\d)([Hk])", r"\1*\2", index)  # "2k + s" -> "2*k + s"
                i = eval(formula, {"H": history, "k": k, "s": s})
                assert names[i] == (template.format(side="lr"[s], k=k), unit)
                covered.add(i)
    assert covered == set(range(len(names)))
    assert [(int(i), name) for i, name, _ in action_rows] == list(enumerate(hip_task.ACTION_NAMES))
    assert env.action_space.shape == (len(hip_task.ACTION_NAMES),)


def test_passes_the_gymnasium_checker_without_warnings():
    with warnings.catch_warnings():  # rendering: test_rgb_array_rendering_with_egl
        warnings.simplefilter("error")
        check_env(gym.make("exosim/HipExo-v0", config=CONFIG).unwrapped, skip_render_check=True)


def test_reward_terms_sum_to_the_reward_and_follow_the_logged_run():
    env = HipExoEnv(CONFIG)
    rng = np.random.default_rng(1)
    _, rewards, infos = _episode(env, rng.uniform(-1.2, 1.2, (TICKS, 2)))
    result = env.simulation.result()
    assert len(result.time_s) == TICKS and result.status == "ok"
    metabolic = np.array([info["reward_metabolic"] for info in infos])
    torque_rate = np.array([info["reward_torque_rate"] for info in infos])
    assert np.array_equal(metabolic + torque_rate, rewards)
    # -P+/m from the run's own log: the person's torques and velocities at each tick's start
    sagittal = [result.joint_names.index(f"{joint}_{side}") for side in ("l", "r")
                for joint in ("hip_flexion", "knee_flexion", "ankle_dorsiflexion")]
    power = (result.person_torque_nm * result.joint_velocity_rad_s)[:, sagittal]  # (T, 6) W
    mass = CONFIG.subject.mass_kg
    np.testing.assert_allclose(metabolic, -np.maximum(power, 0).sum(axis=1) / mass, rtol=1e-12)
    # the penalty from the applied torque (ramps linearly within a tick: mean = mid-point)
    applied = np.vstack([result.exo_torque_nm, infos[-1]["exo_torque_nm"] * 2
                         - result.exo_torque_nm[-1]])  # (T + 1, 2) at tick boundaries
    mean = 0.5 * (applied[:-1] + applied[1:])
    limit = CONFIG.exo.torque_rate_limit_nm_per_s / CONFIG.control_rate_hz
    change = np.diff(np.vstack([np.zeros(2), mean]), axis=0) / limit
    weight = hip_task.TORQUE_RATE_WEIGHT_W_PER_KG
    np.testing.assert_allclose(torque_rate, -weight * (change**2).sum(axis=1), atol=1e-15)
    assert np.all(torque_rate >= -2 * weight - 1e-12)


def test_torque_rate_penalty_is_largest_while_the_motor_ramps_at_its_limit():
    env = HipExoEnv(CONFIG)
    _, _, infos = _episode(env, np.ones((TICKS, 2)))
    penalty = np.array([info["reward_torque_rate"] for info in infos])
    weight = hip_task.TORQUE_RATE_WEIGHT_W_PER_KG
    # from rest to 20 Nm at 3 Nm per tick: applied 3, 6, ..., 18, 20; tick means 1.5, 4.5, ...,
    # 16.5, 19, 20; their changes over the 3 Nm a tick allows: 0.5, 1, 1, 1, 1, 1, 5/6, 1/3, 0
    change = np.array([0.5, 1, 1, 1, 1, 1, 5 / 6, 1 / 3])
    np.testing.assert_allclose(penalty[:8], -2 * weight * change**2)
    np.testing.assert_allclose(infos[6]["exo_torque_nm"], [19.0, 19.0])
    np.testing.assert_allclose(penalty[8:], 0.0, atol=1e-15)


def test_observation_is_the_causal_encoder_history():
    history = 4
    env = HipExoEnv(CONFIG, history_ticks=history)
    observations, _, infos = _episode(env, np.full((TICKS, 2), 0.5))
    result = env.simulation.result()
    encoder = np.vstack([result.encoder_rad, env.sample.hip_angle_rad])  # (T + 1, 2) rad
    _, velocity, _ = differentiate(encoder, CONFIG.control_rate_hz)
    angles = observations[:, :2 * history].reshape(-1, history, 2)
    velocities = observations[:, 2 * history:4 * history].reshape(-1, history, 2)
    for k in range(history):
        past = np.maximum(np.arange(len(encoder)) - k, 0)  # before the start: the first reading
        np.testing.assert_array_equal(angles[:, k], encoder[past])
        np.testing.assert_allclose(velocities[:, k], velocity[past], atol=1e-12)
    torque = np.array([info["exo_torque_nm"] for info in infos])
    np.testing.assert_allclose(observations[1:, 4 * history:4 * history + 2],
                               torque / CONFIG.exo.peak_torque_nm)
    np.testing.assert_array_equal(observations[:, -2:], [[67.0, 1.70]] * len(observations))


@pytest.mark.parametrize("condition", ["no-exo", "assist-off", "assist-on"])
def test_only_assist_on_applies_actions(condition):
    config = SimConfig(condition=condition, controller="oracle")
    task = hip_task.HipExoTask(hip_task.TaskConfig(sim=config))
    task.begin(config, EncoderSample(0.0, np.zeros(2)))
    applied = condition == "assist-on"
    np.testing.assert_array_equal(task.command_nm(np.array([0.5, -3.0])),
                                  [10.0, -20.0] if applied else [0.0, 0.0])


def test_vector_env_steps_through_episode_ends():
    envs = gym.make_vec("exosim/HipExo-v0", num_envs=4, vectorization_mode="sync", config=CONFIG)
    observations, _ = envs.reset(seed=0)
    assert observations.shape == (4, *envs.single_observation_space.shape)
    ends = 0
    for _ in range(TICKS + 5):
        observations, rewards, terminated, truncated, _ = envs.step(envs.action_space.sample())
        assert envs.single_observation_space.contains(observations[0])
        assert np.all(np.isfinite(rewards)) and not terminated.any()
        ends += int(truncated.sum())
    assert ends == 4
    envs.close()


def test_random_variant_draws_subject_and_speed_from_the_reset_seed():
    task = hip_task.TaskConfig(sim=CONFIG, randomize=True)
    configs = [hip_task.episode_config(task, seeding.np_random(seed)[0]) for seed in range(4)]
    assert len({(c.subject, c.speed_m_s, c.seed) for c in configs}) == 4
    env = gym.make("exosim/HipExoRandom-v0", config=CONFIG)
    _, info = env.reset(seed=2)
    assert env.unwrapped.simulation.config == configs[2]
    assert (info["subject"], info["speed_m_s"]) == (configs[2].subject.label, configs[2].speed_m_s)
    observation, *_ = env.step(np.zeros(2, np.float32))
    np.testing.assert_array_equal(observation[-2:], configs[2].subject.body_parameters)


def test_dm_control_physics_rebinds_to_a_new_episodes_simulation(monkeypatch):
    task = hip_task.TaskConfig(sim=CONFIG, randomize=True)
    drawn = hip_task.episode_config(task, seeding.np_random(2)[0])  # built by the test above
    monkeypatch.setattr(hip_task, "episode_config", lambda task, rng: drawn)
    env = dm_control_env.load(task)
    first_simulation = env.physics.simulation
    timestep = env.reset()
    physics = env.physics
    assert physics.simulation is not first_simulation and physics.simulation.config == drawn
    assert physics.data.ptr is physics.simulation.data  # the live state, not a copy
    assert physics.model.nq == physics.simulation.model.nq
    np.testing.assert_array_equal(timestep.observation["body"], drawn.subject.body_parameters)
    env.step(np.zeros(2))
    hips = [physics.simulation.model.joint(f"hip_flexion_{side}").qposadr[0] for side in "lr"]
    np.testing.assert_array_equal(physics.hip_angles(), physics.simulation.data.qpos[hips])


def test_random_subjects_follow_the_study_cohort():
    rng = np.random.default_rng(0)
    subjects = [hip_task.draw_subject(rng) for _ in range(4000)]
    heights = np.array([s.height_m for s in subjects])
    masses = np.array([s.mass_kg for s in subjects])
    assert abs(heights.mean() - 1.70) < 0.005 and abs(heights.std() - 0.07) < 0.01
    assert abs(masses.mean() - 67.8) < 1.0 and 8.0 < masses.std() < 11.6
    assert abs(np.mean([s.sex == "male" for s in subjects]) - 0.6) < 0.03
    assert np.all((masses / heights**2 >= 18.5 - 0.1) & (masses / heights**2 <= 30.0 + 0.1))
    speeds = np.array([hip_task.draw_speed(rng, (0.5, 1.85)) for _ in range(4000)])
    np.testing.assert_array_equal(np.unique(speeds), np.round(np.arange(0.5, 1.851, 0.05), 2))
    assert hip_task.draw_speed(rng, (1.21, 1.24)) == pytest.approx(1.225)


def test_start_stop_variant_runs_the_start_stop_protocol():
    env = gym.make("exosim/HipExoStartStop-v0", seconds=4.0)
    assert env.unwrapped.task_config.sim.protocol == "start-stop"
    assert env.unwrapped.task_config.sim.seconds == 4.0


class _ScaledOracle(OracleController):
    """0.9 × the true moment, exposing its estimate (an `exosim.sim.MomentEstimator`)."""

    last_estimate_nm_per_kg = None

    def estimate(self, sample):
        self.last_estimate_nm_per_kg = 0.9 * super().estimate(sample)
        return self.last_estimate_nm_per_kg


def test_controller_as_policy_gives_the_metrics_of_simulate():
    expected, got = simulate(CONFIG), run_controller(CONFIG)
    assert got.status == expected.status == "ok"
    assert got.metrics.keys() == expected.metrics.keys()
    np.testing.assert_allclose(list(got.metrics.values()), list(expected.metrics.values()),
                               rtol=1e-9, atol=1e-12)
    scaled = run_controller(CONFIG, _ScaledOracle())  # its estimates are logged
    true = scaled.hip_moment_true_nm_per_kg[scaled.time_s >= CONFIG.settle_s]
    np.testing.assert_allclose(scaled.metrics["moment_rmse_nm_per_kg"],
                               0.1 * np.sqrt(np.mean(true**2)), rtol=1e-9)


def test_dm_control_env_follows_dm_env_and_matches_the_gymnasium_env():
    actions = np.random.default_rng(2).uniform(-1, 1, (TICKS, 2))
    gym_observations, gym_rewards, _ = _episode(HipExoEnv(CONFIG), actions)
    env = dm_control_env.load(hip_task.TaskConfig(sim=CONFIG))
    assert env.control_timestep() == pytest.approx(1.0 / CONFIG.control_rate_hz)
    spec = env.observation_spec()
    first = env.reset()
    assert first.step_type == dm_env.StepType.FIRST and first.reward is None
    steps = [first]
    for action in actions:
        env.action_spec().validate(action)
        steps.append(env.step(action))
        assert sum(env.task.reward_terms().values()) == steps[-1].reward
    assert [s.step_type for s in steps[1:-1]] == [dm_env.StepType.MID] * (TICKS - 1)
    assert steps[-1].step_type == dm_env.StepType.LAST and steps[-1].discount == 1.0
    for step, gym_observation in zip(steps, gym_observations, strict=True):
        for key, value in step.observation.items():
            spec[key].validate(value)
        flat = np.concatenate([value.ravel() for value in step.observation.values()])
        np.testing.assert_array_equal(flat, gym_observation)
    np.testing.assert_array_equal([s.reward for s in steps[1:]], gym_rewards)
    assert env.step(actions[0]).step_type == dm_env.StepType.FIRST  # after LAST: a new episode
    np.testing.assert_array_equal(env.physics.hip_angles(), env.physics.named.data.qpos[
        ["hip_flexion_l", "hip_flexion_r"]])


def test_dm_control_env_signals_failure_with_discount_zero():
    env = dm_control_env.load(hip_task.TaskConfig(sim=CONFIG))
    env.reset()
    env.physics.data.qpos[:3] += 1.0  # the pelvis 1.7 m off its reference: a fall
    step = env.step(np.zeros(2))
    assert step.step_type == dm_env.StepType.LAST and step.discount == 0.0
    with pytest.raises(ValueError, match="whole control ticks"):
        env.physics.step(1)


def test_bad_arguments_raise_clear_errors():
    with pytest.raises(ValueError, match="render_mode"):
        HipExoEnv(CONFIG, render_mode="human")
    with pytest.raises(ValueError, match="history_ticks"):
        HipExoEnv(CONFIG, history_ticks=0)
    with pytest.raises(ValueError, match="speed_range_m_s"):
        HipExoEnv(CONFIG, speed_range_m_s=(0.2, 1.0))
    with pytest.raises(ValueError, match=r"Subject\.mass_kg"):
        HipExoEnv(CONFIG, subject=Subject(height_m=1.7, mass_kg=10.0))
    env = HipExoEnv(CONFIG)
    env.reset()
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(3))


def test_rgb_array_rendering_without_gl_is_a_clear_error():
    assert os.environ["MUJOCO_GL"] == "disable"  # tests/conftest.py
    with pytest.raises(RuntimeError, match="MUJOCO_GL=egl"):
        HipExoEnv(CONFIG, render_mode="rgb_array")


_RENDER_SCRIPT = """
import copy, warnings
import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env
import exosim
from exosim.envs import task
from exosim.sim import SimConfig, Simulation

built = Simulation(SimConfig(seconds=1.0, settle_s=0.5))
task.Simulation = lambda config: copy.deepcopy(built)  # one build for the checker's envs
env = gym.make("exosim/HipExo-v0", config=built.config, render_mode="rgb_array", width=64,
               height=48).unwrapped
with warnings.catch_warnings():
    warnings.simplefilter("error")
    check_env(env)
env.reset()
frames = [env.render()]
for _ in range(20):
    env.step(np.zeros(2, np.float32))
frames.append(env.render())
print(frames[0].shape, frames[0].dtype, frames[0].std() > 5, np.any(frames[0] != frames[1]))
"""


def test_rgb_array_rendering_with_egl():
    """In a fresh process with MUJOCO_GL=egl: the full checker, render modes included, and real
    frames that change as the person walks."""
    run = subprocess.run([sys.executable, "-c", _RENDER_SCRIPT], capture_output=True, text=True,
                         env={**os.environ, "MUJOCO_GL": "egl"}, timeout=120)
    if "MUJOCO_GL=egl" in run.stderr:  # no EGL on this machine: the env says so
        pytest.skip("EGL offscreen rendering is not available here")
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["(48,", "64,", "3)", "uint8", "True", "True"]


def test_env_check_command(capsys, monkeypatch):
    from exosim.cli import main
    from exosim.envs import check

    # simulate's own run costs a build; its equality is test_controller_as_policy_...
    monkeypatch.setattr(check, "simulate", run_controller)
    main(["env-check", "--seconds", "1.5", "--controller", "oracle"])
    out = capsys.readouterr().out
    assert "check_env(exosim/HipExo-v0): passed, no warnings" in out
    assert "rgb_array rendering: render_mode='rgb_array' needs MuJoCo offscreen" in out
    assert f"dm_control: {TICKS} steps, every observation within its spec" in out
    rows = re.findall(r"^\| (\w+) +\| +(\S+) +\| +(\S+) +\|$", out, re.M)
    assert [row[0] for row in rows] == ["metabolic_proxy_w_per_kg",
                                        "hip_positive_work_j_per_kg_per_stride",
                                        "peak_assist_stance_nm", "peak_assist_swing_nm",
                                        "moment_rmse_nm_per_kg", "support_force_rms_bw"]
    assert 1.0 < float(rows[0][1]) < 3.0  # W/kg: walking at 1.25 m/s
