"""exosim's benchmarks: `exosim bench` runs them all and writes `bench.json`.

Each suite is a function `run(quick: bool) -> dict[str, float]` whose keys carry their units
(`mj_step_steps_per_s`). Names stay stable across versions: comparisons use them. Ratios are
measured side by side in the same run, since machines are noisy.
"""

from bench import (
    closed_loop,
    controller,
    envs,
    estimation,
    gait_dynamics,
    mujoco_step,
    recording,
    sweep,
)

SUITES = {
    "mujoco_step": mujoco_step.run,
    "gait_dynamics": gait_dynamics.run,
    "estimation": estimation.run,
    "controller": controller.run,
    "recording": recording.run,
    "envs": envs.run,
    "sweep": sweep.run,
    "closed_loop": closed_loop.run,
}
