"""Seeds keyed by the store's secret, the secret's life cycle, secret prior draws, and store semantics that
keep old and new results apart."""

from __future__ import annotations

import hashlib
import hmac
import json
import sqlite3

import numpy as np
import pytest

from ccsbench_core.ccs import CCSConfig
from ccsbench_core.episode import SECRET_BYTES, episode_seeds, new_secret, parse_secret, prior_draw_seed
from ccsbench_core.scenarios import load_file, registered, resolve
from leaderboard.store import Store, StoreError

from .test_scenarios_store import _row

A, B = bytes(range(32)), bytes(range(1, 33))


def test_seeds_are_the_hmac_of_the_episode_key():
    seeds = episode_seeds(A, "sethash", "confighash", 3, 1)
    message = json.dumps(["environment", "sethash", "confighash", 3, 1], separators=(",", ":")).encode()
    assert seeds.environment == int.from_bytes(hmac.new(A, message, hashlib.sha256).digest(), "big")
    agent = json.dumps(["agent", "sethash", "confighash", 3, 1], separators=(",", ":")).encode()
    assert seeds.agent == int.from_bytes(hmac.new(A, agent, hashlib.sha256).digest()[:16], "big")
    assert seeds.to_dict() == {"environment": f"{seeds.environment:064x}", "agent": f"{seeds.agent:032x}"}


def test_seeds_differ_by_every_part_of_the_key_and_by_secret():
    keys = [("s", "c", i, k) for i in range(4) for k in range(3)] + [("t", "c", 0, 0), ("s", "d", 0, 0)]
    seeds = [episode_seeds(A, *key) for key in keys] + [episode_seeds(B, "s", "c", 0, 0)]
    values = [s.environment for s in seeds] + [s.agent for s in seeds]
    assert len(set(values)) == len(values)
    assert episode_seeds(A, "s", "c", 2, 1) == episode_seeds(A, "s", "c", 2, 1)  # reproducible


def test_the_agent_generator_carries_only_its_seed():
    seeds = episode_seeds(new_secret(), "s", "c", 5, 0)
    rng = np.random.default_rng(seeds.agent)
    assert rng.bit_generator.seed_seq.entropy == seeds.agent  # an HMAC output, nothing of the key


def test_parse_secret():
    assert parse_secret(A.hex()) == A and len(new_secret()) == SECRET_BYTES
    assert new_secret() != new_secret()
    for bad in ("", "zz" * 32, A.hex()[:-2]):
        with pytest.raises(ValueError, match="--secret: expected 64 hexadecimal digits"):
            parse_secret(bad)


def test_a_store_keeps_its_secret_and_reveals_it_only_when_asked(tmp_path):
    path = tmp_path / "s.sqlite"
    with Store(path) as store:
        secret = store.secret
        assert len(secret) == SECRET_BYTES and store.secret_status == "generated, private"
    with Store(path) as store:
        assert store.secret == secret  # kept across openings
        assert store.reveal_secret() == secret.hex()
        assert store.secret_status.startswith("generated, revealed 20")
    with Store(tmp_path / "other.sqlite") as other:
        assert other.secret != secret


def test_a_secret_is_imported_only_into_an_empty_store(tmp_path):
    with Store(tmp_path / "new.sqlite") as store:
        store.import_secret(A)
        assert store.secret == A and store.secret_status == "imported, private"
        store.add(_row())
        with pytest.raises(StoreError, match="already holds 1 episode"):
            store.import_secret(B)
        assert store.secret == A


def test_a_schema_1_store_is_refused_untouched(tmp_path):
    path = tmp_path / "old.sqlite"
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE episodes (id INTEGER PRIMARY KEY)")
    db.execute("PRAGMA user_version = 1")
    db.commit()
    db.close()
    before = path.read_bytes()
    for readonly in (False, True):
        with pytest.raises(StoreError, match=r"written by ccsbench 0\.1.*choose a new --db"):
            Store(path, readonly=readonly)
    assert path.read_bytes() == before


@pytest.mark.parametrize("fault", ["worker-lost", "environment-error", "plugin-broken"])
def test_placeholders_do_not_count_as_played_and_are_replaced(tmp_path, fault):
    with Store(tmp_path / "p.sqlite") as store:
        assert store.add(_row(index=0, fault=fault))
        assert store.keys("h1", "c1") == set()  # the next run plays the episode again
        assert store.add(_row(index=0, fault=fault))  # the next run fails the same way ...
        assert store.add(_row(index=0))  # ... and the one after plays it: its row replaces the placeholder
        assert store.count() == 1 and store.rows()[0].ok
        # never without a trace: the row keeps every placeholder it replaced, with its fault and detail
        trace = store.rows()[0].machine["replaced"]
        assert [(t["fault"], t["detail"]) for t in trace] == [(fault, "boom")] * 2
        assert store.add(_row(index=1, fault="crash"))  # a solver fault is a played episode
        assert store.keys("h1", "c1") == {("random", 0, 0), ("random", 1, 0)}
        assert not store.add(_row(index=1))


