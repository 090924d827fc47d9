"""The `exosim` command: model summary and MJCF round trip, usage errors."""

import subprocess
import sys

import mujoco
import pytest

from exosim.cli import main
from exosim.exo import ExoSpec
from exosim.model import build
from exosim.subject import Subject


def test_model_writes_mjcf_that_loads_from_another_folder(tmp_path, capsys, monkeypatch):
    out = tmp_path / "written" / "model.xml"
    main(["model", "--height", "1.75", "--mass", "70", "--sex", "male", "--out", str(out)])
    printed = capsys.readouterr().out
    assert "standing height, m" in printed and "exo mass, kg" in printed
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    loaded = mujoco.MjModel.from_xml_path(str(out))
    built = build(Subject(1.75, 70.0, "male"), ExoSpec()).model
    assert list(loaded.body_mass) == pytest.approx(list(built.body_mass), rel=1e-6)
    assert loaded.body_subtreemass[loaded.body("pelvis").id] == pytest.approx(73.2, rel=1e-6)


def test_no_exo_model_has_the_subjects_mass(tmp_path):
    out = tmp_path / "bare.xml"
    main(["model", "--height", "1.60", "--mass", "55", "--sex", "female", "--no-exo",
          "--out", str(out)])
    loaded = mujoco.MjModel.from_xml_path(str(out))
    assert loaded.body_subtreemass[loaded.body("pelvis").id] == pytest.approx(55.0, rel=1e-6)
    assert loaded.nu == 1  # only the treadmill belt


@pytest.mark.parametrize(("args", "message"), [
    (["model", "--bogus"], "unrecognized arguments: --bogus"),
    (["model", "--height", "3"], "Subject.height_m = 3.0 m is outside the allowed range"),
    (["model", "--sex", "robot"], "invalid choice: 'robot'"),
])
def test_bad_input_is_a_usage_error_with_exit_code_2(args, message):
    result = subprocess.run([sys.executable, "-m", "exosim", *args], capture_output=True,
                            text=True, check=False)
    assert result.returncode == 2
    assert message in result.stderr
