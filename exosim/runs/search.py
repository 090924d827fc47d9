"""Assistance search: per speed, the controller parameters that lower the person's effort most.

For each speed and controller a grid over two parameters (`SPACES`): the mid level's (k, delta)
of tau = lowpass(k · M_hat(t − delta)) for `gmf` and `oracle`, (kappa, delta_t) of delayed-output
feedback for `dof`. Every grid point is one closed-loop assist-on run (`exosim.sim.simulate`),
compared with the assist-off run of the same person, speed, seed and duration:

    change = 100 (proxy_on / proxy_off − 1) %   of `metabolic_proxy_w_per_kg`

(negative: the assistance saves the person positive joint work; the sign convention of every
change exosim reports, `exosim sweep`'s too). The best point is the one of the lowest change.
`refine` rounds add a 3 × 3
grid of half the previous step around the best point so far (within the searched span, delays
on whole control ticks). The reference point (the study's k = 0.15, delta = 0.3 s; dof's
defaults) is always run too. The study found its delay by trial on people; this finds the best
one in simulation, for the simulation's person: `exosim.sim`'s human model takes the applied exo
torque off its own hip torque at once and never changes its gait, so a larger well-timed
assistance always saves more, and the gain's optimum lies at the edge of any grid that stays
within the motors' peak torque; the delay's optimum is the finding.

The output folder (every file written atomically; restarted, the search skips finished cells,
`exosim.runs.cells.CellStore`):

| path | what |
|---|---|
| `search.json` | the last search's config |
| `cells/<key>.json` | one finished run: its config and `exosim.runs.cells.CellResult` |
| `search.csv`, `summary.md`, `heatmap_<speed>.png` | the report (`exosim.runs.search_report`) |
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from exosim.control import make_controller
from exosim.files import check_outputs, write_json_atomic
from exosim.gait import GaitFamily
from exosim.runs import cells, grids
from exosim.runs.cells import CellResult, cell_key
from exosim.runs.executors import Executor, LocalExecutor
from exosim.runs.grids import DECIMALS
from exosim.sim import SimConfig
from exosim.sim.config import ASSIST_OFF, ASSIST_ON
from exosim.subject import DEFAULT_SUBJECT, Subject

FORMAT = "exosim-search"
FORMAT_VERSION = 2
CONFIG_FILE = "search.json"
DEFAULT_SECONDS = 10.0
"""Per cell, s: 8 s measured after the settling time, about 7 strides at 1.25 m/s."""
MAX_VALUES = 100
"""Most values per searched parameter."""
STAGES = ("grid", "refine", "reference")
PROXY = "metabolic_proxy_w_per_kg"


@dataclass(frozen=True)
class SearchSpace:
    """The two parameters searched for a family of controllers: a gain and a delay.

    Attributes:
        gain_param: the controller's keyword for the gain ("gain_k" or "kappa_nm").
        gain_name, gain_unit, gain_option: its symbol, unit ("" or "Nm") and CLI option.
        delay_name, delay_option: the delay's symbol and CLI option (keyword "delay_s", s).
        default_gains, default_delays: the default grids (`parse_values` text).
        reference: the (gain, delay) run beside the grid; `reference_name` names it.
    """

    gain_param: str
    gain_name: str
    gain_unit: str
    gain_option: str
    delay_name: str
    delay_option: str
    default_gains: str
    default_delays: str
    reference: tuple[float, float]
    reference_name: str

    @property
    def gain_label(self) -> str:
        return self.gain_name + (f", {self.gain_unit}" if self.gain_unit else "")

    @property
    def delay_label(self) -> str:
        return f"{self.delay_name}, s"

    def describe(self, gain: float, delay_s: float) -> str:
        """E.g. "k = 0.15, delta = 0.3 s"."""
        unit = f" {self.gain_unit}" if self.gain_unit else ""
        return f"{self.gain_name} = {gain:g}{unit}, {self.delay_name} = {delay_s:g} s"


MID_LEVEL = SearchSpace("gain_k", "k", "", "--k", "delta", "--delta", "0:0.3:0.05",
                        "0:0.5:0.1", (0.15, 0.3), "study")
"""`controllers.midlevel.AssistanceParams`: assistance ratio k and delay delta."""
DELAYED_OUTPUT_FEEDBACK = SearchSpace("kappa_nm", "kappa", "Nm", "--kappa", "delta_t", "--delay",
                                      "0:20:5", "0:0.5:0.1", (10.0, 0.25), "default")
"""`controllers.dof.DelayedOutputFeedback`: feedback gain kappa and delay delta_t."""
SPACES = {"gmf": MID_LEVEL, "oracle": MID_LEVEL, "dof": DELAYED_OUTPUT_FEEDBACK}
"""Controllers the search knows, by registered name."""


# --- the grid ---------------------------------------------------------------------------------
def parse_values(text: str, option: str) -> tuple[float, ...]:
    """A grid option's values (`grids.parse_values`), ascending, at most `MAX_VALUES`."""
    return tuple(sorted(grids.parse_values(text, option, max_values=MAX_VALUES)))


