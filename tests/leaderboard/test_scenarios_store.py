"""Scenario sets (validation, hashing, seeds) and the SQLite results store."""

from __future__ import annotations

import copy
import json
import sqlite3

import pytest

from ccsbench_core.ccs import config_hash
from ccsbench_core.scenarios import content_hash, generate, load_file, parse, registered, resolve
from leaderboard.records import EpisodeKey, EpisodeRow
from leaderboard.store import SCHEMA_VERSION, Store, StoreError


def _document():
    return generate("mine-v1", "test set", 3, seed=1)


def test_registered_sets():
    sets = registered()
    assert len(sets["paper-v1"]) == 10 and len(sets["dev-v1"]) == 100 and len(sets["test-v1"]) == 200
    assert len(sets["test-v2"]) == 200
    # test-v2 is the draw its description states (an independent regeneration, not the stored document)
    assert sets["test-v2"].to_dict()["realizations"] == generate("x", "", 200, seed=20261216)["realizations"]
    assert sets["paper-v1"].config_name == "paper"
    assert sets["paper-v1"].hash == content_hash(sets["paper-v1"].to_dict())
    assert resolve("paper-v1") == sets["paper-v1"]
    with pytest.raises(ValueError, match="--scenarios: unknown scenario set 'nope-v1'"):
        resolve("nope-v1")


def test_file_round_trip_and_hash(tmp_path):
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(_document()))
    loaded = load_file(path)
    assert loaded.id == "mine-v1" and len(loaded) == 3
    assert resolve(str(path)) == loaded
    edited = _document()
    edited["realizations"][0]["lobe"] = 0.2
    assert parse(edited).hash != loaded.hash  # any edit changes the identity of the results


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.pop("realizations"), "missing field"),
        (lambda d: d.update(extra=1), "unknown field"),
        (lambda d: d.update(id="no_version"), "id: expected"),
        (lambda d: d.update(config="nope"), "config"),
        (lambda d: d.update(realizations=[]), "realizations: expected a non-empty list"),
        (lambda d: d["realizations"][1].pop("seed"), r"realizations\[1\]: missing field\(s\) seed"),
        (
            lambda d: d["realizations"][0].update(lobe="0.1"),
            r"realizations\[0\]\.lobe: expected a finite number",
        ),
        (lambda d: d["realizations"][0].update(lobe=0.3), r"lobe: expected a value in the prior's range"),
        (lambda d: d["realizations"][2].update(porosity=2.0), "porosity"),
        (lambda d: d["realizations"][0].update(seed=-1), "seed: expected an integer >= 0"),
        (lambda d: d["realizations"][0].update(seed=True), "seed"),
        (lambda d: d["realizations"][0].update(color=1), "unknown field"),
    ],
)
def test_bad_documents_name_the_field(mutate, message):
    document = copy.deepcopy(_document())
    mutate(document)
    with pytest.raises(ValueError, match=message):
        parse(document)


def test_bad_files(tmp_path):
    with pytest.raises(ValueError, match="cannot read"):
        load_file(tmp_path / "missing.json")
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_file(broken)


def test_public_seeds_are_distinct_stable_and_keyed_by_the_published_key():
    from ccsbench_core.ccs import config_hash
    from ccsbench_core.episode import PUBLIC_KEY, episode_seeds

    scenario_set = parse(_document())
    seeds = {scenario_set.public_seeds(i, k) for i in range(3) for k in range(3)}
    assert len(seeds) == 9 and len({s.environment for s in seeds} | {s.agent for s in seeds}) == 18
    a = scenario_set.public_seeds(1, 0).environment_rng().random()
    b = parse(_document()).public_seeds(1, 0).environment_rng().random()
    assert a == b
    key = (scenario_set.hash, config_hash(scenario_set.config), 1, 0)
    assert scenario_set.public_seeds(1, 0) == episode_seeds(PUBLIC_KEY, *key)
    with pytest.raises(ValueError, match="index"):
        scenario_set.public_seeds(3, 0)


