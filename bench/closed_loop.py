"""Closed-loop simulation throughput against raw `mj_step` of the same model, in one run.

The closed loop is `exosim.sim.simulate` of the default person at 1.25 m/s with the GMF controller
(the shipped weights, `controllers.gmf.DEFAULT_WEIGHTS`; the oracle when they are missing:
`closed_loop_uses_gmf` is 1 or 0) in streaming mode, the O(1) tick (`closed_loop_exact_*`: the
"exact" mode, `GMFController`'s default, O(window) per tick). The raw baseline replays the same
run on the same model: from the same initial state, each tick the closed loop's `ctrl` and
`mj_step(nstep=physics steps per tick)`, nothing else, so it integrates the same motion (the final
states are equal bit for bit). Keys:

- `closed_loop_over_raw`: closed-loop physics steps per wall second over the replay's (target
  >= 0.8); `closed_loop_steps_per_s`, `closed_loop_raw_steps_per_s`: both rates.
- `closed_loop_realtime_factor`: simulated s per wall s of the closed loop.
- `closed_loop_setup_s`: the one-off set-up left out of those: reference gait synthesis, inverse
  dynamics, model compilation.
- `closed_loop_raw_us_per_tick`: the replay's wall time per control tick (the physics alone);
  `closed_loop_overhead_us_per_tick`: what the closed loop adds per tick (controller, loop, and
  the physics running slower between Python's work: caches).
- `closed_loop_zero_*`: the same with the "zero" controller in assist-on (the loop without a
  controller's cost): the bound on `closed_loop_over_raw` that a free controller would reach.

Each rate is the best of `_REPEATS` runs, the closed loop and the replay taking turns (the
machine is shared).
"""

import dataclasses
import math
import time

import mujoco
import numpy as np

from controllers.gmf import DEFAULT_WEIGHTS
from exosim.gait import gait_family
from exosim.sim import SimConfig, Simulation, build_controller, simulate

_REPEATS = 3


def _recorded_ctrl(simulation: Simulation) -> np.ndarray:
    """(ticks, nu) `ctrl` of each tick of the closed loop of `simulation.config`."""
    config = simulation.config
    controller = build_controller(config)
    sample = simulation.reset()
    controller.reset(config.subject, 1.0 / config.control_rate_hz)
    ctrl = []
    while not simulation.done:
        sample = simulation.step(controller.step(sample)).sample
        ctrl.append(simulation.data.ctrl.copy())
    return np.array(ctrl)


def _replay_s(simulation: Simulation, ctrl: np.ndarray, final_qpos: np.ndarray) -> float:
    """Wall time of raw `mj_step` through the recorded `ctrl`, s."""
    config = simulation.config
    substeps = config.physics_steps_per_tick
    simulation.reset()
    model, data = simulation.model, simulation.data
    start = time.perf_counter()
    for tick_ctrl in ctrl:
        data.ctrl[:] = tick_ctrl
        mujoco.mj_step(model, data, substeps)
    wall_s = time.perf_counter() - start
    assert np.array_equal(data.qpos, final_qpos), "the replay left the closed loop's motion"
    return wall_s


def _rates(config: SimConfig, family, simulation: Simulation) -> tuple[float, float, float]:
    """Best closed-loop and replay wall times, s, and the physics steps of one run."""
    ctrl = _recorded_ctrl(simulation)
    final_qpos = simulation.data.qpos.copy()
    closed_s = raw_s = math.inf
    for _ in range(_REPEATS):
        result = simulate(config, family=family)
        if result.status != "ok":
            raise RuntimeError(f"the benchmark run failed: {result.error}")
        closed_s = min(closed_s, result.wall_s)
        raw_s = min(raw_s, _replay_s(simulation, ctrl, final_qpos))
    steps = len(ctrl) * config.physics_steps_per_tick
    return closed_s, raw_s, steps


def run(quick: bool) -> dict[str, float]:
    uses_gmf = DEFAULT_WEIGHTS.is_file()
    seconds = 5.0 if quick else 20.0
    base = SimConfig(seconds=seconds, condition="assist-on",
                     controller="gmf" if uses_gmf else "oracle")
    start = time.perf_counter()
    family = gait_family(base.subject, (base.speed_m_s,))
    simulation = Simulation(base, family)
    setup_s = time.perf_counter() - start
    results = {"closed_loop_uses_gmf": float(uses_gmf), "closed_loop_setup_s": setup_s}
    variants = {"": base, "zero_": dataclasses.replace(base, controller="zero")}
    if uses_gmf:
        variants["exact_"] = dataclasses.replace(base, controller_params=(("mode", "exact"),))
    for prefix, config in variants.items():
        closed_s, raw_s, steps = _rates(config, family, simulation)
        ticks = steps / config.physics_steps_per_tick
        results |= {f"closed_loop_{prefix}over_raw": raw_s / closed_s,
                    f"closed_loop_{prefix}steps_per_s": steps / closed_s,
                    f"closed_loop_{prefix}realtime_factor": seconds / closed_s,
                    f"closed_loop_{prefix}overhead_us_per_tick": (closed_s - raw_s) / ticks * 1e6}
        results.setdefault("closed_loop_raw_us_per_tick", raw_s / ticks * 1e6)
        results.setdefault("closed_loop_raw_steps_per_s", steps / raw_s)
    return results
