"""The package's lazy names (``tremorlab.fes.__getattr__``): every public name comes from the
module its table names, and the three lists of them (the type checker's imports, ``__all__``, the
table) say the same."""

import ast
import importlib
from pathlib import Path

import pytest

from tremorlab import fes


def test_every_public_name_is_the_one_of_its_module() -> None:
    table = fes._SUBMODULES
    assert sorted(fes.__all__) == sorted(table)
    for name, submodule in table.items():
        module = importlib.import_module(f"tremorlab.fes.{submodule}")
        assert getattr(fes, name) is getattr(module, name), name


def test_the_type_checkers_imports_match_the_table() -> None:
    tree = ast.parse(Path(fes.__file__).read_text())
    checked = next(
        node
        for node in tree.body
        if isinstance(node, ast.If) and ast.unparse(node.test) == "TYPE_CHECKING"
    )
    imported = {
        alias.name: node.module.rsplit(".", 1)[1]
        for node in checked.body
        if isinstance(node, ast.ImportFrom) and node.module
        for alias in node.names
    }
    assert imported == fes._SUBMODULES


def test_an_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="has no attribute 'NoSuchName'"):
        fes.NoSuchName  # type: ignore[attr-defined]  # noqa: B018
