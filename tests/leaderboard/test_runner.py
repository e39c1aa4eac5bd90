"""End-to-end runs through the isolation layer: faults cost only their own episodes."""

from __future__ import annotations

from pathlib import Path

import pytest

from ccsbench_core.scenarios import generate, parse
from leaderboard import runner
from leaderboard.catalog import sandboxed_registry
from leaderboard.store import Store

FAKES = Path(__file__).parent / "fakes"
MODULE = "ccsbench_fake_solvers"


@pytest.fixture
def fakes_importable(monkeypatch):
    """Make the fake plugin importable in this process and in spawned workers and agent processes."""
    monkeypatch.syspath_prepend(str(FAKES))
    monkeypatch.setenv("PYTHONPATH", str(FAKES))


#: One seed secret for every store of these tests, so that runs on different stores are comparable.
SECRET = bytes(range(32))


def _run(tmp_path, solvers, workers=2, db="results.sqlite"):
    registry = sandboxed_registry(extra_plugins=(MODULE,), entry_points=False)
    scenario_set = parse(generate("faults-v1", "fault tests", 2, seed=3))
    # fake-hang waits the deadline out; every other agent starts and decides within a fraction of a second,
    # so the deadline leaves a wide margin for a loaded machine
    options = runner.RunOptions(workers=workers, deadline_seconds=10.0)
    with Store(tmp_path / db) as store:
        if not store.count():
            store.import_secret(SECRET)
        tasks = runner.plan(scenario_set, runner.resolve_solvers(solvers, registry), options, store)
        runner.execute(tasks, options, store)
        return {(r.key.solver, r.key.scenario_index): r for r in store.rows()}


def _comparable(row):
    trajectory = {k: v for k, v in row.trajectory.items() if "seconds" not in k and k != "agent_info"}
    metrics = {k: v for k, v in row.metrics.items() if "decision" not in k}
    return metrics, trajectory, row.seed


def test_faults_are_recorded_and_cost_only_their_episodes(tmp_path, fakes_importable):
    faulty = ["fake-raise", "fake-hang", "fake-exit", "fake-illegal", "fake-malformed"]
    rows = _run(tmp_path, ["fake-good", *faulty])
    assert len(rows) == 12
    expected = {
        "fake-raise": "act-error",
        "fake-hang": "deadline",
        "fake-exit": "crash",
        "fake-illegal": "illegal-action",
        "fake-malformed": "malformed-action",
    }
    for (solver, _), row in rows.items():
        assert row.fault == expected.get(solver), (solver, row.fault, row.fault_detail)
        if row.fault:
            assert len(row.trajectory["actions"]) == 2  # the two decisions before the failure are kept
            # the episode counts as if the agent had stopped: metrics of the two played steps
            assert row.scored and row.metrics["steps"] == 2
            assert row.metrics["return"] == sum(row.trajectory["rewards"])
    assert "deliberate failure" in rows["fake-raise", 0].fault_detail
    assert "exit" in rows["fake-exit", 0].fault_detail
    # the good solver's episodes are identical to a run without the faulty solvers, with 1 worker
    alone = _run(tmp_path, ["fake-good"], workers=1, db="alone.sqlite")
    for index in range(2):
        assert _comparable(rows["fake-good", index]) == _comparable(alone["fake-good", index])
        assert rows["fake-good", index].ok and rows["fake-good", index].metrics["steps"] > 3


def test_rerun_skips_stored_episodes(tmp_path, fakes_importable):
    first = _run(tmp_path, ["fake-good"])
    second = _run(tmp_path, ["fake-good"])
    assert first == second


def test_a_changed_solver_configuration_is_not_mixed_into_stored_episodes(tmp_path, fakes_importable):
    """Episodes stored under a solver string by another version, other parameters or another budget
    make the next run refuse (a rerun would skip them and rank two configurations under one name)."""
    _run(tmp_path, ["fake-good"])
    db = tmp_path / "results.sqlite"
    with Store(db) as store:
        store._db.execute("UPDATE episodes SET solver_version = '9.9.9' WHERE scenario_index = 0")
        store._db.commit()
    with pytest.raises(ValueError, match=r"version 9\.9\.9.*another --db"):
        _run(tmp_path, ["fake-good"])
    with Store(db) as store:
        store._db.execute(
            "UPDATE episodes SET solver_version = (SELECT solver_version FROM episodes "
            "WHERE scenario_index = 1), parameters = '{\"x\": 1}' WHERE scenario_index = 0"
        )
        store._db.commit()
    with pytest.raises(ValueError, match=r"parameters \{\"x\": 1\}"):
        _run(tmp_path, ["fake-good"])
