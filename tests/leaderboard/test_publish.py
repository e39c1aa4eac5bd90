"""``ccsbench publish``, ``verify`` and ``merge`` on stores of real runs: a bundle verifies with bit-identical
replays; a changed reward, a deleted row, a changed distribution, a forged trajectory and a wrong secret
are caught; merging two runs on disjoint scenario sets equals one run, and what cannot be merged is
refused with the target left as it was."""

from __future__ import annotations

import dataclasses
import json
import shutil
import sqlite3
from pathlib import Path

import pytest

from ccsbench_core.scenarios import generate, parse, resolve
from leaderboard import publish, replay, runner
from leaderboard.catalog import sandboxed_registry
from leaderboard.cli import main
from leaderboard.store import Store, StoreError
from tests.reliability.tools import require_sandbox

#: The secret of every store of these tests: runs on different stores play the same episodes.
SECRET = bytes(range(32))
SOLVERS = ("random", "fixed-schedule[belief_particles=30,samples_per_iteration=30]")
DEV = resolve("dev-v1")
FAKES = Path(__file__).parent / "fakes"
FAKE_MODULE = "ccsbench_fake_solvers"


def _scenario_file(root: Path, set_id: str, indices: range) -> Path:
    data = DEV.to_dict() | {"id": set_id, "realizations": [DEV.realizations[i].to_dict() for i in indices]}
    path = root / f"{set_id}.json"
    path.write_text(json.dumps(data))
    return path


def _run(db: Path, scenarios: Path) -> None:
    if not db.exists():
        assert main(["secret", "--db", str(db), "--set", SECRET.hex(), "--seed-scheme", "per-solver"]) == 0
    argv = ["run", *(a for s in SOLVERS for a in ("--solver", s)), "--scenarios", str(scenarios)]
    assert main([*argv, "--db", str(db), "--quiet", "--workers", "2"]) == 0


@dataclasses.dataclass(frozen=True)
class Played:
    root: Path
    set_a: Path  # two scenarios
    set_b: Path  # one other scenario
    a: Path  # set A alone
    b: Path  # set B alone
    both: Path  # set A (a copy of a) and set B, played again by a run of its own


@pytest.fixture(scope="module")
def played(tmp_path_factory) -> Played:
    root = tmp_path_factory.mktemp("played")
    set_a, set_b = _scenario_file(root, "pub-a-v1", range(2)), _scenario_file(root, "pub-b-v1", range(2, 3))
    a, b, both = root / "a.sqlite", root / "b.sqlite", root / "both.sqlite"
    _run(a, set_a)
    _run(b, set_b)
    shutil.copy(a, both)
    _run(both, set_b)
    return Played(root, set_a, set_b, a, b, both)


@pytest.fixture(scope="module")
def sandboxed(played) -> None:
    """Replays run only in the agent sandbox: skip a test that replays where the runs had none (fail in
    CI, where security tests must not skip)."""
    with Store(played.both, readonly=True) as store:
        require_sandbox(store.rows()[0])


@pytest.fixture(scope="module")
def bundle(played) -> Path:
    """The bundle of ``both`` with its secret withheld."""
    out = played.root / "bundle"
    argv = ["publish", "--db", str(played.both), "--out", str(out)]
    assert main([*argv, "--scenarios", str(played.set_a), "--scenarios", str(played.set_b)]) == 0
    return out


def _verify(bundle: Path, *extra: str) -> int:
    return main(["verify", str(bundle), "--seed", "7", *extra])


def _copy(bundle: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(bundle, tmp_path / "copy"))


#: Selects the row the SQL of a test changes: the first of ``Store.rows()``.
FIRST = "id = (SELECT id FROM episodes ORDER BY scenario_set, solver, scenario_index, repetition, id LIMIT 1)"


def _update(db: Path, sql: str, *params: object) -> None:
    with sqlite3.connect(db) as connection:
        connection.execute(sql, params)
    connection.close()


# ---------------------------------------------------------------------------------------------------------
# publish and verify


