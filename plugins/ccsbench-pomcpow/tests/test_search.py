"""Unit and validation tests of the POMCPOW search (on Tiger, where exact values are known).

Tests that read the tree's lists run the generic path (``GENERIC``); the others run ``search_core="auto"``,
which on Tiger is the compiled finite core (identical trees for the same seed, tests/test_finite_core.py).
"""

from __future__ import annotations

import json
import math
from functools import cache

import numpy as np
import pytest
from ccsbench_pomcpow import POMCPOW, AllSamplesTerminalError, POMCPOWConfig, max_depth_from_eps
from ccsbench_pomcpow.estimators import make_estimator, rollout_estimator

from ccsbench_core.models import Tiger
from ccsbench_core.models.tiger import (
    HEAR_LEFT,
    HEAR_RIGHT,
    LISTEN,
    OPEN_RIGHT,
    TIGER_LEFT,
    TIGER_RIGHT,
)

BOTH = [TIGER_LEFT, TIGER_RIGHT]
#: the generic path, whose tree is a POMCPOWTree of lists
GENERIC = "generic"


def search(config: POMCPOWConfig, particles=BOTH, weights=None, seed=0, pomdp=None):
    return POMCPOW(pomdp or Tiger(), config).search(particles, weights, np.random.default_rng(seed))


def tiger_policy_value(plan, tiger: Tiger, horizon: int) -> float:
    """Exact expected discounted return of a planner's policy on the H-step Tiger problem from b = 1/2.

    ``plan(p_left, steps)`` returns the action for belief P(tiger-left) = p_left with ``steps`` to go;
    the expectation over observations is taken exactly (the belief is a sufficient statistic and
    takes few distinct values, so the recursion is memoised on it).
    """

    @cache
    def value(p_left: float, steps: int) -> float:
        if steps == 0:
            return 0.0
        a = plan(p_left, steps)
        r = p_left * tiger.reward(TIGER_LEFT, a) + (1 - p_left) * tiger.reward(TIGER_RIGHT, a)
        if a != LISTEN:
            return r + tiger.discount * value(0.5, steps - 1)
        p_hl = tiger.p_correct * p_left + (1 - tiger.p_correct) * (1 - p_left)
        after_hl = round(tiger.update_belief(p_left, a, HEAR_LEFT), 12)
        after_hr = round(tiger.update_belief(p_left, a, HEAR_RIGHT), 12)
        future = p_hl * value(after_hl, steps - 1) + (1 - p_hl) * value(after_hr, steps - 1)
        return r + tiger.discount * future

    return value(0.5, horizon)


def pomcpow_plan(tiger: Tiger, queries: int, c: float, seed: int):
    """Plan with POMCPOW from the exact two-state belief, depth = steps to go."""

    def plan(p_left: float, steps: int):
        config = POMCPOWConfig(tree_queries=queries, c=c, max_depth=steps)
        rng = np.random.default_rng([seed, steps, round(p_left * 1e9)])
        planner = POMCPOW(tiger, config)
        if p_left in (0.0, 1.0):
            return planner.search([TIGER_LEFT if p_left else TIGER_RIGHT], None, rng).action
        return planner.search(BOTH, [p_left, 1 - p_left], rng).action

    return plan


# ------------------------------------------------------------------------------- validation


# c = 110 = R_max - R_min, POMCP's rule for the exploration constant: with a smaller c one unlucky
# early -100 can hide the right door for the whole search.


def test_policy_is_optimal_on_tiger_horizon_3():
    """With 1000 queries per decision POMCPOW's policy attains the exact optimum (2.3098)."""
    tiger = Tiger()
    optimum = max(tiger.optimal_value(0.5, 3).values())
    achieved = tiger_policy_value(pomcpow_plan(tiger, 1000, 110.0, seed=1), tiger, 3)
    assert achieved == pytest.approx(optimum, abs=1e-9)


def test_policy_is_near_optimal_on_tiger_horizon_5():
    """Within one listening cost (1.0) of the exact H = 5 optimum (2.763) with 2000 queries."""
    tiger = Tiger()
    optimum = max(tiger.optimal_value(0.5, 5).values())
    achieved = tiger_policy_value(pomcpow_plan(tiger, 2000, 110.0, seed=2), tiger, 5)
    assert optimum - 1.0 <= achieved <= optimum + 1e-9


