"""The cells of sweeps and searches: one closed-loop run each, stored so that a run resumes.

A cell is one `SimConfig` of a constant-speed run. `run_cell` simulates it on its speed's gait
family (one synthesis per person and speed, shared by the cells there: `speed_family`) and
gives a `CellResult`; `CellStore` keeps each finished result as `cells/<key>.json` in the output
folder, written atomically. The key is 16 hex digits of the SHA-256 of the run's config (but the
person's name) and of the code that runs it (`exosim.provenance.run_digest`), so a restarted
sweep or search skips what is done, and results of other code are never taken for this code's.
Cells finished with status "ok" or "failed" (a physics failure, which would only repeat) are
kept; cells that raised (status "error", e.g. a missing weights file) run again.
"""

from __future__ import annotations

import hashlib
import json
import math
import tempfile
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from exosim.files import write_json_atomic
from exosim.gait import GaitFamily, gait_family
from exosim.protocols import SPEED_RANGE_M_S
from exosim.provenance import run_digest
from exosim.recording import record as write_recording
from exosim.runs.grids import DECIMALS
from exosim.sim import METRIC_KEYS, SimConfig, SimResult, simulate
from exosim.subject import Subject

FORMAT_VERSION = 2
CELLS_DIR = "cells"
NO_CONTROLLER = "none"
"""The controller of no-exo and assist-off cells."""
CYCLE_BINS = 50
"""Bins of the gait-cycle mean assistance torque (2 % of the cycle each)."""
FINISHED = ("ok", "failed")
"""Statuses of a cell that is not run again."""


