"""Bad inputs: each is refused with a message that names the value, before anything is written.

`CASES` is also the table of docs/errors.md: `python tests/test_bad_inputs.py` rewrites that page
from the messages the cases get, and `test_errors_page_lists_every_case` checks the page against
the cases. Command-line cases run `exosim.cli.main` in a folder holding `_FILES`.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

import exosim.envs  # noqa: F401  registers the env ids
from exosim.cli import main
from exosim.dynamics import inverse_dynamics
from exosim.envs.gl import choose_backend
from exosim.envs.hip_exo import HipExoEnv
from exosim.files import check_outputs
from exosim.gait import reference_gait
from exosim.gait_figure import gait_cycle_figure
from exosim.io import read_kinematics
from exosim.model import build
from exosim.protocols import make_protocol
from exosim.runs.cells import CELLS_DIR
from exosim.sim import SimConfig
from exosim.subject import Subject

DATA = Path(__file__).parent / "data"
PAGE = Path(__file__).parents[1] / "docs" / "errors.md"
IK_MOT = DATA / "subject01_walk_IK.mot"


def _subject01() -> tuple[list[str], np.ndarray]:
    """Column names and rows (T, C) of OpenSim's subject01 walk, angles in degrees."""
    lines = IK_MOT.read_text().split("endheader\n")[1].splitlines()
    return lines[0].split("\t"), np.array([[float(v) for v in line.split()]
                                           for line in lines[1:]])


def _write_mot(path: Path, names: list[str], rows: np.ndarray, in_degrees: bool) -> None:
    """An OpenSim coordinates table of `rows`, its header declaring `in_degrees`."""
    header = (f"Coordinates\nversion=1\nnRows={len(rows)}\nnColumns={len(names)}\n"
              f"inDegrees={'yes' if in_degrees else 'no'}\nendheader\n")
    path.write_text(header + "\t".join(names) + "\n"
                    + "".join("\t".join(f"{v:.8f}" for v in row) + "\n" for row in rows))


def _angles(names: list[str]) -> list[int]:
    """Indices of the angle columns (all but time and the pelvis translations)."""
    return [i for i, name in enumerate(names)
            if name not in ("time", "pelvis_tx", "pelvis_ty", "pelvis_tz")]


def _make_files(folder: Path) -> None:
    """The files the cases name: walk.mot (OpenSim subject01's kinematics), deg_as_rad.mot (it
    labelled inDegrees=no), rad_as_deg.mot (its angles in rad, labelled inDegrees=yes),
    g.csv (exosim hip columns), g_deg.csv (the same in degrees), file.txt (a plain file),
    header.csv (a subjects file without people), junk/ (a folder of other files)."""
    (folder / "junk").mkdir()
    (folder / "junk" / "note.txt").write_text("not a dataset\n")
    shutil.copy(IK_MOT, folder / "walk.mot")
    names, rows = _subject01()
    _write_mot(folder / "deg_as_rad.mot", names, rows, in_degrees=False)
    radians = rows.copy()
    radians[:, _angles(names)] = np.radians(rows[:, _angles(names)])
    _write_mot(folder / "rad_as_deg.mot", names, radians, in_degrees=True)
    (folder / "g_deg.csv").write_text("time_s,hip_flexion_l_rad,hip_flexion_r_rad\n"
                                      + "".join(f"{k / 100:g},{30 * np.sin(k / 20):.4f},-5\n"
                                                for k in range(300)))
    (folder / "header.csv").write_text("height_m,mass_kg\n")
    (folder / "g.csv").write_text("time_s,hip_flexion_l_rad,hip_flexion_r_rad\n"
                                  + "".join(f"{k / 100:g},0.1,-0.1\n" for k in range(300)))
    (folder / "file.txt").write_text("not a folder\n")


@dataclass(frozen=True)
class Case:
    """One bad input: `shown` is the command line (or Python call) of the docs' table, `expected`
    a part of its message; `call` runs a Python-API case (None: `shown` is an exosim command)."""

    shown: str
    expected: str
    call: Callable[[], object] | None = None


