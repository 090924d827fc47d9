"""Atomic writes (`exosim.files`): the file is complete or absent, never partial."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from exosim import files
from exosim.files import write_csv_atomic, write_json_atomic


def test_write_csv_atomic_leaves_only_the_file(tmp_path: Path) -> None:
    path = tmp_path / "out.csv"
    write_csv_atomic(path, {"time_s": np.array([0.0, 0.5]), "n": np.array([1, 2])})
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv"]
    assert path.read_text() == "time_s,n\n0,1\n0.5,2\n"


@pytest.mark.parametrize("existing", [False, True])
def test_write_csv_atomic_never_leaves_a_partial_file(tmp_path: Path, monkeypatch,
                                                      existing: bool) -> None:
    path = tmp_path / "out.csv"
    if existing:
        path.write_text("old,content\n")

    def failing_savetxt(handle, *args, **kwargs) -> None:
        handle.write("0,1\n0.5,")
        raise OSError("disk full")

    monkeypatch.setattr(files.np, "savetxt", failing_savetxt)
    with pytest.raises(OSError, match="disk full"):
        write_csv_atomic(path, {"a": np.arange(3.0), "b": np.arange(3.0)})
    assert [p.name for p in tmp_path.iterdir()] == (["out.csv"] if existing else [])
    if existing:
        assert path.read_text() == "old,content\n"


@pytest.mark.parametrize(("columns", "match"), [
    ({"a": np.arange(3), "b": np.arange(2)}, "differ in length"),
    ({}, "no columns"),
    ({"a,b": np.arange(3)}, "column name 'a,b'"),
    ({"a": np.ones((2, 2))}, "must be 1-D numeric"),
])
def test_write_csv_atomic_validates(tmp_path: Path, columns: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        write_csv_atomic(tmp_path / "out.csv", columns)
    assert list(tmp_path.iterdir()) == []


def test_write_json_atomic(tmp_path: Path) -> None:
    path = tmp_path / "r.json"
    write_json_atomic(path, {"w": np.float32(0.5), "n": np.int64(3), "v": np.arange(2.0)})
    assert json.loads(path.read_text()) == {"w": 0.5, "n": 3, "v": [0.0, 1.0]}
    with pytest.raises(ValueError, match=re.escape("Out of range float")):
        write_json_atomic(tmp_path / "nan.json", {"x": float("nan")})
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]
