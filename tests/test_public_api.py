"""The public API is declared: every public module of the core, the application and the shipped plugins
defines ``__all__``, and every name it lists exists in the module. The API reference renders these names
only (mkdocs.yml: ``filters: public``).

A module is public when no part of its dotted name starts with an underscore; tests are not modules of
the API. The check reads the source (importing ``leaderboard.warm`` would compile every kernel); a module
that resolves names lazily (a module-level ``__getattr__``) is imported and asked for them.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
from pathlib import Path

import pytest

PACKAGES = (
    "ccsbench_core",
    "leaderboard",
    "ccsbench_baselines",
    "ccsbench_chance",
    "ccsbench_constrained",
    "ccsbench_mcts",
    "ccsbench_pomcpow",
)


def _module_name(package_dir: Path, path: Path, package: str) -> str:
    parts = [package, *path.relative_to(package_dir).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def public_modules() -> list[tuple[str, Path]]:
    """(dotted name, source file) of every public module of :data:`PACKAGES`."""
    found = []
    for package in PACKAGES:
        spec = importlib.util.find_spec(package)
        assert spec is not None and spec.origin is not None, f"{package} is not installed"
        package_dir = Path(spec.origin).parent
        for path in sorted(package_dir.rglob("*.py")):
            name = _module_name(package_dir, path, package)
            parts = name.split(".")
            if "tests" in parts or any(part.startswith("_") for part in parts):
                continue
            found.append((name, path))
    return found


def _bound_names(body: list[ast.stmt]) -> set[str]:
    """Names bound by the top level of a module (including inside ``if`` and ``try`` blocks)."""
    names: set[str] = set()
    for node in body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Import | ast.ImportFrom):
            names.update((alias.asname or alias.name).split(".")[0] for alias in node.names)
        elif isinstance(node, ast.Assign | ast.AnnAssign | ast.AugAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names.update(n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name))
        elif isinstance(node, ast.If):
            names |= _bound_names(node.body) | _bound_names(node.orelse)
        elif isinstance(node, ast.Try):
            names |= _bound_names(node.body) | _bound_names(node.orelse)
            for handler in node.handlers:
                names |= _bound_names(handler.body)
    return names


def _declared_all(tree: ast.Module) -> ast.expr | None:
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else []
        if any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets):
            return node.value  # type: ignore[union-attr]
    return None


MODULES = public_modules()


def test_the_public_modules_are_found():
    names = {name for name, _ in MODULES}
    assert {"ccsbench_core", "ccsbench_core.agent", "leaderboard.ranking", "ccsbench_chance.agent"} <= names
    assert not any(part.startswith("_") for name in names for part in name.split("."))


@pytest.mark.parametrize(("name", "path"), MODULES, ids=[name for name, _ in MODULES])
def test_a_public_module_declares_all_and_every_listed_name_exists(name, path):
    tree = ast.parse(path.read_text(), filename=str(path))
    declared = _declared_all(tree)
    assert declared is not None, f"{name} ({path}) defines no __all__"
    bound = _bound_names(tree.body)
    if isinstance(declared, ast.List) and all(isinstance(e, ast.Constant) for e in declared.elts):
        listed = [e.value for e in declared.elts]  # type: ignore[attr-defined]
    else:  # computed: ask the module
        listed = list(importlib.import_module(name).__all__)
    assert len(listed) == len(set(listed)), f"{name}.__all__ lists a name twice"
    unbound = [n for n in listed if n not in bound]
    if unbound and "__getattr__" in bound:  # resolved lazily
        module = importlib.import_module(name)
        unbound = [n for n in unbound if not hasattr(module, n)]
    assert not unbound, f"{name}.__all__ names what the module does not define: {unbound}"
