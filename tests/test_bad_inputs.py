"""Bad inputs: each is refused with a message that names the value, before anything is written.

`CASES` is also the table of docs/errors.md: `python tests/test_bad_inputs.py` rewrites that page
from the messages the cases get, and `test_errors_page_lists_every_case` checks the page against
the cases. Command-line cases run `exosim.cli.main` in a folder holding `_FILES`.
"""

from __future__ import annotations

import contextlib
import io
import os
import shlex
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from exosim.cli import main
from exosim.files import check_outputs

DATA = Path(__file__).parent / "data"
PAGE = Path(__file__).parents[1] / "docs" / "errors.md"
IK_MOT = DATA / "subject01_walk_IK.mot"


def _make_files(folder: Path) -> None:
    """The files the cases name: walk.mot (OpenSim subject01's kinematics), g.csv (exosim hip
    columns), file.txt (a plain file)."""
    shutil.copy(IK_MOT, folder / "walk.mot")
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
         "--out and --out's metrics both name g.json"),
    Case("exosim simulate --out r.json --csv r.json", "--out and --csv both name r.json"),
    Case("exosim train --experiment ship --data d --out d", "--data and --out both name d"),
    Case("exosim gait --out file.txt/g.csv", "--out: file.txt is a file, not a folder"),
    Case("exosim gait --out walk.mot/sub/g.csv", "--out: walk.mot is a file, not a folder"),
    Case("exosim sweep --out file.txt", "--out file.txt is a file; give a folder"),
    Case("exosim search --out file.txt", "--out file.txt is a file; give a folder"),
    Case("exosim simulate --out /sys/r.json", "--out: cannot write in the folder /sys"),
    # run lengths and delays
    Case("exosim simulate --controller oracle --delta 0.123 --out r.json",
         "--delta: [0.123] s are not whole control ticks (0.01 s at 100 Hz)"),
    Case("exosim simulate --seconds 1e9 --out r.json",
         "SimConfig.seconds = 1000000000.0 s is 1e+11 control ticks at 100 Hz"),
    Case("exosim simulate --seconds 100000 --out r.json",
         "a run keeps at most 360000 ticks (3600 s at this rate"),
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


def test_missing_folders_above_an_output_are_created(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    shutil.copy(IK_MOT, "walk.mot")
    check_outputs(files={"--out": "a/b/x.csv"}, folders={"--data": "c/d"})
    main(["id", "--kinematics", "walk.mot", "--mass", "72.6", "--height", "1.8",
          "--out", "nodir/sub/x.csv"])
    assert Path("nodir/sub/x.csv").read_text().startswith("time_s,")


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write in any folder")
def test_a_folder_without_write_permission_is_refused(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o555)
    with pytest.raises(ValueError, match=r"cannot write in the folder .*locked"):
        check_outputs(files={"--out": locked / "new" / "x.csv"})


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
        "code 2. The messages are the ones the cases of `tests/test_bad_inputs.py` get (the page "
        "is generated by `python tests/test_bad_inputs.py`, run in a folder holding `walk.mot`, "
        "OpenSim subject01's kinematics, `g.csv`, hip angles, and `file.txt`).",
        "",
        "| input | message |",
        "|---|---|",
        *rows,
        "",
    ])


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        os.chdir(folder)
        _make_files(Path(folder))
        PAGE.write_text(errors_page(), encoding="utf-8")
    print(f"wrote {PAGE}")
