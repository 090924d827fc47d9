"""exosim sweep: parsing, cells, resumable output, summary figures, local vs Ray executors."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from exosim import cli, provenance
from exosim.protocols import STUDY_SPEEDS_M_S
from exosim.runs.cells import CELLS_DIR, CYCLE_BINS, NO_CONTROLLER, CellResult, gait_cycle_mean
from exosim.runs.executors import LocalExecutor, RayExecutor, make_executor
from exosim.runs.sweep import (
    CONFIG_FILE,
    SweepConfig,
    parse_speeds,
    read_subjects,
    resolve_subjects,
    row_columns,
    run_group,
    run_sweep,
)
from exosim.runs.sweep_report import PLOT_FILES, SUMMARY_FILE, write_report
from exosim.sim import METRIC_KEYS
from exosim.subject import DEFAULT_SUBJECT, Subject

REPO = Path(__file__).resolve().parents[1]
FAKE_FACTORS = {"no-exo": 1.0, "assist-off": 1.125, "assist-on": 0.9}
"""Proxy of the fake cells relative to no-exo: on vs off -20 %, on vs no-exo -10 %, off vs
no-exo +12.5 % (the study's figures but for the first, rounded)."""
REAL_SECONDS = 2.5  # real cells just past the 2 s settling time: the cost is the gait synthesis


class SerialExecutor:
    """Runs the cells in the test's process, remembering which."""

    def __init__(self) -> None:
        self.calls: list = []

    def map_unordered(self, fn, items):
        for item in items:
            self.calls.append(item[1])  # a task is (group_fn, cells, record)
            yield item, fn(item)


def fake_cell(cell, record: bool = False) -> CellResult:
    """A cheap stand-in for a simulation: proxy = factor(condition) * (1 + v²) W/kg."""
    speed = cell.speed_m_s
    metrics = dict.fromkeys(METRIC_KEYS, math.nan) | {
        "metabolic_proxy_w_per_kg": FAKE_FACTORS[cell.condition] * (1 + speed**2),
        "moment_rmse_nm_per_kg": 0.1 * speed}
    if speed == 1.5 and cell.condition == "assist-on":
        return CellResult("error", "RuntimeError: boom", 0.0, metrics, np.full(CYCLE_BINS, np.nan))
    cycle = speed * np.sin(2 * np.pi * (np.arange(CYCLE_BINS) + 0.5) / CYCLE_BINS)
    return CellResult("ok", "", 0.01, metrics, cycle, b"rrd" if record else None)


def fake_group(cells, record: bool = False) -> tuple[CellResult, ...]:
    return tuple(fake_cell(cell, record) for cell in cells)


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def _rows(folder: Path) -> list[dict[str, str]]:
    with open(folder / "results.csv", newline="") as handle:
        return list(csv.DictReader(handle))


# --- parsing ------------------------------------------------------------------------------------
def test_default_speeds_are_the_study_speeds():
    assert parse_speeds("0.5:1.85:0.05") == tuple(sorted(STUDY_SPEEDS_M_S))
    assert parse_speeds("0.5:1.0:0.25, 1.6") == (0.5, 0.75, 1.0, 1.6)
    assert parse_speeds("0.6:1.0:0.3") == (0.6, 0.9)  # stop not reached by the steps


@pytest.mark.parametrize("text, message", [
    ("0.5:1.85", "'0.5:1.85' must be a number or start:stop:step in m/s"),
    ("fast", "'fast' must be"),
    ("0.4:1.0:0.1", "0.4 m/s is outside the allowed range [0.5, 1.85]"),
    ("1.0,2.0", "2 m/s is outside"),
    ("0.5:1.0:0", "step 0 m/s must be > 0"),
    ("0.5:1.0:-0.1", "step -0.1 m/s must be > 0"),
    ("1.0:0.5:0.1", "start 1 m/s is above stop 0.5"),
    ("0.5:1.0:0.25,1.0", "repeats 1 m/s"),
])
def test_bad_speed_ranges_are_named(text, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        parse_speeds(text)


def test_subjects_file(tmp_path):
    path = tmp_path / "people.csv"
    path.write_text("name,height_m,mass_kg,sex,seed\nann,1.62,55,female,3\nbob,1.80,80,,\n")
    ann, bob = read_subjects(path)
    assert ann == Subject(1.62, 55.0, "female", name="ann", seed=3)
    assert bob == Subject(1.80, 80.0, "male", name="bob", seed=0)
    assert resolve_subjects(str(path)) == (ann, bob)
    assert resolve_subjects("default") == (DEFAULT_SUBJECT,)


@pytest.mark.parametrize("text, message", [
    ("height_m,mass_kg,shoe_size\n1.7,70,42\n", r"unknown column\(s\) \['shoe_size'\]"),
    ("name,mass_kg\nann,70\n", r"missing: \['height_m'\]"),
    ("height_m,mass_kg\n1.7,70\n2.5,70\n", "line 3: Subject.height_m = 2.5"),
    ("height_m,mass_kg\n", "at least one row"),
])
def test_bad_subjects_files_are_named(tmp_path, text, message):
    path = tmp_path / "people.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        read_subjects(path)


def test_study_cohort_matches_the_published_figures():
    people = resolve_subjects("study")
    heights = np.array([p.height_m for p in people])
    masses = np.array([p.mass_kg for p in people])
    assert len(people) == 20 and sum(p.sex == "male" for p in people) == 12
    assert heights.mean() == pytest.approx(1.70, abs=1e-3)
    assert heights.std(ddof=1) == pytest.approx(0.07, abs=1e-3)
    assert masses.mean() == pytest.approx(67.8, abs=0.05)
    assert masses.std(ddof=1) == pytest.approx(11.6, abs=0.05)


# --- cells --------------------------------------------------------------------------------------
def test_cell_keys_follow_the_code_that_runs_them(monkeypatch: pytest.MonkeyPatch) -> None:
    """A changed controller, simulation or set of shipped weights means other results: a
    resumed sweep must not take the old ones; an edit to the training code keeps them."""
    config = SweepConfig(speeds_m_s=(1.0,), conditions=("assist-on",), controller="gmf",
                         seconds=5.0)
    before = config.cells[0].key
    read = Path.read_bytes
    for edited, changes in (("gmf.py", True), ("simulation.py", True),
                            ("gmf_gru.safetensors", True), ("experiments.py", False)):
        monkeypatch.setattr(Path, "read_bytes", lambda path, edited=edited: read(path) + (
            b"\nEDITED = 1\n" if path.name == edited else b""))
        provenance.digest.cache_clear()
        assert (config.cells[0].key != before) == changes, edited
    monkeypatch.setattr(Path, "read_bytes", read)
    provenance.digest.cache_clear()
    assert config.cells[0].key == before


def test_cells_cover_the_grid_once():
    people = (DEFAULT_SUBJECT, Subject(1.6, 60.0, "female", name="f"))
    config = SweepConfig(subjects=people, speeds_m_s=(0.8, 1.2), controller="oracle",
                         seconds=5.0)
    cells = config.cells
    assert len(cells) == 2 * 2 * 3 and len({c.key for c in cells}) == len(cells)
    assert {c.controller for c in cells if c.condition != "assist-on"} == {NO_CONTROLLER}
    assert {c.controller for c in cells if c.condition == "assist-on"} == {"oracle"}
    same = SweepConfig(subjects=people, speeds_m_s=(0.8, 1.2), controller="oracle",
                       seconds=5.0)
    assert [c.key for c in same.cells] == [c.key for c in cells]
    run = cells[0].sim_config()
    assert (run.subject, run.speed_m_s, run.seconds, run.condition) == (
        DEFAULT_SUBJECT, 0.8, 5.0, "no-exo")


@pytest.mark.parametrize("changes, message", [
    ({"seconds": 2.0}, "must exceed the simulation's settling time"),
    ({"controller": "magic"}, "'magic' is not registered"),
    ({"speeds_m_s": (1.0, 1.0)}, "must be non-empty and distinct"),
    ({"conditions": ("no-exo", "walking")}, r"\['walking'\] not in"),
    ({"subjects": (DEFAULT_SUBJECT, DEFAULT_SUBJECT)}, "distinct"),
])
def test_bad_sweep_configs_are_named(changes, message):
    with pytest.raises(ValueError, match=message):
        SweepConfig(**changes)


def test_gait_cycle_mean_of_a_known_curve():
    """Each leg's cos(2π phase), the right half a cycle behind: the bins hold the curve."""
    phase_l = np.mod(np.linspace(0.0, 7.0, 70001), 1.0)
    phase = np.stack([phase_l, np.mod(phase_l + 0.5, 1.0)], 1)
    phase[::7, 1] = np.nan  # no phase there: left out
    mean = gait_cycle_mean(np.cos(2 * np.pi * phase), phase, bins=20)
    centres = (np.arange(20) + 0.5) / 20
    expected = np.cos(2 * np.pi * centres) * np.sinc(1 / 20)  # the mean over a bin's width
    np.testing.assert_allclose(mean, expected, atol=1e-3)  # a bin is ~500 samples
    empty = gait_cycle_mean(np.ones((3, 2)), np.full((3, 2), 0.1), bins=4)
    assert empty[0] == 1.0 and np.isnan(empty[1:]).all()


def test_an_exception_in_a_cell_is_its_result(monkeypatch):
    def simulate(config, family):
        if config.condition == "assist-off":
            raise RuntimeError("boom")
        raise KeyError("bang")

    families = []
    monkeypatch.setattr("exosim.runs.cells.gait_family", lambda *args: families.append(args))
    monkeypatch.setattr("exosim.runs.cells.simulate", simulate)
    cells = SweepConfig(speeds_m_s=(1.0,), controller="oracle").cells
    results = run_group(cells)
    assert len(families) == 1  # one gait synthesis for the person and speed
    assert [r.status for r in results] == ["error"] * 3
    assert results[1].error.startswith("RuntimeError: boom (test_sweep.py:")
    assert results[2].error.startswith("KeyError: 'bang'")
    assert np.isnan(list(results[0].metrics.values())).all()


# --- the output folder --------------------------------------------------------------------------
def test_fake_sweep_tables_summary_and_resume(tmp_path):
    config = SweepConfig(speeds_m_s=(1.0, 1.5), controller="oracle", seconds=5.0)
    executor = SerialExecutor()
    outcome = run_sweep(config, tmp_path, executor, progress=False, group_fn=fake_group)
    write_report(outcome)
    assert outcome.ran == 6 and outcome.skipped == 0
    assert [len(group) for group in executor.calls] == [3, 3]  # a task per person and speed
    rows = _rows(tmp_path)
    assert tuple(rows[0]) == row_columns()
    assert [(float(r["speed_m_s"]), r["condition"]) for r in rows] == [
        (c.speed_m_s, c.condition) for c in config.cells]
    error = [r for r in rows if r["status"] == "error"]
    assert len(error) == 1 and error[0]["error"] == "RuntimeError: boom"
    import pyarrow.parquet

    table = pyarrow.parquet.read_table(tmp_path / "results.parquet").to_pylist()
    assert [r["cell"] for r in table] == [r["cell"] for r in rows]
    assert [r["metabolic_proxy_w_per_kg"] for r in table] == pytest.approx(
        [float(r["metabolic_proxy_w_per_kg"]) for r in rows])
    summary = (tmp_path / SUMMARY_FILE).read_text()
    # Only 1.0 m/s has all three conditions ok: -20 %, -10 % and +12.5 % there and overall.
    assert "| assist-on vs assist-off | -20.0 % | -20.5 % |" in summary
    assert "| assist-on vs no-exo | -10.0 % | -10.5 % |" in summary
    assert "| assist-off vs no-exo (wearing it unpowered) | +12.5 % | +12.5 % |" in summary
    assert "| 1.50 | 3.250 | 3.656 | – | – | – | +12.5 | – |" in summary
    assert all((tmp_path / name).stat().st_size > 0 for name in PLOT_FILES)

    again = SerialExecutor()  # the error cell runs again, the finished ones do not
    outcome = run_sweep(config, tmp_path, again, progress=False, group_fn=fake_group)
    assert [[(c.speed_m_s, c.condition) for c in group] for group in again.calls] == [
        [(1.5, "assist-on")]]
    assert outcome.skipped == 5 and len(_rows(tmp_path)) == 6


def test_recordings_are_written_and_missing_ones_rerun(tmp_path):
    config = SweepConfig(speeds_m_s=(1.0,), conditions=("no-exo",), seconds=5.0)
    run_sweep(config, tmp_path, SerialExecutor(), progress=False, group_fn=fake_group)
    executor = SerialExecutor()
    run_sweep(config, tmp_path, executor, record=True, progress=False,
              group_fn=fake_group)
    assert len(executor.calls) == 1  # it had no recording yet
    assert (tmp_path / "recordings" / "default_1.00_no-exo_none.rrd").read_bytes() == b"rrd"
    executor = SerialExecutor()
    run_sweep(config, tmp_path, executor, record=True, progress=False,
              group_fn=fake_group)
    assert executor.calls == []


def test_record_speeds_record_only_their_cells(tmp_path):
    config = SweepConfig(speeds_m_s=(1.0, 1.5), conditions=("no-exo",), seconds=5.0)
    run_sweep(config, tmp_path, SerialExecutor(), record=(1.5,), progress=False,
              group_fn=fake_group)
    assert sorted(p.name for p in (tmp_path / "recordings").iterdir()) == [
        "default_1.50_no-exo_none.rrd"]
    with pytest.raises(ValueError, match=r"record speed 1\.2 m/s is not one of"):
        run_sweep(config, tmp_path, SerialExecutor(), record=(1.2,), progress=False,
                  group_fn=fake_group)


def test_another_sweeps_folder_is_refused_untouched(tmp_path):
    config = SweepConfig(speeds_m_s=(1.0,), conditions=("no-exo",), seconds=5.0)
    run_sweep(config, tmp_path, SerialExecutor(), progress=False, group_fn=fake_group)
    before = _files(tmp_path)
    other = SweepConfig(speeds_m_s=(1.0, 1.2), conditions=("no-exo",), seconds=5.0)
    with pytest.raises(ValueError, match=r"holds another sweep .* differs in speeds_m_s"):
        run_sweep(other, tmp_path, SerialExecutor(), progress=False, group_fn=fake_group)
    assert _files(tmp_path) == before
    (tmp_path / CONFIG_FILE).unlink()
    with pytest.raises(ValueError, match=re.escape("not empty and holds no sweep.json")):
        run_sweep(config, tmp_path, SerialExecutor(), progress=False, group_fn=fake_group)


# --- the command --------------------------------------------------------------------------------
@pytest.mark.parametrize("args, message", [
    (["--speeds", "0.4:1.0:0.1"], "0.4 m/s is outside the allowed range"),
    (["--speeds", "0.5:1.0:0"], "step 0 m/s must be > 0"),
    (["--conditions", "no-exo,jogging"], "['jogging'] not in"),
    (["--subjects", "nobody.csv"], "'nobody.csv' is not 'default', 'study' or an existing"),
    (["--workers", "0"], "workers = 0 must be a positive integer"),
    (["--address", "auto"], "--address 'auto' needs --executor ray"),
    (["--executor", "ray", "--address", "head-node"], "must be 'auto' or HOST:PORT"),
])
def test_bad_command_lines_exit_with_the_reason(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["sweep", *args, "--out", str(tmp_path / "out")])
    assert exit_.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_unreachable_ray_address_is_a_clear_error(tmp_path, monkeypatch):
    pytest.importorskip("ray")
    with socket.socket() as probe:  # a free port: nothing listens there
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with pytest.raises(ConnectionError, match=f"no Ray cluster reachable at 127.0.0.1:{port}"):
        make_executor("ray", address=f"127.0.0.1:{port}")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    config = SweepConfig(speeds_m_s=(1.0,), conditions=("no-exo",), seconds=5.0)
    with pytest.raises(ConnectionError, match="Could not find any running Ray instance"):
        run_sweep(config, tmp_path / "out", RayExecutor(address="auto"), progress=False,
                  group_fn=fake_group)
    assert not (tmp_path / "out").exists()  # nothing written


def _sweep_command(out: Path) -> list[str]:
    return [sys.executable, "-m", "exosim", "sweep", "--speeds", "0.8,1.0,1.2",
            "--conditions", "no-exo,assist-off", "--seconds", str(REAL_SECONDS),
            "--workers", "1", "--out", str(out)]


def test_killed_sweep_resumes_without_losing_or_repeating_cells(tmp_path):
    """Six real cells, a task per speed: the CLI is killed once the first task's cells are in
    results.csv, then run again to the end."""
    out, cells = tmp_path / "sweep", tmp_path / "sweep" / CELLS_DIR
    env = {**os.environ, "MUJOCO_GL": "disable"}
    process = subprocess.Popen(_sweep_command(out), cwd=REPO, env=env, start_new_session=True,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not (out / "results.csv").exists():
            assert process.poll() is None and time.monotonic() < deadline, "no progress"
            time.sleep(0.05)
    finally:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    finished = {p.name: p.stat().st_mtime_ns for p in cells.glob("*.json")}
    assert len(finished) in (2, 4) and len(_rows(out)) == len(finished)
    done = subprocess.run(_sweep_command(out), cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"{6 - len(finished)} cell(s) run, {len(finished)} already done (6 ok" in done.stdout
    rows = _rows(out)
    assert len(rows) == 6 and len({r["cell"] for r in rows}) == 6
    assert {(r["speed_m_s"], r["condition"]) for r in rows} == {
        (v, c) for v in ("0.8", "1", "1.2") for c in ("no-exo", "assist-off")}
    assert all(r["status"] == "ok" and float(r["metabolic_proxy_w_per_kg"]) > 0 for r in rows)
    assert {name: (cells / name).stat().st_mtime_ns for name in finished} == finished


def test_ray_gives_the_local_executors_results(tmp_path):
    pytest.importorskip("ray")
    config = SweepConfig(speeds_m_s=(1.0,), conditions=("assist-off", "assist-on"),
                         controller="oracle", seconds=REAL_SECONDS)
    local = run_sweep(config, tmp_path / "local", LocalExecutor(2),
                      progress=False)
    ray = run_sweep(config, tmp_path / "ray", RayExecutor(2), progress=False)

    def results(folder: Path) -> dict[str, dict]:
        stored = {}
        for path in (folder / CELLS_DIR).glob("*.json"):
            result = json.loads(path.read_text())["result"]
            stored[path.name] = {k: v for k, v in result.items() if k != "wall_s"}
        return stored

    assert local.ran == ray.ran == 2
    assert all(r.status == "ok" for r in local.results.values())
    assert results(tmp_path / "local") == results(tmp_path / "ray")
    strip = [{k: v for k, v in row.items() if k != "wall_s"} for row in _rows(tmp_path / "local")]
    assert strip == [{k: v for k, v in row.items() if k != "wall_s"}
                     for row in _rows(tmp_path / "ray")]


def test_record_writes_a_readable_recording_per_cell(tmp_path):
    import rerun as rr

    config = SweepConfig(speeds_m_s=(1.0,), conditions=("no-exo",), seconds=REAL_SECONDS)
    outcome = run_sweep(config, tmp_path, LocalExecutor(1), record=True,
                        progress=False)
    assert [r.status for r in outcome.results.values()] == ["ok"]
    path = tmp_path / "recordings" / "default_1.00_no-exo_none.rrd"
    entities = {c.entity_path for c in rr.chunk.RrdReader(path).stream().to_chunks()}
    assert {"/world/bodies/pelvis", "/signals/belt_speed_m_s"} <= entities
