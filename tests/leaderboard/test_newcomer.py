"""What a newcomer meets: planner errors flagged, solvers run where they belong, a public set's default
store with its published secret, the check against a committed table, and a README whose table is the
committed one."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from ccsbench_core.agent import PLANNER_ERROR, Budget, SolverSpec, planner_error
from ccsbench_core.ccs import CCSConfig, SpillpointPOMDP, Stop
from leaderboard import published, runner
from leaderboard.ranking import rank
from leaderboard.report import render
from leaderboard.report.text import faults_cell
from leaderboard.store import Store

from .test_ranking import B, make_row

ROOT = Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------------------------------------------------
# planner errors


def _with_infos(row, infos):
    return dataclasses.replace(row, trajectory={"agent_info": infos})


def test_planner_errors_are_counted_per_solver_and_flag_it_like_a_fault():
    error = {PLANNER_ERROR: "OSError: [Errno 30] Read-only file system"}
    rows = [
        _with_infos(make_row("a", 0, 0.0), [{"decision": 0}, error]),
        _with_infos(make_row("a", 1, 0.0), [error, error]),
        _with_infos(make_row("a", 2, 1.0), [{"decision": 0}, {PLANNER_ERROR: ""}]),  # empty: no error
        _with_infos(make_row("b", 0, 0.0), [{"decision": 0}]),
        _with_infos(make_row("b", 1, 0.0), [{"decision": 0}]),
        _with_infos(make_row("b", 2, 1.0), [{"decision": 0}]),
    ]
    entries = {e.solver: e for e in rank(rows, n_bootstrap=B).entries}
    a, b = entries["a"], entries["b"]
    assert (a.planner_error_episodes, a.planner_error_decisions, a.flagged) == (2, 3, True)
    assert (b.planner_error_episodes, b.planner_error_decisions, b.flagged) == (0, 0, False)
    assert a.faults == {} and a.completed == 3  # the episodes were played: scored as played
    assert faults_cell(a) == "0; planner errors in 2 episodes (3 decisions)" and faults_cell(b) == "0"
    row = a.to_row()
    assert (row["planner_error_episodes"], row["planner_error_decisions"], row["flagged"]) == (2, 3, True)
    markdown = render(rank(rows, n_bootstrap=B), rows, "md")
    assert "`a` ⚠" in markdown and "`b` ⚠" not in markdown
    assert "planner errors in 2 episodes (3 decisions)" in markdown


def test_planner_error_names_the_exception():
    assert planner_error(OSError(30, "Read-only file system")) == "OSError: [Errno 30] Read-only file system"


def test_chance_constrained_stops_safely_on_an_error_and_says_so(monkeypatch):
    from ccsbench_core.plugins import discover

    pomdp = SpillpointPOMDP(CCSConfig.paper())
    agent = discover().spec("chance-constrained").build(pomdp, {}, Budget(), np.random.default_rng(0))

    def broken(*_):
        raise OSError(30, "Read-only file system")

    monkeypatch.setattr(agent, "_inject_or_observe", broken)
    drill = agent.act()
    assert PLANNER_ERROR not in agent.info
    state = pomdp.state_from_realization(0.3, 0.5, 0.2, 1.0)
    step = pomdp.gen(state, drill, np.random.default_rng(1))
    agent.observe(drill, step.observation)
    action = agent.act()
    assert isinstance(action, Stop)
    assert agent.info[PLANNER_ERROR] == "OSError: [Errno 30] Read-only file system"


# ---------------------------------------------------------------------------------------------------------
# solvers run where they belong


def test_a_solver_declares_the_problems_it_plays():
    spec = SolverSpec("c", "1", "constrained only", lambda *a: None, problems="constrained")
    assert spec.unsupported_reason(SpillpointPOMDP(CCSConfig.paper())) is not None
    assert spec.unsupported_reason(SpillpointPOMDP(CCSConfig.preset("cpomdp-icaps23"))) is None
    assert SolverSpec("u", "1", "any", lambda *a: None).unsupported_reason(SpillpointPOMDP()) is None
    with pytest.raises(ValueError, match=r"problems: expected one of \['any', 'constrained'\]"):
        SolverSpec("x", "1", "bad", lambda *a: None, problems="unconstrained")


def test_a_default_run_leaves_out_what_does_not_play_the_problem_and_a_named_one_is_an_error():
    solvers = [
        runner.SolverRun("any", "any", {}, {}, "1", "d"),
        runner.SolverRun("con", "con", {}, {}, "1", "d", problems="constrained"),
    ]
    paper = SpillpointPOMDP(CCSConfig.paper())
    kept, left_out = runner.playable(solvers, paper, leave_out=True)
    assert [s.text for s in kept] == ["any"] and set(left_out) == {"con"}
    assert "constrained problems only" in left_out["con"]
    with pytest.raises(ValueError, match="--solver con: it plays constrained problems only"):
        runner.playable(solvers, paper, leave_out=False)
    kept, left_out = runner.playable(solvers, SpillpointPOMDP(CCSConfig.preset("cpomdp-icaps23")), False)
    assert len(kept) == 2 and left_out == {}


def test_the_shipped_constrained_planners_declare_constrained_problems():
    from ccsbench_core.plugins import discover

    registry = discover()
    declared = {name: entry.spec.problems for name, entry in registry.solvers.items()}
    assert {declared[n] for n in ("cpomcpow", "cpft-dpw", "cpomcp-dpw", "cobets")} == {"constrained"}
    assert {declared[n] for n in ("random", "fixed-schedule", "pomcpow-sir", "chance-constrained")} == {"any"}


# ---------------------------------------------------------------------------------------------------------
# the published table


def test_a_public_set_with_a_committed_table_has_its_own_default_store_and_secret(tmp_path):
    assert published.default_db("paper-v1") == Path("ccsbench-paper-v1.sqlite")
    assert published.default_db("dev-v1") == Path("ccsbench-results.sqlite")
    assert published.default_db("prior:100") == Path("ccsbench-results.sqlite")
    assert published.published_secret("prior:100") is None
    committed = published.COMMITTED_TABLES["paper-v1"].read_text()
    # the committed table's store was made with this secret, and says so
    assert "Seed secret of the results store: published, private." in committed


def test_the_default_store_of_a_public_set_is_created_with_the_published_secret(tmp_path, monkeypatch):
    from leaderboard.commands import _store

    monkeypatch.chdir(tmp_path)

    class Args:
        db = None
        scenarios = "paper-v1"

    with _store(Args()) as store:
        assert store.path.name == "ccsbench-paper-v1.sqlite"
        assert store.secret == published.published_secret("paper-v1")
        assert store.secret_status == "published, private"
    Args.scenarios = "prior:5"
    with _store(Args()) as store:
        assert store.path.name == "ccsbench-results.sqlite"
        assert store.secret != published.published_secret("paper-v1")  # a fresh secret: the draw stays secret
    Args.db = tmp_path / "mine.sqlite"
    Args.scenarios = "paper-v1"
    with _store(Args()) as store:
        assert store.secret != published.published_secret("paper-v1") and "generated" in store.secret_status


TABLE = """\
# ccsbench leaderboard: s

