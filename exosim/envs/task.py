"""The hip-exoskeleton walking task, shared by the Gymnasium and dm_control environments.

The environments are thin adapters: everything that defines the task lives here, once.

- Episode: one closed-loop `exosim.sim.Simulation` run of a `SimConfig`; with `randomize` each
  episode draws a new subject and speed (`draw_subject`, `draw_speed`) from the episode's
  generator.
- Action: the exo torque command (left, right) normalised by the exo's peak torque, in [-1, 1]
  (clipped); the motor then limits its rate (`ExoSpec.torque_rate_limit_nm_per_s`). Applied in
  the assist-on condition only: assist-off and no-exo command zero, whatever the action.
- Observation (`HipExoTask.observe`, `observation_names`): the last `history_ticks` encoder
  angles and their velocities (the controllers' causal differentiator, `exosim.sensors`), the
  exo torque applied over the last tick / peak torque, and optionally q = [mass, height].
- Reward (`reward_terms`), per control tick:
      r = -P+ / m  -  w · Σ_side (Δτ_side / (R dt))²
  P+ (W) is the person's positive joint power, Σ_joints max(τ ω, 0), over the sagittal hips, knees
  and ankles at the tick's first physics step (`Tick.person_positive_power_w`), and m the body mass
  (kg): the tick's sample of `exosim simulate`'s `metabolic_proxy_w_per_kg`. Δτ (Nm) is the
  change of the exo torque applied from one tick to the next, R the motor's rate limit (Nm/s) and dt
  the control period (s): each ratio lies in [-1, 1], so the penalty is bounded by 2w. w =
  `torque_rate_weight_w_per_kg` (W/kg).
- Termination: the tick was unstable (`Tick.unstable`); truncation: the protocol's end.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from exosim.cohort import STUDY_HEIGHT_M, STUDY_MASS_KG, STUDY_N_MALE, STUDY_N_SUBJECTS
from exosim.control import EncoderSample
from exosim.model import SIDES
from exosim.protocols import SPEED_RANGE_M_S
from exosim.sensors import Differentiator
from exosim.sim import SimConfig, Simulation, Tick
from exosim.subject import HEIGHT_RANGE_M, MASS_RANGE_KG, SEXES, Subject

ACTION_NAMES = ("hip_flexion_l_torque_command", "hip_flexion_r_torque_command")
"""Action entries: exo torque command / peak torque (dimensionless) on each hip's joint."""
ANGLE_BOUND_RAD = math.pi
"""Observed encoder angles are clipped to ±this, rad (the encoder reads one turn)."""
VELOCITY_BOUND_RAD_S = 20.0
"""Observed hip velocities are clipped to ±this, rad/s (walking stays below about 6 rad/s)."""
TORQUE_RATE_WEIGHT_W_PER_KG = 0.1
"""Default weight w of the torque-rate penalty, W/kg (the proxy at 1.25 m/s is about 1-2 W/kg)."""

# Domain randomisation: the study's cohort (12 men / 8 women, 1.70 ± 0.07 m, 67.8 ± 11.6 kg),
# each draw clipped to ±2 SD and the mass to a BMI of 18.5-30 kg/m² at the drawn height.
_MALE_SHARE = STUDY_N_MALE / STUDY_N_SUBJECTS
_CLIP_SD = 2.0
_BMI_RANGE_KG_PER_M2 = (18.5, 30.0)
_SPEED_STEP_M_S = 0.05
"""Random speeds lie on the study's 0.05 m/s grid."""
_SEED_BOUND = 2**31
"""Drawn seeds (gait style, simulation) lie in [0, this)."""


