"""The rerun commands of the HTML report: built from what each row records, and valid ``ccsbench`` lines."""

from __future__ import annotations

import dataclasses
import shlex

import pytest

from leaderboard.cli import build_parser
from leaderboard.ranking import rank
from leaderboard.report.rerun import RERUN_DB, StoreFacts, rerun_commands, scenarios_argument

from .test_ranking import make_row

SECRET = "ab" * 32


def _rows(solvers, set_id="paper-v1", repetitions=1, budget=None):
    rows = [
        make_row(solver, s, float(s), set_id=set_id, repetition=r)
        for solver in solvers
        for s in range(3)
        for r in range(repetitions)
    ]
    return [dataclasses.replace(r, budget=dict(budget or {})) for r in rows]


def _commands(lines):
    """The ccsbench command lines, as argument lists (comments and shell assignments left out)."""
    return [shlex.split(line) for line in lines if line.startswith("ccsbench ")]


def _parse(argv):
    """Parse one generated command line with ccsbench's own parser (an unknown option exits)."""
    argv = [SECRET if a == "$SECRET" else a for a in argv[1:]]
    return build_parser(argv[0]).parse_args(argv)


def test_a_store_with_the_published_secret_reruns_into_the_default_store():
    rows = _rows(["random", "random[stop_on_leak=false]"])
    ranking = rank(rows, "paper-v1", n_bootstrap=20, secret_status="published, private")
    lines = rerun_commands(ranking, rows, StoreFacts("ccsbench-paper-v1.sqlite", "published", "common"))
    (command,) = _commands(lines)
    solvers = "random,random[stop_on_leak=false]"
    assert command == [
        "ccsbench", "leaderboard", "--scenarios", "paper-v1", "--solvers", solvers,
        "--out", "leaderboard.html",
    ]  # fmt: skip
    assert not any("secret" in line and not line.startswith("#") for line in lines)
    assert _parse(command).db is None


def test_another_store_imports_its_secret_with_its_seed_scheme_into_a_new_store():
    rows = _rows(["a", "b[x=1]"], repetitions=2, budget={"tree_queries": 300})
    ranking = rank(rows, "paper-v1", n_bootstrap=20, fault_penalty=50, secret_status="generated, private")
    lines = rerun_commands(ranking, rows, StoreFacts("my results.sqlite", "generated", "per-solver"))
    assert "SECRET=$(ccsbench secret --db 'my results.sqlite')" in lines  # quoted for the shell
    reveal, play = _commands(lines)
    assert reveal == [
        "ccsbench",
        "secret",
        "--db",
        RERUN_DB,
        "--set",
        "$SECRET",
        "--seed-scheme",
        "per-solver",
    ]
    assert _parse(reveal).seed_scheme == "per-solver"
    args = _parse(play)
    assert (args.solvers, args.repetitions, args.tree_queries, args.fault_penalty) == ("a,b[x=1]", 2, 300, 50)
    assert str(args.db) == RERUN_DB and args.scenarios == "paper-v1"
    assert any("--deadline, --memory-mb and --setup-cpu-seconds are not recorded" in line for line in lines)
    assert any("ccsbench 0.1.0" in line and "a 1.0 (ccsbench-a)" in line for line in lines)


def test_solvers_of_different_budgets_or_repetitions_run_apart_and_rank_together():
    rows = _rows(["a"], budget={"cpu_seconds": 0.5}) + _rows(["b"], repetitions=2)
    rows += _rows(["c@tree_queries=300"], budget={"tree_queries": 300})  # the label sets its budget
    ranking = rank(rows, "paper-v1", n_bootstrap=20, secret_status="generated, private")
    facts = StoreFacts("s.sqlite", seed_scheme="common")
    secret, *runs, last = [_parse(c) for c in _commands(rerun_commands(ranking, rows, facts))]
    assert (secret.set, secret.seed_scheme) == (SECRET, "common")
    assert sorted((r.solver, r.repetitions, r.cpu_seconds, r.tree_queries) for r in runs) == [
        (["a"], 1, 0.5, None), (["b"], 2, None, None), (["c@tree_queries=300"], 1, None, None),
    ]  # fmt: skip
    assert last.no_run and set(last.solvers.split(",")) == {"a", "b", "c@tree_queries=300"}


def test_a_large_tree_query_budget_stays_an_integer():
    rows = _rows(["a"], budget={"tree_queries": 1_000_000, "cpu_seconds": 2.5})
    ranking = rank(rows, "paper-v1", n_bootstrap=20, secret_status="published, private")
    facts = StoreFacts("ccsbench-paper-v1.sqlite", "published")
    args = _parse(_commands(rerun_commands(ranking, rows, facts))[-1])
    assert (args.tree_queries, args.cpu_seconds) == (1_000_000, 2.5)


def test_without_the_seed_scheme_the_command_says_where_to_find_it():
    rows = _rows(["a"])
    ranking = rank(rows, "paper-v1", n_bootstrap=20, secret_status="imported, private")
    lines = rerun_commands(ranking, rows)  # no StoreFacts: the origin from the ranking, the scheme unknown
    assert any(line.endswith("--seed-scheme SCHEME  # the scheme it printed") for line in lines)


@pytest.mark.parametrize(
    ("scenario_set", "argument", "noted"),
    [
        ("dev-v1", "dev-v1", False),
        ("prior-paper-n50-v1", "prior:50", False),
        ("prior-cpomdp-icaps23-n8-v1", "prior:8@cpomdp-icaps23", False),
        ("my-private-v1", "my-private-v1.json", True),
    ],
)
def test_the_scenarios_argument_names_the_set_again(scenario_set, argument, noted):
    assert scenarios_argument(scenario_set)[0] == argument
    assert (scenarios_argument(scenario_set)[1] is not None) == noted


def test_a_private_file_set_gets_a_placeholder_and_a_note():
    rows = _rows(["a"], set_id="my-private-v1")
    ranking = rank(rows, "my-private-v1", n_bootstrap=20)
    lines = rerun_commands(ranking, rows, StoreFacts("s.sqlite", seed_scheme="per-solver"))
    assert "# --scenarios: the private scenario file of my-private-v1: give its path" in lines
    assert _parse(_commands(lines)[-1]).scenarios == "my-private-v1.json"
