"""``ccsbench compare``: paired differences on common noise, the verdict, the exit status as a CI gate."""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
import pytest

from leaderboard.compare import add_arguments, compare_rows, main
from leaderboard.store import Store

from .test_ranking import make_row

#: Per-scenario returns that vary a lot between scenarios (what pairing removes).
BASE = [0.0, 40.0, -30.0, 80.0, 10.0, -60.0, 25.0, 5.0, -15.0, 55.0]


def side(solver, shift=0.0, reps=1, **kwargs):
    return [
        make_row(solver, s, r + shift + 0.01 * rep, repetition=rep, **kwargs)
        for s, r in enumerate(BASE)
        for rep in range(reps)
    ]


def _args(*argv):
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return parser.parse_args(list(argv))


def test_pairing_resolves_a_small_shift_that_the_scenarios_spread_would_hide():
    a, b = side("a"), side("b", shift=0.5)
    result = compare_rows(a, b, "a", "b")
    ret = next(m for m in result.metrics if m.metric == "return")
    assert ret.difference == pytest.approx(0.5) and ret.ci == pytest.approx((0.5, 0.5))
    assert ret.better and not result.regression and "b is better than a" in result.verdict()
    # the same shift without common noise (B's scenarios in another order): lost in the spread
    order = np.random.default_rng(0).permutation(len(BASE))
    unpaired = [make_row("b", s, BASE[order[s]] + 0.5) for s in range(len(BASE))]
    lost = next(m for m in compare_rows(a, unpaired, "a", "b").metrics if m.metric == "return")
    assert lost.difference == pytest.approx(0.5) and not lost.significant


def test_a_regression_and_a_new_fault_are_named_and_flagged():
    a, b = side("a"), side("b", shift=-0.5)
    worse = compare_rows(a, b, "a", "b")
    assert worse.regression and "b is worse than a" in worse.verdict() and "(regression)" in worse.verdict()
    faulted = [dataclasses.replace(r, fault="crash", fault_detail="boom") if r.key.scenario_index == 3 else r
               for r in side("b")]  # fmt: skip
    result = compare_rows(a, faulted, "a", "b")
    assert [f["scenario"] for f in result.new_faults] == [3] and result.new_faults[0]["fault"] == "crash"
    assert result.regression and "1 new fault(s) of b" in result.verdict()
    # a fault A had too is not new
    assert compare_rows(faulted, faulted, "b", "b").new_faults == []


def test_per_scenario_means_over_the_common_repetitions_only():
    """B has 2 repetitions, A 1: only repetition 0 pairs; the difference is B - A of those episodes."""
    a, b = side("a"), side("b", shift=1.0, reps=2)
    result = compare_rows(a, b, "a", "b")
    assert result.episodes == 10 and result.scenarios == 10
    assert next(m for m in result.metrics if m.metric == "return").difference == pytest.approx(1.0)


def test_what_cannot_be_paired_is_refused():
    with pytest.raises(ValueError, match="different scenario sets"):
        compare_rows(side("a"), side("b", set_hash="other"), "a", "b")
    with pytest.raises(ValueError, match="no \\(scenario, repetition\\) in common"):
        compare_rows(side("a")[:3], side("b")[5:], "a", "b")
    with pytest.raises(ValueError, match="B: no stored episodes"):
        compare_rows(side("a"), [], "a", "b")


def _store(path, rows, secret=bytes(32)):
    with Store(path) as store:
        store.import_secret(secret)
        for row in rows:
            store.add(row)
    return path


def test_the_command_exits_one_on_a_regression_and_zero_otherwise(tmp_path, capsys):
    db = _store(tmp_path / "one.sqlite", [*side("a"), *side("b", shift=0.25), *side("c", shift=-0.25)])
    assert main(_args("--db", str(db), "a", "b")) == 0
    assert "b is better than a" in capsys.readouterr().err
    assert main(_args("--db", str(db), "a", "c", "--format", "json")) == 1
    assert '"regression": true' in capsys.readouterr().out


def test_two_stores_of_one_solver_need_the_same_secret(tmp_path):
    old = _store(tmp_path / "old.sqlite", side("s"))
    new = _store(tmp_path / "new.sqlite", side("s", shift=-1.0))
    assert main(_args("--db", str(old), "--against", str(new))) == 1
    other = _store(tmp_path / "other.sqlite", side("s"), secret=bytes(range(32)))
    with pytest.raises(ValueError, match="another secret"):
        main(_args("--db", str(old), "--against", str(other)))
    with pytest.raises(ValueError, match="expected two solver strings"):
        main(_args("--db", str(old), "s"))
