"""What one closed-loop run is: `SimConfig`, validated on construction, and the run's conditions.

`no-exo` is the model without the exo, `assist-off` the exo worn with a zero command (its mass,
rotor inertia, damping and friction act), `assist-on` a controller found by name
(`exosim.control.make_controller`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from exosim.control import available_controllers
from exosim.exo import ExoSpec
from exosim.protocols import SPEED_RANGE_M_S
from exosim.sim.faults import Fault
from exosim.subject import DEFAULT_SUBJECT, Subject

CONDITIONS = ("no-exo", "assist-off", "assist-on")
NO_EXO, ASSIST_OFF, ASSIST_ON = CONDITIONS
PHYSICS_RATE_RANGE_HZ = (500.0, 20000.0)
CONTROL_RATE_RANGE_HZ = (50.0, 1000.0)
MAX_TICKS = 360_000
"""Most control ticks of one run (an hour at 100 Hz), checked before anything is allocated: each
tick keeps about `_BYTES_PER_TICK` of arrays, so a run at the cap holds about 0.7 GB."""
_BYTES_PER_TICK = 2_000
"""Arrays kept per control tick, bytes: the reference trajectory (~540), its targets (~200) and
the logs (~680) of the default model, rounded up."""


@dataclass(frozen=True)
class SimConfig:
    """One closed-loop run.

    Attributes:
        subject: the person (its seed also picks the gait style).
        protocol: "constant", "study", "start-stop" or "short" (`exosim.protocols.make_protocol`).
        speed_m_s: belt speed of "constant" and the held speed of "start-stop", m/s.
        seconds: duration of "constant" (and the hold of "start-stop"), s; at most
            `MAX_TICKS` control ticks.
        condition: "no-exo", "assist-off" (exo worn, zero command) or "assist-on".
        controller: registered controller name (`exosim.control.make_controller`) for assist-on.
        controller_params: keyword parameters of the controller, as (name, value) pairs.
        exo: the device worn in assist-off and assist-on.
        physics_rate_hz: MuJoCo step rate, Hz, in [500, 20000], a multiple of the control rate.
        control_rate_hz: encoder sampling and torque command rate, Hz, in [50, 1000].
        adaptation: share of the exo torque the person takes off their own hip torque, in [0, 1]
            (1: full adaptation, the kinematics stay on reference while the effort changes).
        settle_s: initial time left out of the metrics, s.
        seed: seeds encoder noise and every other random choice of the run.
        stiffness_scale: multiplies the person's PD gains (1: the model's), > 0.
        faults: faults injected into the loop (`exosim.sim.faults`), each over its own span.
    """

    subject: Subject = DEFAULT_SUBJECT
    protocol: str = "constant"
    speed_m_s: float = 1.25
    seconds: float = 20.0
    condition: str = ASSIST_ON
    controller: str = "gmf"
    controller_params: tuple[tuple[str, Any], ...] = ()
    exo: ExoSpec = field(default_factory=ExoSpec)
    physics_rate_hz: float = 1000.0
    control_rate_hz: float = 100.0
    adaptation: float = 1.0
    settle_s: float = 2.0
    seed: int = 0
    stiffness_scale: float = 1.0
    faults: tuple[Fault, ...] = ()

    def __post_init__(self) -> None:
        if self.condition not in CONDITIONS:
            raise ValueError(f"SimConfig.condition = {self.condition!r}; allowed: {CONDITIONS}")
        if self.condition == ASSIST_ON and self.controller not in available_controllers():
            raise ValueError(f"SimConfig.controller = {self.controller!r} is not registered; "
                             f"available: {available_controllers()}")
        _check_range("physics_rate_hz", self.physics_rate_hz, PHYSICS_RATE_RANGE_HZ, "Hz")
        _check_range("control_rate_hz", self.control_rate_hz, CONTROL_RATE_RANGE_HZ, "Hz")
        ratio = self.physics_rate_hz / self.control_rate_hz
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"SimConfig.physics_rate_hz = {self.physics_rate_hz!r} Hz must be a "
                             f"whole multiple of control_rate_hz = {self.control_rate_hz!r} Hz")
        _check_range("adaptation", self.adaptation, (0.0, 1.0), "")
        _check_range("speed_m_s", self.speed_m_s, SPEED_RANGE_M_S, "m/s")
        _check_range("seconds", self.seconds, (0.0, math.inf), "s")
        ticks = self.seconds * self.control_rate_hz
        if ticks > MAX_TICKS:
            raise ValueError(
                f"SimConfig.seconds = {self.seconds!r} s is {ticks:.3g} control ticks at "
                f"{self.control_rate_hz:g} Hz, about {ticks * _BYTES_PER_TICK / 1e9:.3g} GB of "
                f"arrays; a run keeps at most {MAX_TICKS} ticks "
                f"({MAX_TICKS / self.control_rate_hz:g} s at this rate, about "
                f"{MAX_TICKS * _BYTES_PER_TICK / 1e9:.1g} GB)")
        _check_range("settle_s", self.settle_s, (0.0, math.inf), "s")
        _check_range("stiffness_scale", self.stiffness_scale, (0.0, math.inf), "")
        if self.stiffness_scale == 0:
            raise ValueError("SimConfig.stiffness_scale = 0 must be > 0")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"SimConfig.seed = {self.seed!r} must be an integer")
        if not isinstance(self.faults, tuple) or not all(isinstance(f, Fault) for f in self.faults):
            raise ValueError(f"SimConfig.faults = {self.faults!r} must be a tuple of "
                             "exosim.sim.faults.Fault")

    @property
    def params(self) -> dict[str, Any]:
        """`controller_params` as a dict."""
        return dict(self.controller_params)

    @property
    def physics_steps_per_tick(self) -> int:
        """Physics steps in one control tick."""
        return round(self.physics_rate_hz / self.control_rate_hz)

    @property
    def wears_exo(self) -> bool:
        """True in assist-off and assist-on."""
        return self.condition != NO_EXO

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly copy (subject and exo as dicts, params as a dict, faults as a list of
        dicts: equal to itself after a JSON round trip, as the cell store compares)."""
        out = asdict(self)
        out["controller_params"] = self.params
        out["faults"] = list(out["faults"])
        return out


def _check_range(name: str, value: float, allowed: tuple[float, float], unit: str) -> None:
    """ValueError naming `name` unless `value` is a number (not a bool) in `allowed`."""
    low, high = allowed
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"SimConfig.{name} = {value!r} must be a number (int or float), not "
                         f"{type(value).__name__}")
    if not low <= value <= high:  # also rejects NaN
        raise ValueError(f"SimConfig.{name} = {value!r} {unit} must lie in [{low}, {high}] {unit}")

