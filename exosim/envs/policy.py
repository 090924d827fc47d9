"""Any registered `Controller` run as the policy of `HipExoEnv`: the same run as `simulate`.

Each tick the controller maps the env's encoder sample (`HipExoEnv.sample`) to a torque command,
Nm, which enters the env as the normalised action command / peak torque; a controller that
estimates hip moments has its estimate logged (`HipExoEnv.log_estimate`). The result, metrics
included, is `exosim.sim.simulate`'s for the same config.
"""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from exosim.control import Controller
from exosim.envs.hip_exo import HipExoEnv
from exosim.sim import MomentEstimator, SimConfig, SimResult, build_controller


def run_controller(config: SimConfig, controller: Controller | None = None,
                   progress: bool = False) -> SimResult:
    """Runs `config` through `HipExoEnv` with `controller` as the policy (default: the config's,
    as `simulate` builds it: `exosim.sim.build_controller`) in assist-on; in assist-off and no-exo
    the env commands zero and no controller runs. The finished run's `SimResult`."""
    env = HipExoEnv(config)
    env.reset()
    assisting = config.condition == "assist-on"
    if assisting and controller is None:
        controller = build_controller(config)
    if assisting:
        controller.reset(config.subject, 1.0 / config.control_rate_hz)
    peak_nm = config.exo.peak_torque_nm
    zero = np.zeros(2)
    estimates = isinstance(controller, MomentEstimator)
    with tqdm(total=len(env.simulation.trajectory) - 1, disable=not progress, unit="tick",
              desc=f"policy {config.controller if assisting else config.condition}") as bar:
        while True:
            action = controller.step(env.sample) / peak_nm if assisting else zero
            if estimates:
                env.log_estimate(controller.last_estimate_nm_per_kg)
            _, _, terminated, truncated, _ = env.step(action)
            bar.update()
            if terminated or truncated:
                return env.simulation.result()