def _row(solver="random", index=0, repetition=0, fault=None, set_hash="h1") -> EpisodeRow:
    return EpisodeRow(
        key=EpisodeKey(solver, "mine-v1", set_hash, index, repetition),
        solver_name=solver,
        solver_version="1.0",
        distribution="ccsbench-baselines",
        parameters={"p": 1},
        budget={},
        ccsbench_version="0.1.0",
        pomdp_config={"dt": 0.1},
        config_hash="c1",
        seed=[1, 2, index, repetition],
        metrics={} if fault else {"return": float(index), "leaked": 0.0},
        trajectory={"actions": [{"type": "Stop"}], "rewards": [0.0]},
        fault=fault,
        fault_detail="boom" if fault else "",
        machine={"cpus": 2},
        started_at="2026-01-01T00:00:00+00:00",
        finished_at="2026-01-01T00:00:01+00:00",
        wall_seconds=1.0,
        scenario={"lobe": 0.1, "seed": index},
    )


def test_store_round_trip_and_no_duplicates(tmp_path):
    path = tmp_path / "results.sqlite"
    with Store(path) as store:
        assert store.add(_row(index=0))
        assert store.add(_row(index=1, fault="act-error"))
        assert not store.add(_row(index=0))  # same key: ignored, not duplicated
        assert store.count() == 2
        assert store.keys("h1", "c1") == {("random", 0, 0), ("random", 1, 0)}
    with Store(path, readonly=True) as store:
        rows = store.rows("mine-v1")
    assert rows == [_row(index=0), _row(index=1, fault="act-error")]
    assert rows[1].fault == "act-error" and not rows[1].ok


def test_two_connections_do_not_duplicate(tmp_path):
    path = tmp_path / "results.sqlite"
    a, b = Store(path), Store(path)
    assert a.add(_row()) and not b.add(_row())
    assert a.count() == b.count() == 1
    a.close()
    b.close()


def test_newer_schema_is_refused_untouched(tmp_path):
    path = tmp_path / "future.sqlite"
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE episodes (id INTEGER)")
    db.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    db.commit()
    db.close()
    before = path.read_bytes()
    with pytest.raises(StoreError, match="newer"):
        Store(path)
    assert path.read_bytes() == before


def test_foreign_and_corrupt_files_are_refused_untouched(tmp_path):
    foreign = tmp_path / "foreign.sqlite"
    db = sqlite3.connect(foreign)
    db.execute("CREATE TABLE customers (name TEXT)")
    db.commit()
    db.close()
    before = foreign.read_bytes()
    with pytest.raises(StoreError, match="something else"):
        Store(foreign)
    assert foreign.read_bytes() == before
    corrupt = tmp_path / "corrupt.sqlite"
    corrupt.write_bytes(b"this is not a database at all" * 100)
    before = corrupt.read_bytes()
    with pytest.raises(StoreError, match="not a ccsbench results database"):
        Store(corrupt)
    assert corrupt.read_bytes() == before


def test_missing_directory_and_readonly_missing_file(tmp_path):
    with pytest.raises(StoreError, match="directory"):
        Store(tmp_path / "no" / "such" / "dir.sqlite")
    with pytest.raises(StoreError, match="does not exist"):
        Store(tmp_path / "absent.sqlite", readonly=True)


def test_migration_from_an_empty_file(tmp_path):
    path = tmp_path / "empty.sqlite"
    sqlite3.connect(path).close()  # a new, empty SQLite file (user_version 0, no tables)
    with Store(path) as store:
        assert store.count() == 0
    assert sqlite3.connect(path).execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION


def test_config_hash_changes_with_config():
    from ccsbench_core.ccs import CCSConfig

    assert config_hash(CCSConfig.paper()) == config_hash(CCSConfig.paper().to_dict())
    assert config_hash(CCSConfig.paper()) != config_hash(CCSConfig.original_package())
