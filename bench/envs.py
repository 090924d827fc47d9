"""Gymnasium env throughput, against the bare simulation and raw `mj_step` of the same model.

`env_steps_per_s`: `HipExoEnv.step` calls (control ticks) per wall second, zero action,
    default subject at 1.25 m/s, assist-on, one thread, episode start not counted.
`env_physics_steps_per_s`: the same in physics steps (ticks × physics steps per tick).
`env_over_raw`: `env_physics_steps_per_s` / raw `mj_step` steps/s of the env's own model in the
    same run: `mj_step(nstep=500)` from the walk's first state (the pose of heel strike, the belt
    running, actuator states held), restarted every 500 steps, no Python per step. The share of raw
    MuJoCo speed left after the closed loop (reference targets, exo, encoders) and the task.
`env_over_sim`: env steps/s / `Simulation.step` calls per s of the same run without the env: the
    cost of the adapter and the task (observation, reward) alone.
"""

import copy
import time

import numpy as np

from bench.mujoco_step import steps_per_second
from exosim.envs.hip_exo import HipExoEnv
from exosim.sim import SimConfig, Simulation

_ROUNDS = 3
"""Each rate is the best of this many interleaved measurements."""


def _rate(step, ticks: int) -> float:
    """Calls of `step` per wall second."""
    start = time.perf_counter()
    for _ in range(ticks):
        step()
    return ticks / (time.perf_counter() - start)


def _raw_steps_per_s(simulation: Simulation, steps: int) -> float:
    """`mj_step` per wall second on the simulation's model from its state after one tick."""
    simulation.reset()
    simulation.step(np.zeros(2))
    first = copy.copy(simulation.data)
    first.ctrl[simulation.model.actuator_actadr >= 0] = 0.0  # integrator actuators: hold
    return steps_per_second(simulation.model, steps, first)


def run(quick: bool) -> dict[str, float]:
    ticks = 300 if quick else 2000
    env = HipExoEnv(speed=1.25, seconds=ticks / SimConfig().control_rate_hz + 3.0)
    env.reset(seed=0)
    simulation = env.simulation
    action, command = np.zeros(2, dtype=np.float32), np.zeros(2)
    env_rates, sim_rates = [], []
    for _ in range(_ROUNDS):  # interleaved, best of each: the machine's noise hits both alike
        env.reset(seed=0)
        env_rates.append(_rate(lambda: env.step(action), ticks))
        simulation.reset()
        sim_rates.append(_rate(lambda: simulation.step(command), ticks))
    physics_steps_per_s = max(env_rates) * simulation.config.physics_steps_per_tick
    raw = max(_raw_steps_per_s(simulation, 10 * ticks) for _ in range(_ROUNDS))
    return {"env_steps_per_s": max(env_rates), "env_physics_steps_per_s": physics_steps_per_s,
            "env_over_raw": physics_steps_per_s / raw,
            "env_over_sim": max(env_rates) / max(sim_rates)}