@dataclass(frozen=True)
class TaskConfig:
    """The task: a base simulation and how episodes, observations and rewards are made.

    Attributes:
        sim: the run of each episode (subject, protocol, speed, seconds, condition, seed, ...);
            its `controller` is unused: the agent's actions command the exo.
        history_ticks: encoder samples in the observation, >= 1 (the newest first).
        observe_body: append q = [mass kg, height m] to the observation.
        torque_rate_weight_w_per_kg: w of the torque-rate penalty, W/kg, >= 0.
        randomize: draw the subject (`draw_subject`), the speed (`draw_speed`) and the
            simulation seed from the episode's generator at every reset.
        speed_range_m_s: (low, high) of the random speeds, m/s, inside `SPEED_RANGE_M_S`.
    """

    sim: SimConfig = dataclasses.field(default_factory=SimConfig)
    history_ticks: int = 10
    observe_body: bool = True
    torque_rate_weight_w_per_kg: float = TORQUE_RATE_WEIGHT_W_PER_KG
    randomize: bool = False
    speed_range_m_s: tuple[float, float] = SPEED_RANGE_M_S

    def __post_init__(self) -> None:
        if isinstance(self.history_ticks, bool) or not isinstance(self.history_ticks, int) \
                or self.history_ticks < 1:
            raise ValueError(f"history_ticks = {self.history_ticks!r} must be an integer >= 1")
        if not 0.0 <= self.torque_rate_weight_w_per_kg < math.inf:
            raise ValueError(f"torque_rate_weight_w_per_kg = "
                             f"{self.torque_rate_weight_w_per_kg!r} W/kg must be finite and >= 0")
        low, high = self.speed_range_m_s
        if not SPEED_RANGE_M_S[0] <= low <= high <= SPEED_RANGE_M_S[1]:
            raise ValueError(f"speed_range_m_s = {self.speed_range_m_s!r} m/s must be (low, high) "
                             f"with {SPEED_RANGE_M_S[0]} <= low <= high <= {SPEED_RANGE_M_S[1]}")

    @property
    def control_period_s(self) -> float:
        """Time of one env step (one control tick), s."""
        return 1.0 / self.sim.control_rate_hz


def draw_subject(rng: np.random.Generator) -> Subject:
    """A person from the study's cohort distribution (see `_MALE_SHARE` and below)."""
    sex = SEXES[0] if rng.random() < _MALE_SHARE else SEXES[1]
    height = _clipped_normal(rng, *STUDY_HEIGHT_M)
    mass = _clipped_normal(rng, *STUDY_MASS_KG)
    mass = float(np.clip(mass, _BMI_RANGE_KG_PER_M2[0] * height**2,
                         _BMI_RANGE_KG_PER_M2[1] * height**2))
    return Subject(height_m=round(height, 3), mass_kg=round(mass, 1), sex=sex,
                   seed=int(rng.integers(_SEED_BOUND)))


def _clipped_normal(rng: np.random.Generator, mean: float, sd: float) -> float:
    return float(np.clip(rng.normal(mean, sd), mean - _CLIP_SD * sd, mean + _CLIP_SD * sd))


def draw_speed(rng: np.random.Generator, speed_range_m_s: tuple[float, float]) -> float:
    """A speed on the 0.05 m/s grid inside `speed_range_m_s`, uniformly, m/s."""
    low, high = speed_range_m_s
    slack = 1e-9  # grid steps: a bound on the grid counts despite rounding
    grid = np.arange(math.ceil(low / _SPEED_STEP_M_S - slack),
                     math.floor(high / _SPEED_STEP_M_S + slack) + 1) * _SPEED_STEP_M_S
    if grid.size == 0:  # a range narrower than the grid step: its middle
        return (low + high) / 2
    return round(float(rng.choice(grid)), 2)


def episode_config(task: TaskConfig, rng: np.random.Generator) -> SimConfig:
    """The simulation of the next episode: `task.sim`, or with `randomize` a fresh draw."""
    if not task.randomize:
        return task.sim
    return dataclasses.replace(task.sim, subject=draw_subject(rng),
                               speed_m_s=draw_speed(rng, task.speed_range_m_s),
                               seed=int(rng.integers(_SEED_BOUND)))


def start_episode(config: SimConfig, current: Simulation | None
                  ) -> tuple[Simulation, EncoderSample]:
    """A reset simulation of `config` (reusing `current` when it runs the same config) and its
    first encoder sample."""
    simulation = current if current is not None and current.config == config \
        else Simulation(config)
    return simulation, simulation.reset()


