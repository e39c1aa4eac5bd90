"""Every shipped solver, sandboxed, from a cold compile cache: a copy of ccsbench's core and app without any
``__pycache__`` (so no numba cache) comes first on the path, the agent server compiles every kernel before
its sandbox, and one episode of each solver on a problem it plays must end without a fault, without a
planner error and without any kernel compiled inside the sandbox (the defect that made
``chance-constrained`` score 0 on a fresh install: its importance kernel compiled inside the read-only
root and failed)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from ccsbench_core.agent import PLANNER_ERROR
from ccsbench_core.scenarios import generate
from leaderboard.isolation import COMPILED_IN_SANDBOX

from .tools import Cli, run_args, stored_rows

ROOT = Path(__file__).resolve().parents[2]
#: The shipped solvers, by the preset of the problem each plays.
SHIPPED = {
    "paper": (
        "random",
        "fixed-schedule",
        "best-guess-mdp",
        "pomcpow-basic",
        "pomcpow-sir",
        "chance-constrained",
    ),
    "cpomdp-icaps23": ("cpomcpow", "cpft-dpw", "cpomcp-dpw", "cobets"),
}


@pytest.fixture(scope="module")
def cold_cli(tmp_path_factory) -> Cli:
    """The CLI with a copy of ccsbench_core and leaderboard (no caches) first on its path."""
    site = tmp_path_factory.mktemp("cold-site")
    for package in ("ccsbench_core", "leaderboard"):
        shutil.copytree(ROOT / package, site / package, ignore=shutil.ignore_patterns("__pycache__"))
    assert not list(site.rglob("*.nbi")) and not list(site.rglob("__pycache__"))
    return Cli(site, tmp_path_factory.mktemp("cold-cwd"))


@pytest.mark.parametrize("preset", sorted(SHIPPED))
def test_every_shipped_solver_plays_in_the_sandbox_from_a_cold_cache(cold_cli, preset, tmp_path):
    set_id = f"cold-{preset.replace('-', '')}-v1"
    scenarios = tmp_path / f"{set_id}.json"
    scenarios.write_text(json.dumps(generate(set_id, "one scenario", 1, seed=5, config_name=preset)))
    db = tmp_path / "cold.sqlite"
    args = run_args(scenarios, db, SHIPPED[preset], "--workers", "1", "--tree-queries", "30")
    result = cold_cli.run(*args, timeout=1500)
    assert result.returncode == 0, result.stderr[-3000:]
    rows = stored_rows(db)
    assert {solver for solver, _, _ in rows} == set(SHIPPED[preset])
    for (solver, _, _), row in rows.items():
        assert row.fault is None, f"{solver}: {row.fault}: {row.fault_detail[-2000:]}"
        infos = row.trajectory["agent_info"]
        assert infos, solver
        assert [i for i in infos if i.get(PLANNER_ERROR)] == [], solver
        assert [i[COMPILED_IN_SANDBOX] for i in infos if COMPILED_IN_SANDBOX in i] == [], solver
    # the kernels were compiled cold, into the copy, by the agent server before its sandbox
    assert list((cold_cli.site / "ccsbench_core").rglob("*.nbi"))