def test_the_bundle_holds_rows_manifest_sets_and_sorted_reports(bundle, played):
    manifest = json.loads((bundle / publish.MANIFEST_FILE).read_text())
    with Store(played.both, readonly=True) as store:
        rows = store.rows()
    assert manifest["rows"]["count"] == len(rows) == 6
    assert [e["sha256"] for e in manifest["rows"]["episodes"]] == [publish.row_digest(r) for r in rows]
    names = [d["name"] for d in manifest["distributions"]]
    assert names == ["ccsbench", "ccsbench-baselines"]
    assert all(
        d["installed"] and len(d["files_sha256"]) == 64 and d["files"] for d in manifest["distributions"]
    )
    assert sorted(s["id"] for s in manifest["scenario_sets"]) == ["pub-a-v1", "pub-b-v1"]
    for listed in manifest["scenario_sets"]:  # one directory per set, each with its report and table
        assert 'table id="leaderboard" class="sortable"' in (bundle / listed["report"]).read_text()
        assert (bundle / listed["table"]).read_text().startswith(f"# ccsbench leaderboard: {listed['id']}")
    assert "pub-a-v1" in (bundle / "index.html").read_text()
    # the secret is withheld, and no page of the copy keeps it; the manifest commits to it
    commitment = publish.secret_commitment(SECRET)
    assert manifest["secret"] | {"status": ""} == {
        "included": False, "status": "", "seed_scheme": "per-solver", "sha256": commitment
    }  # fmt: skip
    assert SECRET not in (bundle / publish.ROWS_FILE).read_bytes()
    assert SECRET.hex().encode() not in (bundle / publish.ROWS_FILE).read_bytes()
    assert "ccsbench verify . --secret HEX" in (bundle / "README.md").read_text()


def test_every_replay_is_bit_identical_to_the_sandboxed_run(bundle, capsys, sandboxed):
    assert _verify(bundle, "--sample", "6", "--secret", SECRET.hex()) == 0
    out = capsys.readouterr().out
    assert out.count("  identical ") == 6, out
    for check in ("rows", "scenario sets", "tables", "distributions", "secret", "seeds"):
        assert f"ok      {check}: " in out
    assert out.rstrip().endswith("verified: 6 of 6 checks passed; replays: 6 identical")


def test_without_the_secret_replays_are_impossible_and_digests_still_checked(bundle, capsys):
    assert _verify(bundle, "--sample", "1") == 2
    assert "no episode can be replayed without it" in capsys.readouterr().err
    assert _verify(bundle, "--sample", "0", "--json") == 0
    result = json.loads(capsys.readouterr().out)
    assert result["passed"] and result["replays"] == []
    assert [c["name"] for c in result["checks"]][-1] == "secret" and "withheld" in result["checks"][-1][
        "detail"
    ]
    assert _verify(bundle, "--sample", "1", "--secret", bytes(32).hex()) == 2  # not the committed secret
    assert "does not match the manifest's commitment" in capsys.readouterr().err


def test_a_revealed_secret_is_published_with_the_rows(played, tmp_path, capsys, sandboxed):
    db = tmp_path / "revealed.sqlite"
    shutil.copy(played.b, db)
    assert main(["secret", "--db", str(db)]) == 0
    assert (
        main(["publish", "--db", str(db), "--out", str(tmp_path / "out"), "--scenarios", str(played.set_b)])
        == 0
    )
    manifest = json.loads((tmp_path / "out" / publish.MANIFEST_FILE).read_text())
    assert manifest["secret"]["included"] and "revealed" in manifest["secret"]["status"]
    capsys.readouterr()
    assert _verify(tmp_path / "out", "--sample", "2") == 0  # no --secret needed
    assert capsys.readouterr().out.count("  identical ") == 2


def test_a_changed_reward_and_a_deleted_row_are_named(bundle, tmp_path, capsys):
    copy = _copy(bundle, tmp_path)
    rows = copy / publish.ROWS_FILE
    with Store(rows, readonly=True) as store:
        first = store.rows()[0]
    trajectory = first.trajectory | {
        "rewards": [first.trajectory["rewards"][0] + 1e-9, *first.trajectory["rewards"][1:]]
    }
    _update(rows, f"UPDATE episodes SET trajectory = ? WHERE {FIRST}", json.dumps(trajectory, sort_keys=True))
    _update(rows, "DELETE FROM episodes WHERE id = (SELECT MAX(id) FROM episodes)")
    assert _verify(copy, "--sample", "0") == 1
    out = capsys.readouterr().out
    assert f"FAILED  rows: 5 row(s) against 6 in the manifest; changed: {first.key.solver} on " in out
    assert "missing from the rows: " in out and "NOT verified" in out