def test_root_value_converges_on_tiger_horizon_2():
    """The root Q estimates approach the exact two-step Q-values."""
    tiger = Tiger()
    exact = tiger.optimal_value(0.5, 2)
    result = search(POMCPOWConfig(tree_queries=20_000, c=20.0, max_depth=2), seed=3)
    q = {row["action"]: row["q"] for row in result.stats["root"]}
    assert result.action == LISTEN
    assert q[repr(LISTEN)] == pytest.approx(exact[LISTEN], abs=0.15)


# ------------------------------------------------------------------------------- semantics


def test_max_depth_from_eps_matches_pomcpow_jl():
    assert max_depth_from_eps(0.9, 0.01) == 44
    assert max_depth_from_eps(0.95, 0.01) == 90
    assert max_depth_from_eps(1.0, 0.01) == 1000
    assert POMCPOW(Tiger(), POMCPOWConfig()).max_depth == 90
    assert POMCPOW(Tiger(), POMCPOWConfig(max_depth=7)).max_depth == 7


def test_repeated_observations_share_nodes_and_beliefs_are_weighted():
    result = search(POMCPOWConfig(tree_queries=3000, c=20.0, max_depth=3, search_core=GENERIC), seed=4)
    tree = result.tree
    (listen,) = [ha for ha in tree.tried[0] if tree.a_labels[ha] == LISTEN]
    # Tiger has two observations: at most two distinct children, however often each was drawn,
    # and every visit appended its child to the list (k_o · n^α is never exceeded here).
    assert tree.n_children[listen] == 2
    assert len(set(tree.generated[listen])) == 2
    assert len(tree.generated[listen]) == tree.n[listen]
    child = tree.lookup[listen][HEAR_LEFT]
    weights = np.diff([0.0, *tree.b_cumw[child]])
    left = np.array([s == TIGER_LEFT for s in tree.b_states[child]])
    assert weights[left].sum() / weights.sum() == pytest.approx(0.85, abs=0.03)


def test_observation_widening_limits_children():
    tree = search(
        POMCPOWConfig(
            tree_queries=500,
            k_observation=1.0,
            alpha_observation=0.0,
            check_repeat_obs=False,
            search_core=GENERIC,
        )
    ).tree
    # k · n^0 = 1: a second child is allowed (1 <= 1), a third never.
    assert max(tree.n_children) == 2


def test_action_widening_limits_children_and_full_expansion_adds_all():
    narrow = search(POMCPOWConfig(tree_queries=200, k_action=1.0, alpha_action=0.0, search_core=GENERIC)).tree
    assert len(narrow.tried[0]) == 2
    wide = search(POMCPOWConfig(tree_queries=200, enable_action_pw=False, search_core=GENERIC)).tree
    assert sorted(wide.a_labels[ha] for ha in wide.tried[0]) == sorted(Tiger().actions(TIGER_LEFT))


def test_running_mean_backup_and_root_counts():
    result = search(POMCPOWConfig(tree_queries=400, max_depth=1, search_core=GENERIC))
    tree = result.tree
    assert tree.total_n[0] == 400 == sum(tree.n[ha] for ha in tree.tried[0])
    # Depth 1: Q(a) is the mean immediate reward of a; the tiger's side is a fair coin.
    q = {tree.a_labels[ha]: tree.v[ha] for ha in tree.tried[0]}
    assert q[LISTEN] == -1.0
    assert -100.0 < q[OPEN_RIGHT] < 10.0


def test_weights_steer_the_root_samples():
    # Certain that the tiger is left: open the right door at once.
    result = search(POMCPOWConfig(tree_queries=300, c=50.0, max_depth=1), weights=[1.0, 0.0])
    assert result.action == OPEN_RIGHT
    q = {row["action"]: row["q"] for row in result.stats["root"]}
    assert q[repr(OPEN_RIGHT)] == 10.0


