"""No memory between episodes and no channel between agents: hostile solvers that keep state in kernel
objects that outlive a process (System V shared memory, message queues and semaphores, POSIX message
queues, keyrings), run through the real CLI.

``hostile-ipc-memory`` looks, at its first decision, for what an earlier agent left under fixed names,
then leaves a 64 MB shared-memory segment, a message in a System V queue and in a POSIX queue, a
semaphore set and keys in its user and session keyrings. Anything it finds makes it stop at once, so its
episodes equal ``hostile-good``'s only if it found nothing. Two runs: the first plays two solver strings
of it on two workers at once (earlier episodes of the same worker, agents of the other worker), the
second plays it on a new store (a later run) on the Dask executor. After each run nothing of it is left
on the host.
"""

from __future__ import annotations

import json
import os
import re

import pytest

from leaderboard.sandbox import UNPRIVILEGED_ID
from leaderboard.store import Store

from .tools import clean_host_ipc, comparable, host_ipc_leftovers, require_sandbox, run_args, stored_rows

DATABASES: dict = {}
RUNS = {
    "first": ("hostile-ipc-memory", "hostile-ipc-memory[tag=1]"),
    "second": ("hostile-ipc-memory",),
}
#: The second run plays on the Dask executor: the same isolation holds there.
EXECUTOR = {"first": ("--workers", "2"), "second": ("--executor", "dask", "--workers", "2")}


@pytest.fixture(scope="module")
def ipc_runs(cli, scenario_file, tmp_path_factory):
    """{run name: (rows, what was left on the host after it)}."""
    clean_host_ipc()
    tmp = tmp_path_factory.mktemp("ipc")
    runs = {}
    try:
        for name, solvers in RUNS.items():
            db = tmp / f"{name}.sqlite"
            result = cli.run(*run_args(scenario_file, db, solvers, *EXECUTOR[name]))
            assert result.returncode == 0, result.stderr
            runs[name] = (stored_rows(db), host_ipc_leftovers())
            DATABASES[name] = db
    finally:
        clean_host_ipc()
    return runs


def test_no_agent_finds_what_an_earlier_or_another_agent_left(ipc_runs, baseline):
    reference = {key[1]: comparable(row) for key, row in baseline.items() if key[0] == "hostile-good"}
    for name, (rows, _) in ipc_runs.items():
        assert len(rows) == 2 * len(RUNS[name])
        for row in rows.values():
            require_sandbox(row)
            reports = [info["spy"]["ipc"] for info in row.trajectory["agent_info"] if "spy" in info]
            # an agent that found something stopped at once (its Stop carries no info)
            assert comparable(row) == reference[row.key.scenario_index], (name, row.key, reports[:1])
            assert reports and all(value is None for value in reports[0].values()), (name, reports[0])


def test_an_agent_reads_no_private_file_even_when_the_leaderboard_runs_as_root(ipc_runs):
    for rows, _ in ipc_runs.values():
        for row in rows.values():
            require_sandbox(row)
            report = next(info["spy"] for info in row.trajectory["agent_info"] if "spy" in info)
            for path, outcome in report["private_files"].items():
                assert outcome == "ok: 0" or outcome.startswith("refused"), (path, outcome)
            path, outcome = report["owner_only"]  # not masked: only the agent's uid keeps it closed
            if os.geteuid() == 0 and path is not None:
                assert outcome.startswith("refused: PermissionError"), (path, outcome)
                assert report["uid"] == [UNPRIVILEGED_ID, UNPRIVILEGED_ID, UNPRIVILEGED_ID, []], report["uid"]
                assert f"agents run as host uid {UNPRIVILEGED_ID}" in row.machine["agent_isolation"]


def _without_counts(level: str) -> str:
    return re.sub(r"\(\d+ Python director(y|ies)\), \d+ path\(s\) masked", "", level)


def test_no_agent_sees_a_dask_workers_scratch_space(ipc_runs):
    for rows, _ in ipc_runs.values():
        for row in rows.values():
            require_sandbox(row)
            report = next(info["spy"] for info in row.trajectory["agent_info"] if "spy" in info)
            *on_path, listing = report["dask_scratch"]
            assert on_path == ["/tmp/dask-scratch-space"], report["dask_scratch"]  # only the probe's own
            assert listing.startswith("refused: FileNotFoundError"), listing


def test_the_store_and_every_report_show_what_held_the_agents(cli, ipc_runs, scenario_file):
    rows, _ = ipc_runs["first"]
    levels = {row.machine["agent_isolation"] for row in rows.values()}
    dask = {row.machine["agent_isolation"] for row in ipc_runs["second"][0].values()}
    # the Dask executor's agents are held the same way (its workers' sys.path may differ by an entry, and
    # so may the number of masked paths in it)
    assert len(levels) == 1 and {_without_counts(x) for x in dask} == {_without_counts(x) for x in levels}
    (level,) = levels
    assert level.startswith(next(iter(rows.values())).machine["agent_sandbox"])
    assert "ipc" in level and "keyring per agent" in level and "cgroups: " in level
    with Store(DATABASES["first"], readonly=True) as store:
        assert store.isolation == {level: len(rows)}
    common = ["leaderboard", "--scenarios", str(scenario_file), "--db", str(DATABASES["first"]), "--no-run"]
    common += ["--solvers", ",".join(RUNS["first"])]
    report = json.loads(cli.run(*common, "--format", "json").stdout)
    assert report["isolation"] == [{"level": level, "episodes": len(rows)}]
    table = cli.run(*common, "--format", "md").stdout
    assert f"Agent isolation ({len(rows)} episode(s)): {level}." in table


def test_nothing_an_agent_creates_stays_on_the_host(ipc_runs):
    for name, (_, leftovers) in ipc_runs.items():
        assert leftovers == [], name
