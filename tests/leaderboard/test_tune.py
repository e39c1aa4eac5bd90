"""``ccsbench tune``: the selection on the development set, one play of the held-out set, the trail in
the store and the reports that say which numbers are in-sample."""

from __future__ import annotations

import json
import statistics
from collections import defaultdict

import pytest

from leaderboard.cli import main
from leaderboard.ranking import rank
from leaderboard.ranking.in_sample import selection_notes
from leaderboard.store import Store
from leaderboard.tune import select

from .test_ranking import make_row

CANDIDATES = ["random[stop_on_leak=false]", "random[stop_on_leak=true]"]
SWEEP = "random[stop_on_leak=true|false]"


def test_the_selection_is_the_first_ranked_candidate_and_ignores_other_solvers():
    rows = [
        make_row(s, i, r)
        for s, base in (("a", 1.0), ("b", 3.0), ("c", 2.0))
        for i, r in enumerate([base] * 4)
    ]
    ranking = rank(rows, n_bootstrap=200)
    assert [e.solver for e in ranking.entries] == ["b", "c", "a"]
    assert select(ranking, ["a", "c"]) == "c"  # b is ranked first but is not a candidate
    with pytest.raises(ValueError, match="--solver: no candidate has a ranked episode"):
        select(ranking, ["d"])


TRAIL = {
    "dev": {"id": "dev-v1", "hash": "devhash"},
    "final": {"id": "prior-paper-n200-v1", "hash": "finalhash"},
    "selected": "x[k=2]",
    "selected_at": "2026-01-01T00:00:00+00:00",
    "candidates": [{"solver": "x[k=1]"}, {"solver": "x[k=2]"}],
}


def test_the_notes_name_the_in_sample_and_the_held_out_set():
    (dev,) = selection_notes([TRAIL], "devhash")
    assert dev.startswith("In-sample: `x[k=2]` was selected on this set among `x[k=1]`, `x[k=2]`")
    assert "held-out result is on `prior-paper-n200-v1`" in dev
    (final,) = selection_notes([TRAIL], "finalhash")
    assert final.startswith("Held out: `x[k=2]` was selected on `dev-v1`") and "played this set once" in final
    assert selection_notes([TRAIL], "otherhash") == ()


def test_the_store_keeps_every_trail_in_order(tmp_path):
    path = tmp_path / "s.sqlite"
    with Store(path) as store:
        assert store.selections() == []
        store.record_selection(TRAIL)
        store.record_selection(TRAIL | {"selected": "x[k=1]"})
    with Store(path, readonly=True) as store:
        assert [t["selected"] for t in store.selections()] == ["x[k=2]", "x[k=1]"]


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    """random's two settings compared on a secret draw of 3 realizations, the winner played on 2 others."""
    db = tmp_path_factory.mktemp("tune") / "tune.sqlite"
    argv = ["tune", "--solver", SWEEP, "--dev", "prior:3", "--final", "prior:2", "--db", str(db)]
    assert main([*argv, "--quiet", "--workers", "1"]) == 0
    return db, argv


def test_the_winner_on_the_development_set_is_played_once_on_the_final_set(tuned):
    db, _ = tuned
    with Store(db, readonly=True) as store:
        rows = store.rows()
        (trail,) = store.selections()
    returns = defaultdict(list)
    for row in rows:
        if row.key.scenario_set == trail["dev"]["id"]:
            returns[row.key.solver].append(row.metrics["return"])
    assert sorted(returns) == CANDIDATES and all(len(v) == 3 for v in returns.values())
    best = max(CANDIDATES, key=lambda s: statistics.fmean(returns[s]))
    assert trail["selected"] == best
    final = [r for r in rows if r.key.scenario_set == trail["final"]["id"]]
    assert {r.key.solver for r in final} == {best} and len(final) == 2
    assert {c["solver"] for c in trail["candidates"]} == set(CANDIDATES)


def test_a_final_set_already_played_is_refused(tuned, capsys):
    _, argv = tuned
    capsys.readouterr()
    assert main([*argv, "--quiet", "--workers", "1"]) == 2
    assert "--final: the store already holds 2 episode(s)" in capsys.readouterr().err


def test_the_leaderboard_of_the_development_set_says_it_is_in_sample(tuned, capsys):
    db, _ = tuned
    capsys.readouterr()
    argv = ["leaderboard", "--scenarios", "prior:3", "--db", str(db), "--no-run", "--format", "json"]
    assert main([*argv, "--solvers", SWEEP]) == 0
    notes = json.loads(capsys.readouterr().out)["notes"]
    assert len(notes) == 1 and notes[0].startswith("In-sample: ")


@pytest.mark.parametrize(
    ("solvers", "dev", "final", "message"),
    [
        (["random"], "prior:3", "prior:2", "--solver: expected at least two candidates"),
        ([SWEEP], "prior:3", "paper-v1", "--final: paper-v1 is a public set"),
        ([SWEEP], "prior:3", "prior:3", "--final: the same set as --dev"),
        ([SWEEP], "prior:3", "prior:0", "expected prior:N or prior:N@preset"),
    ],
)
def test_bad_tunes_are_refused_before_anything_runs(tmp_path, capsys, solvers, dev, final, message):
    db = tmp_path / "t.sqlite"
    argv = ["tune", *(x for s in solvers for x in ("--solver", s)), "--dev", dev, "--final", final]
    assert main([*argv, "--db", str(db), "--quiet", "--workers", "1"]) == 2
    assert message in capsys.readouterr().err
    if not db.exists():
        return
    with Store(db, readonly=True) as store:
        assert store.count() == 0
