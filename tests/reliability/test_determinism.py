"""Same scenario set, solver and seed: bit-identical stored metrics and trajectories.

Across reruns and across 1 vs 2 worker processes here; across the local and the Dask executor in
``test_run_faults.py::test_dask_worker_killed_mid_run_gives_identical_results`` (a Dask run, with one of
its workers killed, equals the local baseline episode for episode), and across racing runs in
``test_two_runs_on_one_database_at_once``.
"""

from __future__ import annotations

import json

from .tools import BASELINE_SOLVERS, comparable, run_args, stored_rows


def test_rerun_with_one_worker_is_bit_identical(cli, scenario_file, baseline, tmp_path):
    db = tmp_path / "rerun.sqlite"
    result = cli.run(*run_args(scenario_file, db, BASELINE_SOLVERS, "--workers", "1"))
    assert result.returncode == 0, result.stderr
    rows = stored_rows(db)
    assert set(rows) == set(baseline)
    for key, row in rows.items():
        assert comparable(row) == comparable(baseline[key]), key
        # bit-identical: the stored JSON text itself, not only values that compare equal
        assert json.dumps(row.metrics["return"]) == json.dumps(baseline[key].metrics["return"])
        assert row.trajectory["rewards"] == baseline[key].trajectory["rewards"]
        assert _info(row) == _info(baseline[key])


def _info(row):
    """The agent's reported info per decision, without its timing."""
    return [{k: v for k, v in info.items() if "seconds" not in k} for info in row.trajectory["agent_info"]]


def test_different_episodes_really_differ(baseline):
    """The comparison above has teeth: distinct scenarios and solvers give distinct trajectories."""
    trajectories = [json.dumps(comparable(row)[2], sort_keys=True) for row in baseline.values()]
    assert len(set(trajectories)) == len(trajectories)
