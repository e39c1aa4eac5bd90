"""The layering, checked on the source: the core imports nothing above it, and no modules import each other
in a circle (function-level imports included: a cycle hidden in a function is still a cycle).

Layers (docs/architecture.md): ``ccsbench_core`` (depends on numpy, scipy, numba, pluggy; optional
hypothesis for the physics kit) < the app ``leaderboard`` < the solver plugins, which depend on the core
alone (not the app, not another plugin). Imports under ``if TYPE_CHECKING:`` are annotations, not
imports, and are left out; dynamic imports of a literal name (``importlib.import_module("x")``,
``import_module("x")``, ``__import__("x")``) count as imports.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("ccsbench_core", "leaderboard")
PLUGINS = sorted(p for p in (ROOT / "plugins").glob("*/ccsbench_*") if p.is_dir())


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules(root: Path, package: str) -> dict[str, Path]:
    return {_module_name(p, root): p for p in (root / package).rglob("*.py")}


def _imports(path: Path, module: str, is_package: bool, known: frozenset[str] = frozenset()) -> set[str]:
    """Every module ``path`` imports (absolute names), TYPE_CHECKING blocks left out. ``from P import m``
    of a submodule m (one of ``known``) is an import of P.m; importing a submodule implies its parent
    packages for every importer alike, so parents are not counted."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skipped = {
        id(node)
        for block in ast.walk(tree)
        if isinstance(block, ast.If) and "TYPE_CHECKING" in ast.unparse(block.test)
        for stmt in block.body
        for node in ast.walk(stmt)
    }
    found: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if (dynamic := _dynamic_import(node)) is not None:
            found.add(dynamic)
        elif isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = module.split(".") if is_package else module.split(".")[:-1]
                anchor = anchor[: len(anchor) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            submodules = {f"{base}.{alias.name}" for alias in node.names} & known
            found |= submodules or {base}
            if len(submodules) < len(node.names):
                found.add(base)
    return found


#: Calls that import the module their first argument names.
DYNAMIC_IMPORTS = {"import_module", "__import__"}


def _dynamic_import(node: ast.AST) -> str | None:
    """The module a call ``importlib.import_module("x")`` / ``import_module("x")`` / ``__import__("x")``
    names with a literal string, else None."""
    if not isinstance(node, ast.Call) or not node.args:
        return None
    func = node.func
    name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else None
    first = node.args[0]
    if name in DYNAMIC_IMPORTS and isinstance(first, ast.Constant) and isinstance(first.value, str):
        return first.value
    return None


def _graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    known = frozenset(modules)
    return {
        name: {
            m for m in _imports(path, name, path.name == "__init__.py", known) if m in modules and m != name
        }
        for name, path in modules.items()
    }


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_core_imports_nothing_above_it():
    offenders = {}
    for name, path in _modules(ROOT, "ccsbench_core").items():
        above = {
            m for m in _imports(path, name, path.name == "__init__.py") if m.split(".")[0] != "ccsbench_core"
        }
        above = {m for m in above if m.split(".")[0] in ("leaderboard", *(p.name for p in PLUGINS))}
        if above:
            offenders[name] = sorted(above)
    assert offenders == {}


def test_the_app_imports_no_plugin():
    """The app finds solvers through entry points only, and imports their code only inside the sandbox."""
    plugins = {p.name for p in PLUGINS}
    offenders = {}
    for name, path in _modules(ROOT, "leaderboard").items():
        found = sorted(
            m for m in _imports(path, name, path.name == "__init__.py") if m.split(".")[0] in plugins
        )
        if found:
            offenders[name] = found
    assert offenders == {}


def _forbidden_for_plugin(plugin: str, imported: set[str]) -> list[str]:
    """What a plugin package ``plugin`` imports of the app or of another plugin."""
    others = {"leaderboard", *(p.name for p in PLUGINS)} - {plugin}
    return sorted(m for m in imported if m.split(".")[0] in others)


@pytest.mark.parametrize("plugin", PLUGINS, ids=lambda p: p.name)
def test_plugins_depend_on_the_core_alone(plugin):
    """No import of the app, nor of another plugin: each plugin installs and runs with the core alone."""
    offenders = {}
    for name, path in _modules(plugin.parent, plugin.name).items():
        above = _forbidden_for_plugin(plugin.name, _imports(path, name, path.name == "__init__.py"))
        if above:
            offenders[name] = above
    assert offenders == {}


def test_the_boundary_checks_see_dynamic_imports_and_plugin_to_plugin_imports(tmp_path):
    """The checks have teeth: a core module importing the app by importlib, and a plugin importing another
    plugin (statically, by import_module or by __import__), are found; a variable name is not a literal."""
    core = tmp_path / "core.py"
    core.write_text(
        "import importlib\n\ndef load():\n    return importlib.import_module('leaderboard.store')\n"
        "def other(name):\n    return importlib.import_module(name)\n"
    )
    assert _imports(core, "ccsbench_core.core", False) == {"importlib", "leaderboard.store"}
    plugin = tmp_path / "plugin.py"
    plugin.write_text(
        "from importlib import import_module\nimport ccsbench_pomcpow.search\n"
        "X = import_module('ccsbench_mcts')\nY = __import__('leaderboard')\nimport ccsbench_chance.risk\n"
    )
    imported = _imports(plugin, "ccsbench_chance.plugin", False)
    assert _forbidden_for_plugin("ccsbench_chance", imported) == [
        "ccsbench_mcts", "ccsbench_pomcpow.search", "leaderboard"
    ]  # fmt: skip


def test_no_import_cycles():
    modules = {}
    for package in PACKAGES:
        modules |= _modules(ROOT, package)
    assert _cycles(_graph(modules)) == []


def test_the_cycle_check_finds_a_cycle(tmp_path):
    """The check has teeth: a cycle through a function-level import is found."""
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("from pkg import b\n")
    (package / "b.py").write_text("def f():\n    from pkg.a import x\n")
    (package / "c.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg import a\n"
    )
    graph = _graph(_modules(tmp_path, "pkg"))
    assert _cycles(graph) == [["pkg.a", "pkg.b"]]
    assert graph["pkg.c"] == set()


#: Third-party distributions the core may import (pyproject's dependencies), and what the two kits that run
#: inside a user's pytest may import besides (the physics kit's extra adds hypothesis).
CORE_DEPENDENCIES = {"numpy", "scipy", "numba", "pluggy"}
KITS = {"ccsbench_core.testing": {"pytest"}, "ccsbench_core.physics_kit": {"pytest", "hypothesis"}}


def test_the_core_needs_only_its_declared_dependencies():
    """A solver plugin installs the core without rich, matplotlib, dask or gymnasium."""
    import sys

    allowed = {*sys.stdlib_module_names, "ccsbench_core", *CORE_DEPENDENCIES}
    offenders = {}
    for name, path in _modules(ROOT, "ccsbench_core").items():
        extra = next((deps for kit, deps in KITS.items() if name == kit or name.startswith(kit + ".")), set())
        tops = {m.split(".")[0] for m in _imports(path, name, path.name == "__init__.py")}
        if tops - allowed - extra:
            offenders[name] = sorted(tops - allowed - extra)
    assert offenders == {}