- Scenario set `s`: 2 episodes over 1 scenarios, latest finished 2026-12-24T11:00:00.123+00:00.

| Rank | Method | Return | Decision time | CPU per decision | Faults |
| --- | --- | --- | --- | --- | --- |
| 1 | `a` | 1.00 ± 0.10 | 12 ms | 11 ms | 0 |
| 2 | `b` | 0.50 ± 0.10 | 3 ms | 2 ms | 0 |
"""


def test_the_check_against_a_committed_table_ignores_timings_only():
    other_machine = (
        TABLE.replace("12 ms | 11 ms", "40 ms | 39 ms").replace("11:00:00.123", "17:42:01.001") + "\n\n"
    )
    assert published.table_differences(other_machine, TABLE) == []
    isolated = TABLE.replace(
        "+00:00.\n",
        "+00:00.\n- Agent isolation (2 episode(s)): user+mount+net+ipc+pid namespaces; cgroups: ...\n",
    )  # what held the agents on the machine that ran (not in the tables committed before it was shown)
    assert isolated != TABLE and published.table_differences(isolated, TABLE) == []
    for changed in (
        TABLE.replace("1.00 ± 0.10", "1.01 ± 0.10"),  # a number
        TABLE.replace("| 0 |\n| 2", "| 1 crash |\n| 2"),  # a fault
        TABLE.replace("| 0 |\n| 2", "| 0; planner errors in 1 episode (1 decision) |\n| 2"),
        TABLE.replace("`b`", "`c`"),  # another solver
        TABLE.replace("2 episodes", "3 episodes"),
    ):
        differences = published.table_differences(changed, TABLE)
        assert differences and any(line.startswith("+") for line in differences)


def _markdown_table(text: str, heading: str) -> list[list[str]]:
    """The rows (cells) of the first Markdown table after ``heading``."""
    lines = text[text.index(heading) :].splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("|"))
    rows = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return [rows[0], *rows[2:]]


def test_the_readme_table_is_the_committed_table_of_the_first_command():
    """Every row and figure of the README's table is the committed paper-v1 table's (the table the README's
    first command prints, `--check` in CI), and it shows every solver that table holds."""
    readme = _markdown_table((ROOT / "README.md").read_text(), "## Current leaderboard")
    committed = _markdown_table(published.COMMITTED_TABLES["paper-v1"].read_text(), "| Rank |")
    header = committed[0]
    by_solver = {row[header.index("Method")]: row for row in committed[1:]}
    readme_header = readme[0]
    assert readme_header == [
        "Rank", "Solver", "Return [95% CI]", "Sensor locations", "Leak fraction [95% Wilson]",
        "Trap efficiency",
    ]  # fmt: skip
    assert [row[1] for row in readme[1:]] == list(by_solver)
    for row in readme[1:]:
        mine = by_solver[row[1]]
        assert row[0] == mine[header.index("Rank")]
        assert row[2] == f"{mine[header.index('Return')]} {mine[header.index('Return 95% CI')]}"
        assert row[3] == mine[header.index("Observations")]
        assert row[4] == f"{mine[header.index('Leak fraction')]} {mine[header.index('Leak 95% CI')]}"
        assert row[5] == mine[header.index("Trap efficiency")]
    bound = re.search(r"Omniscient bound: ([0-9.]+)", published.COMMITTED_TABLES["paper-v1"].read_text())
    assert bound is not None and f"{bound.group(1)} per episode" in (ROOT / "README.md").read_text()


def test_stores_keep_a_published_origin(tmp_path):
    with Store(tmp_path / "s.sqlite") as store:
        store.import_secret(bytes(32), origin="published")
        assert store.secret_status == "published, private"
