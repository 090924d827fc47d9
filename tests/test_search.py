"""exosim search: the grid and its checks, refinement, a real 2 x 2 oracle search, resuming."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from exosim import cli
from exosim.runs.cells import CELLS_DIR, cell_key
from exosim.runs.search import (
    DELAYED_OUTPUT_FEEDBACK,
    MAX_VALUES,
    MID_LEVEL,
    PROXY,
    SearchConfig,
    assist_off_config,
    assist_on_config,
    grid_points,
    parse_values,
    refinement,
    run_search,
)
from exosim.runs.search_report import (
    SUMMARY_FILE,
    TABLE_FILE,
    heatmap_file,
    table_columns,
    write_report,
)
from exosim.sim import SimConfig
from exosim.subject import Subject

GAINS = (0.0, 0.2)
DELAYS = (0.0, 0.3)
KAPPAS = (0.0, 10.0)
SECONDS = 3.0  # 1 s measured after the settling time: the cost is the gait synthesis


class SerialExecutor:
    """Runs items in the test's process, remembering which."""

    def __init__(self) -> None:
        self.calls: list = []

    def map_unordered(self, fn, items):
        for item in items:
            self.calls.append(item)
            yield item, fn(item)


def _config(**changes) -> SearchConfig:
    return SearchConfig(**{"controllers": ("oracle", "dof"), "k_values": GAINS,
                           "delta_values_s": DELAYS, "kappa_values_nm": KAPPAS,
                           "delta_t_values_s": DELAYS, "seconds": SECONDS} | changes)


def _rows(folder: Path) -> list[dict[str, str]]:
    with open(folder / TABLE_FILE, newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope="module")
def searched(tmp_path_factory):
    """2 x 2 oracle and dof grids with their reference points at 1.25 m/s, 3 s runs."""
    folder = tmp_path_factory.mktemp("search")
    executor = SerialExecutor()
    outcome = run_search(_config(), folder, executor, progress=False)
    write_report(outcome)
    return folder, outcome, executor


# --- the grid ---------------------------------------------------------------------------------
def test_parse_values_ranges_and_lists():
    assert parse_values("0:0.3:0.1", "--k") == (0.0, 0.1, 0.2, 0.3)
    assert parse_values("0.5, 0:0.2:0.1", "--k") == (0.0, 0.1, 0.2, 0.5)
    assert parse_values("0:0.25:0.1", "--k") == (0.0, 0.1, 0.2)  # stop only when reached
    assert parse_values("0.15", "--k") == (0.15,)
    assert parse_values("0:0.3:0.05", "--k")[3] == 0.15  # rounded, not 0.15000000000000002


@pytest.mark.parametrize(("text", "named"), [
    ("0:0.3:0", "step 0 must be > 0"), ("0:0.3:-0.1", "step -0.1"),
    ("0.3:0:0.1", "start 0.3 is above stop 0"), ("a:b:c", "'a:b:c'"), ("nan", "'nan'"),
    ("0:1", "'0:1'"), ("0.1,0.1", "repeats 0.1"), ("0:1:0.001", f"more than {MAX_VALUES}"),
])
def test_parse_values_rejects(text, named):
    with pytest.raises(ValueError, match="--delta") as error:
        parse_values(text, "--delta")
    assert named in str(error.value)


@pytest.mark.parametrize(("changes", "named"), [
    ({"controllers": ("phase",)}, "['phase'] cannot be searched"),
    ({"k_values": (0.0, 1.5)}, "gain_k = 1.5"),
    ({"delta_values_s": (-0.1, 0.2)}, "delay_s = -0.1"),
    ({"delta_values_s": (0.0, 0.005)}, "[0.005] s are not whole control ticks"),
    ({"controllers": ("dof",), "kappa_values_nm": (-5.0, 5.0)}, "kappa_nm = -5.0"),
    ({"seconds": 2.0}, "seconds = 2.0 s must exceed"),
    ({"refine": -1}, "refine = -1"),
    ({"speeds_m_s": (1.25, 2.5)}, "[2.5] outside"),
    ({"controllers": ("oracle", "oracle")}, "distinct"),
])
def test_search_config_rejects(changes, named):
    with pytest.raises(ValueError) as error:
        _config(**changes)
    assert named in str(error.value)


def test_grid_points_add_the_reference_once():
    oracle = grid_points(SearchConfig(), "oracle")  # default grid, 7 k x 6 delta
    assert len(oracle) == 7 * 6 and oracle[MID_LEVEL.reference] == "grid"
    dof = grid_points(SearchConfig(controllers=("dof",)), "dof")  # 0.25 s is off its grid
    assert len(dof) == 5 * 6 + 1 and dof[DELAYED_OUTPUT_FEEDBACK.reference] == "reference"


def test_refinement_stays_within_the_span_and_on_ticks():
    points = refinement((0.2, 0.3), (0.025, 0.05), ((0.0, 0.2), (0.0, 0.5)))
    assert sorted(points) == sorted([(0.175, 0.25), (0.175, 0.3), (0.175, 0.35), (0.2, 0.25),
                                     (0.2, 0.35)])  # k = 0.225 is beyond the span
    on_ticks = refinement((0.1, 0.1), (0.05, 0.0125), ((0.0, 0.3), (0.0, 0.5)))
    assert {d for _, d in on_ticks} == {0.09, 0.1, 0.11}  # 0.0875 and 0.1125 s rounded
    assert refinement((0.1, 0.3), (0.05, 0.0), ((0.0, 0.3), (0.3, 0.3))) == [(0.05, 0.3),
                                                                           (0.15, 0.3)]