CASES = (
    # outputs: never an input, checked before any work
    Case("exosim id --kinematics walk.mot --mass 72.6 --height 1.8 --out walk.mot",
         "--kinematics and --out both name walk.mot"),
    Case("exosim id --kinematics walk.mot --mass 72.6 --height 1.8 --out sub/../walk.mot",
         "--kinematics and --out both name sub/../walk.mot"),
    Case("exosim estimate --kinematics g.csv --mass 70 --height 1.75 --out g.csv",
         "--kinematics and --out both name g.csv"),
    Case("exosim estimate --kinematics g.csv --mass 70 --height 1.75 --out g.json",
         "the metrics (--out as .json) and --out both name g.json"),
    Case("exosim simulate --out r.json --csv r.json", "--out and --csv both name r.json"),
    Case("exosim train --experiment ship --data d --out d", "--data and --out both name d"),
    Case("exosim gait --out file.txt/g.csv", "--out: file.txt is a file, not a folder"),
    Case("exosim gait --out walk.mot/sub/g.csv", "--out: walk.mot is a file, not a folder"),
    Case("exosim sweep --out file.txt", "--out file.txt is a file; give a folder"),
    Case("exosim search --out file.txt", "--out file.txt is a file; give a folder"),
    Case("exosim simulate --out /sys/r.json", "--out: cannot write in the folder /sys"),
    # units on import
    Case("exosim id --kinematics deg_as_rad.mot --mass 72.6 --height 1.8",
         "the values look like degrees, but the header says inDegrees=no: set inDegrees=yes"),
    Case("exosim id --kinematics rad_as_deg.mot --mass 72.6 --height 1.8",
         "the header says inDegrees=yes, but every angle stays within ±3.14 deg"),
    Case("exosim estimate --kinematics rad_as_deg.mot --mass 72.6 --height 1.8 --out e.csv",
         "the values look like radians (walking moves them about 0.7 and 1.1 rad)"),
    Case("exosim estimate --kinematics g_deg.csv --mass 70 --height 1.75 --out e.csv",
         "the values look like degrees, but the column names say rad: convert them to rad"),
    # datasets and training
    Case("exosim train --experiment ship --data junk --out e",
         "junk holds ['note.txt'] but no dataset (manifest.json); nothing was changed"),
    Case("exosim dataset --out junk", "junk holds ['note.txt'] but no dataset (manifest.json)"),
    # run lengths and delays
    Case("exosim simulate --controller oracle --delta 0.123 --out r.json",
         "--delta: [0.123] s are not whole control ticks (0.01 s at 100 Hz)"),
    Case("exosim simulate --seconds 1e9 --out r.json",
         "SimConfig.seconds = 1000000000.0 s is 1e+11 control ticks at 100 Hz"),
    Case("exosim simulate --seconds 100000 --out r.json",
         "a run keeps at most 360000 ticks (3600 s at this rate"),
    # messages that name the right thing
    Case("exosim sweep --subjects header.csv --out s",
         "header.csv: the header ['height_m', 'mass_kg'] is complete but no person follows"),
    Case("exosim sweep --record 9 --out s",
         "--record item '9': 9 m/s is outside the allowed range"),
    Case("exosim dataset --subjects 1 --out d",
         "--subjects 1: the t-SNE subject split needs at least 2 people"),
    Case("exosim gait --out g2.csv --plot g.txt",
         "--plot g.txt: the suffix '.txt' is not a figure"),
    Case('SimConfig(speed_m_s="1.25")',
         "ValueError: SimConfig.speed_m_s = '1.25' must be a number (int or float), not str",
         lambda: SimConfig(speed_m_s="1.25")),
    Case("build(None)", "TypeError: build(subject=None): a Subject is needed",
         lambda: build(None)),
    Case('gym.make("exosim/HipExo-v0", speed=5)',
         "ValueError: SimConfig.speed_m_s = 5 m/s must lie in [0.5, 1.85] m/s",
         lambda: gym.make("exosim/HipExo-v0", speed=5)),
    Case('HipExoEnv(render_mode="rgb_array") with MUJOCO_GL=disable',
         "rendering is off in this process (MUJOCO_GL=disable); start it with MUJOCO_GL=egl",
         lambda: HipExoEnv(render_mode="rgb_array")),
)


def refusal(case: Case) -> tuple[int | None, str]:
    """(exit code, message) of `case`, run in the current folder; the exit code is None for a
    Python-API case, whose message is "ExceptionType: text"."""
    if case.call is not None:
        try:
            case.call()
        except Exception as error:
            return None, f"{type(error).__name__}: {error}"
        raise AssertionError(f"{case.shown} was accepted")
    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            main(shlex.split(case.shown)[1:])
    except SystemExit as stop:
        return stop.code, captured.getvalue().strip()
    raise AssertionError(f"{case.shown} was accepted")


def _snapshot(folder: Path) -> dict[str, bytes | None]:
    """Every path under `folder` with its bytes (None for a folder)."""
    return {str(p.relative_to(folder)): None if p.is_dir() else p.read_bytes()
            for p in sorted(folder.rglob("*"))}


