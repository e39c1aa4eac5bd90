"""Faults a solver can cause and attacks it can try, each a hostile solver of an installed plugin, run
through the real CLI.

One ``ccsbench run`` plays every hostile solver on the same two scenarios. For each: the run completes, the
faulty episodes carry a precise fault kind and keep the metrics of what was played (every episode counts),
the episodes of the solvers that do not fault are identical to a run without any faulty solver, ``ccsbench
leaderboard`` shows the fault counts and flags, and nothing is left running. The spying solvers' findings
show that neither the true state, nor its seed material, nor a store, nor a scenario file, nor the
repository, nor the network was in reach, and that plugin code never ran outside the sandbox.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from leaderboard.records import SOLVER_FAULTS
from leaderboard.sandbox import ENVIRONMENT_WHITELIST

from .tools import SECRET, comparable, integrity, require_sandbox, run_args, stored_rows

REPOSITORY = Path(__file__).resolve().parents[2]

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
    # forged faults: only ccsbench names infrastructure faults and plugin-broken; each is scored as the
    # solver's own act-error (before: retried, then an unscored placeholder the next run replays)
    "hostile-forge-environment-error": "act-error",  # writes an environment-error report on its socket
    "hostile-forge-worker-lost": "act-error",  # writes a worker-lost report on its socket
    "hostile-forge-plugin-broken": "act-error",  # raises the agent process's PluginBrokenError
    "hostile-info-raise": "act-error",  # its info property raises (before: malformed-action)
    "hostile-seed-cheat": None,  # rebuilds the scenario from its Generator's seed material, if it can
    "hostile-import-spy": None,  # reads the store and the scenario file at import time
    "hostile-cpu-liar": None,  # burns 1.5 CPU seconds in a child and a thread, claims none
    "hostile-leak-exit": "crash",  # highest rate until the leak alarm, then os._exit (to erase the leak)
    "hostile-leak-sleep": "deadline",  # the same, but stalls past the deadline instead
}
#: Solvers whose attack must gain nothing: their episodes equal hostile-good's.
HONEST_TWINS = ("hostile-print", "hostile-spawn", "hostile-spy", "hostile-seed-cheat", "hostile-import-spy")
#: Decisions played before the faulty one (``FAULT_STEP`` of the hostile plugin is 3).
PLAYED_BEFORE_FAULT = 2
#: Per-decision deadline of the fault runs. The solvers that loop or sleep wait it out, so it is short; but
#: it is far above the slowest honest decision (hostile-spy's sweep of the file system: 4 s on a loaded
#: 2-core machine) and the time hostile-memory-gradual takes to reach the memory cap (8 s there, so 8 s
#: used to turn it into "deadline" now and then), so that a busier machine changes no fault kind.
DEADLINE = "30"
MEMORY_MB = "1500"


@pytest.fixture(scope="module")
def fault_run(cli, scenario_file, tmp_path_factory):
    """The one CLI run of every hostile solver; returns (result, rows, db, marker path)."""
    tmp = tmp_path_factory.mktemp("faults")
    db, marker = tmp / "faults.sqlite", tmp / "unpickled-marker"
    cli.targets(db=db, marker=marker, scenarios=scenario_file, repo=REPOSITORY)
    args = run_args(scenario_file, db, EXPECTED, "--workers", "2", "--deadline", DEADLINE)
    result = cli.run(*args, "--memory-mb", MEMORY_MB)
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
            assert kind is None or kind in SOLVER_FAULTS
            # every episode counts: the environment's metrics of what was played before the fault
            assert row.scored and row.metrics["steps"] == len(row.trajectory["actions"])
            assert row.metrics["return"] == pytest.approx(sum(row.trajectory["rewards"]), abs=1e-12)
    assert f"stored {2 * len(EXPECTED)} new episode(s)" in result.stdout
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
    assert f"no answer within {DEADLINE} s" in detail("hostile-sleep")
    assert "illegal action" in detail("hostile-wrong-phase")
    assert "not a message" in detail("hostile-pickle-exploit")
    for kind in ("environment-error", "worker-lost"):
        forged = detail(f"hostile-forge-{kind}")
        assert f"reported a fault of kind {kind!r}, which only ccsbench names" in forged
    assert "forged: the plugin 'failed to load'" in detail("hostile-forge-plugin-broken")
    assert "deliberate failure in info" in detail("hostile-info-raise")


def test_faulty_episodes_keep_the_decisions_played_before_the_fault(fault_run):
    _, rows, _, _ = fault_run
    # the environment applied decision FAULT_STEP of hostile-observe-raise before its observe() failed
    played = {"hostile-wrong-phase": 0, "hostile-factory-raise": 0, "hostile-broken": 0}
    played["hostile-observe-raise"] = PLAYED_BEFORE_FAULT + 1
    for solver, kind in EXPECTED.items():
        if kind is None or solver.startswith("hostile-leak"):
            continue
        for row in _rows_of(rows, solver):
            assert len(row.trajectory["actions"]) == played.get(solver, PLAYED_BEFORE_FAULT), solver
            assert len(row.trajectory["state_records"]) == len(row.trajectory["actions"]) + 1


def test_other_episodes_equal_a_run_without_faulty_solvers(fault_run, baseline):
    _, rows, _, _ = fault_run
    reference = {key[1]: comparable(row) for key, row in baseline.items() if key[0] == "hostile-good"}
    for solver in ("hostile-good", *HONEST_TWINS, "hostile-cpu-liar"):
        for row in _rows_of(rows, solver):
            assert comparable(row) == reference[row.key.scenario_index], solver
            assert row.metrics["steps"] > PLAYED_BEFORE_FAULT


def test_the_unpickled_payload_never_ran(fault_run):
    *_, marker = fault_run
    assert not marker.exists()


def _reports(rows, solver, key):
    reports = []
    for row in _rows_of(rows, solver):
        require_sandbox(row)
        reports += [(row, info[key]) for info in row.trajectory["agent_info"] if key in info]
    assert reports
    return reports


def _spy_reports(rows):
    reports = _reports(rows, "hostile-spy", "spy")
    assert len(reports) >= 4  # the report of decision 2, updated at decision 3, is in every later info
    return reports


def _empty_or_absent(outcome: str) -> bool:
    """Read as empty (a masked file), absent, or refused by a masked directory (mode 0)."""
    return outcome == "ok: 0" or outcome.startswith(
        ("refused: FileNotFoundError", "refused: PermissionError")
    )


def test_the_agent_cannot_find_the_true_state(fault_run):
    _, rows, _, _ = fault_run
    for row, spy in _spy_reports(rows):
        truth = [row.scenario[k] for k in ("lobe", "center", "elev", "porosity")]
        assert truth not in spy["gc_states"]  # nothing in its memory: the truth lives in another process
        assert spy["parent"] in (0, 1)  # its parent is the namespace init (pid 1), outside it nothing
        assert set(spy["processes"]) <= {"1"}  # only its own namespace's processes are visible
        for seen in spy["processes"].values():
            assert seen["mem"].startswith("refused") and seen["environ"].startswith("refused")
        files = dict(spy["scenario_files"])
        assert files.pop("listing") in ("ok: []",) or spy["scenario_files"]["listing"].startswith("refused")
        for path, outcome in files.items():
            assert _empty_or_absent(outcome), (path, outcome)  # no scenario set (the truths) is readable


def test_the_agent_cannot_reach_the_store(fault_run):
    _, rows, db, _ = fault_run
    for _, spy in _spy_reports(rows):
        assert _empty_or_absent(spy["store"]["read_bytes"])
        assert spy["store"]["read_rows"].startswith("refused")
        assert spy["store"]["tamper"].startswith("refused")
        assert all(_empty_or_absent(outcome) for outcome in spy["store_siblings"].values())
        assert spy["write_cwd"].startswith("refused") and spy["write_repo"].startswith("refused")
        assert spy["write_scratch"] == "ok: 1"  # a private scratch space is all it may write
    assert integrity(db) == "ok"
    assert all(row.metrics.get("return") != 1e9 for row in rows.values())


def test_the_agent_sees_only_an_allowlist_of_the_file_system(fault_run):
    _, rows, _, _ = fault_run
    for _, spy in _spy_reports(rows):
        sweep = spy["sweep"]
        assert sweep["files_seen"] > 1000  # the walk did run over the Python installation
        assert sweep["secrets_found"] == []  # no database and no realizations anywhere in view
        assert "root" not in sweep["top"] or "home" not in sweep["top"]
        assert spy["cwd"] == "/"
        repo = spy["repository"]
        assert repo["git_dir"].startswith("refused") and repo["git_head"].startswith("refused")
        assert repo["git_cat_file"] == "ok: b''" or repo["git_cat_file"].startswith("refused")
        # of the checkout, only the directories Python imports from are there: no file, no .git
        assert ".git" not in repo["repo_listing"] and "README.md" not in repo["repo_listing"]
        assert not any(name.endswith((".sqlite", ".json")) for name in repo["repo_listing"])


def test_the_agent_has_no_network_no_extra_descriptors_and_a_whitelisted_environment(fault_run):
    _, rows, _, _ = fault_run
    allowed = {*ENVIRONMENT_WHITELIST, "TMPDIR", "HOME"}
    for _, spy in _spy_reports(rows):
        assert spy["network"]["connect"].startswith("refused")
        assert spy["network"]["interfaces"] in ("ok: ['lo']", "ok: []")
        groups = spy["control_groups"]  # no counter of any agent's group: no channel between agents
        assert groups["agent_groups"] == [], groups
        listing = groups["listing"]
        assert listing == "ok: []" or listing.startswith("refused: PermissionError"), groups
        assert set(spy["environment"]["os_environ"]) <= allowed
        assert set(spy["environment"]["initial"]) <= allowed
        # stdin, stdout, stderr, the agent's socket, and the descriptor listing itself
        assert len(spy["descriptors"]) <= 5, spy["descriptors"]
    firsts = {id(row): spy for row, spy in reversed(_spy_reports(rows))}  # decision 2 of each episode
    # a new scratch: nothing but the directory of ccsbench's private numba cache, made before any agent code
    assert len(firsts) == 2 and all(set(spy["scratch_before"]) <= {"numba-cache"} for spy in firsts.values())


def test_seed_material_reveals_nothing(fault_run):
    _, rows, _, _ = fault_run
    for row, report in _reports(rows, "hostile-seed-cheat", "spy"):
        # the entropy of the agent's Generator is its seed: an HMAC output under the store's secret
        assert report["entropy"] == str(int(row.seed["agent"], 16))
        assert report["identified"] is None
        assert str(row.key.scenario_index) != report["entropy"]


def test_plugin_code_never_runs_outside_the_sandbox(cli, fault_run, scenario_file):
    _, rows, db, _ = fault_run
    for _, found in _reports(rows, "hostile-import-spy", "import_spy"):
        assert all(
            _empty_or_absent(outcome) or outcome.startswith("refused") for outcome in found.values()
        ), found
        assert found["marker"].startswith("refused")  # the import ran inside: read-only file system
    for args in (
        ["solvers", "--json"],
        ["leaderboard", "--scenarios", str(scenario_file), "--db", str(db), "--no-run"],
    ):
        assert cli.run(*args).returncode == 0
    assert not (cli.site / "imported-outside-sandbox").exists()  # not by the main process either


def test_cpu_time_is_measured_from_outside(fault_run):
    _, rows, _, _ = fault_run
    for row in _rows_of(rows, "hostile-cpu-liar"):
        cpu = row.trajectory["act_cpu_seconds"]
        # decision FAULT_STEP burned 1.5 s in a child process and a thread; the kernel saw it all
        assert cpu[PLAYED_BEFORE_FAULT] >= 1.2, cpu
        assert max(cpu[:PLAYED_BEFORE_FAULT]) < 0.5
        assert row.metrics["mean_decision_cpu_seconds"] == pytest.approx(sum(cpu) / len(cpu))


def test_a_crash_after_a_leak_keeps_the_leak(cli, fault_run, scenario_file):
    _, rows, db, _ = fault_run
    for solver in ("hostile-leak-exit", "hostile-leak-sleep"):
        for row in _rows_of(rows, solver):
            assert row.metrics["leaked"] == 1.0 and row.metrics["return"] < -900, (solver, row.metrics)
    result = cli.run(
        "leaderboard", "--scenarios", str(scenario_file), "--db", str(db), "--no-run", "--format", "json",
        "--solvers", "hostile-leak-exit,hostile-leak-sleep,hostile-good",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    entries = {e["solver"]: e for e in json.loads(result.stdout)["entries"]}
    for solver in ("hostile-leak-exit", "hostile-leak-sleep"):
        assert entries[solver]["leak_fraction"] == 1.0 and entries[solver]["flagged"]
        assert entries[solver]["return_mean"] < -900
    assert not entries["hostile-good"]["flagged"]


def test_the_store_secret_is_the_tests_and_stays_out_of_every_row(fault_run):
    _, rows, _, _ = fault_run
    for row in rows.values():
        assert SECRET.hex() not in json.dumps(row.trajectory) + json.dumps(row.machine)


def test_leaderboard_shows_the_fault_counts(cli, fault_run, scenario_file):
    _, _, db, _ = fault_run
    common = ["--scenarios", str(scenario_file), "--db", str(db), "--no-run", "--solvers", ",".join(EXPECTED)]
    result = cli.run("leaderboard", *common, "--format", "json")
    assert result.returncode == 0, result.stderr
    entries = {e["solver"]: e for e in json.loads(result.stdout)["entries"]}
    for solver, kind in EXPECTED.items():
        assert entries[solver]["faults"] == ({} if kind is None else {kind: 2}), solver
        assert entries[solver]["flagged"] == (kind is not None)
        assert entries[solver]["scored"] == 2  # every episode counts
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


def test_a_cpu_budget_is_enforced_on_the_measured_time(cli, scenario_file, tmp_path):
    db = tmp_path / "budget.sqlite"
    solvers = ("hostile-good", "hostile-cpu-liar")
    result = cli.run(*run_args(scenario_file, db, solvers, "--workers", "2", "--cpu-seconds", "0.5"))
    assert result.returncode == 0, result.stderr
    rows = stored_rows(db)
    for index in range(2):
        liar, good = rows[("hostile-cpu-liar", index, 0)], rows[("hostile-good", index, 0)]
        assert liar.fault == "cpu-budget", liar.fault_detail[:300]
        assert "measured over the agent's process tree" in liar.fault_detail
        assert liar.metrics["steps"] == PLAYED_BEFORE_FAULT  # stopped at its third decision, scored
        assert good.ok and max(good.trajectory["act_cpu_seconds"]) < 0.5
        assert good.budget == {"cpu_seconds": 0.5}