def test_prior_draws_are_secret_reproducible_and_inside_the_prior():
    first, again, other = resolve("prior:20", A), resolve("prior:20", A), resolve("prior:20", B)
    assert first == again and first.hash != other.hash and not first.public
    assert first.id == "prior-paper-n20-v1" and len(first) == 20
    bounds = CCSConfig.paper().prior_bounds
    values = np.array([[r.lobe, r.center, r.elev, r.porosity] for r in first.realizations])
    assert np.all(values >= bounds[:, 0]) and np.all(values <= bounds[:, 1])
    assert len({tuple(v) for v in values}) == 20
    preset = resolve("prior:5@original-package", A)
    assert preset.config_name == "original-package" and preset.hash != resolve("prior:5", A).hash
    assert prior_draw_seed(A, 5, "paper") != prior_draw_seed(A, 6, "paper")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("prior:0", "1 <= N"),
        ("prior:x", "expected prior:N"),
        ("prior:5@nope", "expected one of"),
        ("prior:1000001", "1 <= N"),
    ],
)
def test_bad_prior_draws_name_the_argument(text, message):
    with pytest.raises(ValueError, match=message):
        resolve(text, A)


def test_a_prior_draw_needs_a_store():
    with pytest.raises(ValueError, match="give --db"):
        resolve("prior:5")


def test_registered_sets_are_public_and_files_private(tmp_path):
    assert all(s.public for s in registered().values())
    path = tmp_path / "private-v1.json"
    path.write_text(json.dumps(registered()["paper-v1"].to_dict() | {"id": "private-v1"}))
    assert not load_file(path).public and not resolve(str(path)).public


def test_per_solver_agent_seeds_keep_the_environment_common():
    common = episode_seeds(A, "s", "c", 2, 1)
    first, second = episode_seeds(A, "s", "c", 2, 1, "random"), episode_seeds(A, "s", "c", 2, 1, "greedy")
    assert first.environment == second.environment == common.environment  # paired comparisons unchanged
    assert len({first.agent, second.agent, common.agent}) == 3
    message = json.dumps(["agent", "s", "c", 2, 1, "random"], separators=(",", ":")).encode()
    assert first.agent == int.from_bytes(hmac.new(A, message, hashlib.sha256).digest()[:16], "big")


def test_the_seed_scheme_is_recorded_and_old_or_imported_stores_keep_theirs(tmp_path):
    with Store(tmp_path / "new.sqlite") as store:
        assert store.seed_scheme == "per-solver" and store.seed_solver("random") == "random"
    with Store(tmp_path / "published.sqlite") as store:  # the secret of a committed table
        store.import_secret(A)
        assert store.seed_scheme == "common" and store.seed_solver("random") is None
    with Store(tmp_path / "later.sqlite") as store:
        store.import_secret(A, seed_scheme="per-solver")
        assert store.seed_scheme == "per-solver"
        with pytest.raises(StoreError, match="--seed-scheme: expected one of"):
            store.import_secret(A, seed_scheme="shared")
    old = tmp_path / "new.sqlite"
    connection = sqlite3.connect(old)
    with connection:
        connection.execute("DELETE FROM meta WHERE key = 'seed_scheme'")  # a store of an older ccsbench
    connection.close()
    with Store(old, readonly=True) as store:
        assert store.seed_scheme == "common"


def test_a_run_plans_the_agent_seeds_of_its_store_scheme(tmp_path):
    from leaderboard import runner

    scenario_set = resolve("dev-v1")
    solvers = [
        runner.SolverRun(text=t, name=t, overrides={}, parameters={}, version="1", distribution="x")
        for t in ("random", "greedy")
    ]
    for name, imported, differ in (("new", False, True), ("imported", True, False)):
        with Store(tmp_path / f"{name}.sqlite") as store:
            if imported:
                store.import_secret(A)
            tasks = runner.plan(scenario_set, solvers, runner.RunOptions(), store)
        by_key = {(t.key.solver, t.key.scenario_index): t.seeds for t in tasks}
        for index in range(len(scenario_set)):
            a, b = by_key[("random", index)], by_key[("greedy", index)]
            assert a.environment == b.environment
            assert (a.agent != b.agent) == differ, name
