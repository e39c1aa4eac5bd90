"""Bad input to ``ccsbench run``: a clear error naming the argument, exit code 2, nothing written.

These go through ``leaderboard.cli.main`` in this process (the same code as the console script, without
the start-up cost of a subprocess per case).
"""

from __future__ import annotations

import json

import pytest

from ccsbench_core.scenarios import generate, load_file
from leaderboard.cli import main


def _document():
    return generate("input-v1", "bad input tests", 2, seed=4)


def _mutated(mutate):
    document = _document()
    mutate(document)
    return json.dumps(document)


SCENARIO_FILES = {
    "not JSON": ('{"id": "input-v1", ', "is not valid JSON"),
    "not an object": ("[1, 2, 3]", "expected a JSON object"),
    "missing field": (_mutated(lambda d: d.pop("config")), "missing field(s) config"),
    "unknown field": (_mutated(lambda d: d.update(owner="me")), "unknown field(s) owner"),
    "id without version": (_mutated(lambda d: d.update(id="input")), "id: expected"),
    "wrong type of a value": (
        _mutated(lambda d: d["realizations"][1].update(lobe="0.1")),
        "realizations[1].lobe: expected a finite number",
    ),
    "wrong type of the list": (_mutated(lambda d: d.update(realizations={})), "realizations: expected"),
    "out of the prior": (
        _mutated(lambda d: d["realizations"][0].update(elev=0.9)),
        "realizations[0].elev: expected a value in the prior's range",
    ),
    "negative seed": (_mutated(lambda d: d["realizations"][0].update(seed=-3)), "seed: expected an integer"),
    "bad config preset": (_mutated(lambda d: d.update(config="paper-ish")), "config:"),
    "missing realization field": (
        _mutated(lambda d: d["realizations"][0].pop("porosity")),
        "realizations[0]: missing field(s) porosity",
    ),
}


@pytest.fixture
def run(tmp_path, capsys):
    """``ccsbench run`` with defaults that work; returns (exit code, stderr, database path)."""

    def call(*args: str, scenarios: str | None = None, solver: str = "random"):
        db = tmp_path / "never-written.sqlite"
        if scenarios is None:
            path = tmp_path / "good.json"
            path.write_text(json.dumps(_document()))
            scenarios = str(path)
        code = main(["run", "--solver", solver, "--scenarios", scenarios, "--db", str(db), "--quiet", *args])
        return code, capsys.readouterr().err, db

    return call


@pytest.mark.parametrize("case", sorted(SCENARIO_FILES))
def test_malformed_scenario_files(run, tmp_path, case):
    text, message = SCENARIO_FILES[case]
    path = tmp_path / "bad.json"
    path.write_text(text)
    code, err, db = run(scenarios=str(path))
    assert code == 2
    assert message in err and str(path) in err
    assert not db.exists()


@pytest.mark.parametrize(
    ("scenarios", "message"),
    [
        ("nope-v1", "--scenarios: unknown scenario set 'nope-v1'"),
        ("/no/such/set.json", "--scenarios: cannot read"),
    ],
)
def test_unknown_scenario_sets(run, scenarios, message):
    code, err, db = run(scenarios=scenarios)
    assert code == 2 and message in err and not db.exists()


@pytest.mark.parametrize(
    "text",
    [
        '{"id": "other-v1", ' + json.dumps(_document())[1:],  # "id" given twice: which one counts?
        _mutated(lambda d: d["realizations"].append(dict(d["realizations"][0]))),
    ],
    ids=["duplicate key", "duplicate realization"],
)
def test_duplicates_in_scenario_files(tmp_path, text):
    path = tmp_path / "set.json"
    path.write_text(text)
    with pytest.raises(ValueError, match="duplicate"):
        load_file(path)


@pytest.mark.parametrize(
    ("solver", "message"),
    [
        ("no-such-solver", "solver: unknown solver 'no-such-solver'"),
        ("random[stop_on_leak=true", "unbalanced brackets"),
        ("random[=1]", "empty key"),
        ("random[stop_on_leak]", "missing '='"),
        ("random[stop_on_leak=true,stop_on_leak=false]", "duplicate key 'stop_on_leak'"),
        ("random[depth=3]", "unknown parameter 'depth'"),
        ("random[stop_on_leak=maybe]", "stop_on_leak: expected true or false"),
        ("fixed-schedule[drill_location=1.5]", "drill_location: expected a value in [0.0, 1.0]"),
        ("fixed-schedule[observe_every=2.5]", "observe_every: expected an integer"),
        ("random solver", "invalid solver name"),
    ],
)
def test_bad_solver_strings(run, solver, message):
    code, err, db = run(solver=solver)
    assert code == 2 and message in err and not db.exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--tree-queries", "-5"), "tree_queries: expected an integer >= 1"),
        (("--tree-queries", "0"), "tree_queries: expected an integer >= 1"),
        (("--cpu-seconds", "-1"), "cpu_seconds: expected a number > 0"),
        (("--cpu-seconds", "nan"), "cpu_seconds: expected a number > 0"),
        (("--repetitions", "0"), "--repetitions: expected an integer >= 1"),
        (("--deadline", "-1"), "--deadline: expected a number of seconds"),
        (("--deadline", "inf"), "--deadline: expected a number of seconds"),
        (("--memory-mb", "10"), "--memory-mb: expected at least 64"),
        (("--workers", "0"), "--workers: expected an integer >= 1"),
        (("--executor", "cluster"), "invalid choice: 'cluster'"),
        (("--repetitions", "two"), "invalid int value: 'two'"),
    ],
)
def test_bad_run_options(run, args, message):
    code, err, db = run(*args)
    assert code == 2 and message in err and not db.exists()
