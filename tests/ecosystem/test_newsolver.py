"""``ccsbench new-solver``: names, files, and the whole path of a newcomer (generate, pip install, list,
run on paper-v1, pass the generated tests)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from leaderboard.cli import main as cli_main
from leaderboard.newsolver import Skeleton, skeleton, write_skeleton

# A name no real plugin uses, so a leftover installation is recognisable and removable.
SELFTEST = "newsolver-selftest"


@pytest.mark.parametrize(
    ("name", "distribution", "package"),
    [
        ("my-solver", "ccsbench-my-solver", "ccsbench_my_solver"),
        ("POMCP.v2", "ccsbench-pomcp.v2", "ccsbench_pomcp_v2"),
        ("ccsbench-thing", "ccsbench-thing", "ccsbench_thing"),
        ("3d", "ccsbench-3d", "ccsbench_3d"),
    ],
)
def test_names(name, distribution, package):
    names = Skeleton.of(name)
    assert (names.solver, names.distribution, names.package) == (name, distribution, package)
    assert names.package.isidentifier()


@pytest.mark.parametrize("name", ["", "-x", "my solver", "a/b", "é"])
def test_bad_names(name):
    with pytest.raises(ValueError, match="NAME"):
        Skeleton.of(name)


def test_skeleton_files_are_valid_python_and_toml():
    import tomllib

    files = skeleton("my-solver")
    assert sorted(files) == [
        ".github/workflows/ccsbench.yml",
        "README.md",
        "ccsbench_my_solver/__init__.py",
        "ccsbench_my_solver/agent.py",
        "ccsbench_my_solver/plugin.py",
        "pyproject.toml",
        "tests/test_my_solver.py",
    ]
    for path, text in files.items():
        assert "$" not in text.replace("$ ", ""), path  # every placeholder substituted
        if path.endswith(".py"):
            compile(text, path, "exec")
    project = tomllib.loads(files["pyproject.toml"])
    assert project["project"]["name"] == "ccsbench-my-solver"
    assert project["project"]["entry-points"]["ccsbench"] == {
        "ccsbench_my_solver": "ccsbench_my_solver.plugin"
    }
    import yaml

    workflow = yaml.safe_load(files[".github/workflows/ccsbench.yml"])
    steps = workflow["jobs"]["compare"]["steps"]
    assert "ccsbench compare --db ../base.sqlite --against ../change.sqlite my-solver" in steps[-1]["run"]
    assert steps[-1]["run"].count('--set "`cat ../secret.txt`"') == 2  # one secret, both stores


def test_write_refuses_a_non_empty_directory(tmp_path):
    (tmp_path / "keep.txt").write_text("mine")
    with pytest.raises(ValueError, match="--dir"):
        write_skeleton("x", tmp_path)
    assert [p.name for p in tmp_path.iterdir()] == ["keep.txt"]


def test_cli_writes_into_the_default_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli_main(["new-solver", "my-solver"]) == 0
    assert (tmp_path / "ccsbench-my-solver" / "ccsbench_my_solver" / "agent.py").is_file()
    assert "pip install -e ccsbench-my-solver" in capsys.readouterr().out
    assert cli_main(["new-solver", "my-solver"]) == 2  # the directory is not empty any more
    assert cli_main(["new-solver", "not a name"]) == 2


def test_generated_spec_and_agent_work_without_installation(tmp_path, monkeypatch):
    """The generated plugin module imports from its source tree and its agent plays a CCS episode."""
    import importlib

    import numpy as np

    from ccsbench_core.agent import Budget
    from ccsbench_core.ccs import SpillpointPOMDP
    from ccsbench_core.simulate import simulate
    from ccsbench_core.testing import spec_problems

    write_skeleton("inline-check", tmp_path / "plugin")
    monkeypatch.syspath_prepend(str(tmp_path / "plugin"))
    plugin = importlib.import_module("ccsbench_inline_check.plugin")
    assert spec_problems(plugin.SOLVER) == []
    pomdp = SpillpointPOMDP()
    agent = plugin.SOLVER.build(pomdp, {"particles": 30}, Budget(tree_queries=40), np.random.default_rng(0))
    truth = pomdp.state_from_realization(0.11, 0.24, 0.063, 1.0)
    episode = simulate(pomdp, agent, truth, np.random.default_rng(1))
    assert episode.steps >= 2 and episode.metrics["trapped"] > 0
    assert all(info["simulations"] <= 40 for info in episode.agent_info)


def _run(args: list[str], cwd: Path, timeout: float = 900) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    result = subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)
    assert result.returncode == 0, f"{' '.join(args)} failed:\n{result.stdout}\n{result.stderr}"
    return result


def _pip(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return _run([sys.executable, "-m", "pip", *args, "--disable-pip-version-check", "-q"], cwd)


@pytest.fixture
def installed_selftest(tmp_path):
    """The skeleton of SELFTEST, pip-installed (editable) into this interpreter; uninstalled afterwards."""
    names = Skeleton.of(SELFTEST)
    root = tmp_path / names.distribution
    write_skeleton(SELFTEST, root)
    subprocess.run(
        [sys.executable, "-m", "pip", "uninstall", "-y", "-q", names.distribution], capture_output=True
    )
    try:
        _pip("install", "-e", str(root), cwd=tmp_path)
        yield root
    finally:
        subprocess.run(
            [sys.executable, "-m", "pip", "uninstall", "-y", "-q", names.distribution], capture_output=True
        )


# Not marked slow (slow tests do not run by default, and this is the acceptance test): pip's
# isolated build, 10 short episodes and the kit took 65-160 s on a 2-core machine busy with other jobs
# (load average 8), mostly waiting for a core.
def test_generated_plugin_installs_lists_runs_and_passes_its_tests(installed_selftest, tmp_path):
    cli = [sys.executable, "-m", "leaderboard.cli"]
    listed = json.loads(_run([*cli, "solvers", "--json"], tmp_path).stdout)
    entry = next(row for row in listed if row["name"] == SELFTEST)
    assert entry["status"] == "ok" and entry["distribution"] == "ccsbench-newsolver-selftest 0.1.0"
    db = tmp_path / "results.sqlite"
    run = [*cli, "run", "--solver", SELFTEST, "--scenarios", "paper-v1", "--db", str(db), "--quiet"]
    _run([*run, "--tree-queries", "20", "--workers", "2"], tmp_path)
    from leaderboard.store import Store

    with Store(db, readonly=True) as store:
        rows = store.rows("paper-v1")
    assert len(rows) == 10 and all(r.ok for r in rows), [r.fault_detail for r in rows if not r.ok]
    assert {r.solver_name for r in rows} == {SELFTEST} and rows[0].budget == {"tree_queries": 20}
    tests = _run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider"], installed_selftest)
    assert " passed" in tests.stdout and "failed" not in tests.stdout


def test_no_decision_of_the_skeleton_exceeds_its_budget(tmp_path, monkeypatch):
    """On a clock that advances 10 ms per reading: after a belief update of 0.6 s under a 1 s budget the
    skeleton's search stops once it has used the 0.4 s left, so the decision stays within its budget. (The
    earlier skeleton capped the search at 0.8 of the budget whatever the update had used: 1.4 s here.)"""
    import importlib

    from ccsbench_core.agent import Budget
    from ccsbench_core.models import Tiger

    write_skeleton("budget-check", tmp_path / "plugin")
    monkeypatch.syspath_prepend(str(tmp_path / "plugin"))
    agent_module = importlib.import_module("ccsbench_budget_check.agent")
    clock = {"now": 0.0}

    def tick() -> float:
        clock["now"] += 0.01
        return clock["now"]

    monkeypatch.setattr(agent_module.time, "process_time", tick)
    params = {"particles": 20, "samples": 10_000, "belief_cpu_seconds": 5.0}
    agent = agent_module.GreedyAgent(Tiger(), params, Budget(cpu_seconds=1.0), np.random.default_rng(0))
    agent.update_seconds = 0.6  # what the belief update of this decision took
    start = clock["now"]
    _, info = agent.decide()
    search = clock["now"] - start
    assert 0.35 <= search <= 0.42, search  # the 0.4 s the update left, to within one clock reading
    assert 0.6 + search <= 1.0 + 0.02
    assert info["simulations"] >= 1