def test_a_forged_trajectory_with_a_consistent_manifest_fails_its_replay(bundle, tmp_path, capsys, sandboxed):
    """A forger who rewrites a reward and the manifest's digests alike is caught by the replay."""
    copy = _copy(bundle, tmp_path)
    rows = copy / publish.ROWS_FILE
    with Store(rows, readonly=True) as store:
        first = store.rows()[0]
    rewards = [*first.trajectory["rewards"]]
    rewards[-1] += 1.0
    _update(rows, f"UPDATE episodes SET trajectory = ? WHERE {FIRST}",
            json.dumps(first.trajectory | {"rewards": rewards}, sort_keys=True))  # fmt: skip
    manifest_path = copy / publish.MANIFEST_FILE
    manifest = json.loads(manifest_path.read_text())
    with Store(rows, readonly=True) as store:
        digests = [publish.row_digest(r) for r in store.rows()]
    for entry, digest in zip(manifest["rows"]["episodes"], digests, strict=True):
        entry["sha256"] = digest
    manifest["rows"]["sha256"] = publish.rows_digest(digests)
    manifest_path.write_text(json.dumps(manifest))
    assert _verify(copy, "--sample", "6", "--secret", SECRET.hex()) == 1
    out = capsys.readouterr().out
    assert "ok      rows: " in out
    steps = len(rewards) - 1
    assert f"differs at step {steps} (rewards): rewards: stored {rewards[-1]!r}" in out, out


def test_installed_distributions_must_match_the_manifest(bundle, tmp_path, capsys):
    copy = _copy(bundle, tmp_path)
    manifest_path = copy / publish.MANIFEST_FILE
    manifest = json.loads(manifest_path.read_text())
    baselines = manifest["distributions"][1]
    baselines["version"] = "9.9.9"
    core = manifest["distributions"][0]
    changed = sorted(core["files"])[0]
    core["files"][changed] = "0" * 64
    core["files_sha256"] = "0" * 64
    manifest_path.write_text(json.dumps(manifest))
    assert _verify(copy, "--sample", "0") == 1
    out = capsys.readouterr().out
    assert "ccsbench-baselines: 0.2" in out and "the bundle lists 9.9.9" in out
    assert f"other files than the bundle's: {changed}" in out
    assert "manifest: sha256" not in out  # no --expect, no manifest check
    assert _verify(copy, "--sample", "0", "--expect", "0" * 64) == 1
    assert "FAILED  manifest: sha256 " in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--sample", "-1"], "--sample: expected an integer >= 0, got -1"),
        (["--secret", "zz"], "--secret: expected 64 hexadecimal digits"),
    ],
)
def test_verify_refuses_bad_input(bundle, capsys, argv, message):
    assert _verify(bundle, *argv) == 2
    assert message in capsys.readouterr().err


def test_verify_refuses_what_is_not_a_bundle(tmp_path, capsys):
    assert main(["verify", str(tmp_path)]) == 2
    assert "has no manifest.json: not a bundle of ccsbench publish" in capsys.readouterr().err


def test_publish_refuses_bad_input_before_writing(played, bundle, tmp_path, capsys):
    empty = tmp_path / "empty.sqlite"
    Store(empty).close()
    cases = [
        (["--db", str(empty), "--out", str(tmp_path / "a")], "holds no episodes: nothing to publish"),
        (["--db", str(played.both), "--out", str(bundle)], "is not empty; publish into a new or empty"),
        (["--db", str(tmp_path / "none.sqlite"), "--out", str(tmp_path / "b")], "does not exist"),
        (["--db", str(played.both), "--out", str(tmp_path / "c")], "give its scenario-set file"),
        (["--db", str(played.a), "--out", str(tmp_path / "d"), "--scenarios", str(played.set_b)],
         "holds no episodes of pub-b-v1"),
    ]  # fmt: skip
    for argv, message in cases:
        assert main(["publish", *argv]) == 2
        assert message in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.sqlite"]


