"""Tests of the ``ccsbench`` command line."""

from __future__ import annotations

import json

import pytest

from ccsbench_core.agent import Agent, Parameter, SolverSpec
from ccsbench_core.plugins import PluginSource, discover, hookimpl
from ccsbench_core.tables import plain_table
from leaderboard import cli
from leaderboard.cli import Subcommand, main, register_subcommand


class _Agent(Agent):
    def act(self):
        return 0

    def observe(self, action, observation):
        pass


def _spec(name, version="1.0"):
    return SolverSpec(
        name,
        version,
        f"{name}: a test solver",
        lambda *args: _Agent(),
        {
            "tree_queries": Parameter(int, 100, "simulations per decision", low=1),
            "mode": Parameter(str, "fast", "how to plan", choices=("fast", "slow")),
        },
    )


def _plugin(specs):
    class Plugin:
        @hookimpl
        def ccsbench_solvers(self):
            return specs

    return Plugin()


def _raise():
    raise ImportError("No module named 'cvxpy'")


@pytest.fixture
def registry(monkeypatch):
    reg = discover(
        [
            PluginSource.from_object("a", _plugin([_spec("alpha"), _spec("twin")]), "dist-a", "1.2"),
            PluginSource.from_object("b", _plugin([_spec("twin", "2.0")]), "dist-b", "0.3"),
            PluginSource("chance", _raise, "ccsbench-chance", "0.1", "ccsbench_chance.plugin"),
        ],
        entry_points=False,
    )
    monkeypatch.setattr(cli, "installed_solvers", lambda: reg)
    return reg


def test_solvers_plain_table(registry, capsys):
    assert main(["solvers", "--plain"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0].split() == ["name", "version", "distribution", "status"]
    alpha = next(line for line in lines if line.startswith("alpha"))
    assert alpha.split() == ["alpha", "1.0", "dist-a", "1.2", "ok"]
    assert "dist-a:twin" in out and "dist-b:twin" in out
    assert "duplicate: solver 'twin' is offered by dist-a 1.2, dist-b 0.3" in out
    chance = next(line for line in lines if line.startswith("chance"))
    assert "ccsbench-chance 0.1" in chance
    assert "broken: import failed: ImportError: No module named 'cvxpy'" in chance


def test_solvers_json(registry, capsys):
    assert main(["solvers", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["name"]: r["status"] for r in rows}["alpha"] == "ok"
    assert sum(r["status"].startswith("broken") for r in rows) == 1


def test_solvers_rich_table(registry, capsys):
    pytest.importorskip("rich")
    assert main(["solvers"]) == 0
    out = capsys.readouterr().out
    assert "alpha" in out and "chance" in out and "ccsbench solvers" in out


def test_solvers_verbose_shows_traceback(registry, capsys):
    assert main(["solvers", "--plain", "-v"]) == 0
    assert "Traceback" in capsys.readouterr().out


def test_solver_details_with_overrides(registry, capsys):
    assert main(["solvers", "--plain", "alpha[tree_queries=7]"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("alpha 1.0 (dist-a 1.2): alpha: a test solver")
    row = next(line for line in out.splitlines() if line.startswith("tree_queries"))
    assert row.split()[:4] == ["tree_queries", "int", "7", "[1,"]
    assert "one of 'fast', 'slow'" in out
    assert main(["solvers", "--json", "dist-b:twin"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["version"] == "2.0" and info["parameters"]["tree_queries"]["value"] == 100


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["solvers", "alpha[tree_queries=0]"], "tree_queries: expected a value in [1"),
        (["solvers", "alpha[depth=3]"], "unknown parameter 'depth'"),
        (["solvers", "alpha[tree_queries=1"], "unbalanced brackets"),
        (["solvers", "gamma"], "unknown solver 'gamma'"),
        (["solvers", "twin"], "use a qualified name"),
    ],
)
def test_bad_solver_input_exits_2(registry, capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("ccsbench solvers: error: ") and message in err


def test_usage_errors_exit_2(capsys):
    assert main([]) == 2
    assert "required: COMMAND" in capsys.readouterr().err
    assert main(["frobnicate"]) == 2
    assert "invalid choice: 'frobnicate'" in capsys.readouterr().err
    assert main(["solvers", "--plain", "--json"]) == 2
    assert "not allowed with argument" in capsys.readouterr().err


def test_help_and_version(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "solvers" in out and "demo" in out
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("ccsbench ")


def test_demo_runs(capsys):
    pytest.importorskip("leaderboard.demo")
    assert main(["demo", "--max-steps", "3"]) == 0
    out = capsys.readouterr().out
    assert "drill x=0.5" in out


def test_demo_bad_input_exits_2(capsys):
    pytest.importorskip("leaderboard.demo")
    assert main(["demo", "--seed", "x"]) == 2
    assert "--seed" in capsys.readouterr().err
    assert main(["demo", "--max-steps", "0"]) == 2
    assert "--max-steps" in capsys.readouterr().err


def test_registered_subcommand_is_loaded_lazily(monkeypatch, capsys):
    monkeypatch.setattr(cli, "_SUBCOMMANDS", dict(cli._SUBCOMMANDS))
    seen = {}

    def configure(parser):
        parser.add_argument("--n", type=int, required=True)

    def run(args):
        seen["n"] = args.n
        return 0

    register_subcommand(Subcommand("count", "count things", run=run, configure=configure))
    register_subcommand(Subcommand("ghost", "missing module", run="ccsbench_no_such_cli:run"))
    register_subcommand(
        Subcommand("broken", "bad configure", run=run, configure="ccsbench_no_such_cli:configure")
    )
    assert main(["count", "--n", "4"]) == 0 and seen == {"n": 4}
    # The broken subcommands break only themselves.
    assert main(["--help"]) == 0
    assert "ghost" in capsys.readouterr().out
    assert main(["broken"]) == 1
    assert "ccsbench broken: unavailable: No module named 'ccsbench_no_such_cli'" in (capsys.readouterr().err)
    with pytest.raises(ValueError, match="'count' is already registered"):
        register_subcommand(Subcommand("count", "again", run=run))


def test_plain_table_alignment():
    text = plain_table(("a", "bb"), [["xxx", "y"], ["z", "wwww"]])
    assert text.splitlines() == ["a    bb", "---  ----", "xxx  y", "z    wwww"]