def observation_names(history_ticks: int, observe_body: bool) -> tuple[tuple[str, str], ...]:
    """(name, unit) of each entry of the flat observation, in order (see the env docstrings)."""
    names = [(f"hip_angle_{side}_rad[t-{k}]", "rad")
             for k in range(history_ticks) for side in SIDES]
    names += [(f"hip_velocity_{side}_rad_s[t-{k}]", "rad/s")
              for k in range(history_ticks) for side in SIDES]
    names += [(f"exo_torque_{side}_of_peak", "1") for side in SIDES]
    if observe_body:
        names += [("body_mass_kg", "kg"), ("height_m", "m")]
    return tuple(names)


@dataclass(frozen=True)
class ObservationBounds:
    """Finite bounds of each observation part (same keys and shapes as `HipExoTask.observe`)."""

    low: dict[str, np.ndarray]
    high: dict[str, np.ndarray]


def observation_bounds(history_ticks: int, observe_body: bool) -> ObservationBounds:
    """The bounds every observation lies in (values are clipped to them)."""
    ones = np.ones((history_ticks, 2))
    high = {"hip_angle_rad": ANGLE_BOUND_RAD * ones,
            "hip_velocity_rad_s": VELOCITY_BOUND_RAD_S * ones, "exo_torque_of_peak": np.ones(2)}
    low = {key: -value for key, value in high.items()}
    if observe_body:
        low["body"] = np.array([MASS_RANGE_KG[0], HEIGHT_RANGE_M[0]])
        high["body"] = np.array([MASS_RANGE_KG[1], HEIGHT_RANGE_M[1]])
    return ObservationBounds(low=low, high=high)


@dataclass(frozen=True)
class RewardTerms:
    """One tick's reward, term by term, W/kg; `total` is their sum.

    Attributes:
        metabolic: -P+ / m, the negated metabolic proxy rate over the tick, W/kg.
        torque_rate: -w Σ (Δτ / (R dt))², the torque-rate penalty, W/kg.
    """

    metabolic: float
    torque_rate: float

    @property
    def total(self) -> float:
        return self.metabolic + self.torque_rate

    def as_info(self) -> dict[str, float]:
        """`reward_<term>` entries, which sum to the reward."""
        return {"reward_metabolic": self.metabolic, "reward_torque_rate": self.torque_rate}


def reward_terms(tick: Tick, previous_torque_nm: np.ndarray, mass_kg: float, dt_s: float,
                 rate_limit_nm_per_s: float, weight_w_per_kg: float) -> RewardTerms:
    """The reward of `tick` (see the module docstring); `previous_torque_nm` (2,) is the exo
    torque applied over the tick before, Nm."""
    step_limit_nm = rate_limit_nm_per_s * dt_s
    squares = sum(((now - before) / step_limit_nm) ** 2 for now, before in  # floats: 2 values
                  zip(tick.exo_torque_nm.tolist(), previous_torque_nm.tolist(), strict=True))
    return RewardTerms(metabolic=-tick.person_positive_power_w / mass_kg,
                       torque_rate=-weight_w_per_kg * squares)


