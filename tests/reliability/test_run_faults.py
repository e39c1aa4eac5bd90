"""Faults of the run itself: kill -9 of the main process, killed workers, concurrent runs, Dask workers.

Every run goes through the real CLI; the final store is compared, episode for episode (metrics and
trajectories without timing fields), with an uninterrupted run.
"""

from __future__ import annotations

import json
import os
import re
import signal
import time

import numpy as np
import pytest

from ccsbench_core.scenarios import generate

from .tools import (
    BASELINE_SOLVERS,
    SET_SIZE,
    WORKER_MARKS,
    assert_no_leftovers,
    busy,
    cmdline,
    comparable,
    count_rows,
    descendants,
    environment_workers,
    integrity,
    playing_worker,
    run_args,
    still_playing,
    stored_rows,
    wait_for,
    wait_until,
)

#: hostile-slow plays hostile-good's policy, sleeping at every decision: episodes long enough to interrupt.
SLOW = "hostile-slow[seconds=0.3]"


def _same_as(rows, reference, solver_map=None):
    """Every row equals the reference row of the same episode (of solver_map[solver] if mapped)."""
    solver_map = solver_map or {}
    for (solver, index, repetition), row in rows.items():
        ref = reference[(solver_map.get(solver, solver), index, repetition)]
        assert comparable(row) == comparable(ref), (solver, index, repetition)


#: Kills of the kill -9 test after the one during start-up, each after the run stored new episodes.
MID_RUN_KILLS = 3


def _kill_at_a_random_moment(process, db, rng, start_up: bool, scale: float) -> bool:
    """SIGKILL the ``ccsbench run`` ``process`` at a random moment tied to what it observably did (so that
    a loaded machine shifts the moment, not what it tests); False if it ended first.

    ``start_up``: 0.5-3 s after the start (times ``scale``), sooner once it plays or stores an episode.
    Otherwise: after it stored new episodes, 0-1 s later, sooner once it stores another (at most a few
    episodes per run, so that episodes are always left to play)."""
    before = count_rows(db)

    def ended() -> bool:
        return process.poll() is not None

    if start_up:
        wait_until(
            lambda: (
                ended() or any(busy(w) for w in environment_workers(process.pid)) or count_rows(db) > before
            ),
            rng.uniform(0.5, 3.0) * scale,
        )
    else:
        wait_for(lambda: ended() or count_rows(db) > before, 300, "new episodes")
        stored = count_rows(db)
        wait_until(lambda: ended() or count_rows(db) > stored, rng.uniform(0.0, 1.0))
    if ended():
        return False
    os.kill(process.pid, signal.SIGKILL)
    return True


def test_kill_9_at_random_moments_then_rerun_equals_an_uninterrupted_run(cli, tmp_path):
    scenarios = tmp_path / "killing-v1.json"
    scenarios.write_text(json.dumps(generate("killing-v1", "kill -9 test", 6, seed=5)))
    solvers = ("hostile-slow[seconds=0.1]", "cheap-random[p_observe=0.5]")
    env: dict[str, str] = {}
    reference_db, db = tmp_path / "reference.sqlite", tmp_path / "killed.sqlite"
    args = run_args(scenarios, db, solvers, "--workers", "2")
    total = 12
    rng = np.random.default_rng(2026)
    start_up_kills, mid_run_kills, scale, after = 0, 0, 1.0, 0
    for _ in range(3 * (1 + MID_RUN_KILLS)):  # bounded; every kill but a late start-up one counts
        if start_up_kills and mid_run_kills >= MID_RUN_KILLS:
            break
        before = after
        process, token = cli.start(*args, **env)
        killed = _kill_at_a_random_moment(process, db, rng, not start_up_kills, scale)
        process.wait()
        _, err = process.communicate()
        assert_no_leftovers(token)  # workers and agents die with the main process
        assert integrity(db) == "ok"
        after = len(stored_rows(db))  # no duplicate, every row parses
        assert killed, f"the run ended before its kill (exit code {process.returncode}): {err[-2000:]}"
        assert after < total  # killed mid-run: episodes were left to play
        if not start_up_kills and after == before:
            start_up_kills += 1  # before the run stored anything
        else:
            mid_run_kills += 1
            if not start_up_kills:
                scale /= 2  # the start-up kill came after the first episode: the next one comes earlier
    assert start_up_kills == 1 and mid_run_kills >= MID_RUN_KILLS, (start_up_kills, mid_run_kills)
    final = cli.run(*args, **env)
    assert final.returncode == 0, final.stderr
    reference = cli.run(*run_args(scenarios, reference_db, solvers, "--workers", "2"), **env)
    assert reference.returncode == 0, reference.stderr
    rows, expected = stored_rows(db), stored_rows(reference_db)
    assert set(rows) == set(expected) and len(rows) == total
    assert all(row.ok for row in rows.values())
    _same_as(rows, expected)


def _kill_mid_episode(workers) -> int | None:
    """SIGKILL a worker of ``workers()`` (None once the run ended) 0.5 s into an episode it plays (its
    first decisions), only if it still plays that episode then; the worker, or None if that episode was
    over by then."""
    found = playing_worker(workers, 300, "a worker playing an episode")
    assert found is not None, "the run ended before a worker could be killed mid-episode"
    worker, tree = found
    time.sleep(0.5)
    if not still_playing(worker, tree):
        return None
    os.kill(worker, signal.SIGKILL)
    return worker


#: The solver of the worker-kill test: hostile-good's policy at 0.5 s per decision, so that the shortest
#: episode of the set (7 decisions) lasts over 3 s, far longer than it takes to see and kill its worker.
SLOWER = "hostile-slow[seconds=0.5]"


def test_a_killed_worker_costs_one_retry_then_the_episode_is_a_fault(cli, scenario_file, baseline, tmp_path):
    db = tmp_path / "workers.sqlite"
    process, token = cli.start(*run_args(scenario_file, db, [SLOWER], "--workers", "1"))
    killed: list[int] = []

    def kill_the_next_worker() -> None:
        def workers():
            if process.poll() is not None:
                return None
            return [w for w in environment_workers(process.pid) if w not in killed]

        worker = _kill_mid_episode(workers)
        assert worker is not None, "the episode ended before its worker could be killed"
        killed.append(worker)

    kill_the_next_worker()  # episode 0, first attempt
    kill_the_next_worker()  # episode 0, the retry: now a fault
    wait_for(lambda: count_rows(db) == 1, 120, "the fault row of episode 0")
    kill_the_next_worker()  # episode 1, first attempt: the retry completes it
    _, err = process.communicate(timeout=600)
    assert process.returncode == 0, err
    assert_no_leftovers(token)
    rows = stored_rows(db)
    lost, retried = rows[(SLOWER, 0, 0)], rows[(SLOWER, 1, 0)]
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

    def workers():
        if process.poll() is not None:
            return None
        return [w for w in descendants(process.pid) if re.search(WORKER_MARKS, cmdline(w))]

    while _kill_mid_episode(workers) is None:  # that episode was a short one, over before the kill
        pass
    _, err = process.communicate(timeout=600)
    assert process.returncode == 0, err
    assert_no_leftovers(token)
    rows = stored_rows(db)
    assert len(rows) == len(solvers) * SET_SIZE and all(row.ok for row in rows.values())
    _same_as(rows, baseline, {SLOW: "hostile-good"})
