"""Packaging that cannot drift: each distribution's version in one place, every plugin's range on the core
satisfied by the core (and closed before the next minor release, which may break the plugin API), the
package data declared, and the published results hidden from agents."""

from __future__ import annotations

import ast
import tempfile
import tomllib
from pathlib import Path

import pytest
from packaging.specifiers import SpecifierSet
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
PLUGIN_DIRS = sorted(p for p in (ROOT / "plugins").glob("ccsbench-*") if (p / "pyproject.toml").is_file())


def _project(directory: Path) -> dict:
    return tomllib.loads((directory / "pyproject.toml").read_text(encoding="utf-8"))["project"]


CORE_VERSION = Version(_project(ROOT)["version"])


def _core_range(dependencies: list[str]) -> SpecifierSet:
    """The specifier of the 'ccsbench' requirement among ``dependencies`` (PEP 508 strings)."""
    from packaging.requirements import Requirement

    ranges = [Requirement(d).specifier for d in dependencies if Requirement(d).name == "ccsbench"]
    assert len(ranges) == 1, f"expected one requirement on ccsbench, got {dependencies}"
    return ranges[0]


def _next_minor(version: Version) -> Version:
    return Version(f"{version.major}.{version.minor + 1}")


def test_the_shipped_plugins_are_found():
    names = {p.name for p in PLUGIN_DIRS}
    assert {"ccsbench-baselines", "ccsbench-chance", "ccsbench-mcts", "ccsbench-pomcpow"} <= names


@pytest.mark.parametrize("plugin", PLUGIN_DIRS, ids=lambda p: p.name)
def test_the_core_satisfies_each_plugins_range(plugin):
    core = _core_range(_project(plugin)["dependencies"])
    assert CORE_VERSION in core, f"{plugin.name} requires ccsbench{core}, the core is {CORE_VERSION}"
    # a plugin built against this core's API must not claim the next minor release, which may break it
    assert _next_minor(CORE_VERSION) not in core, f"{plugin.name}: ccsbench{core} is open past this API"
    assert Version(f"{CORE_VERSION.major}.{CORE_VERSION.minor}.0") in core


def test_the_new_solver_template_asks_for_the_same_range():
    from leaderboard.newsolver import write_skeleton

    with tempfile.TemporaryDirectory() as tmp:
        write_skeleton("range-check", Path(tmp) / "plugin")
        template = tomllib.loads((Path(tmp) / "plugin" / "pyproject.toml").read_text())["project"]
    plugins = {str(_core_range(_project(p)["dependencies"])) for p in PLUGIN_DIRS}
    assert plugins == {str(_core_range(template["dependencies"]))}


def _packages(directory: Path) -> list[Path]:
    names = ("ccsbench_core", "leaderboard") if directory == ROOT else ()
    return [directory / n for n in names] or sorted(directory.glob("ccsbench_*/"))


def _version_literals(path: Path) -> bool:
    """True if ``path`` assigns a literal version to ``__version__`` (the source-tree fallback aside)."""
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        targets = getattr(node, "targets", [])
        if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "__version__" for t in targets):
            value = node.value
            if isinstance(value, ast.Constant) and value.value != "0.0.0+unknown":
                return True
    return False


@pytest.mark.parametrize("directory", [ROOT, *PLUGIN_DIRS], ids=lambda p: p.name)
def test_each_version_is_written_once(directory):
    """The version is in pyproject.toml only; the package reads it from the installed metadata."""
    project = _project(directory)
    assert "version" not in project.get("dynamic", [])
    Version(project["version"])  # a valid version
    packages = _packages(directory)
    assert packages and all(p.is_dir() for p in packages)
    literal = [str(f) for p in packages for f in p.rglob("*.py") if _version_literals(f)]
    assert literal == []


@pytest.mark.parametrize("directory", [ROOT, *PLUGIN_DIRS], ids=lambda p: p.name)
def test_release_metadata(directory):
    """What ``twine check`` and an index page need: a Markdown readme, a description, a license (and the
    license files it names)."""
    project = _project(directory)
    assert project["readme"] == "README.md" and (directory / "README.md").is_file()
    assert project["license"]
    assert all((directory / name).is_file() for name in project.get("license-files", []))
    assert project["description"] and project["requires-python"] == ">=3.11"


def test_package_data_is_declared():
    """The registered scenario sets and the published result tables ship in the wheel (.ci/wheels checks
    the built wheel itself)."""
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    assert data == {"ccsbench_core": ["data/*.json"], "leaderboard": ["results/*.md"]}
    registered = {p.name for p in (ROOT / "ccsbench_core" / "data").glob("*.json")}
    assert {"dev-v1.json", "paper-v1.json", "test-v1.json", "test-v2.json"} <= registered
    assert (ROOT / "leaderboard" / "results" / "paper-v1.md").is_file()


def test_agents_cannot_read_the_published_results():
    """The result tables hold the secrets of their stores: the sandbox masks them wherever they are
    installed, like the registered scenario data."""
    from leaderboard import runner, sandbox

    plan = sandbox.plan_sandbox(tempfile.mkdtemp(), hidden=runner.hidden_package_data())
    masked = [*plan.masked_dirs, *plan.masked_files]
    shipped = [
        *(ROOT / "leaderboard" / "results").glob("*.md"),
        *(ROOT / "ccsbench_core" / "data").glob("*.json"),
    ]
    assert shipped
    for path in shipped:
        visible = any(str(path).startswith(b.rstrip("/") + "/") for b in plan.binds)
        hidden = any(str(path) == m or str(path).startswith(m.rstrip("/") + "/") for m in masked)
        assert hidden or not visible, f"{path} is readable by agents"
