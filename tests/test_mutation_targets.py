"""The mutation-testing targets of ``benchmarks/mutation.py`` name code that exists: a function moved to
another module would otherwise leave its target mutating nothing, and its recorded score stale."""

from __future__ import annotations

import ast
import importlib.util
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _mutation():
    spec = importlib.util.spec_from_file_location("mutation_script", ROOT / "benchmarks" / "mutation.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


MUTATION = _mutation()


@pytest.mark.parametrize("module", sorted(MUTATION.TARGETS))
def test_every_target_module_and_its_functions_exist(module: str) -> None:
    source = ROOT / module
    assert source.is_file(), f"{module}: no such file"
    defined = {
        node.name
        for node in ast.walk(ast.parse(source.read_text(encoding="utf-8")))
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
    }
    missing = set(MUTATION.FUNCTIONS.get(module) or ()) - defined
    assert not missing, f"{module}: the mutation target names functions it does not define: {sorted(missing)}"


@pytest.mark.parametrize("module", sorted(MUTATION.TARGETS))
def test_every_target_runs_test_files_that_exist(module: str) -> None:
    arguments = MUTATION.TARGETS[module]
    files = [a.split("::")[0] for a in arguments if a.endswith(".py") or ".py::" in a]
    assert files, f"{module}: no test file in {shlex.join(arguments)}"
    for name in files:
        assert (ROOT / name).is_file(), f"{module}: no test file {name}"