# --- a real search --------------------------------------------------------------------------
def test_search_runs_every_cell_once(searched):
    folder, outcome, executor = searched
    runs = [item[0] for item in executor.calls if isinstance(item[0], SimConfig)]
    assert len(runs) == 1 + 2 * (4 + 1)  # assist-off, per controller the grid and reference
    assert len({cell_key(run) for run in runs}) == len(runs)
    assert len(list((folder / CELLS_DIR).glob("*.json"))) == len(runs)
    assert all(p.result.status == "ok" for p in outcome.points)
    assert [p.stage for p in outcome.points].count("reference") == 2
    assert {(p.gain, p.delay_s) for p in outcome.at("dof", 1.25)} == {
        (0.0, 0.0), (0.0, 0.3), (10.0, 0.0), (10.0, 0.3), (10.0, 0.25)}


def test_change_is_against_the_matching_assist_off_run(searched):
    folder, outcome, _ = searched
    rows = _rows(folder)
    assert tuple(rows[0]) == table_columns()
    (off,) = [r for r in rows if r["condition"] == "assist-off"]
    off_proxy = float(off[PROXY])
    assert off_proxy == pytest.approx(outcome.off[1.25].metrics[PROXY], rel=1e-8)
    on = [r for r in rows if r["condition"] == "assist-on"]
    assert len(on) == 10
    for row in on:
        expected = 100.0 * (float(row[PROXY]) / off_proxy - 1.0)  # negative: a saving
        assert float(row["change_pct"]) == pytest.approx(expected, rel=1e-6, abs=1e-9)
        assert float(row["assist_off_proxy_w_per_kg"]) == pytest.approx(off_proxy, rel=1e-8)


def test_zero_gain_is_assist_off(searched):
    """k = 0 or kappa = 0: a zero command, the exo worn unpowered: the run of assist-off."""
    _, outcome, _ = searched
    zero = [p for p in outcome.points if p.gain == 0.0]
    assert len(zero) == 4
    for point in zero:
        assert abs(point.change_pct) < 1e-9


def test_in_phase_assistance_saves_hip_work(searched):
    """The oracle with delta = 0, k > 0 gives positive hip power the person then does not."""
    _, outcome, _ = searched
    (point,) = [p for p in outcome.at("oracle", 1.25) if (p.gain, p.delay_s) == (0.2, 0.0)]
    off = outcome.off[1.25].metrics["hip_positive_power_w_per_kg"]
    assert point.result.metrics["hip_positive_power_w_per_kg"] < 0.95 * off
    assert point.change_pct < -1.0


def test_best_is_the_lowest_change_and_reported(searched):
    folder, outcome, _ = searched
    points = outcome.at("oracle", 1.25)
    best = outcome.best("oracle", 1.25)
    assert best.change_pct == min(p.change_pct for p in points)
    reference = outcome.reference("oracle", 1.25)
    assert (reference.gain, reference.delay_s) == (0.15, 0.3)
    summary = (folder / SUMMARY_FILE).read_text()
    assert (f"| 1.25 | {outcome.off[1.25].metrics[PROXY]:.3f} | {best.gain:g} | "
            f"{best.delay_s:g} | {best.change_pct:+.1f} | {reference.change_pct:+.1f} |"
            in summary)
    assert (folder / heatmap_file(1.25)).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_resume_skips_finished_cells(searched):
    folder, first, _ = searched
    executor = SerialExecutor()
    again = run_search(_config(), folder, executor, progress=False)
    assert executor.calls == [] and (again.ran, again.skipped) == (0, 11)
    # A lost cell and an unreadable one run again, and only they.
    lost = assist_on_config(_config(), "oracle", 1.25, 0.2, 0.0)
    broken = assist_off_config(_config(), 1.25)
    (folder / CELLS_DIR / f"{cell_key(lost)}.json").unlink()
    (folder / CELLS_DIR / f"{cell_key(broken)}.json").write_text("{not json")
    executor = SerialExecutor()
    resumed = run_search(_config(), folder, executor, progress=False)
    assert (resumed.ran, resumed.skipped) == (2, 9)
    runs = [item[0] for item in executor.calls if isinstance(item[0], SimConfig)]
    assert {cell_key(run) for run in runs} == {cell_key(lost), cell_key(broken)}
    assert [item for item in executor.calls if isinstance(item[0], Subject)] == [
        (_config().subject, 1.25)]  # the family of their speed
    for before, after in zip(first.points, resumed.points, strict=True):
        assert after.change_pct == pytest.approx(before.change_pct, rel=1e-9, abs=1e-12)


def test_cli_tune_resumes_the_search(searched, capsys):
    folder, outcome, _ = searched
    cli.main(["search", "--controller", "oracle,dof", "--k", "0,0.2", "--delta", "0,0.3",
              "--kappa", "0,10", "--delay", "0,0.3", "--seconds", str(SECONDS),
              "--workers", "1", "--out", str(folder)])
    out = capsys.readouterr().out
    best = outcome.best("oracle", 1.25)
    assert f"k = {best.gain:g}, delta = {best.delay_s:g} s" in out
    assert f"{best.change_pct:+.1f} %" in out and "0 run(s), 11 already done" in out
    dof = outcome.best("dof", 1.25)
    assert f"kappa = {dof.gain:g} Nm, delta_t = {dof.delay_s:g} s" in out


def test_cli_tune_rejects_bad_grids(tmp_path, capsys):
    for argv, named in ((["--kappa", "0:10:5"], "--kappa does not apply"),
                        (["--k", "0:2:0.5"], "gain_k = 2.0"),
                        (["--controller", "zero"], "['zero'] cannot be searched")):
        with pytest.raises(SystemExit) as exit_:
            cli.main(["search", *argv, "--out", str(tmp_path / "t")])
        assert exit_.value.code == 2 and named in capsys.readouterr().err
    assert not (tmp_path / "t").exists()
