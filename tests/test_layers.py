"""Layers point one way: the numerical packages import only numpy, scipy and filterpy."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "backend" / "tremorlab"
NUMERICAL = ("signals", "tracking", "fes", "biomech")
ALLOWED_THIRD_PARTY = {"numpy", "scipy", "filterpy"}
# tremorlab modules a numerical package may use: its own package, other numerical ones, errors.
ALLOWED_INTERNAL = {"tremorlab.errors", *(f"tremorlab.{p}" for p in NUMERICAL)}
STDLIB_OK = {
    "math",
    "dataclasses",
    "functools",
    "typing",
    "collections",
    "enum",
    "fractions",
    "itertools",
    "abc",
    "warnings",
    "time",
    "__future__",
    "cmath",
    "statistics",
    "heapq",
    "bisect",
    "operator",
    "numbers",
    "copy",
    "logging",
    # the safety layer's own small lock beside the stimulator's (an e-stop waiting for it)
    "threading",
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _numerical_files() -> list[Path]:
    files = []
    for pkg in NUMERICAL:
        root = PACKAGE / pkg
        if root.exists():
            files += [p for p in root.rglob("*.py") if "stimulators" not in p.parts]
    return files


@pytest.mark.parametrize("path", _numerical_files(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_numerical_modules_import_no_framework(path: Path) -> None:
    for name in _imports(path):
        top = name.split(".")[0]
        if top == "tremorlab":
            assert any(name == a or name.startswith(a + ".") for a in ALLOWED_INTERNAL), name
        else:
            assert top in ALLOWED_THIRD_PARTY or top in STDLIB_OK, f"{path.name} imports {name}"
