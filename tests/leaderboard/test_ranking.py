"""Ranking statistics on constructed episode rows with known answers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from leaderboard.ranking import (
    BOOTSTRAP_SEED,
    COLUMNS,
    bootstrap_weights,
    mean_std,
    rank,
    wilson_interval,
)
from leaderboard.records import INFRASTRUCTURE_FAULTS, EpisodeKey, EpisodeRow

B = 400  # small bootstrap in tests: the statistics under test do not need 10,000 replicates


def make_row(
    solver: str = "a",
    scenario: int = 0,
    ret: float = 0.0,
    *,
    repetition: int = 0,
    fault: str | None = None,
    set_id: str = "paper-v1",
    set_hash: str = "sethash1",
    config_hash: str = "config1",
    finished_at: str = "2024-01-01T00:00:00+00:00",
    **metrics: float,
) -> EpisodeRow:
    """An EpisodeRow with the given return; other metrics default to plausible values. A solver fault keeps
    its metrics (the episode as played up to the fault), an infrastructure fault has none."""
    values = {
        "return": ret,
        "discounted_return": 0.9 * ret,
        "observations": 3.0,
        "observe_actions": 1.0,
        "leaked": 0.0,
        "trap_efficiency": 0.5,
        "trapped": 0.1,
        "exited": 0.0,
        "steps": 10.0,
        "mean_decision_seconds": 0.01,
        "max_decision_seconds": 0.02,
    } | metrics
    return EpisodeRow(
        key=EpisodeKey(solver, set_id, set_hash, scenario, repetition),
        solver_name=solver.split("[")[0],
        solver_version="1.0",
        distribution=f"ccsbench-{solver.split('[')[0]}",
        parameters={},
        budget={},
        ccsbench_version="0.1.0",
        pomdp_config={"grid_nodes": 51},
        config_hash=config_hash,
        seed={"environment": f"{scenario:064x}", "agent": f"{repetition:032x}"},
        metrics={} if fault in INFRASTRUCTURE_FAULTS else values,
        trajectory={},
        fault=fault,
        fault_detail="boom" if fault else "",
        machine={},
        started_at=finished_at,
        finished_at=finished_at,
        wall_seconds=1.0,
        scenario={"lobe": 0.1, "center": 0.2, "elev": 0.2, "porosity": 1.0, "seed": scenario},
    )


def rows_for(solver: str, returns, **kwargs) -> list[EpisodeRow]:
    return [make_row(solver, s, float(r), **kwargs) for s, r in enumerate(returns)]


# ---------------------------------------------------------------------------------------------------------
# elementary statistics


def test_wilson_interval_matches_hand_computation():
    # k = 1, n = 10, z = 1.959964: centre (0.1 + z²/20) / (1 + z²/10) = 0.211012,
    # half-width z / (1 + z²/10) · sqrt(0.009 + z²/400) = 0.193137
    low, high = wilson_interval(1, 10)
    assert low == pytest.approx(0.0178762, abs=1e-6)
    assert high == pytest.approx(0.4041500, abs=1e-6)


def test_wilson_interval_edges():
    low, high = wilson_interval(0, 10)
    assert low == 0.0 and high == pytest.approx(0.2775328, abs=1e-6)
    low, high = wilson_interval(10, 10)
    assert high == 1.0 and low == pytest.approx(1 - 0.2775328, abs=1e-6)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    narrow, wide = wilson_interval(5, 10, 0.5), wilson_interval(5, 10, 0.99)
    assert wide[0] < narrow[0] < 0.5 < narrow[1] < wide[1]


@pytest.mark.parametrize(
    ("successes", "n", "confidence", "name"),
    [(3, 2, 0.95, "successes"), (-1, 2, 0.95, "successes"), (0, -1, 0.95, "n"), (1, 2, 1.0, "confidence")],
)
def test_wilson_interval_rejects_bad_input(successes, n, confidence, name):
    with pytest.raises(ValueError, match=name):
        wilson_interval(successes, n, confidence)


def test_mean_std_is_sample_std_and_ignores_nan():
    mean, std = mean_std([1.0, 2.0, 3.0, 4.0, math.nan])
    assert mean == 2.5
    assert std == pytest.approx(math.sqrt(5 / 3))
    assert math.isnan(mean_std([7.0])[1])
    assert all(math.isnan(v) for v in mean_std([]))


def test_bootstrap_weights_are_resample_counts():
    w = bootstrap_weights(7, 500, np.random.default_rng(1))
    assert w.shape == (500, 7)
    assert np.all(w.sum(axis=1) == 7)
    assert w.mean() == pytest.approx(1.0)
    with pytest.raises(ValueError, match="n_scenarios"):
        bootstrap_weights(0, 10, np.random.default_rng(1))


# ---------------------------------------------------------------------------------------------------------
# per-solver figures


def test_figures_of_one_solver():
    returns = [10.0, -5.0, 3.0, 8.0]
    rows = [
        make_row("a", s, r, leaked=float(s == 1), trap_efficiency=0.1 * (s + 1), observations=float(s))
        for s, r in enumerate(returns)
    ]
    entry = rank(rows, n_bootstrap=B).entries[0]
    assert (entry.episodes, entry.completed, entry.scenarios, entry.faults) == (4, 4, 4, {})
    assert entry.return_mean == pytest.approx(np.mean(returns))
    assert entry.return_std == pytest.approx(np.std(returns, ddof=1))
    assert entry.discounted_return_mean == pytest.approx(0.9 * np.mean(returns))
    assert entry.discounted_return_std == pytest.approx(0.9 * np.std(returns, ddof=1))
    assert entry.leaked_episodes == 1 and entry.leak_fraction == 0.25
    assert entry.leak_ci == pytest.approx(wilson_interval(1, 4))
    assert entry.trap_efficiency_mean == pytest.approx(0.25)
    assert entry.trap_efficiency_std == pytest.approx(np.std([0.1, 0.2, 0.3, 0.4], ddof=1))
    assert entry.observations_mean == pytest.approx(1.5)
    assert (entry.rank, entry.rank_label, entry.tied, entry.diff_to_above) == (1, "1", False, None)


def test_return_is_the_mean_of_per_scenario_means_over_repetitions():
    rows = [
        make_row("a", 0, 0.0, repetition=0),
        make_row("a", 0, 10.0, repetition=1),
        make_row("a", 0, 20.0, repetition=2),
        make_row("a", 1, 100.0, repetition=0),
    ]
    ranking = rank(rows, n_bootstrap=B)
    entry = ranking.entries[0]
    assert ranking.n_scenarios == 2 and entry.scenarios == 2 and entry.completed == 4
    assert entry.return_mean == pytest.approx((10.0 + 100.0) / 2)
    assert entry.return_std == pytest.approx(np.std([0, 10, 20, 100], ddof=1))


def test_decision_time_is_weighted_by_steps():
    rows = [
        make_row("a", 0, 1.0, steps=10.0, mean_decision_seconds=1.0, max_decision_seconds=2.0),
        make_row("a", 1, 1.0, steps=30.0, mean_decision_seconds=2.0, max_decision_seconds=5.0),
    ]
    entry = rank(rows, n_bootstrap=B).entries[0]
    assert entry.mean_decision_seconds == pytest.approx((10 * 1.0 + 30 * 2.0) / 40)
    assert entry.max_decision_seconds == 5.0


def test_bootstrap_ci_contains_the_mean_and_shrinks_with_n():
    rng = np.random.default_rng(7)
    small = rank(rows_for("a", rng.normal(0.0, 10.0, 10)), n_bootstrap=B).entries[0]
    large = rank(rows_for("a", rng.normal(0.0, 10.0, 400)), n_bootstrap=B).entries[0]
    for entry in (small, large):
        assert entry.return_ci[0] < entry.return_mean < entry.return_ci[1]
    width = lambda e: e.return_ci[1] - e.return_ci[0]  # noqa: E731
    assert width(large) < 0.5 * width(small)
    # the percentile CI of a mean is about ± 1.96 σ/√n
    assert width(large) == pytest.approx(2 * 1.96 * 10.0 / math.sqrt(400), rel=0.25)


def test_single_scenario_has_no_ci():
    entry = rank([make_row("a", 0, 5.0), make_row("a", 0, 7.0, repetition=1)], n_bootstrap=B).entries[0]
    assert entry.return_mean == 6.0
    assert all(math.isnan(v) for v in entry.return_ci)


def test_same_rows_same_numbers_and_seed_is_recorded():
    rows = rows_for("a", np.arange(20.0)) + rows_for("b", np.arange(20.0)[::-1] * 0.9)
    first, second = rank(rows, n_bootstrap=B), rank(list(reversed(rows)), n_bootstrap=B)
    assert first.to_dict() == second.to_dict()
    assert first.bootstrap_seed == BOOTSTRAP_SEED
    other = rank(rows, n_bootstrap=B, seed=BOOTSTRAP_SEED + 1)
    assert other.entries[0].return_ci != first.entries[0].return_ci


# ---------------------------------------------------------------------------------------------------------
# rank and ties


def test_identical_solvers_are_tied():
    returns = np.random.default_rng(3).normal(0.0, 50.0, 12)
    ranking = rank(rows_for("b", returns) + rows_for("a", returns), n_bootstrap=B)
    labels = [(e.solver, e.rank, e.rank_label, e.tied) for e in ranking.entries]
    assert labels == [("a", 1, "1=", False), ("b", 1, "1=", True)]
    diff = ranking.entries[1].diff_to_above
    assert (diff.mean, diff.ci_low, diff.ci_high, diff.scenarios) == (0.0, 0.0, 0.0, 12)


def test_clearly_different_solvers_are_not_tied():
    rng = np.random.default_rng(4)
    ranking = rank(
        rows_for("low", rng.normal(-10.0, 1.0, 12)) + rows_for("high", rng.normal(10.0, 1.0, 12)),
        n_bootstrap=B,
    )
    assert [(e.solver, e.rank_label, e.tied) for e in ranking.entries] == [
        ("high", "1", False),
        ("low", "2", False),
    ]
    diff = ranking.entries[1].diff_to_above
    assert diff.upper == "high" and diff.lower == "low"
    assert diff.ci_low > 15 and diff.significant


def test_pairing_separates_a_constant_shift_despite_overlapping_cis():
    spread = np.random.default_rng(5).normal(0.0, 100.0, 10)
    ranking = rank(rows_for("a", spread) + rows_for("b", spread - 1.0), n_bootstrap=B)
    a, b = ranking.entries
    assert b.return_ci[1] > a.return_ci[0]  # the unpaired intervals overlap widely
    assert b.diff_to_above.ci_low == pytest.approx(1.0) and b.diff_to_above.ci_high == pytest.approx(1.0)
    assert not b.tied and b.rank_label == "2"


def test_ties_chain_and_share_the_rank_of_the_one_above():
    rng = np.random.default_rng(6)
    base = rng.normal(0.0, 5.0, 15)
    noise = rng.normal(0.0, 1.0, 15)
    noise -= noise.mean() + 0.001  # mid2 is 0.001 below mid1 on average, well inside the noise
    rows = (
        rows_for("top", base + 100.0)
        + rows_for("mid1", base)
        + rows_for("mid2", base + noise)
        + rows_for("last", base - 100.0)
    )
    ranking = rank(rows, n_bootstrap=B)
    assert [(e.solver, e.rank, e.rank_label) for e in ranking.entries] == [
        ("top", 1, "1"),
        ("mid1", 2, "2="),
        ("mid2", 2, "2="),
        ("last", 4, "4"),
    ]


# ---------------------------------------------------------------------------------------------------------
# faults


def test_solver_faults_are_scored_counted_by_kind_and_flag_the_solver():
    faulted = [make_row("a", 4, -1000.0, fault="deadline", leaked=1.0), make_row("a", 5, 0.0, fault="crash")]
    rows = rows_for("a", [1.0, 2.0, 3.0, 4.0]) + faulted
    entry = rank(rows, n_bootstrap=B).entries[0]
    assert entry.faults == {"crash": 1, "deadline": 1} and entry.flagged
    assert (entry.episodes, entry.completed, entry.scored, entry.faulted) == (6, 4, 6, 2)
    assert (entry.solver_faults, entry.infrastructure_faults, entry.scenarios) == (2, 0, 6)
    # every episode counts: the faulted ones with what was played before the fault
    assert entry.return_mean == pytest.approx((1 + 2 + 3 + 4 - 1000 + 0) / 6)
    assert (entry.leaked_episodes, entry.leak_fraction) == (1, pytest.approx(1 / 6))
    row = entry.to_row()
    assert (row["faults_deadline"], row["faults_crash"], row["faulted"], row["flagged"]) == (1, 1, 2, True)


def test_infrastructure_faults_are_counted_apart_and_take_part_in_nothing():
    rows = [*rows_for("a", [1.0, 2.0, 3.0]), make_row("a", 3, fault="worker-lost")]
    rows += [make_row("a", 4, fault="environment-error")]
    ranking = rank(rows, n_bootstrap=B)
    entry = ranking.entries[0]
    assert (entry.scored, entry.infrastructure_faults, entry.solver_faults) == (3, 2, 0)
    assert not entry.flagged and entry.return_mean == 2.0 and entry.scenarios == 3
    assert ranking.n_scenarios == 5


def test_a_fault_penalty_lowers_only_the_faulted_episodes():
    rows = [*rows_for("a", [1.0, 2.0]), make_row("a", 2, 3.0, fault="crash")]
    plain, penalized = (rank(rows, n_bootstrap=B, fault_penalty=p).entries[0] for p in (0.0, 30.0))
    assert plain.return_mean == 2.0 and penalized.return_mean == pytest.approx((1 + 2 + 3 - 30) / 3)
    assert penalized.discounted_return_mean == pytest.approx((0.9 + 1.8 + 2.7 - 30) / 3)
    assert rank(rows, n_bootstrap=B, fault_penalty=30.0).fault_penalty == 30.0
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="fault_penalty"):
            rank(rows, n_bootstrap=B, fault_penalty=bad)


def test_faulting_cannot_hide_a_leak():
    """A solver that dies right after its leak (fault) ranks exactly like one that stops after it."""
    stops = rows_for("stops", [-999.0, 2.0], leaked=1.0)
    dies = [make_row("dies", 0, -999.0, fault="crash", leaked=1.0), make_row("dies", 1, 2.0, leaked=1.0)]
    ranking = rank(stops + dies, n_bootstrap=B)
    a, b = ranking.entry("stops"), ranking.entry("dies")
    assert (a.return_mean, a.leak_fraction) == (b.return_mean, b.leak_fraction) == (-498.5, 1.0)
    assert b.flagged and not a.flagged


def test_solver_without_scored_episode_is_ranked_last_with_its_faults():
    rows = (
        [make_row("lost", s, fault="worker-lost") for s in range(3)]
        + rows_for("good", [1.0, 2.0, 3.0])
        + rows_for("bad", [-50.0, -60.0, -70.0])
    )
    ranking = rank(rows, n_bootstrap=B)
    assert [e.solver for e in ranking.entries] == ["good", "bad", "lost"]
    lost = ranking.entries[-1]
    assert (lost.rank, lost.rank_label, lost.tied) == (3, "3", False)
    assert lost.faults == {"worker-lost": 3} and lost.scored == 0 and not lost.flagged
    assert math.isnan(lost.return_mean) and math.isnan(lost.leak_fraction)
    json.dumps(ranking.to_dict(), allow_nan=False)


def test_a_broken_plugin_scores_as_stopping_at_once():
    broken = [make_row("broken", s, 0.0, fault="plugin-broken", steps=0.0) for s in range(3)]
    ranking = rank(broken + rows_for("bad", [-50.0, -60.0, -70.0]), n_bootstrap=B)
    assert [e.solver for e in ranking.entries] == ["broken", "bad"]
    assert ranking.entries[0].flagged and ranking.entries[0].return_mean == 0.0


def test_solvers_without_data_tie_among_themselves():
    faulted = [make_row("x", 0, fault="worker-lost"), make_row("y", 1, fault="environment-error")]
    rows = rows_for("good", [1.0, 2.0]) + faulted
    labels = [(e.solver, e.rank_label, e.tied) for e in rank(rows, n_bootstrap=B).entries]
    assert labels == [("good", "1", False), ("x", "2=", False), ("y", "2=", True)]


def test_a_ranking_of_only_infrastructure_faults_still_reports_them():
    rows = [make_row("a", 0, fault="worker-lost"), make_row("b", 1, fault="environment-error")]
    ranking = rank(rows, n_bootstrap=B)
    assert [(e.solver, e.rank_label, e.faults) for e in ranking.entries] == [
        ("a", "1=", {"worker-lost": 1}),
        ("b", "1=", {"environment-error": 1}),
    ]
    assert math.isnan(ranking.improvement.get("a", "b")[0])
    json.dumps(ranking.to_dict(), allow_nan=False)


def test_paired_comparison_uses_only_common_scenarios():
    # "a" scores 1000 on scenario 0, where "b"'s worker was lost: the paired difference must not see it
    rows = rows_for("a", [1000.0, 5.0, 6.0, 7.0, 8.0])
    rows += [make_row("b", 0, fault="worker-lost")] + [make_row("b", s, 0.0) for s in range(1, 5)]
    ranking = rank(rows, n_bootstrap=B)
    diff = ranking.entry("b").diff_to_above
    assert diff.scenarios == 4
    assert diff.mean == pytest.approx(6.5)
    assert ranking.improvement.scenarios[0][1] == 4


# ---------------------------------------------------------------------------------------------------------
# probability of improvement


def test_probability_of_improvement_counts_ties_as_half():
    rows = rows_for("a", [3.0, 3.0, 3.0, 1.0, 9.0]) + rows_for("b", [1.0, 2.0, 0.0, 1.0, 10.0])
    improvement = rank(rows, n_bootstrap=B).improvement
    assert improvement.solvers == ("a", "b")
    p, low, high = improvement.get("a", "b")
    assert p == pytest.approx((3 + 0.5) / 5)
    assert improvement.get("b", "a")[0] == pytest.approx(1.5 / 5)
    assert 0.0 <= low <= p <= high <= 1.0
    assert math.isnan(improvement.probability[0][0])
    assert improvement.scenarios == ((0, 5), (5, 0))


def test_improvement_of_disjoint_solvers_is_undefined():
    rows = [*rows_for("a", [1.0, 2.0]), make_row("b", 5, 1.0), make_row("b", 6, 2.0)]
    ranking = rank(rows, n_bootstrap=B)
    assert math.isnan(ranking.improvement.get("a", "b")[0])
    assert ranking.entries[1].tied  # no common scenario: no evidence of a difference


# ---------------------------------------------------------------------------------------------------------
# compatibility


def test_rows_of_other_hashes_configs_and_sets_are_excluded_with_reasons():
    old = "2024-01-01T00:00:00+00:00"
    new = "2024-02-01T00:00:00+00:00"
    rows = (
        rows_for("a", [1.0, 2.0, 3.0], set_hash="new", finished_at=new)
        + rows_for("a", [100.0, 100.0], set_hash="old", finished_at=old)
        + rows_for("b", [100.0], config_hash="other", set_hash="new", finished_at=old)
        + rows_for("b", [7.0], set_hash="zzz", config_hash="other", finished_at=old)
        + rows_for("a", [100.0] * 4, set_id="dev-v1", set_hash="dev", finished_at=new)
    )
    ranking = rank(rows, "paper-v1", n_bootstrap=B)
    assert (ranking.scenario_set, ranking.scenario_set_hash, ranking.config_hash) == (
        "paper-v1",
        "new",
        "config1",
    )
    assert ranking.n_rows == 3 and [e.solver for e in ranking.entries] == ["a"]
    assert ranking.entries[0].return_mean == 2.0
    excluded = {(x.scenario_set, x.scenario_set_hash, x.config_hash): x for x in ranking.excluded}
    assert {k: (x.rows, x.reason_code) for k, x in excluded.items()} == {
        ("paper-v1", "old", "config1"): (2, "scenario-set-hash"),
        ("paper-v1", "new", "other"): (1, "config-hash"),
        ("paper-v1", "zzz", "other"): (1, "scenario-set-hash+config-hash"),
        ("dev-v1", "dev", "config1"): (4, "scenario-set"),
    }
    assert "old" in excluded["paper-v1", "old", "config1"].reason
    assert "dev-v1" in excluded["dev-v1", "dev", "config1"].reason
    assert all(
        ranking.selects(r) == ((r.key.scenario_set_hash, r.config_hash) == ("new", "config1"))
        for r in rows
        if r.key.scenario_set == "paper-v1"
    )


def test_requested_hash_wins_over_recency():
    rows = rows_for("a", [1.0, 2.0], set_hash="old", finished_at="2024-01-01T00:00:00") + rows_for(
        "a", [5.0], set_hash="new", finished_at="2024-05-01T00:00:00"
    )
    ranking = rank(rows, "paper-v1", scenario_set_hash="old", n_bootstrap=B)
    assert ranking.scenario_set_hash == "old" and ranking.entries[0].return_mean == 1.5
    assert [(x.scenario_set_hash, x.rows) for x in ranking.excluded] == [("new", 1)]
    with pytest.raises(ValueError, match="scenario_set_hash"):
        rank(rows, "paper-v1", scenario_set_hash="missing")


def test_default_scenario_set_is_the_most_recent_one():
    rows = rows_for("a", [1.0], set_id="dev-v1", finished_at="2024-03-01T00:00:00") + rows_for(
        "a", [2.0], finished_at="2024-01-01T00:00:00+00:00"
    )
    assert rank(rows, n_bootstrap=B).scenario_set == "dev-v1"


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"n_bootstrap": 1}, "n_bootstrap"),
        ({"confidence": 0.0}, "confidence"),
        ({"scenario_set": "nope"}, "scenario_set"),
    ],
)
def test_rank_rejects_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        rank([make_row()], **kwargs)


def test_rank_rejects_no_rows():
    with pytest.raises(ValueError, match="rows"):
        rank([])


def test_to_dict_is_strict_json_with_stable_columns():
    rows = rows_for("a", [1.0, 2.0, 3.0]) + rows_for("b", [0.0]) + [make_row("c", 0, fault="memory")]
    data = json.loads(json.dumps(rank(rows, n_bootstrap=B).to_dict(), allow_nan=False))
    assert data["columns"] == list(COLUMNS)
    for entry in data["entries"]:
        assert set(COLUMNS) <= set(entry)
    assert data["entries"][1]["return_std"] is None  # one episode: no std
    assert data["improvement"]["solvers"] == ["a", "b", "c"]


def test_return_as_a_fraction_of_the_omniscient_bound():
    rows = (
        rows_for("a", [1.0, 2.0, 3.0]) + rows_for("b", [0.0, 0.0]) + [make_row("b", 2, fault="worker-lost")]
    )
    ranking = rank(rows, n_bootstrap=B, bounds=[2.0, 4.0, 6.0])
    assert ranking.omniscient_bound == 4.0
    assert ranking.entry("a").return_fraction_of_bound == pytest.approx(2.0 / 4.0)
    assert ranking.entry("b").return_fraction_of_bound == 0.0  # over its scenarios 0 and 1 (bound 3)
    assert math.isnan(rank(rows, n_bootstrap=B).entry("a").return_fraction_of_bound)
    assert ranking.to_dict()["omniscient_bound"] == 4.0
