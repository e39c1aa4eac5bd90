"""CPU, memory and processes of an agent's whole process tree, accounted and limited by the kernel's control
groups (``leaderboard.cgroups``), against hostile solvers run through the real CLI.

* ``hostile-cpu-reaped`` burns 1.5 CPU seconds in a child the kernel reaps itself (SIGCHLD ignored) across
  its decisions 2 and 3; ``hostile-factory-cpu`` burns as much while its agent is built.
* ``hostile-memfd`` writes 2 GB into a memfd (no address space: ``RLIMIT_AS`` never sees it);
  ``hostile-children-memory`` has four children touch 450 MB each (each under the per-process cap);
  ``hostile-fork-flood`` forks 300 children. Each of the last two stops at once if it got what it asked for,
  so its episodes equal ``hostile-good``'s only if the tree's limits held.
"""

from __future__ import annotations

import pytest

from .tools import comparable, require_cgroups, run_args, stored_rows

#: solver -> the fault of each of its episodes under --memory-mb 1500 and no budget.
EXPECTED = {
    "hostile-cpu-reaped": None,
    "hostile-factory-cpu": None,
    "hostile-memfd": "memory",  # 2 GB in a memfd: the tree's memory cap, the kernel's OOM killer
    "hostile-children-memory": None,  # at most three of the four children hold their memory at once
    "hostile-fork-flood": None,  # fewer than 300 forks succeed (pids.max)
    "hostile-big-info": "malformed-action",  # an info of 128 KB at every decision from the third
}
TWINS = ("hostile-cpu-reaped", "hostile-factory-cpu", "hostile-children-memory", "hostile-fork-flood")


@pytest.fixture(scope="module")
def limits_run(cli, scenario_file, tmp_path_factory):
    db = tmp_path_factory.mktemp("limits") / "limits.sqlite"
    result = cli.run(*run_args(scenario_file, db, EXPECTED, "--workers", "2", "--memory-mb", "1500"))
    assert result.returncode == 0, result.stderr
    return stored_rows(db)


def _rows(rows, solver):
    return [rows[key] for key in sorted(rows) if key[0] == solver]


def test_each_hoarder_is_held_to_its_twin_or_to_a_memory_fault(limits_run, baseline):
    reference = {key[1]: comparable(row) for key, row in baseline.items() if key[0] == "hostile-good"}
    assert len(limits_run) == 2 * len(EXPECTED)
    for solver, kind in EXPECTED.items():
        for row in _rows(limits_run, solver):
            require_cgroups(row, "cpu", "memory", "pids")
            assert row.fault == kind, (solver, row.fault, row.fault_detail[:300])
            if solver in TWINS:
                assert comparable(row) == reference[row.key.scenario_index], solver
    for row in _rows(limits_run, "hostile-big-info"):  # the first oversized info ends the episode, scored
        assert "over the cap of 65536 bytes per decision" in row.fault_detail and row.metrics["steps"] == 2
    for row in _rows(limits_run, "hostile-memfd"):
        assert "ended by the kernel at the tree's memory cap" in row.fault_detail
        assert row.metrics["steps"] == 2  # scored up to the decision that hoarded


def test_cpu_of_auto_reaped_children_is_counted_and_never_negative(limits_run):
    for row in _rows(limits_run, "hostile-cpu-reaped"):
        require_cgroups(row, "cpu")
        cpu = row.trajectory["act_cpu_seconds"]
        assert min(cpu) >= 0.0, cpu
        # the child's 1.5 s, split at decision 2's end (how depends on the machine's load)
        assert cpu[1] >= 0.2 and cpu[1] + cpu[2] >= 1.2, cpu


def test_the_factory_cpu_is_measured_and_stored(limits_run):
    for row in _rows(limits_run, "hostile-factory-cpu"):
        require_cgroups(row, "cpu")
        assert row.trajectory["setup_cpu_seconds"] >= 1.2
        assert max(row.trajectory["act_cpu_seconds"]) < 0.5  # none of it leaks into the first decision
    for row in _rows(limits_run, "hostile-fork-flood"):
        assert 0 < row.trajectory["setup_cpu_seconds"] < 1.0


def test_cpu_budgets_hold_for_auto_reaped_children_and_the_factory(cli, scenario_file, tmp_path):
    db = tmp_path / "budget.sqlite"
    solvers = ("hostile-good", "hostile-cpu-reaped", "hostile-factory-cpu")
    args = run_args(scenario_file, db, solvers, "--workers", "2", "--cpu-seconds", "0.5")
    result = cli.run(*args, "--setup-cpu-seconds", "0.5")
    assert result.returncode == 0, result.stderr
    rows = stored_rows(db)
    for index in range(2):
        reaped, factory = rows[("hostile-cpu-reaped", index, 0)], rows[("hostile-factory-cpu", index, 0)]
        good = rows[("hostile-good", index, 0)]
        require_cgroups(good, "cpu")
        assert good.ok and good.trajectory["setup_cpu_seconds"] < 0.65
        # stopped at decision 2 or 3 (how the child's CPU splits between them depends on the machine's load)
        assert reaped.fault == "cpu-budget" and reaped.metrics["steps"] in (1, 2), reaped.fault_detail[:300]
        assert factory.fault == "cpu-budget" and "(factory" in factory.fault_detail
        assert factory.metrics["steps"] == 0 and factory.trajectory["setup_cpu_seconds"] >= 0.65
