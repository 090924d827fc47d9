"""Closed-loop treadmill simulation: the person, the exoskeleton, a controller.

- `exosim.sim.config`: `SimConfig`, one run, and its conditions (no-exo / assist-off / assist-on).
- `exosim.sim.plant`: the subject's treadmill model with the person's, the support's and the exo's
  actuators and the feet's force sensors, and named accessors for its state.
- `exosim.sim.simulation`: the loop (`Simulation`, one control tick at a time; `simulate`, a whole
  run) and `build_controller`.
- `exosim.sim.result`: `Tick` and `SimResult`; `exosim.sim.metrics`: `METRIC_KEYS` of a run.
- `exosim.sim.faults`: `Fault`, encoder and motor faults injected into the loop, and their metrics.
"""

from exosim.sim.config import CONDITIONS, SimConfig
from exosim.sim.faults import Fault
from exosim.sim.metrics import METRIC_KEYS
from exosim.sim.result import SimResult, Tick
from exosim.sim.simulation import MomentEstimator, Simulation, build_controller, simulate

__all__ = ["CONDITIONS", "METRIC_KEYS", "Fault", "MomentEstimator", "SimConfig", "SimResult",
           "Simulation", "Tick", "build_controller", "simulate"]
