"""Faults of the run itself: kill -9 of the main process, killed workers, concurrent runs, Dask workers.

Every run goes through the real CLI; the final store is compared, episode for episode (metrics and
trajectories without timing fields), with an uninterrupted run.
"""

from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest

from ccsbench_core.scenarios import generate

from .tools import (
    BASELINE_SOLVERS,
    SET_SIZE,
    assert_no_leftovers,
    busy,
    cmdline,
    comparable,
    count_rows,
    descendants,
    environment_workers,
    integrity,
    run_args,
    stored_rows,
    wait_for,
)

#: hostile-slow plays hostile-good's policy, sleeping at every decision: episodes long enough to interrupt.
SLOW = "hostile-slow[seconds=0.3]"


def _same_as(rows, reference, solver_map=None):
    """Every row equals the reference row of the same episode (of solver_map[solver] if mapped)."""
    solver_map = solver_map or {}
    for (solver, index, repetition), row in rows.items():
        ref = reference[(solver_map.get(solver, solver), index, repetition)]
        assert comparable(row) == comparable(ref), (solver, index, repetition)


def test_kill_9_at_random_moments_then_rerun_equals_an_uninterrupted_run(cli, tmp_path):
    scenarios = tmp_path / "killing-v1.json"
    scenarios.write_text(json.dumps(generate("killing-v1", "kill -9 test", 6, seed=5)))
    solvers = ("hostile-slow[seconds=0.1]", "cheap-random[p_observe=0.5]")
    env: dict[str, str] = {}
    reference_db, db = tmp_path / "reference.sqlite", tmp_path / "killed.sqlite"
    args = run_args(scenarios, db, solvers, "--workers", "2")
    total = 12
    rng = np.random.default_rng(2026)
    killed_mid_run = 0
    for attempt in range(4):
        process, token = cli.start(*args, **env)
        if attempt == 0:  # during start-up, before any episode is stored
            time.sleep(rng.uniform(0.5, 3.0))
        else:  # after the next episodes are stored, at a random moment
            before = count_rows(db)
            wait_for(lambda b=before, p=process: count_rows(db) > b or p.poll() is not None, 300, "rows")
            time.sleep(rng.uniform(0.0, 1.0))
        stored = count_rows(db)
        if process.poll() is None:
            os.kill(process.pid, signal.SIGKILL)
            killed_mid_run += stored < total
        process.wait()
        process.communicate()
        assert_no_leftovers(token)  # workers and agents die with the main process
        if db.exists():
            assert integrity(db) == "ok"
            stored_rows(db)  # no duplicate, every row parses
    assert killed_mid_run >= 2
    final = cli.run(*args, **env)
    assert final.returncode == 0, final.stderr
    reference = cli.run(*run_args(scenarios, reference_db, solvers, "--workers", "2"), **env)
    assert reference.returncode == 0, reference.stderr
    rows, expected = stored_rows(db), stored_rows(reference_db)
    assert set(rows) == set(expected) and len(rows) == total
    assert all(row.ok for row in rows.values())
    _same_as(rows, expected)


def test_a_killed_worker_costs_one_retry_then_the_episode_is_a_fault(cli, scenario_file, baseline, tmp_path):
    db = tmp_path / "workers.sqlite"
    process, token = cli.start(*run_args(scenario_file, db, [SLOW], "--workers", "1"))
    killed: list[int] = []

    def kill_a_busy_worker() -> None:
        worker = wait_for(
            lambda: next((w for w in environment_workers(process.pid) if w not in killed and busy(w)), None),
            300,
            "a worker playing an episode",
        )
        time.sleep(1.0)  # well inside the episode
        os.kill(worker, signal.SIGKILL)
        killed.append(worker)

    kill_a_busy_worker()  # episode 0, first attempt
    kill_a_busy_worker()  # episode 0, the retry: now a fault
    wait_for(lambda: count_rows(db) == 1, 120, "the fault row of episode 0")
    kill_a_busy_worker()  # episode 1, first attempt: the retry completes it
    _, err = process.communicate(timeout=600)
    assert process.returncode == 0, err
    assert_no_leftovers(token)
    rows = stored_rows(db)
    lost, retried = rows[(SLOW, 0, 0)], rows[(SLOW, 1, 0)]
    assert lost.fault == "worker-lost" and "-9" in lost.fault_detail
    assert retried.ok
    assert comparable(retried) == comparable(baseline[("hostile-good", 1, 0)])


def test_two_runs_on_one_database_at_once(cli, scenario_file, baseline, tmp_path):
    db = tmp_path / "shared.sqlite"
    args = run_args(scenario_file, db, BASELINE_SOLVERS, "--workers", "1")
    first, first_token = cli.start(*args)
    second, second_token = cli.start(*args)
    outputs = [p.communicate(timeout=600) for p in (first, second)]
    assert first.returncode == 0 and second.returncode == 0, outputs
    for token in (first_token, second_token):
        assert_no_leftovers(token)
    stored = [int(out.split("stored ")[1].split()[0]) for out, _ in outputs]
    assert sum(stored) == len(BASELINE_SOLVERS) * SET_SIZE  # each episode stored by exactly one run
    assert integrity(db) == "ok"
    rows = stored_rows(db)  # no duplicate key
    assert set(rows) == set(baseline)
    _same_as(rows, baseline)  # 1 worker each, racing, equals 2 workers alone


def test_dask_worker_killed_mid_run_gives_identical_results(cli, scenario_file, baseline, tmp_path):
    pytest.importorskip("dask.distributed")
    db = tmp_path / "dask.sqlite"
    solvers = (*BASELINE_SOLVERS, SLOW)
    process, token = cli.start(*run_args(scenario_file, db, solvers, "--workers", "2", "--executor", "dask"))
    worker = wait_for(
        lambda: next((w for w in descendants(process.pid) if "spawn_main" in cmdline(w) and busy(w)), None),
        300,
        "a Dask worker playing an episode",
    )
    time.sleep(1.0)
    os.kill(worker, signal.SIGKILL)
    _, err = process.communicate(timeout=600)
    assert process.returncode == 0, err
    assert_no_leftovers(token)
    rows = stored_rows(db)
    assert len(rows) == len(solvers) * SET_SIZE and all(row.ok for row in rows.values())
    _same_as(rows, baseline, {SLOW: "hostile-good"})
