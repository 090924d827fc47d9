"""Files written atomically: each appears complete or not at all.

Every writer goes through a temporary file in the target's folder (created if missing), synced,
then renamed over the target with `os.replace`; an existing file stays intact if anything fails.
Files get mode 0o644. Long runs (sweeps, searches, datasets, training) write every result this
way, so an interrupted run loses nothing it had finished.

`check_outputs` is the one check of a command's output paths, run before any work: the rule for
every command is that missing folders above an output are created when it is written.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np


def _write_atomic(path: str | os.PathLike[str], write: Callable[[IO], None],
                  binary: bool = False) -> None:
    """Write through a temporary file in the target's folder (created if missing), then
    `os.replace` it into place; `write` receives the open file (text, or bytes if `binary`)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, temporary = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        mode = {"mode": "wb"} if binary else {"mode": "w", "encoding": "utf-8", "newline": ""}
        with os.fdopen(fd, **mode) as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(temporary, 0o644)  # mkstemp creates 0o600
        os.replace(temporary, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
        raise


def write_csv_atomic(path: str | os.PathLike[str], columns: Mapping[str, np.ndarray],
                     float_format: str = "%.6g") -> None:
    """Write `columns` as a CSV (names on the first line, then one row per sample).

    The file appears complete or not at all: it is written to a temporary file in the same folder,
    synced, then renamed over `path` (an existing file stays intact if anything fails). Mode 0o644.
    `float_format` applies to every value: the default `%.6g` keeps 6 significant digits, too few
    for e.g. the time of a long high-rate record (use `%.9g` there).

    Raises:
        ValueError: no columns, a name that is empty or holds `,`, `"` or a line break, a column
            that is not 1-D and numeric, or columns of different lengths.
    """
    if not columns:
        raise ValueError(f"{path}: no columns to write")
    arrays = {}
    for name, values in columns.items():
        if not name or any(char in name for char in ',"\r\n'):
            raise ValueError(f"{path}: column name {name!r} must be non-empty without , \" or "
                             f"line breaks")
        array = np.asarray(values)
        if array.ndim != 1 or not (np.issubdtype(array.dtype, np.number)
                                   or array.dtype == bool):
            raise ValueError(f"{path}: column {name!r} has shape {array.shape} and dtype "
                             f"{array.dtype}; must be 1-D numeric")
        arrays[name] = array
    lengths = {name: len(array) for name, array in arrays.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"{path}: columns differ in length: {lengths}")
    table = np.column_stack(list(arrays.values()))

    def write(handle: IO[str]) -> None:
        handle.write(",".join(arrays) + "\n")
        np.savetxt(handle, table, fmt=float_format, delimiter=",")

    _write_atomic(path, write)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def write_json_atomic(path: str | os.PathLike[str], obj: Any) -> None:
    """Write `obj` as indented JSON, atomically as `write_csv_atomic` does.

    NumPy arrays and scalars become lists and numbers. NaN and inf are refused (strict JSON).

    Raises:
        ValueError: for NaN or inf; TypeError for an object JSON cannot hold. Nothing is written.
    """
    write_text_atomic(path, json.dumps(obj, indent=2, allow_nan=False,
                                       default=_json_default) + "\n")


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write `text` to `path` atomically, as `write_csv_atomic` does."""
    _write_atomic(path, lambda handle: handle.write(text))


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> None:
    """Write `data` to `path` atomically, as `write_csv_atomic` does."""
    _write_atomic(path, lambda handle: handle.write(data), binary=True)


def figure_format(path: str | os.PathLike[str], option: str = "figure") -> str:
    """The matplotlib format of `path`'s suffix (e.g. "png", "pdf", "svg"); ValueError naming
    `option` and the allowed suffixes for a missing or unknown one."""
    from matplotlib.backend_bases import FigureCanvasBase  # matplotlib only when drawing

    allowed = FigureCanvasBase.get_supported_filetypes()
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in allowed:
        raise ValueError(f"{option} {path}: the suffix {Path(path).suffix or '(none)'!r} is not "
                         f"a figure format; allowed: {', '.join('.' + s for s in allowed)}")
    return suffix


def write_figure_atomic(path: str | os.PathLike[str], figure: Any) -> None:
    """Save a matplotlib `figure` to `path` atomically, in the format of its suffix
    (`figure_format`)."""
    form = figure_format(path)
    _write_atomic(path, lambda handle: figure.savefig(handle, format=form), binary=True)


Paths = Mapping[str, str | os.PathLike[str] | None]
"""Option name (e.g. "--out") -> path, None where the option was not given."""


def check_outputs(*, files: Paths | None = None, folders: Paths | None = None,
                  inputs: Paths | None = None) -> None:
    """ValueError unless every output can be written; run before any work, writes nothing.

    Each of `files` (outputs that are files) and `folders` (outputs that are folders) must not be
    an input or another output, a file output must not be a folder and a folder output not a
    file, and the nearest existing folder at or above each must be a folder this process can
    write in (tried with a nameless temporary file). Missing folders above an output are fine:
    the writers create them.
    """
    outputs = {option: (Path(path), is_folder)
               for paths, is_folder in ((files or {}, False), (folders or {}, True))
               for option, path in paths.items() if path is not None}
    given = {option: Path(path) for option, path in (inputs or {}).items() if path is not None}
    given.update({option: path for option, (path, _) in outputs.items()})
    options = list(given)
    for i, option in enumerate(options):
        for other in options[i + 1:]:
            if other in outputs and _same_path(given[option], given[other]):
                raise ValueError(f"{option} and {other} both name {given[other]}; an output must "
                                 f"not overwrite an input or another output: give another "
                                 f"{other}")
    for option, (path, is_folder) in outputs.items():
        if is_folder and path.exists() and not path.is_dir():
            raise ValueError(f"{option} {path} is a file; give a folder")
        if not is_folder and path.is_dir():
            raise ValueError(f"{option} {path} is a folder; give a file name")
        _check_writable(option, path if is_folder else path.parent)


def _same_path(a: Path, b: Path) -> bool:
    """Whether `a` and `b` name the same file (links and relative paths resolved)."""
    if a.exists() and b.exists():
        return os.path.samefile(a, b)
    return a.resolve() == b.resolve()


def _check_writable(option: str, folder: Path) -> None:
    """ValueError unless the nearest existing path at or above `folder` is a writable folder."""
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise ValueError(f"{option}: {existing} is a file, not a folder; give a path in a folder")
    try:
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as error:
        raise ValueError(f"{option}: cannot write in the folder {existing} "
                         f"({error.strerror})") from None
