"""`exosim env-check`: the environments checked end to end on one config.

Gymnasium's `check_env` on the registered env (warnings collected), whether `rgb_array`
rendering works here, one dm_control episode validated against its specs, and a controller
run as the policy beside `exosim.sim.simulate` of the same config.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env

from exosim.envs import dm_control_env
from exosim.envs.hip_exo import HipExoEnv
from exosim.envs.policy import run_controller
from exosim.envs.task import TaskConfig
from exosim.sim import SimConfig, SimResult, simulate


@dataclass(frozen=True, eq=False)
class EnvCheck:
    """What `check` found.

    Attributes:
        checker_warnings: the warnings `check_env` raised (none when the env is clean).
        rendering: "available", or why `render_mode="rgb_array"` is not (the env's error).
        dm_control_steps: steps of the dm_control episode, every observation within its spec.
        policy, simulated: the controller through the env, and `simulate`, on the same config.
    """

    checker_warnings: tuple[str, ...]
    rendering: str
    dm_control_steps: int
    policy: SimResult
    simulated: SimResult


def check(config: SimConfig, env_id: str = "exosim/HipExo-v0") -> EnvCheck:
    """Runs every check on `config` (the policy is `config.controller`)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make(env_id, config=config).unwrapped, skip_render_check=True)
    try:
        HipExoEnv(config, render_mode="rgb_array").close()
        rendering = "available"
    except RuntimeError as error:
        rendering = str(error)
    return EnvCheck(checker_warnings=tuple(str(w.message) for w in caught), rendering=rendering,
                    dm_control_steps=_dm_control_episode(config),
                    policy=run_controller(config), simulated=simulate(config))


def _dm_control_episode(config: SimConfig) -> int:
    """Steps of one zero-action dm_control episode; ValueError if a spec is violated."""
    env = dm_control_env.load(TaskConfig(sim=config))
    specs, action = env.observation_spec(), np.zeros(2)
    env.action_spec().validate(action)
    step, steps = env.reset(), 0
    while True:
        for key, value in step.observation.items():
            specs[key].validate(value)
        if step.last():
            return steps
        step, steps = env.step(action), steps + 1