@pytest.mark.parametrize("case", CASES, ids=lambda case: case.shown)
def test_bad_input_is_refused_before_anything_is_written(case, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _make_files(tmp_path)
    before = _snapshot(tmp_path)
    code, message = refusal(case)
    assert case.expected in message
    assert code in (None, 2)
    assert _snapshot(tmp_path) == before


def test_id_creates_missing_folders_and_flags_large_residuals(tmp_path, monkeypatch, capsys):
    """One rule for every command: missing folders above an output are created. OpenSim's
    subject01 record is planar: its residual moment is above the target and says so."""
    monkeypatch.chdir(tmp_path)
    shutil.copy(IK_MOT, "walk.mot")
    check_outputs(files={"--out": "a/b/x.csv"}, folders={"--data": "c/d"})
    main(["id", "--kinematics", "walk.mot", "--mass", "72.6", "--height", "1.8",
          "--out", "nodir/sub/x.csv"])
    assert Path("nodir/sub/x.csv").read_text().startswith("time_s,")
    printed = capsys.readouterr().out
    moment = next(line for line in printed.splitlines() if "residual moment RMS" in line)
    assert "(above the target 0.05)" in moment
    assert float(moment.split("|")[2].split()[0]) > 0.05
    assert "note: residuals above their targets" in printed and "planar record" in printed


def test_version_is_the_package_metadata(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"exosim {version('exosim')}"


def test_model_prints_the_person_and_the_exo_apart(capsys):
    main(["model", "--height", "1.75", "--mass", "70"])
    printed = capsys.readouterr().out
    for label, value in (("person mass, kg", "70.000"), ("exo mass, kg", "3.200"),
                         ("person + exo (pelvis subtree), kg", "73.200")):
        assert re.search(rf"^{re.escape(label)} +{value}$", printed, re.MULTILINE), label


def test_gait_figure_takes_its_format_from_the_suffix_and_tells_bands_apart(tmp_path):
    subject = Subject(1.75, 70.0, "male")
    trajectory = reference_gait(subject, make_protocol("constant", speed_m_s=1.25,
                                                       duration_s=4.0), rate_hz=100.0)
    result = inverse_dynamics(build(subject, exo=None, scene="none"), trajectory)
    figure = gait_cycle_figure(trajectory, result, tmp_path / "g.pdf")
    assert (tmp_path / "g.pdf").read_bytes()[:5] == b"%PDF-"
    (legend,) = figure.legends
    patches = {text.get_text(): tuple(handle.get_facecolor()[:3]) for text, handle
               in zip(legend.get_texts(), legend.legend_handles, strict=True)
               if text.get_text().endswith("mean ± SD")}
    assert len(patches) == 3 and len(set(patches.values())) == 3  # Bovi, Winter, Schwartz
    # The reference gait repeats its cycle: the legend does not promise a band it cannot show.
    assert any("SD too small to show" in text.get_text() for text in legend.get_texts())


@pytest.mark.parametrize(("environ", "libraries", "chosen"), [
    ({"MUJOCO_GL": "osmesa"}, {"EGL"}, "osmesa"),  # the user's choice is kept
    ({"DISPLAY": ":0"}, {"EGL"}, None),  # a display: GLFW
    ({}, {"EGL", "OSMesa"}, "egl"),
    ({}, {"OSMesa"}, "osmesa"),
    ({}, set(), "disable"),
])
def test_gl_backend_is_chosen_as_dm_control_does(environ, libraries, chosen):
    assert choose_backend(environ, lambda name: name if name in libraries else None) == chosen


def test_importing_the_envs_sets_the_backend_before_mujoco():
    environ = {k: v for k, v in os.environ.items()
               if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}
    run = subprocess.run([sys.executable, "-c", "import os, exosim.envs, mujoco; "
                          "print(os.environ['MUJOCO_GL'])"], capture_output=True, text=True,
                         env=environ, check=True, timeout=120)
    assert run.stdout.strip() == choose_backend(environ)


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write in any folder")
def test_a_folder_without_write_permission_is_refused(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o555)
    with pytest.raises(ValueError, match=r"cannot write in the folder .*locked"):
        check_outputs(files={"--out": locked / "new" / "x.csv"})


@pytest.mark.parametrize("scale", [1.0, 0.1])
def test_still_records_in_degrees_pass_the_unit_check(tmp_path, scale):
    """subject01's first pose held for 2 s, and the same pose shrunk to within ±3 deg with 0.1 deg
    of noise: nothing walks, nothing is refused."""
    names, rows = _subject01()
    still = np.repeat(rows[:1], 200, axis=0)
    still[:, 0] = np.arange(200) / 100
    angles = _angles(names)
    still[:, angles] = scale * still[:, angles] + np.random.default_rng(0).normal(
        0.0, 0.1, (200, len(angles)))
    _write_mot(tmp_path / "still.mot", names, still, in_degrees=True)
    kinematics = read_kinematics(tmp_path / "still.mot")
    assert np.degrees(kinematics.coordinates["hip_flexion_l"]).mean() == pytest.approx(
        scale * rows[0, names.index("hip_flexion_l")], abs=0.05)


def test_an_experiment_needs_two_training_people():
    """Two people split into folds of one: one body to train on is refused before any run."""
    from training.experiments import make_splits  # imports torch

    with pytest.raises(ValueError, match=r"people leaves 1 to train on .*needs at least 2: give "
                                         r"a dataset of at least 4 people"):
        make_splits(SimpleNamespace(subject_ids=("s00", "s01")), seed=0, window=100,
                    eval_stride=10, folds=2)


def _sweep(out: Path) -> list[str]:
    """Two cells of 3 s, a task each, on one worker."""
    return [sys.executable, "-m", "exosim", "sweep", "--speeds", "0.8,1.0", "--conditions",
            "no-exo", "--seconds", "3", "--workers", "1", "--out", str(out)]


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_ends_a_sweep_cleanly_and_a_restart_resumes(tmp_path, signum, code):
    """The signal goes to the whole process group, as a terminal's Ctrl-C does, once the first
    cell is stored: one line, exit code 128 + signal, no traceback, the cell kept and not run
    again."""
    out, environ = tmp_path / "sweep", {**os.environ, "MUJOCO_GL": "disable"}
    process = subprocess.Popen(_sweep(out), env=environ, start_new_session=True, text=True,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while not list((out / CELLS_DIR).glob("*.json")):
        assert process.poll() is None and time.monotonic() < deadline, "no cell stored"
        time.sleep(0.05)
    os.killpg(process.pid, signum)
    stderr = process.communicate(timeout=120)[1]
    assert process.returncode == code
    assert "Traceback" not in stderr
    name = signal.Signals(signum).name
    assert f"exosim sweep: stopped by {name}; results already written are kept" in stderr
    kept = {path.name: path.stat().st_mtime_ns for path in (out / CELLS_DIR).glob("*.json")}
    assert len(kept) == 1
    done = subprocess.run(_sweep(out), env=environ, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "1 cell(s) run, 1 already done (2 ok" in done.stdout
    assert {name: (out / CELLS_DIR / name).stat().st_mtime_ns for name in kept} == kept


def test_errors_page_lists_every_case():
    """docs/errors.md holds every case with a message that has the case's expected part."""
    rows = PAGE.read_text(encoding="utf-8").splitlines()
    for case in CASES:
        row = next((r for r in rows if r.startswith(f"| `{case.shown}` |")), None)
        assert row is not None, f"{PAGE} lacks {case.shown!r}: {REGENERATE}"
        assert case.expected.replace("|", "\\|") in row, f"{case.shown!r}: {REGENERATE}"


REGENERATE = "regenerate it with `MUJOCO_GL=disable python tests/test_bad_inputs.py`"


def errors_page() -> str:
    """docs/errors.md: every case with the message it gets (run in a temporary folder)."""
    rows = []
    for case in CASES:
        message = refusal(case)[1].replace("|", "\\|")
        rows.append(f"| `{case.shown}` | {message} |")
    return "\n".join([
        "# Bad inputs and their messages",
        "",
        "Each input below is refused before any work or any write; command-line errors exit with "
        "code 2 (Python calls raise the exception shown). The messages are the ones the cases of "
        "`tests/test_bad_inputs.py` get: the page is generated by `MUJOCO_GL=disable python "
        "tests/test_bad_inputs.py`, which runs them in a folder holding the files "
        "`_make_files` describes (`walk.mot` is OpenSim's subject01 walk; `deg_as_rad.mot` and "
        "`rad_as_deg.mot` the same with wrong units; `g.csv` hip angles; `file.txt` a plain "
        "file; `junk/` a folder of other files).",
        "",
        "| input | message |",
        "|---|---|",
        *rows,
        "",
    ])


if __name__ == "__main__":
    import tempfile

    assert os.environ.get("MUJOCO_GL") == "disable", REGENERATE

    with tempfile.TemporaryDirectory() as folder:
        os.chdir(folder)
        _make_files(Path(folder))
        PAGE.write_text(errors_page(), encoding="utf-8")
    print(f"wrote {PAGE}")