def test_rows_that_cannot_be_bit_identical_say_why(played):
    with Store(played.a, readonly=True) as store:
        row = store.rows()[0]
    catalog, options = sandboxed_registry(), runner.RunOptions()

    def outcome(changed, secret=SECRET, scheme="per-solver"):
        return replay.replay_task(changed, secret, scheme, "paper", catalog, options)

    assert isinstance(outcome(row), runner.EpisodeTask)  # played again, the others are not
    assert outcome(dataclasses.replace(row, budget={"cpu_seconds": 1.0})).status == "time-dependent"
    assert outcome(dataclasses.replace(row, fault="deadline")).status == "not-replayable"
    older = outcome(dataclasses.replace(row, solver_version="0.0.1"))
    assert older.status == "unavailable" and "the episode was played by" in older.detail
    other = outcome(dataclasses.replace(row, distribution="ccsbench-elsewhere"))
    assert other.status == "unavailable" and "the episode's by ccsbench-elsewhere" in other.detail
    assert outcome(row, secret=bytes(32)).difference.parts == ("seed",)
    assert outcome(row, scheme="common").difference.parts == ("seed",)


def test_verify_replays_nothing_without_the_sandbox(bundle, capsys, monkeypatch):
    """With the sandbox off (CCSBENCH_SANDBOX=0) no solver is replayed: a clear error, and --sample 0
    still checks everything else."""
    monkeypatch.setenv(runner.SANDBOX_ENV, "0")
    assert _verify(bundle, "--sample", "1", "--secret", SECRET.hex()) == 2
    err = capsys.readouterr().err
    assert "the replays play each solver in the agent sandbox, which is not in force here" in err
    assert "CCSBENCH_SANDBOX=0" in err and "--sample 0" in err
    assert _verify(bundle, "--sample", "0") == 0


def test_faults_of_the_solvers_own_code_replay_and_those_the_sandbox_decides_do_not(tmp_path, monkeypatch):
    """Real rows of deliberately faulty solvers (tests/leaderboard/fakes), replayed through the sandbox:
    an act() that raises and an illegal action recur at the same step in the replay; a malformed action is
    the sandbox's verdict."""
    monkeypatch.syspath_prepend(str(FAKES))
    monkeypatch.setenv("PYTHONPATH", str(FAKES))
    solvers = ["fake-good", "fake-raise", "fake-illegal", "fake-malformed"]
    registry = sandboxed_registry(extra_plugins=(FAKE_MODULE,), entry_points=False)
    scenario_set = parse(generate("faults-v1", "fault replays", 1, seed=3))
    options = runner.RunOptions(workers=1, deadline_seconds=30.0)
    with Store(tmp_path / "faults.sqlite") as store:
        store.import_secret(SECRET, seed_scheme="per-solver")
        runner.execute(
            runner.plan(scenario_set, runner.resolve_solvers(solvers, registry), options, store),
            options,
            store,
        )
        rows = store.rows()
    require_sandbox(rows[0])
    replays = replay.replay_rows(
        [(r, scenario_set.config_name) for r in rows], SECRET, "per-solver", registry, options
    )
    outcomes = {r.key.solver: (r.fault, result.status) for r, result in zip(rows, replays, strict=True)}
    assert outcomes == {
        "fake-good": (None, "identical"),
        "fake-raise": ("act-error", "identical"),
        "fake-illegal": ("illegal-action", "identical"),
        "fake-malformed": ("malformed-action", "not-replayable"),
    }


def test_first_difference_names_the_step_and_the_parts():
    stored = {"actions": [1, 2, 3], "observations": ["a", "b", "c"], "rewards": [0.0, 0.5, 1.0]}
    assert replay.first_difference(stored, stored) is None
    other = stored | {"observations": ["a", "x", "c"], "rewards": [0.0, 0.25, 1.0]}
    assert replay.first_difference(stored, other) == replay.Difference(
        1,
        ("observations", "rewards"),
        "observations: stored 'b', replayed 'x'; rewards: stored 0.5, replayed 0.25",
    )
    shorter = {part: values[:2] for part, values in stored.items()}
    assert replay.first_difference(stored, shorter).parts == ("length",)


