"""dm_control environment: the hip-exo task of `HipExoEnv` behind the dm_env interface.

`load()` returns a `dm_control.rl.control.Environment` built from a `HipExoPhysics` and a
`HipExoControlTask`, so agents written for dm_env (`reset()` / `step()` TimeSteps, `action_spec()`,
`observation_spec()`) run it unchanged. Observation, reward and termination are those of
`exosim.envs.task`, shared with the Gymnasium env; observations are its named parts
in an OrderedDict (`hip_angle_rad`, `hip_velocity_rad_s`, `exo_torque_of_peak`, `body`) whose
concatenation is the Gymnasium observation; `observation_spec()` gives their bounds.

Design: the closed loop (reference gait, the person's actuators, the motor's limits, encoders)
lives in `exosim.sim.Simulation`, which steps its own `MjModel`/`MjData`. `HipExoPhysics` is a
`dm_control.mujoco.Physics` over that very `MjData` (`wrapper.MjData` wraps an existing
`mujoco.MjData`), so `physics.named.data`, `physics.render` and the rest of dm_control see the
live state, while `physics.step` advances the simulation by one control tick (the environment's
`n_sub_steps` physics steps, at once) with the command set by `set_control`. A new episode
(`start`) reuses the simulation or, when the config changes (the random variant), builds a new
one and re-binds the physics to its data (`_reload_from_data`, as dm_control's own
`reload_from_xml_*` do).

`MUJOCO_GL`, which dm_control reads on import, is chosen by `exosim.envs.gl` when unset (no GLFW
and its warnings on machines without a display).
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.mujoco import wrapper
from dm_control.rl import control
from dm_env import specs

from exosim.control import EncoderSample
from exosim.envs import task as hip_task
from exosim.model import HIP_FLEXION_JOINTS
from exosim.sim import SimConfig, Simulation, Tick

_SEED_BOUND = 2**32
"""Episode generators are seeded from the task's RandomState with an integer below this."""


class HipExoPhysics(dm_mujoco.Physics):
    """A dm_control `Physics` over a `Simulation`'s MjData, stepped one control tick at a time.

    Attributes:
        simulation: the run being stepped.
        tick: what the last step produced (None before the first step of an episode).

    Named accessor: `hip_angles()`; the last tick's exo torque and powers are in `tick`.
    """

    def __init__(self, simulation: Simulation) -> None:
        self.simulation = simulation
        self.tick: Tick | None = None
        self._command_nm = np.zeros(2)
        super().__init__(wrapper.MjData(simulation.data))

    @property
    def steps_per_tick(self) -> int:
        """Physics steps in one control tick."""
        return self.simulation.config.physics_steps_per_tick

    def start(self, config: SimConfig) -> EncoderSample:
        """Starts an episode running `config`; its first encoder sample."""
        simulation, sample = hip_task.start_episode(config, self.simulation)
        if simulation is not self.simulation:
            self.simulation = simulation
            self._reload_from_data(wrapper.MjData(simulation.data))
        self.tick = None
        self._command_nm = np.zeros(2)
        return sample

    def reset(self, keyframe_id: int | None = None) -> None:
        """Nothing: episodes start in `start`, which knows the episode's config."""

    def after_reset(self) -> None:
        """Nothing: the simulation leaves its data consistent after a reset."""

    def set_control(self, control: np.ndarray) -> None:
        """The exo torque command (left, right), Nm, of the next step."""
        self._command_nm = np.array(control, dtype=float)

    def step(self, nstep: int = 1) -> None:
        """One control tick; `nstep` must be `steps_per_tick` (the env's n_sub_steps)."""
        if nstep != self.steps_per_tick:
            raise ValueError(f"nstep = {nstep!r}; HipExoPhysics steps whole control ticks of "
                             f"{self.steps_per_tick} physics steps")
        self.tick = self.simulation.step(self._command_nm)

    def hip_angles(self) -> np.ndarray:
        """True hip flexion angles (left, right), rad."""
        return self.named.data.qpos[list(HIP_FLEXION_JOINTS)].copy()


class HipExoControlTask(control.Task):
    """The task of `exosim.envs.task` as a dm_control `Task`.

    Args:
        config: the task (default `TaskConfig()`).
        random: a `numpy.random.RandomState`, an integer seed or None; the random variant draws
            each episode's subject, speed and simulation seed from it.
    """

    def __init__(self, config: hip_task.TaskConfig | None = None,
                 random: np.random.RandomState | int | None = None) -> None:
        self.config = config or hip_task.TaskConfig()
        self.logic = hip_task.HipExoTask(self.config)
        self.random = random if isinstance(random, np.random.RandomState) \
            else np.random.RandomState(random)
        self._terms: hip_task.RewardTerms | None = None

    def initialize_episode(self, physics: HipExoPhysics) -> None:
        rng = np.random.default_rng(self.random.randint(_SEED_BOUND, dtype=np.int64))
        config = hip_task.episode_config(self.config, rng)
        self.logic.begin(config, physics.start(config))
        self._terms = None

    def before_step(self, action: np.ndarray, physics: HipExoPhysics) -> None:
        physics.set_control(self.logic.command_nm(action))

    def after_step(self, physics: HipExoPhysics) -> None:
        self._terms = self.logic.after_tick(physics.tick)

    def action_spec(self, physics: HipExoPhysics) -> specs.BoundedArray:
        return specs.BoundedArray((len(hip_task.ACTION_NAMES),), np.float64, -1.0, 1.0,
                                  name=",".join(hip_task.ACTION_NAMES))

    def observation_spec(self, physics: HipExoPhysics) -> dict[str, specs.BoundedArray]:
        bounds = self.logic.bounds
        return {key: specs.BoundedArray(low.shape, np.float64, low, bounds.high[key], name=key)
                for key, low in bounds.low.items()}

    def get_observation(self, physics: HipExoPhysics) -> OrderedDict[str, np.ndarray]:
        return OrderedDict(self.logic.observe())

    def get_reward(self, physics: HipExoPhysics) -> float:
        return self._terms.total

    def get_termination(self, physics: HipExoPhysics) -> float | None:
        """Discount 0 when the physics went unstable, 1 at the protocol's end, else None."""
        if physics.tick is not None and self.logic.terminated(physics.tick):
            return 0.0
        return 1.0 if physics.simulation.done else None

    def reward_terms(self) -> dict[str, float]:
        """The last step's reward terms (`reward_<term>`, summing to the reward)."""
        return self._terms.as_info()


def load(config: hip_task.TaskConfig | None = None,
         random: np.random.RandomState | int | None = None) -> control.Environment:
    """The hip-exo task as a dm_control `Environment` (one step = one control tick).

    The physics starts on `config.sim`'s simulation; the random variant replaces it at the
    first reset.
    """
    task = HipExoControlTask(config, random)
    physics = HipExoPhysics(Simulation(task.config.sim))
    return control.Environment(physics, task, control_timestep=task.config.control_period_s)