class HipExoTask:
    """The per-episode state of the task: encoder history and the last exo torque.

    `begin(config, sample)` starts an episode; `command_nm(action)` maps an action to the torque
    command for `Simulation.step`; `after_tick(tick)` updates the state and returns the reward
    terms; `info(tick, terms)` gives the per-step metrics; `observe()` the observation parts
    (dict of arrays, see `observation_bounds`); `flat_observation()` those concatenated in
    `observation_names` order.
    """

    def __init__(self, config: TaskConfig) -> None:
        self.config = config
        self.bounds = observation_bounds(config.history_ticks, config.observe_body)
        self._differentiator = Differentiator(config.sim.control_rate_hz)

    def begin(self, config: SimConfig, sample: EncoderSample) -> None:
        """Start of an episode running `config`, whose first encoder reading is `sample`."""
        self.sim_config = config
        self.sample = sample
        self._differentiator.reset()
        angle, velocity = self._reading(sample)
        history = self.config.history_ticks
        self._angles = np.tile(angle, (history, 1))  # (H, 2) rad, newest first
        self._velocities = np.tile(velocity, (history, 1))  # (H, 2) rad/s
        self._torque_nm = np.zeros(2)
        self._body = np.array(config.subject.body_parameters)

    def _reading(self, sample: EncoderSample) -> tuple[np.ndarray, np.ndarray]:
        """(angle rad, velocity rad/s) of a sample, clipped to the bounds; 0 for a joint whose
        encoder has not given a reading yet (NaN)."""
        left, right, velocity_l, velocity_r, _, _ = self._differentiator.step(
            *sample.hip_angle_rad.tolist())
        return (np.array([_bounded(left, ANGLE_BOUND_RAD), _bounded(right, ANGLE_BOUND_RAD)]),
                np.array([_bounded(velocity_l, VELOCITY_BOUND_RAD_S),
                          _bounded(velocity_r, VELOCITY_BOUND_RAD_S)]))

    def command_nm(self, action: np.ndarray) -> np.ndarray:
        """Exo torque command (left, right), Nm, of a normalised action (2,), clipped to [-1, 1];
        zero unless the condition is assist-on."""
        values = np.asarray(action, dtype=float)
        if values.shape != (2,) or not all(map(math.isfinite, pair := values.tolist())):
            raise ValueError(f"action = {action!r} must be 2 finite numbers (left, right hip)")
        if self.sim_config.condition != "assist-on":
            return np.zeros(2)
        peak = self.sim_config.exo.peak_torque_nm
        return np.array([min(max(value, -1.0), 1.0) * peak for value in pair])

    def after_tick(self, tick: Tick) -> RewardTerms:
        """Folds `tick` into the state; its reward terms."""
        exo = self.sim_config.exo
        terms = reward_terms(tick, self._torque_nm, self.sim_config.subject.mass_kg,
                             1.0 / self.sim_config.control_rate_hz, exo.torque_rate_limit_nm_per_s,
                             self.config.torque_rate_weight_w_per_kg)
        self._torque_nm = tick.exo_torque_nm
        self.sample = tick.sample
        angle, velocity = self._reading(tick.sample)
        self._angles[1:], self._angles[0] = self._angles[:-1], angle  # newest first
        self._velocities[1:], self._velocities[0] = self._velocities[:-1], velocity
        return terms

    def _parts(self) -> dict[str, np.ndarray]:
        """The observation parts, as held (not copies)."""
        parts = {"hip_angle_rad": self._angles, "hip_velocity_rad_s": self._velocities,
                 "exo_torque_of_peak": self._torque_nm / self.sim_config.exo.peak_torque_nm}
        if self.config.observe_body:
            parts["body"] = self._body
        return parts

    def observe(self) -> dict[str, np.ndarray]:
        """The observation parts (fresh arrays), within `bounds`."""
        return {name: part.copy() for name, part in self._parts().items()}

    def flat_observation(self) -> np.ndarray:
        """`observe()` concatenated in `observation_names` order."""
        return np.concatenate([part.ravel() for part in self._parts().values()])

    def info(self, tick: Tick, terms: RewardTerms) -> dict[str, float | np.ndarray | str]:
        """Per-step metrics of `tick`, keys with units, and its reward terms."""
        return {
            "time_s": tick.time_s,
            "exo_torque_nm": tick.exo_torque_nm,
            "person_hip_power_w": tick.person_hip_power_w,
            "person_positive_power_w": tick.person_positive_power_w,
            "person_positive_power_w_per_kg": tick.person_positive_power_w
                                              / self.sim_config.subject.mass_kg,
            "support_force_n": tick.support_force_n,
            "unstable_reason": tick.reason,
            **terms.as_info(),
        }

    @staticmethod
    def terminated(tick: Tick) -> bool:
        """The episode failed: the physics went unstable."""
        return tick.unstable


def _bounded(value: float, bound: float) -> float:
    """`value` clipped to ±`bound`; 0 when it is not finite (no reading yet)."""
    return min(max(value, -bound), bound) if math.isfinite(value) else 0.0