# ---------------------------------------------------------------------------------------------------------
# merge


def _episodes(db: Path) -> dict[tuple, tuple]:
    """Each stored episode by its key: what a rerun reproduces (seeds, steps, metrics but timings)."""
    with Store(db, readonly=True) as store:
        return {
            (r.key.solver, r.key.scenario_set, r.key.scenario_index, r.key.repetition): (
                r.seed, r.fault, {k: r.trajectory[k] for k in replay.COMPARED},
                {k: v for k, v in r.metrics.items() if "decision" not in k},
            )
            for r in store.rows()
        }  # fmt: skip


def test_merging_runs_on_disjoint_sets_equals_one_run_and_is_idempotent(played, tmp_path, capsys):
    target, tuned = tmp_path / "merged.sqlite", tmp_path / "tuned.sqlite"
    shutil.copy(played.b, tuned)
    with Store(tuned) as store:
        store.record_selection({"selected": "random"})  # a trail of ccsbench tune
    assert main(["merge", "--into", str(target), str(played.a), str(tuned)]) == 0
    assert "merged 6 new episode(s)" in capsys.readouterr().err
    assert _episodes(target) == _episodes(played.both)
    with Store(target, readonly=True) as merged, Store(played.a, readonly=True) as source:
        assert (merged.secret, merged.seed_scheme) == (source.secret, source.seed_scheme)
        assert sum(merged.isolation.values()) == 6
        assert merged.selections() == [{"selected": "random"}]
    before = target.read_bytes()
    assert main(["merge", "--into", str(target), str(tuned), str(played.both)]) == 0
    captured = capsys.readouterr()
    assert (
        "merged 0 new episode(s)" in captured.err
        and "6 episode(s): 0 added, 6 already stored" in captured.out
    )
    assert _episodes(target) == _episodes(played.both) and len(target.read_bytes()) == len(before)
    with Store(target, readonly=True) as merged:
        assert merged.selections() == [{"selected": "random"}]  # once


def test_add_all_stores_every_row_or_none(played, tmp_path):
    target = tmp_path / "target.sqlite"
    shutil.copy(played.b, target)
    with Store(played.a, readonly=True) as source:
        rows = source.rows()
    unbindable = dataclasses.replace(rows[-1], fault_detail={"not": "text"})  # SQLite refuses to bind it
    unencodable = dataclasses.replace(rows[-1], parameters={"x": object()})  # not JSON
    with Store(target) as store:
        with pytest.raises(StoreError, match="cannot write"):
            store.add_all([*rows[:-1], unbindable])
        with pytest.raises(TypeError):
            store.add_all([*rows[:-1], unencodable])
        assert store.count() == 2  # the rows before the failing one were rolled back
        assert store.add_all(rows) == 4 and store.add_all(rows) == 0


def test_merge_refuses_another_secret_other_episodes_and_another_version(played, tmp_path, capsys):
    target = tmp_path / "target.sqlite"
    foreign = tmp_path / "foreign.sqlite"
    Store(foreign).close()
    forged = tmp_path / "forged.sqlite"
    shutil.copy(played.a, forged)
    _update(
        forged, f"UPDATE episodes SET trajectory = json_set(trajectory, '$.rewards[0]', 99.0) WHERE {FIRST}"
    )
    newer = tmp_path / "newer.sqlite"  # set B's episodes as repetition 1, played by another version
    shutil.copy(played.b, newer)
    _update(newer, "UPDATE episodes SET solver_version = '9.9.9', repetition = 1")
    shutil.copy(played.both, target)
    before = target.read_bytes()
    cases = [
        (foreign, "has another secret than"),
        (forged, "hold different episodes"),
        (newer, "One name must mean one configuration"),
        (target, "is the target itself"),
    ]
    for source, message in cases:
        assert main(["merge", "--into", str(target), str(source)]) == 2
        assert message in capsys.readouterr().err
        assert target.read_bytes() == before  # nothing written
    assert main(["merge", "--into", str(tmp_path / "new.sqlite"), str(played.b), str(newer)]) == 2
    assert "One name must mean one configuration" in capsys.readouterr().err
    assert not (tmp_path / "new.sqlite").exists()  # no target is created for a refused merge
