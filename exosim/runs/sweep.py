"""Speed sweeps: every subject × speed × condition cell of one controller, resumable.

A `SweepConfig` expands into cells (`Cell`: one closed-loop run of `exosim.sim.simulate`).
`run_sweep` runs the cells not yet done on an executor (`exosim.runs.executors`: a local process
pool or Ray tasks) and writes, in the output folder:

| path | what |
|---|---|
| `sweep.json` | the sweep's config; a folder holding another sweep's is refused |
| `cells/<key>.json` | one finished cell (`exosim.runs.cells`) |
| `results.csv`, `results.parquet` | one row per finished cell, in cell order (`row_columns`) |
| `recordings/<cell>.rrd` | with `record=True`: each cell's Rerun recording (`exosim.recording`) |
| `summary.md`, `*.png` | the proxy reductions and plots (`exosim.runs.sweep_report.write_report`) |

The cells of one person and speed are one task (`run_group`: one gait-cycle synthesis for all).
Every file is written atomically, each cell's by the calling process as soon as its task returns
(Ray workers on other machines need no shared file system), and `results.csv` is rebuilt after
every task, so a killed sweep loses at most the tasks that were running. Restarted with the same
config it skips the finished cells (`exosim.runs.cells.CellStore`).
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from functools import cached_property
from io import BytesIO
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.csv
import pyarrow.parquet
from tqdm import tqdm

from exosim.cohort import sample_cohort
from exosim.control import available_controllers, make_controller
from exosim.files import check_outputs, write_bytes_atomic, write_json_atomic
from exosim.protocols import SPEED_RANGE_M_S
from exosim.runs.cells import (
    NO_CONTROLLER,
    CellResult,
    CellStore,
    cell_key,
    check_seconds,
    check_speeds,
    error_result,
    run_cell,
    speed_family,
)
from exosim.runs.executors import Executor, LocalExecutor
from exosim.runs.grids import parse_values
from exosim.sim import CONDITIONS, METRIC_KEYS, SimConfig
from exosim.sim.config import ASSIST_ON
from exosim.subject import DEFAULT_SUBJECT, Subject

FORMAT = "exosim-sweep"
FORMAT_VERSION = 2
CONFIG_FILE = "sweep.json"
RECORDINGS_DIR = "recordings"
DEFAULT_SPEEDS = "0.5:1.85:0.05"
DEFAULT_SECONDS = 30.0
"""Per cell, s: 26 complete strides after the settling time at 1.25 m/s (14 at 0.5, 32 at 1.85),
and the default sweep in about a minute on 2 idle cores (see the README)."""
HEADLINE_METRICS = ("metabolic_proxy_w_per_kg", "hip_positive_work_j_per_kg_per_stride",
                    "peak_assist_stance_nm", "peak_assist_swing_nm", "moment_rmse_nm_per_kg",
                    "support_force_rms_bw", "tracking_rms_deg", "n_strides")
"""The metrics first in a results row; the other `exosim.sim.METRIC_KEYS` follow."""
SUBJECT_FILE_COLUMNS = ("name", "height_m", "mass_kg", "sex", "seed")
"""Columns of a subjects CSV: height_m and mass_kg required; name (default: the row's label),
sex (default male) and seed (gait style, default 0) optional."""


# --- parsing the command's arguments ------------------------------------------------------------
def parse_speeds(text: str, option: str = "--speeds") -> tuple[float, ...]:
    """Speeds, m/s, in the order given, from "start:stop:step" and/or comma-separated values
    (`exosim.runs.grids.parse_values`), each in [0.5, 1.85]; ValueError naming `option` and the
    bad item."""
    return parse_values(text, option, "m/s", SPEED_RANGE_M_S, example=DEFAULT_SPEEDS)


def read_subjects(path: str | Path) -> tuple[Subject, ...]:
    """The people of a subjects CSV (`SUBJECT_FILE_COLUMNS`), one per row.

    Raises:
        ValueError: an unknown or missing column, a bad value (naming the line), no rows, or two
            people with one name.
    """
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        rows = list(reader)
        columns = list(reader.fieldnames or ())
    unknown = [c for c in columns if c not in SUBJECT_FILE_COLUMNS]
    if unknown:
        raise ValueError(f"{path}: unknown column(s) {unknown}; allowed: "
                         f"{', '.join(SUBJECT_FILE_COLUMNS)} (height_m and mass_kg required)")
    missing = [c for c in ("height_m", "mass_kg") if c not in columns]
    if missing:
        raise ValueError(f"{path}: the header {columns or '(none)'} needs height_m and mass_kg "
                         f"(missing: {missing})")
    if not rows:
        raise ValueError(f"{path}: the header {columns} is complete but no person follows; give "
                         f"at least one row, one per person")
    subjects = []
    for line, row in enumerate(rows, start=2):
        try:
            subjects.append(Subject(
                height_m=float(row["height_m"]), mass_kg=float(row["mass_kg"]),
                sex=row.get("sex") or "male", name=row.get("name") or None,
                seed=int(row.get("seed") or 0)))
        except (ValueError, TypeError) as error:
            raise ValueError(f"{path}, line {line}: {error}") from None
    return tuple(subjects)


def resolve_subjects(spec: str) -> tuple[Subject, ...]:
    """"default" (`DEFAULT_SUBJECT`), "study" (the study's 20 people, `exosim.cohort`) or a
    subjects CSV (`read_subjects`)."""
    if spec == "default":
        return (DEFAULT_SUBJECT,)
    if spec == "study":
        return tuple(sample_cohort())
    if not Path(spec).is_file():
        raise ValueError(f"--subjects {spec!r} is not 'default', 'study' or an existing CSV file")
    return read_subjects(spec)


# --- what a sweep is -----------------------------------------------------------------------------
def _subject_dict(subject: Subject) -> dict[str, Any]:
    return {**asdict(subject), "name": subject.label}


@dataclass(frozen=True)
class Cell:
    """One run of a sweep: a person at one speed in one condition.

    Attributes:
        subject: the person; speed_m_s: belt speed, m/s; seconds: duration, s.
        condition: "no-exo", "assist-off" or "assist-on".
        controller: the assist-on controller's registered name; `NO_CONTROLLER` otherwise.
    """

    subject: Subject
    speed_m_s: float
    condition: str
    controller: str
    seconds: float

    def sim_config(self) -> SimConfig:
        """The run (`exosim.sim`), every other setting at its default."""
        return SimConfig(subject=self.subject, speed_m_s=self.speed_m_s, seconds=self.seconds,
                         condition=self.condition, controller=self.controller)

    @cached_property
    def key(self) -> str:
        """The run's cell key (`exosim.runs.cells.cell_key`; computed once: building the config
        looks up the controller registry)."""
        return cell_key(self.sim_config())

    @property
    def label(self) -> str:
        """A readable name, e.g. `default_1.25_assist-on_gmf`."""
        return f"{self.subject.label}_{self.speed_m_s:.2f}_{self.condition}_{self.controller}"


@dataclass(frozen=True)
class SweepConfig:
    """A sweep: every subject × speed × condition, assist-on with `controller`.

    Attributes:
        subjects: the people (distinct labels).
        speeds_m_s: belt speeds, m/s, each in [0.5, 1.85], distinct.
        conditions: a subset of "no-exo", "assist-off", "assist-on", distinct.
        controller: registered controller name (`exosim.control`) of the assist-on cells.
        seconds: duration of each run, s; more than the simulation's settling time (2 s).
    """

    subjects: tuple[Subject, ...] = (DEFAULT_SUBJECT,)
    speeds_m_s: tuple[float, ...] = parse_speeds(DEFAULT_SPEEDS)
    conditions: tuple[str, ...] = CONDITIONS
    controller: str = "gmf"
    seconds: float = DEFAULT_SECONDS

    def __post_init__(self) -> None:
        for name in ("subjects", "speeds_m_s", "conditions"):
            values = tuple(getattr(self, name))
            object.__setattr__(self, name, values)
            keys = [s.label for s in values] if name == "subjects" else list(values)
            if not values or len(set(keys)) < len(keys):
                raise ValueError(f"SweepConfig.{name} = {keys!r} must be non-empty and distinct")
        object.__setattr__(self, "speeds_m_s",
                           check_speeds("SweepConfig.speeds_m_s", self.speeds_m_s))
        unknown = [c for c in self.conditions if c not in CONDITIONS]
        if unknown:
            raise ValueError(f"SweepConfig.conditions: {unknown} not in {CONDITIONS}")
        if self.controller not in available_controllers():
            raise ValueError(f"SweepConfig.controller = {self.controller!r} is not registered; "
                             f"available: {', '.join(available_controllers())}")
        object.__setattr__(self, "seconds", check_seconds("SweepConfig.seconds", self.seconds))

    @property
    def cells(self) -> tuple[Cell, ...]:
        """Subject by subject, speed by speed, condition by condition."""
        return tuple(Cell(subject, speed, condition,
                          self.controller if condition == ASSIST_ON else NO_CONTROLLER,
                          self.seconds)
                     for subject in self.subjects for speed in self.speeds_m_s
                     for condition in self.conditions)

    def to_dict(self) -> dict[str, Any]:
        """What `sweep.json` holds (with the format)."""
        return {"format": FORMAT, "format_version": FORMAT_VERSION,
                "subjects": [_subject_dict(s) for s in self.subjects],
                "speeds_m_s": list(self.speeds_m_s), "conditions": list(self.conditions),
                "controller": self.controller, "seconds": self.seconds}


# --- one task ---------------------------------------------------------------------------------
def run_group(cells: tuple[Cell, ...], record: bool = False) -> tuple[CellResult, ...]:
    """Simulates cells of one person and speed (and records them if `record`), with one
    synthesis of their reference gait (`exosim.gait.gait_family`, about 1 s, the larger part
    of a short cell's cost). An exception becomes status "error" (of every cell, if the gait
    synthesis raised). Each cell's `wall_s` includes its share of the synthesis."""
    first = cells[0]
    assert all((c.subject, c.speed_m_s) == (first.subject, first.speed_m_s) for c in cells)
    start = time.perf_counter()
    try:
        family = speed_family((first.subject, first.speed_m_s))
    except Exception as error:  # recorded with the cells; the sweep goes on
        return tuple(error_result(error, (time.perf_counter() - start) / len(cells))
                     for _ in cells)
    share = (time.perf_counter() - start) / len(cells)
    return tuple(replace(result, wall_s=share + result.wall_s)
                 for result in (run_cell(cell.sim_config(), family, record) for cell in cells))


# --- the output folder ---------------------------------------------------------------------------
def _check_folder(folder: Path, config: SweepConfig) -> None:
    """Check that `folder` is missing, empty or holds this sweep; nothing is written."""
    check_outputs(folders={"--out": folder})
    path = folder / CONFIG_FILE
    wanted = config.to_dict()
    if path.exists():
        try:
            stored = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as error:
            raise ValueError(f"{path} is unreadable ({error}); not touching {folder}") from None
        if stored != wanted:
            differ = sorted(k for k in wanted.keys() | stored.keys()
                            if wanted.get(k) != stored.get(k))
            raise ValueError(f"{folder} holds another sweep (its {CONFIG_FILE} differs in "
                             f"{', '.join(differ)}); nothing was changed: give another --out, or "
                             f"delete the folder to start again")
        return
    if folder.exists() and any(folder.iterdir()):
        raise ValueError(f"{folder} is not empty and holds no {CONFIG_FILE}: not a sweep folder; "
                         f"nothing was changed: give a new or empty --out")


def _recording_path(folder: Path, cell: Cell) -> Path:
    return folder / RECORDINGS_DIR / f"{cell.label}.rrd"


def _store_cell(store: CellStore, cell: Cell, result: CellResult) -> None:
    if result.recording is not None:
        write_bytes_atomic(_recording_path(store.folder, cell), result.recording)
    store.store(cell.sim_config(), result, cell.label)


def row_columns() -> tuple[str, ...]:
    """The columns of `results.csv`, units in the names."""
    rest = tuple(k for k in METRIC_KEYS if k not in HEADLINE_METRICS)
    return ("subject", "height_m", "mass_kg", "sex", "speed_m_s", "condition", "controller",
            "seconds", *HEADLINE_METRICS, "status", "error", "wall_s", *rest, "cell")


def result_row(cell: Cell, result: CellResult) -> dict[str, Any]:
    """One results row (`row_columns`); NaN where a metric is undefined."""
    subject = cell.subject
    row = {"subject": subject.label, "height_m": subject.height_m, "mass_kg": subject.mass_kg,
           "sex": subject.sex, "speed_m_s": cell.speed_m_s, "condition": cell.condition,
           "controller": cell.controller, "seconds": cell.seconds, "status": result.status,
           "error": result.error, "wall_s": result.wall_s, "cell": cell.key,
           **{k: result.metrics.get(k, math.nan) for k in METRIC_KEYS}}
    return {name: row[name] for name in row_columns()}


def _write_tables(folder: Path, rows: list[dict[str, Any]], parquet: bool) -> None:
    """results.csv (and results.parquet) of `rows`, atomically."""
    names = row_columns()
    columns = {name: [row[name] for row in rows] for name in names}
    text = {"subject", "sex", "condition", "controller", "status", "error", "cell"}
    table = pa.table({name: pa.array(values, pa.string() if name in text else pa.float64(),
                                     from_pandas=True)  # NaN: null, an empty CSV field
                      for name, values in columns.items()})
    buffer = BytesIO()
    pyarrow.csv.write_csv(table, buffer)
    write_bytes_atomic(folder / "results.csv", buffer.getvalue())
    if parquet:
        buffer = BytesIO()
        pyarrow.parquet.write_table(table, buffer)
        write_bytes_atomic(folder / "results.parquet", buffer.getvalue())


# --- the sweep -----------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class SweepOutcome:
    """A finished `run_sweep`.

    Attributes:
        folder: the output folder.
        ran, skipped: cells run now and cells found finished.
        results: every cell's result, in cell order.
        wall_s: wall-clock time of this call, s.
    """

    folder: Path
    config: SweepConfig
    ran: int
    skipped: int
    results: dict[Cell, CellResult]
    wall_s: float

    @property
    def rows(self) -> list[dict[str, Any]]:
        return [result_row(cell, result) for cell, result in self.results.items()]


def _recorded_speeds(config: SweepConfig, record: bool | tuple[float, ...]) -> set[float]:
    """The sweep's speeds whose cells are recorded; ValueError for a speed not swept."""
    if isinstance(record, bool):
        return set(config.speeds_m_s) if record else set()
    chosen = set()
    for speed in record:
        match = [s for s in config.speeds_m_s if math.isclose(s, speed, abs_tol=1e-9)]
        if not match:
            raise ValueError(f"record speed {speed!r} m/s is not one of the sweep's speeds "
                             f"{list(config.speeds_m_s)}")
        chosen.add(match[0])
    return chosen


def _run_task(task: tuple[Callable[..., tuple[CellResult, ...]], tuple[Cell, ...], bool],
              ) -> tuple[CellResult, ...]:
    """One executor task: `group_fn(cells, record=...)` (a plain function: Ray refuses
    partials)."""
    group_fn, cells, record = task
    return group_fn(cells, record=record)


def run_sweep(config: SweepConfig, folder: str | Path, executor: Executor | None = None,
              record: bool | tuple[float, ...] = False, progress: bool = True,
              group_fn: Callable[[tuple[Cell, ...]], tuple[CellResult, ...]] = run_group,
              ) -> SweepOutcome:
    """Runs the cells of `config` not yet finished in `folder` (see the module docstring) and
    writes results.csv and results.parquet; `exosim.runs.sweep_report.write_report` of the
    outcome writes the summary and plots.

    Args:
        executor: where cells run (default `LocalExecutor()`: one process per core).
        record: also write the Rerun recording of each cell (True) or of the cells at these
            speeds, m/s (cells asked for without a recording run again).
        progress: a progress bar with ETA, one step per cell.
        group_fn: runs the unfinished cells of one person and speed, one task each
            (`run_group`; picklable for process and Ray workers; tests pass fakes).

    Raises:
        ValueError: `folder` holds another sweep or other files (nothing is changed), or the
            assist-on controller cannot be built (e.g. its weights file is missing).
    """
    start = time.perf_counter()
    folder = Path(folder)
    _check_folder(folder, config)
    store = CellStore(folder)
    cells = config.cells
    recorded = _recorded_speeds(config, record)
    results: dict[Cell, CellResult] = {}
    for cell in cells:
        stored = store.load(cell.sim_config())
        if stored is not None and (cell.speed_m_s not in recorded
                                   or _recording_path(folder, cell).exists()):
            results[cell] = stored
    todo = [cell for cell in cells if cell not in results]
    skipped = len(results)
    if todo and ASSIST_ON in config.conditions:
        try:  # fails here rather than in every cell
            make_controller(config.controller)
        except Exception as error:
            raise ValueError(f"controller {config.controller!r} cannot be built: "
                             f"{type(error).__name__}: {error}") from None
    groups: dict[tuple[Subject, float], list[Cell]] = {}
    for cell in todo:
        groups.setdefault((cell.subject, cell.speed_m_s), []).append(cell)

    def ordered() -> dict[Cell, CellResult]:
        return {cell: results[cell] for cell in cells if cell in results}

    with tqdm(total=len(cells), initial=skipped, unit="cell", desc="sweep",
              disable=not progress) as bar:
        tasks = [(group_fn, tuple(group), speed in recorded)
                 for (_, speed), group in groups.items()]
        for (_, group, _), group_results in (executor or LocalExecutor()).map_unordered(
                _run_task, tasks):
            if not (folder / CONFIG_FILE).exists():  # with the first results: an executor that
                write_json_atomic(folder / CONFIG_FILE, config.to_dict())  # fails leaves no trace
            for cell, result in zip(group, group_results, strict=True):
                _store_cell(store, cell, result)
                results[cell] = result
            _write_tables(folder, [result_row(c, r) for c, r in ordered().items()],
                          parquet=False)
            bar.update(len(group))
            bar.set_postfix_str(f"{group[0].subject.label} {group[0].speed_m_s:.2f} m/s")
    outcome = SweepOutcome(folder, config, len(todo), skipped, ordered(), 0.0)
    _write_tables(folder, outcome.rows, parquet=True)
    return replace(outcome, wall_s=time.perf_counter() - start)

