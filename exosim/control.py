"""What a controller sees and returns, and the registry that finds controllers by name.

A controller maps encoder readings to exo torque commands, one call per control tick. `exosim`
never imports the `controllers` package: controllers register under the entry-point group
`exosim.controllers` (declared in `pyproject.toml`), so a user's own controller plugs in the same
way and a worker process can rebuild any controller from `(name, params)`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, Protocol, runtime_checkable

import numpy as np

from exosim.subject import Subject

ENTRY_POINT_GROUP = "exosim.controllers"


@dataclass(frozen=True)
class EncoderSample:
    """One control tick's inputs.

    Attributes:
        time_s: time of the reading, s.
        hip_angle_rad: measured hip flexion angles (left, right), rad, shape (2,); NaN where a
            reading was dropped.
        hip_moment_true_nm_per_kg: privileged ground truth (left, right) of the person's total hip
            flexion moment, Nm/kg, for the oracle controller only; None when unavailable.
    """

    time_s: float
    hip_angle_rad: np.ndarray
    hip_moment_true_nm_per_kg: np.ndarray | None = None


@runtime_checkable
class Controller(Protocol):
    """Maps encoder samples to hip flexion torque commands (left, right), Nm."""

    def reset(self, subject: Subject, dt: float) -> None:
        """Start of a run: the wearer and the control period `dt` in s."""

    def step(self, sample: EncoderSample) -> np.ndarray:
        """The torque command (left, right) in Nm for this tick, shape (2,)."""


def available_controllers() -> tuple[str, ...]:
    """Names of the registered controllers."""
    return tuple(sorted(ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)))


def controller_factory(name: str) -> Callable[..., Controller]:
    """The factory (class or function) registered as controller `name`."""
    found = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
    if not found:
        raise ValueError(f"controller {name!r} is not registered; available: "
                         f"{', '.join(available_controllers()) or 'none'}")
    return found[0].load()


def make_controller(name: str, **params: Any) -> Controller:
    """Builds the controller registered as `name` with keyword `params`."""
    return controller_factory(name)(**params)
