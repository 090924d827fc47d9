"""Digests of the code and files that results are made by.

A cached dataset or a resumed sweep is reused only when its key matches; these digests go into
those keys, so that results made by other code (a changed inverse dynamics, controller or set of
weights) are never taken for this code's, while edits elsewhere keep them valid.
"""

from __future__ import annotations

import ast
import functools
import hashlib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]  # the repository: exosim/, controllers/, assets/
PACKAGES = ("exosim", "controllers", "training")
MODELS = (("exosim/data", "*.csv"), ("exosim/data", "*.json"), ("assets/mjcf", "*.xml"))


def _source(module: str) -> Path | None:
    """The file of `module` (dotted, one of PACKAGES), None if it is not a module of ours or is
    this one (how a digest is taken does not make results)."""
    base = ROOT.joinpath(*module.split("."))
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if module.split(".")[0] in PACKAGES and path.is_file() and path != Path(__file__).resolve():
            return path
    return None


def _imported_trees(modules: tuple[str, ...]) -> dict[Path, ast.Module]:
    """The syntax trees of `modules` and of every module of ours they import, directly or not,
    by file (each file parsed once)."""
    found, todo = {}, [path for path in map(_source, modules) if path]
    while todo:
        path = todo.pop()
        if path in found:
            continue
        tree = found[path] = ast.parse(path.read_bytes())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
            else:
                continue
            todo += [source for source in map(_source, names) if source and source not in found]
    return found


def _code(tree: ast.Module) -> bytes:
    """What of a Python file runs: its syntax tree without docstrings (comments and layout are
    not in it). Takes the docstrings out of `tree`."""
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        first = body[0] if isinstance(body, list) and body else None
        if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(
                first.value.value, str):
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree).encode()


@functools.cache
def digest(modules: tuple[str, ...], globs: tuple[tuple[str, str], ...] = MODELS) -> str:
    """SHA-256 (hex) of the code of `modules` and of what they import from our packages (`_code`:
    comments and docstrings do not count), and of the files matching the (folder, pattern)
    `globs` under ROOT (their bytes), each by its path relative to ROOT."""
    contents = {path: _code(tree) for path, tree in _imported_trees(modules).items()}
    contents |= {path: path.read_bytes() for folder, pattern in globs
                 for path in (ROOT / folder).glob(pattern)}
    out = hashlib.sha256()
    for path in sorted(contents):
        out.update(path.relative_to(ROOT).as_posix().encode() + b"\0" + contents[path] + b"\0")
    return out.hexdigest()


def run_digest() -> str:
    """What a closed-loop run is made by: the simulation and what it imports, every controller of
    `controllers/` (not those other packages register), the models and the shipped weights."""
    controllers = tuple(f"controllers.{path.stem}" for path in (ROOT / "controllers").glob("*.py"))
    return digest(("exosim.sim", "exosim.control", *controllers),
                  (*MODELS, ("assets/weights", "*.safetensors")))