@dataclass(frozen=True, eq=False)
class CellResult:
    """What a cell's run gave.

    Attributes:
        status: "ok" or "failed" (the simulation's), or "error" (it raised; see `error`).
        error: why it failed or raised, "" when ok.
        wall_s: wall-clock time of the cell, s.
        metrics: `exosim.sim.METRIC_KEYS`, NaN where undefined.
        assist_cycle_nm: (CYCLE_BINS,) mean applied exo torque over the gait cycle (both legs,
            each at its own phase, after the settling time), Nm; NaN where no sample fell.
        recording: the cell's `.rrd` file, when asked for; not stored in the cell's JSON.
    """

    status: str
    error: str
    wall_s: float
    metrics: dict[str, float]
    assist_cycle_nm: np.ndarray
    recording: bytes | None = None

    def to_dict(self) -> dict[str, Any]:
        def number(value: float) -> float | None:
            return float(value) if math.isfinite(value) else None

        return {"status": self.status, "error": self.error, "wall_s": self.wall_s,
                "metrics": {k: number(v) for k, v in self.metrics.items()},
                "assist_cycle_nm": [number(v) for v in self.assist_cycle_nm]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> CellResult:
        def number(value: float | None) -> float:
            return math.nan if value is None else float(value)

        return cls(status=data["status"], error=data["error"], wall_s=float(data["wall_s"]),
                   metrics={k: number(v) for k, v in data["metrics"].items()},
                   assist_cycle_nm=np.array([number(v) for v in data["assist_cycle_nm"]]))


def gait_cycle_mean(values: np.ndarray, phase: np.ndarray, bins: int = CYCLE_BINS,
                    ) -> np.ndarray:
    """Mean of `values` (T, 2) over the gait cycle, both legs pooled, each leg binned by its own
    `phase` (T, 2), cycles (NaN: no phase); (bins,), NaN for an empty bin."""
    valid = np.isfinite(phase)
    index = np.minimum((np.mod(phase[valid], 1.0) * bins).astype(int), bins - 1)
    sums = np.bincount(index, weights=values[valid], minlength=bins)
    counts = np.bincount(index, minlength=bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, sums / counts, np.nan)


def cell_result(result: SimResult, wall_s: float, record: bool) -> CellResult:
    """The `CellResult` of a finished simulation (with its Rerun recording if `record`)."""
    keep = result.time_s >= result.config.settle_s
    recording = None
    if record and len(result.time_s) >= 2:
        with tempfile.TemporaryDirectory() as folder:
            recording = write_recording(result, Path(folder) / "cell.rrd").read_bytes()
    return CellResult(result.status, result.error, wall_s, dict(result.metrics),
                      gait_cycle_mean(result.exo_torque_nm[keep], result.phase[keep]), recording)


def error_result(error: Exception, wall_s: float) -> CellResult:
    """A cell that raised `error`: status "error", the message and where it was raised."""
    where = traceback.extract_tb(error.__traceback__)[-1]
    return CellResult("error", f"{type(error).__name__}: {error} ({Path(where.filename).name}:"
                               f"{where.lineno})", wall_s,
                      dict.fromkeys(METRIC_KEYS, math.nan), np.full(CYCLE_BINS, np.nan))


def speed_family(item: tuple[Subject, float]) -> GaitFamily:
    """The gait family of (person, speed, m/s) that every constant-speed cell there runs on
    (about 1 s); a plain function of one argument, as executors (Ray) need."""
    subject, speed_m_s = item
    return gait_family(subject, (speed_m_s,))


def run_cell(run: SimConfig, family: GaitFamily, record: bool = False) -> CellResult:
    """Simulates one cell on its speed's gait family; an exception becomes status "error"."""
    start = time.perf_counter()
    try:
        result = simulate(run, family=family)
        return cell_result(result, time.perf_counter() - start, record)
    except Exception as error:  # recorded with the cell; the sweep or search goes on
        return error_result(error, time.perf_counter() - start)


def run_identity(run: SimConfig) -> dict[str, Any]:
    """What makes a run: its config without the person's name."""
    identity = run.to_dict()
    del identity["subject"]["name"]
    return identity


def cell_key(run: SimConfig) -> str:
    """The run's cell key (the module docstring)."""
    text = json.dumps({"format_version": FORMAT_VERSION, "run": run_identity(run),
                       "code": run_digest()}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class CellStore:
    """The finished cells under `folder / CELLS_DIR`, one JSON file per run."""

    folder: Path

    def path(self, run: SimConfig) -> Path:
        return self.folder / CELLS_DIR / f"{cell_key(run)}.json"

    def load(self, run: SimConfig) -> CellResult | None:
        """The stored result of `run` when it finished ("ok" or "failed"), else None (missing,
        unreadable, of another run, or an "error" to run again)."""
        try:
            data = json.loads(self.path(run).read_text(encoding="utf-8"))
            if data["key"] != cell_key(run) or data["run"] != run_identity(run):
                return None
            result = CellResult.from_dict(data["result"])
        except (OSError, ValueError, KeyError, TypeError):
            return None
        return result if result.status in FINISHED else None

    def store(self, run: SimConfig, result: CellResult, label: str) -> None:
        """Writes `result` of `run` (`label`: a readable name of the cell) atomically."""
        write_json_atomic(self.path(run), {
            "format_version": FORMAT_VERSION, "key": cell_key(run), "label": label,
            "run": run_identity(run), "result": result.to_dict()})


def check_speeds(owner: str, speeds_m_s: tuple[float, ...]) -> tuple[float, ...]:
    """`speeds_m_s` rounded to `DECIMALS`, after checking they are non-empty, distinct and in
    [0.5, 1.85] m/s; `owner` (e.g. "SweepConfig.speeds_m_s") names them in the error."""
    speeds = tuple(round(float(v), DECIMALS) for v in speeds_m_s)
    if not speeds or len(set(speeds)) < len(speeds):
        raise ValueError(f"{owner} = {tuple(speeds_m_s)!r} must be non-empty and distinct")
    low, high = SPEED_RANGE_M_S
    bad = [v for v in speeds if not low <= v <= high]
    if bad:
        raise ValueError(f"{owner}: {bad} outside [{low}, {high}] m/s")
    return speeds


def check_seconds(owner: str, seconds: float) -> float:
    """`seconds` as a float after checking it exceeds the simulation's settling time."""
    settle_s = SimConfig.settle_s
    if not seconds > settle_s:  # also rejects NaN
        raise ValueError(f"{owner} = {seconds!r} s must exceed the simulation's settling time, "
                         f"{settle_s:g} s")
    return float(seconds)