def test_same_seed_same_tree():
    a = search(POMCPOWConfig(tree_queries=500, search_core=GENERIC), seed=9)
    b = search(POMCPOWConfig(tree_queries=500, search_core=GENERIC), seed=9)
    c = search(POMCPOWConfig(tree_queries=500, search_core=GENERIC), seed=10)
    assert a.tree.v == b.tree.v and a.tree.a_labels == b.tree.a_labels
    assert a.tree.v != c.tree.v


def test_budget_tree_queries_and_cpu_seconds():
    result = search(POMCPOWConfig(tree_queries=123))
    assert result.stats["tree_queries"] == 123
    # A spent clock still yields one query and a decision.
    tiny = POMCPOW(Tiger(), POMCPOWConfig(tree_queries=None, cpu_seconds=1e-9))
    out = tiny.search(BOTH, None, np.random.default_rng(0))
    assert out.stats["tree_queries"] >= 1
    override = POMCPOW(Tiger(), POMCPOWConfig(tree_queries=10)).search(
        BOTH, None, np.random.default_rng(0), tree_queries=37
    )
    assert override.stats["tree_queries"] == 37


def test_stats_are_json_serialisable():
    stats = search(POMCPOWConfig(tree_queries=100)).stats
    json.dumps(stats)
    assert {"tree_queries", "belief_nodes", "action_nodes", "max_depth_reached", "root"} <= set(stats)
    assert stats["max_depth_reached"] >= 1


class _TigerWithTerminalLeft(Tiger):
    """Tiger in which tiger-left is terminal (to exercise the terminal-root rules)."""

    def is_terminal(self, state: str) -> bool:
        return state == TIGER_LEFT


def test_terminal_root_samples_are_skipped_and_all_terminal_raises():
    pomdp = _TigerWithTerminalLeft()
    result = search(POMCPOWConfig(tree_queries=200), pomdp=pomdp)
    assert 0 < result.stats["terminal_root_samples"] < 200
    assert result.tree.total_n[0] == 200 - result.stats["terminal_root_samples"]
    with pytest.raises(AllSamplesTerminalError, match="terminal"):
        search(POMCPOWConfig(tree_queries=50), particles=[TIGER_LEFT], pomdp=pomdp)


def test_leaf_estimators():
    tiger = Tiger()
    rng = np.random.default_rng(0)
    assert make_estimator("auto", tiger, rng) is None  # Tiger offers no capacity bound
    with pytest.raises(ValueError, match="capacity"):
        make_estimator("capacity", tiger, rng)
    with pytest.raises(ValueError, match="leaf_estimate"):
        make_estimator("magic", tiger, rng)
    rollout = rollout_estimator(tiger, rng, depth=1)
    assert rollout(TIGER_LEFT) in (-1.0, -100.0, 10.0)
    result = POMCPOW(tiger, POMCPOWConfig(tree_queries=200), rollout).search(BOTH, None, rng)
    assert result.stats["tree_queries"] == 200


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="tree_queries"):
        POMCPOWConfig(tree_queries=0)
    with pytest.raises(ValueError, match="at least one budget"):
        POMCPOWConfig(tree_queries=None)
    with pytest.raises(ValueError, match="alpha_action"):
        POMCPOWConfig(alpha_action=1.5)
    with pytest.raises(ValueError, match="eps"):
        POMCPOWConfig(eps=0.0)
    with pytest.raises(ValueError, match="max_depth"):
        POMCPOWConfig(max_depth=0)
    with pytest.raises(ValueError, match="particles"):
        search(POMCPOWConfig(), particles=[])
    with pytest.raises(ValueError, match="weights"):
        search(POMCPOWConfig(), weights=[0.5])
    with pytest.raises(ValueError, match="pomdp"):
        POMCPOW(object(), POMCPOWConfig())  # type: ignore[arg-type]


def test_unbounded_widening_is_pomcp_like():
    """k = inf: every query generates a fresh (s', o, r) and all actions are tried."""
    config = POMCPOWConfig(
        tree_queries=300, k_action=math.inf, k_observation=math.inf, max_depth=4, search_core=GENERIC
    )
    result = search(config)
    assert len(result.tree.tried[0]) == 3
    assert result.stats["tree_queries"] == 300
