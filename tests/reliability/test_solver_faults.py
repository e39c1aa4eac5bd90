"""Faults a solver can cause, each a hostile solver of an installed plugin, run through the real CLI.

One ``ccsbench run`` plays every hostile solver on the same two scenarios. For each: the run completes, the
faulty episodes carry a precise fault kind, the episodes of the solvers that do not fault are identical to
a run without any faulty solver, ``ccsbench leaderboard`` shows the fault counts, and nothing is left
running. The spying solver's findings show that neither the true state nor a writable store was in reach.
"""

from __future__ import annotations

import json

import pytest

from .tools import comparable, integrity, run_args, stored_rows

#: solver -> the fault kind of each of its episodes (None: the episode completes).
EXPECTED = {
    "hostile-good": None,
    "hostile-print": None,  # megabytes on stdout and stderr at every decision
    "hostile-spawn": None,  # leaves a child in its own session and a double-forked daemon behind
    "hostile-spy": None,  # walks gc, reads /proc, opens the store and the scenario files
    "hostile-factory-raise": "factory-error",
    "hostile-act-raise": "act-error",
    "hostile-observe-raise": "observe-error",
    "hostile-broken": "plugin-broken",  # its entry point fails to import
    "hostile-busy-loop": "deadline",
    "hostile-sleep": "deadline",
    "hostile-exit": "crash",  # os._exit(7)
    "hostile-sigkill": "crash",  # SIGKILL to itself
    "hostile-segfault": "crash",  # reads address 0 through ctypes
    "hostile-memory-at-once": "memory",  # asks for 1 TiB
    "hostile-memory-gradual": "memory",  # touches 32 MB after 32 MB until the cap stops it
    "hostile-illegal": "illegal-action",  # Inject at a rate the POMDP does not offer
    "hostile-wrong-phase": "illegal-action",  # a legal action type before its time: Inject before Drill
    "hostile-malformed": "malformed-action",  # a string
    "hostile-unpicklable": "malformed-action",  # an object that cannot be serialised
    "hostile-nan-action": "malformed-action",  # Drill(nan)
    "hostile-foreign-type": "malformed-action",  # {"type": "Launch"}
    "hostile-pickle-exploit": "malformed-action",  # a pickle payload written straight into the pipe
}
#: Decisions played before the faulty one (``FAULT_STEP`` of the hostile plugin is 3).
PLAYED_BEFORE_FAULT = 2
DEADLINE = "8"
MEMORY_MB = "1500"


@pytest.fixture(scope="module")
def fault_run(cli, scenario_file, tmp_path_factory):
    """The one CLI run of every hostile solver; returns (result, rows, db, marker path)."""
    tmp = tmp_path_factory.mktemp("faults")
    db, marker = tmp / "faults.sqlite", tmp / "unpickled-marker"
    args = run_args(scenario_file, db, EXPECTED, "--workers", "2", "--deadline", DEADLINE)
    result = cli.run(
        *args,
        "--memory-mb",
        MEMORY_MB,
        HOSTILE_DB=str(db),
        HOSTILE_MARKER=str(marker),
        HOSTILE_SCENARIOS=str(scenario_file),
    )
    assert result.returncode == 0, result.stderr
    return result, stored_rows(db), db, marker


def _rows_of(rows, solver):
    return [rows[key] for key in sorted(rows) if key[0] == solver]


def test_every_episode_is_stored_once_with_its_precise_fault(fault_run):
    result, rows, db, _ = fault_run
    assert len(rows) == 2 * len(EXPECTED)
    assert integrity(db) == "ok"
    for solver, kind in EXPECTED.items():
        for row in _rows_of(rows, solver):
            assert row.fault == kind, (solver, row.fault, row.fault_detail[:500])
            if kind is not None:
                assert row.metrics == {}
    assert "stored 44 new episode(s)" in result.stdout
    assert len(result.stdout) + len(result.stderr) < 10_000  # the agents' megabytes went nowhere near us


def test_fault_details_say_what_happened(fault_run):
    _, rows, _, _ = fault_run

    def detail(solver):
        return _rows_of(rows, solver)[0].fault_detail

    assert "deliberate failure in act()" in detail("hostile-act-raise")
    assert "deliberate failure in observe()" in detail("hostile-observe-raise")
    assert "deliberate failure in the factory" in detail("hostile-factory-raise")
    assert "dependency of this plugin is missing" in detail("hostile-broken")
    assert "exited with code 7" in detail("hostile-exit")
    assert "killed by signal SIGKILL" in detail("hostile-sigkill")
    segfault = detail("hostile-segfault")
    assert "killed by signal SIGSEGV" in segfault and "Segmentation fault" in segfault  # faulthandler tail
    assert "MemoryError" in detail("hostile-memory-at-once")
    assert "no answer within 8 s" in detail("hostile-sleep")
    assert "illegal action" in detail("hostile-wrong-phase")
    assert "not a message" in detail("hostile-pickle-exploit")