_GRID_FIELDS = ("k_values", "delta_values_s", "kappa_values_nm", "delta_t_values_s")


def _control_period_s() -> float:
    return 1.0 / SimConfig.control_rate_hz


def check_on_ticks(option: str, delays_s: tuple[float, ...]) -> None:
    """ValueError naming `option` unless every delay, s, is a whole number of control ticks."""
    period = _control_period_s()
    off_tick = [d for d in delays_s if abs(d / period - round(d / period)) >= 1e-6]
    if off_tick:
        raise ValueError(f"{option}: {off_tick} s are not whole control ticks ({period:g} s at "
                         f"{SimConfig.control_rate_hz:g} Hz)")


@dataclass(frozen=True)
class SearchConfig:
    """One assistance search.

    Attributes:
        controllers: registered names, each in `SPACES`, distinct.
        speeds_m_s: belt speeds, m/s, each in [0.5, 1.85], distinct.
        k_values, delta_values_s: the gmf/oracle grid (k; delta, s), each non-empty, distinct
            (stored sorted).
        kappa_values_nm, delta_t_values_s: the dof grid (kappa, Nm; delta_t, s), the same.
        seconds: duration of each run, s, more than the settling time (2 s).
        refine: rounds of refinement around the best point, >= 0.
        subject: the person (its seed picks the gait style); seed: seeds each run.

    Delays must be whole control ticks (0.01 s at 100 Hz: the controllers round them). Every
    controller is built at the corners of its grid, so values it refuses (|k| > 1, a negative
    delay, missing GMF weights) raise ValueError here, before any run.
    """

    controllers: tuple[str, ...] = ("oracle",)
    speeds_m_s: tuple[float, ...] = (1.25,)
    k_values: tuple[float, ...] = parse_values(MID_LEVEL.default_gains, "--k")
    delta_values_s: tuple[float, ...] = parse_values(MID_LEVEL.default_delays, "--delta")
    kappa_values_nm: tuple[float, ...] = parse_values(DELAYED_OUTPUT_FEEDBACK.default_gains,
                                                      "--kappa")
    delta_t_values_s: tuple[float, ...] = parse_values(DELAYED_OUTPUT_FEEDBACK.default_delays,
                                                       "--delay")
    seconds: float = DEFAULT_SECONDS
    refine: int = 0
    subject: Subject = DEFAULT_SUBJECT
    seed: int = 0

    def __post_init__(self) -> None:
        controllers = tuple(self.controllers)
        if not controllers or len(set(controllers)) < len(controllers):
            raise ValueError(f"SearchConfig.controllers = {controllers!r} must be non-empty and "
                             f"distinct")
        object.__setattr__(self, "controllers", controllers)
        unknown = [c for c in self.controllers if c not in SPACES]
        if unknown:
            raise ValueError(f"SearchConfig.controllers: {unknown} cannot be searched; allowed: "
                             f"{', '.join(SPACES)}")
        object.__setattr__(self, "speeds_m_s",
                           cells.check_speeds("SearchConfig.speeds_m_s", self.speeds_m_s))
        object.__setattr__(self, "seconds",
                           cells.check_seconds("SearchConfig.seconds", self.seconds))
        if isinstance(self.refine, bool) or not isinstance(self.refine, int) or self.refine < 0:
            raise ValueError(f"SearchConfig.refine = {self.refine!r} must be an integer >= 0")
        for name in _GRID_FIELDS:
            values = [round(float(v), DECIMALS) for v in getattr(self, name)]
            if not values or not all(map(math.isfinite, values)) \
                    or len(set(values)) < len(values):
                raise ValueError(f"SearchConfig.{name} = {getattr(self, name)!r} must be "
                                 f"non-empty, finite and distinct")
            object.__setattr__(self, name, tuple(sorted(values)))
        for space, _, delays in {(SPACES[c], *self._grid_fields(SPACES[c]))
                                 for c in self.controllers}:
            check_on_ticks(space.delay_option, delays)
        for controller in self.controllers:
            self._check_accepted(controller)

    def _grid_fields(self, space: SearchSpace) -> tuple[tuple[float, ...], tuple[float, ...]]:
        if space is MID_LEVEL:
            return self.k_values, self.delta_values_s
        return self.kappa_values_nm, self.delta_t_values_s

    def grid(self, controller: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(gains, delays in s) searched for `controller`."""
        return self._grid_fields(SPACES[controller])

    def _check_accepted(self, controller: str) -> None:
        """Builds `controller` at the grid's corners (its own checks are intervals)."""
        space = SPACES[controller]
        gains, delays = self.grid(controller)
        for gain in {gains[0], gains[-1]}:
            for delay in {delays[0], delays[-1]}:
                try:
                    make_controller(controller, **{space.gain_param: gain, "delay_s": delay})
                except Exception as error:
                    raise ValueError(
                        f"{space.gain_option} / {space.delay_option}: controller {controller!r} "
                        f"refuses {space.describe(gain, delay)}: {type(error).__name__}: "
                        f"{error}") from None

    def to_dict(self) -> dict[str, Any]:
        """What `search.json` holds."""
        return {"format": FORMAT, "format_version": FORMAT_VERSION, **asdict(self),
                "subject": {**asdict(self.subject), "name": self.subject.label}}


# --- cells ------------------------------------------------------------------------------------
def assist_off_config(config: SearchConfig, speed_m_s: float) -> SimConfig:
    """The assist-off run every assist-on point at `speed_m_s` is compared with."""
    return SimConfig(subject=config.subject, speed_m_s=speed_m_s, seconds=config.seconds,
                     condition=ASSIST_OFF, controller=cells.NO_CONTROLLER, seed=config.seed)


def assist_on_config(config: SearchConfig, controller: str, speed_m_s: float, gain: float,
                     delay_s: float) -> SimConfig:
    """The run of one grid point."""
    return SimConfig(subject=config.subject, speed_m_s=speed_m_s, seconds=config.seconds,
                     condition=ASSIST_ON, controller=controller,
                     controller_params=((SPACES[controller].gain_param, gain),
                                        ("delay_s", delay_s)),
                     seed=config.seed)


def grid_points(config: SearchConfig, controller: str) -> dict[tuple[float, float], str]:
    """The (gain, delay) points run first and their stage: the grid ("grid"), then the
    reference point ("reference") unless it is on the grid."""
    gains, delays = config.grid(controller)
    points = {(g, d): "grid" for g in gains for d in delays}
    return points | {p: "reference" for p in [SPACES[controller].reference] if p not in points}


def refinement(best: tuple[float, float], steps: tuple[float, float],
               span: tuple[tuple[float, float], tuple[float, float]],
               ) -> list[tuple[float, float]]:
    """The 3 × 3 points best ± step (gain, delay) within `span` ((low, high) per parameter),
    delays rounded to whole control ticks, without `best` itself and without repeats.

    A step of 0 (a parameter with one value) keeps that parameter at the best value."""
    axes = []
    for value, step, (low, high) in zip(best, steps, span, strict=True):
        axes.append(sorted({round(min(max(value + s * step, low), high), DECIMALS)
                            for s in (-1, 0, 1)}))
    period = _control_period_s()
    delays = sorted({round(round(d / period) * period, DECIMALS) for d in axes[1]})
    return [(g, d) for g in axes[0] for d in delays if (g, d) != best]


def _step(values: tuple[float, ...]) -> float:
    """Smallest spacing of sorted `values`; 0 for one value."""
    return float(np.diff(values).min()) if len(values) > 1 else 0.0


def _run_on_family(item: tuple[SimConfig, GaitFamily]) -> CellResult:
    """One executor task: `cells.run_cell` of (run, its speed's family)."""
    return cells.run_cell(*item)


# --- results ----------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Point:
    """One assist-on run of the search and its change vs assist-off.

    Attributes:
        controller, speed_m_s (m/s), gain (k, or kappa in Nm), delay_s (s), stage (`STAGES`).
        result: the run's `CellResult`.
        off_proxy_w_per_kg: the matching assist-off run's proxy, W/kg (NaN unless it is ok).
    """

    controller: str
    speed_m_s: float
    gain: float
    delay_s: float
    stage: str
    result: CellResult
    off_proxy_w_per_kg: float

    @property
    def proxy_w_per_kg(self) -> float:
        return self.result.metrics[PROXY] if self.result.status == "ok" else math.nan

    @property
    def change_w_per_kg(self) -> float:
        """Proxy on − off, W/kg (negative: a saving)."""
        return self.proxy_w_per_kg - self.off_proxy_w_per_kg

    @property
    def change_pct(self) -> float:
        """100 (on / off − 1) % (negative: a saving); NaN unless both runs are ok."""
        return 100.0 * self.change_w_per_kg / self.off_proxy_w_per_kg


@dataclass(frozen=True, eq=False)
class SearchOutcome:
    """A finished `run_search`.

    Attributes:
        folder, config: where and what.
        off: speed → the assist-off `CellResult`.
        points: every assist-on point, by controller, speed, stage.
        ran, skipped: cells run now and cells found finished; wall_s: this call's time, s.
    """

    folder: Path
    config: SearchConfig
    off: dict[float, CellResult]
    points: tuple[Point, ...]
    ran: int
    skipped: int
    wall_s: float

    def at(self, controller: str, speed_m_s: float) -> list[Point]:
        """The points of one controller at one speed."""
        return [p for p in self.points
                if p.controller == controller and p.speed_m_s == speed_m_s]

    def best(self, controller: str, speed_m_s: float) -> Point | None:
        """The point with the lowest change, the largest saving (None when no point is ok)."""
        ok = [p for p in self.at(controller, speed_m_s) if math.isfinite(p.change_pct)]
        return min(ok, key=lambda p: p.change_pct) if ok else None

    def reference(self, controller: str, speed_m_s: float) -> Point:
        """The reference point (`SearchSpace.reference`)."""
        wanted = SPACES[controller].reference
        return next(p for p in self.at(controller, speed_m_s) if (p.gain, p.delay_s) == wanted)


# --- the search -------------------------------------------------------------------------------
@dataclass
class _Cells:
    """The search's runs so far, by cell key, and how many ran or were found."""

    store: cells.CellStore
    subject: Subject
    executor: Executor
    progress: bool
    results: dict[str, CellResult]
    ran: int = 0
    skipped: int = 0
    families: dict[float, GaitFamily] = field(default_factory=dict)  # kept across the stages

    def run(self, runs: list[SimConfig], stage: str) -> None:
        """Loads or simulates every run of `runs` not yet in `results`."""
        todo: dict[str, SimConfig] = {}
        for run in runs:
            key = cell_key(run)
            if key in self.results or key in todo:
                continue
            stored = self.store.load(run)
            if stored is None:
                todo[key] = run
            else:
                self.results[key] = stored
                self.skipped += 1
        if not todo:
            return
        wanted = sorted({run.speed_m_s for run in todo.values()} - set(self.families))
        self.families.update((speed, family) for (_, speed), family in
                             self.executor.map_unordered(cells.speed_family,
                                                         [(self.subject, v) for v in wanted]))
        items = [(run, self.families[run.speed_m_s]) for run in todo.values()]
        with tqdm(total=len(items), unit="cell", desc=f"search ({stage})",
                  disable=not self.progress) as bar:
            for (run, _), result in self.executor.map_unordered(_run_on_family, items):
                self.store.store(run, result, f"{run.controller} {run.speed_m_s:g} m/s")
                self.results[cell_key(run)] = result
                self.ran += 1
                bar.update()


def _outcome(config: SearchConfig, found: _Cells,
             stages: dict[tuple[str, float, float, float], str], start: float) -> SearchOutcome:
    off = {v: found.results[cell_key(assist_off_config(config, v))] for v in config.speeds_m_s}
    off_proxy = {v: r.metrics[PROXY] if r.status == "ok" else math.nan for v, r in off.items()}
    points = tuple(
        Point(c, v, g, d, stage, found.results[cell_key(assist_on_config(config, c, v, g, d))],
              off_proxy[v])
        for (c, v, g, d), stage in stages.items())
    return SearchOutcome(found.store.folder, config, off, points, found.ran, found.skipped,
                         time.perf_counter() - start)


def run_search(config: SearchConfig, folder: str | Path, executor: Executor | None = None,
               progress: bool = True) -> SearchOutcome:
    """Runs the search (the module docstring) into `folder`, resuming there; its report is
    `exosim.runs.search_report.write_report` of the outcome.

    Args:
        executor: where runs go (default `LocalExecutor()`: one process per core); each speed's
            gait family is synthesised once, on the executor too, and sent with its runs.
        progress: progress bars, one step per run.

    Raises:
        ValueError: `folder` is a file or cannot be written (`exosim.files.check_outputs`).
    """
    start = time.perf_counter()
    folder = Path(folder)
    check_outputs(folders={"--out": folder})
    write_json_atomic(folder / CONFIG_FILE, config.to_dict())
    found = _Cells(cells.CellStore(folder), config.subject, executor or LocalExecutor(),
                   progress, {})
    stages: dict[tuple[str, float, float, float], str] = {}
    for controller in config.controllers:
        for speed in config.speeds_m_s:
            for point, stage in grid_points(config, controller).items():
                stages[(controller, speed, *point)] = stage
    runs = [assist_off_config(config, v) for v in config.speeds_m_s]
    runs += [assist_on_config(config, *key) for key in stages]
    found.run(runs, "grid")
    for round_ in range(1, config.refine + 1):
        outcome = _outcome(config, found, stages, start)
        new = []
        for controller in config.controllers:
            gains, delays = config.grid(controller)
            steps = (_step(gains) / 2**round_, _step(delays) / 2**round_)
            span = ((gains[0], gains[-1]), (delays[0], delays[-1]))
            for speed in config.speeds_m_s:
                best = outcome.best(controller, speed)
                if best is None:
                    continue
                for point in refinement((best.gain, best.delay_s), steps, span):
                    key = (controller, speed, *point)
                    if key not in stages:
                        stages[key] = "refine"
                        new.append(assist_on_config(config, *key))
        found.run(new, f"refine {round_}")
    return _outcome(config, found, stages, start)
