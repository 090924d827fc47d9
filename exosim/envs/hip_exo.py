"""Gymnasium environment: a person walking on the treadmill with the hip exo under your control.

Registered on `import exosim.envs` as `exosim/HipExo-v0` (the fixed task), `exosim/HipExoRandom-v0`
(a new subject and speed every episode) and `exosim/HipExoStartStop-v0` (standing, up to speed,
standing again). The task itself (observation, reward, termination) is `exosim.envs.task`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np

from exosim.control import EncoderSample
from exosim.envs.gl import rendering_advice
from exosim.envs.task import ACTION_NAMES, HipExoTask, TaskConfig, episode_config, start_episode
from exosim.envs.task import observation_names as task_observation_names
from exosim.sim import SimConfig, Simulation
from exosim.subject import Subject

_CAMERA_DISTANCE_AZIMUTH_ELEVATION = (3.0, 90.0, -10.0)
"""Rendering camera: m from the pelvis, and degrees (a side view, slightly from above)."""


def _given(**values: Any) -> dict[str, Any]:
    """The keyword arguments that are not None (those a caller set)."""
    return {key: value for key, value in values.items() if value is not None}


class HipExoEnv(gym.Env):
    """Walking with a hip exoskeleton; the agent commands the two hip motors every control tick.

    One step is one control tick (`1 / control_rate_hz`, 10 ms by default: several physics
    steps). An episode is one `exosim.sim.Simulation` run of the config (20 s by default).

    ## Action space
    `Box(-1, 1, (2,), float32)`: exo torque command / the exo's peak torque (`ExoSpec`, ±20 Nm);
    values outside [-1, 1] are clipped, and the motor limits the torque rate. Only the assist-on
    condition applies actions: assist-off (exo worn, zero command) and no-exo ignore them,
    baselines under the same reward.

    | index | name | unit |
    |---|---|---|
    | 0 | hip_flexion_l_torque_command | 1 (× peak torque, Nm) |
    | 1 | hip_flexion_r_torque_command | 1 (× peak torque, Nm) |

    ## Observation space
    `Box(low, high, (4 H + 2 [+ 2],), float64)`, finite bounds; H = `history_ticks`,
    k = 0 … H − 1 ticks ago (k = 0 the newest), s = 0 (left, `hip_flexion_l`), 1 (right). Angles
    are encoder readings; velocities come from the controllers' causal low-pass and backward
    difference (`exosim.sensors.Differentiator`). Before the first tick the history holds the
    first reading, at zero velocity.

    | index | name | unit |
    |---|---|---|
    | 2k + s | hip_angle_{side}_rad[t-{k}] | rad |
    | 2H + 2k + s | hip_velocity_{side}_rad_s[t-{k}] | rad/s |
    | 4H + s | exo_torque_{side}_of_peak | 1 |
    | 4H + 2 | body_mass_kg | kg |
    | 4H + 3 | height_m | m |

    The last two (q) only with `observe_body`. Angles are clipped to ±π rad, velocities to
    ±20 rad/s, the exo torque (the mean applied over the last tick) to ±1.

    ## Rewards
    Per step, in W/kg: `reward_metabolic` = −(the person's positive joint power at the tick's
    start; sagittal hips, knees and ankles) / body mass, the tick's sample of `exosim simulate`'s
    `metabolic_proxy_w_per_kg` (see `exosim.envs.task`); plus
    `reward_torque_rate` = −w Σ_side (Δτ / (R dt))² (Δτ: change of the applied exo torque since
    the last tick, R: the motor's rate limit, dt: the tick; at most 2w). Both are in `info`; they
    sum to the reward.

    ## Episode end
    `terminated`: the physics went unstable (`info["unstable_reason"]` says why).
    `truncated`: the protocol's end (`seconds`, or the whole start-stop protocol).

    ## Info
    `time_s`, `exo_torque_nm` (2,), `person_hip_power_w` (2,), `person_positive_power_w`,
    `person_positive_power_w_per_kg`, `support_force_n` (3,), `unstable_reason` and the reward
    terms (units in the names).

    ## Arguments
    - `config`: the `SimConfig` of every episode (default `SimConfig()`; its controller is not
      used). `speed` (m/s), `subject` (`Subject`), `condition`, `protocol` and `seconds` (s)
      override its fields.
    - `history_ticks` (10), `observe_body` (True), `torque_rate_weight_w_per_kg` (w, 0.1),
      `randomize` (False), `speed_range_m_s`: see `exosim.envs.task.TaskConfig`.
    - `render_mode`: None or "rgb_array" (MuJoCo offscreen rendering through the back-end
      `exosim.envs.gl` picks, or `MUJOCO_GL` as set), `width`, `height` (pixels).

    ## Seeding
    `reset(seed=...)` seeds the env's generator, from which the random variant draws each
    episode's subject, speed and simulation seed; the fixed task always runs `config` (its seed
    included), so each of its episodes is the same deterministic run.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(self, config: SimConfig | None = None, *, speed: float | None = None,
                 subject: Subject | None = None, condition: str | None = None,
                 protocol: str | None = None, seconds: float | None = None,
                 history_ticks: int = 10, observe_body: bool = True,
                 torque_rate_weight_w_per_kg: float | None = None, randomize: bool = False,
                 speed_range_m_s: tuple[float, float] | None = None,
                 render_mode: str | None = None, width: int = 480, height: int = 360) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode = {render_mode!r}; allowed: None, "
                             f"{', '.join(map(repr, self.metadata['render_modes']))}")
        overrides = _given(speed_m_s=speed, subject=subject, condition=condition,
                           protocol=protocol, seconds=seconds)
        task = _given(torque_rate_weight_w_per_kg=torque_rate_weight_w_per_kg,
                      speed_range_m_s=speed_range_m_s)
        sim_config = dataclasses.replace(config or SimConfig(), **overrides)
        self.task_config = TaskConfig(sim=sim_config, history_ticks=history_ticks,
                                      observe_body=observe_body, randomize=randomize, **task)
        self.task = HipExoTask(self.task_config)
        self.simulation: Simulation | None = None
        self._estimate: np.ndarray | None = None
        self.metadata = {**self.metadata, "render_fps": sim_config.control_rate_hz}
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(len(ACTION_NAMES),),
                                           dtype=np.float32)
        bounds = self.task.bounds
        self.observation_space = gym.spaces.Box(
            np.concatenate([part.ravel() for part in bounds.low.values()]),
            np.concatenate([part.ravel() for part in bounds.high.values()]), dtype=np.float64)
        self.render_mode = render_mode
        self._render_size = (height, width)
        self._renderer: mujoco.Renderer | None = None
        self._rendered_model: mujoco.MjModel | None = None
        if render_mode == "rgb_array":
            _check_offscreen_rendering()

    @property
    def observation_names(self) -> tuple[tuple[str, str], ...]:
        """(name, unit) of each observation entry."""
        return task_observation_names(self.task_config.history_ticks,
                                      self.task_config.observe_body)

    @property
    def sample(self) -> EncoderSample:
        """The encoder sample behind the latest observation (for controllers run as policies)."""
        return self.task.sample

    def log_estimate(self, estimate_nm_per_kg: np.ndarray | None) -> None:
        """Logs a controller's hip moment estimate (left, right), Nm/kg, for the next step into
        the run's result (its `moment_rmse_nm_per_kg`); for controllers run as policies."""
        self._estimate = estimate_nm_per_kg

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        config = episode_config(self.task_config, self.np_random)
        self.simulation, sample = start_episode(config, self.simulation)
        self.task.begin(config, sample)
        self._estimate = None
        info = {"time_s": sample.time_s, "subject": config.subject.label,
                "speed_m_s": config.speed_m_s}
        return self.task.flat_observation(), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.simulation is None:
            raise RuntimeError("call reset() before step()")
        tick = self.simulation.step(self.task.command_nm(action), self._estimate)
        self._estimate = None
        terms = self.task.after_tick(tick)
        info = self.task.info(tick, terms)
        terminated = self.task.terminated(tick)
        truncated = self.simulation.done and not terminated
        return self.task.flat_observation(), terms.total, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """An RGB frame (height, width, 3) of the current state, tracking the pelvis."""
        if self.render_mode is None:
            return None
        if self.simulation is None:
            raise RuntimeError("call reset() before render()")
        model = self.simulation.model
        if self._renderer is None or self._rendered_model is not model:
            self.close()
            self._renderer = mujoco.Renderer(model, *self._render_size)
            self._rendered_model = model
        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        camera.trackbodyid = model.body("pelvis").id
        camera.distance, camera.azimuth, camera.elevation = _CAMERA_DISTANCE_AZIMUTH_ELEVATION
        self._renderer.update_scene(self.simulation.data, camera)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _check_offscreen_rendering() -> None:
    """RuntimeError, saying what to do, unless MuJoCo can render offscreen in this process."""
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody>"
                                           "</mujoco>")
    try:
        mujoco.Renderer(model, 8, 8).close()
    except Exception as error:  # the GL back-ends fail in many ways (AttributeError, OSError...)
        raise RuntimeError(f"render_mode='rgb_array' needs MuJoCo offscreen rendering: "
                           f"{rendering_advice()} ({type(error).__name__}: {error})") from error