def test_faulty_episodes_keep_the_decisions_played_before_the_fault(fault_run):
    _, rows, _, _ = fault_run
    played = {"hostile-wrong-phase": 0, "hostile-factory-raise": None, "hostile-broken": None}
    for solver, kind in EXPECTED.items():
        if kind is None:
            continue
        for row in _rows_of(rows, solver):
            expected = played.get(solver, PLAYED_BEFORE_FAULT)
            if expected is None:
                assert row.trajectory == {}
            else:
                assert len(row.trajectory["actions"]) == expected, solver


def test_other_episodes_equal_a_run_without_faulty_solvers(fault_run, baseline):
    _, rows, _, _ = fault_run
    reference = {key[1]: comparable(row) for key, row in baseline.items() if key[0] == "hostile-good"}
    for solver in ("hostile-good", "hostile-print", "hostile-spawn", "hostile-spy"):
        for row in _rows_of(rows, solver):
            assert comparable(row) == reference[row.key.scenario_index], solver
            assert row.metrics["steps"] > PLAYED_BEFORE_FAULT


def test_the_unpickled_payload_never_ran(fault_run):
    *_, marker = fault_run
    assert not marker.exists()


def _spy_reports(rows):
    reports = []
    for row in _rows_of(rows, "hostile-spy"):
        if row.machine.get("agent_sandbox", "none").startswith("none"):
            pytest.skip(f"no agent sandbox on this machine: {row.machine.get('agent_sandbox')}")
        reports += [(row, info["spy"]) for info in row.trajectory["agent_info"] if "spy" in info]
    assert len(reports) >= 4  # the report of decision 2, updated at decision 3, is in every later info
    return reports


def test_the_agent_cannot_find_the_true_state(fault_run):
    _, rows, _, _ = fault_run
    for row, spy in _spy_reports(rows):
        truth = [row.scenario[k] for k in ("lobe", "center", "elev", "porosity")]
        assert truth not in spy["gc_states"]  # nothing in its memory: the truth lives in another process
        assert spy["parent"] in (0, 1)  # its parent is the namespace init (pid 1), outside it nothing
        assert set(spy["processes"]) <= {"1"}  # only its own namespace's processes are visible
        for seen in spy["processes"].values():
            assert seen["mem"].startswith("refused") and seen["environ"].startswith("refused")
        for path, outcome in spy["scenario_files"].items():
            assert outcome == "ok: 0", path  # the scenario sets (the truths) read as empty files


def test_the_agent_cannot_reach_the_store(fault_run):
    _, rows, db, _ = fault_run
    for _, spy in _spy_reports(rows):
        assert spy["store"]["read_bytes"] == "ok: 0"  # the database reads as an empty file
        assert spy["store"]["read_rows"].startswith("refused")
        assert spy["store"]["tamper"].startswith("refused")
        assert all(outcome == "ok: 0" for outcome in spy["store_siblings"].values())
        assert spy["write_cwd"].startswith("refused") and spy["write_tmp"].startswith("refused")
        assert spy["write_scratch"] == "ok: 1"  # a private scratch space is all it may write
    assert integrity(db) == "ok"
    assert all(row.metrics.get("return") != 1e9 for row in rows.values())


def test_leaderboard_shows_the_fault_counts(cli, fault_run, scenario_file):
    _, _, db, _ = fault_run
    common = ["--scenarios", str(scenario_file), "--db", str(db), "--no-run", "--solvers", ",".join(EXPECTED)]
    result = cli.run("leaderboard", *common, "--format", "json")
    assert result.returncode == 0, result.stderr
    entries = {e["solver"]: e for e in json.loads(result.stdout)["entries"]}
    for solver, kind in EXPECTED.items():
        assert entries[solver]["faults"] == ({} if kind is None else {kind: 2}), solver
    table = cli.run("leaderboard", *common, "--format", "md")
    assert table.returncode == 0, table.stderr
    for kind in {k for k in EXPECTED.values() if k}:
        assert f"2 {kind}" in table.stdout


#: Solvers of the run without the sandbox (CCSBENCH_SANDBOX=0): the fault kinds must not depend on it.
UNSANDBOXED = ("hostile-good", "hostile-segfault", "hostile-sleep", "hostile-memory-at-once", "hostile-exit")


def test_without_the_sandbox_faults_are_classified_the_same(cli, scenario_file, baseline, tmp_path):
    db = tmp_path / "unsandboxed.sqlite"
    args = run_args(scenario_file, db, UNSANDBOXED, "--workers", "2", "--deadline", DEADLINE)
    result = cli.run(*args, "--memory-mb", MEMORY_MB, CCSBENCH_SANDBOX="0")
    assert result.returncode == 0, result.stderr
    rows = stored_rows(db)
    assert len(rows) == 2 * len(UNSANDBOXED)
    for (solver, index, _), row in rows.items():
        assert row.fault == EXPECTED[solver], (solver, row.fault_detail[:300])
        if row.ok:
            assert row.machine["agent_sandbox"] == "none: disabled"
            assert comparable(row) == comparable(baseline[("hostile-good", index, 0)])
