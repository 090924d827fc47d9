"""Reinforcement-learning environments over `exosim.sim.Simulation`.

- `exosim.envs.task`: the task (observation, action scaling, reward, termination, episodes),
  written once and shared.
- `exosim.envs.hip_exo.HipExoEnv`: the Gymnasium env, registered on `import exosim.envs` as
  `exosim/HipExo-v0`, `exosim/HipExoRandom-v0` and `exosim/HipExoStartStop-v0` (or make it
  without an import: `gym.make("exosim.envs:exosim/HipExo-v0")`).
- `exosim.envs.dm_control_env.load()`: the same task as a dm_control `Environment` (dm_env).
- `exosim.envs.policy.run_controller`: any registered `Controller` run as the policy.
- `exosim.envs.check.check`: all of the above checked on one config (`exosim env-check`).
- `exosim.envs.gl`: the OpenGL back-end, chosen on `import exosim.envs` when `MUJOCO_GL` is unset.
"""

import gymnasium

from exosim.envs.gl import set_backend

set_backend()  # before the env modules import mujoco

gymnasium.register(id="exosim/HipExo-v0", entry_point="exosim.envs.hip_exo:HipExoEnv")
gymnasium.register(id="exosim/HipExoRandom-v0", entry_point="exosim.envs.hip_exo:HipExoEnv",
                   kwargs={"randomize": True})
gymnasium.register(id="exosim/HipExoStartStop-v0", entry_point="exosim.envs.hip_exo:HipExoEnv",
                   kwargs={"protocol": "start-stop"})
