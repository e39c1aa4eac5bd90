"""CPOMCPOW: the MaxCUCB rule, the dual ascent, the budget update, the solver spec and the conformance kit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ccsbench_constrained.cpomcpow import (
    BUDGET_FLOOR,
    CPOMCPOW,
    CPOMCPOWConfig,
    CPOMCPOWTree,
    reward_span,
    select_best,
    updated_budget,
)
from ccsbench_constrained.plugin import SPECS
from ccsbench_constrained.problems import Gamble, variant_problem

from ccsbench_core.agent import Budget
from ccsbench_core.ccs import CCSConfig, Drill, SpillpointPOMDP
from ccsbench_core.models import Tiger
from ccsbench_core.plugins import discover
from ccsbench_core.testing import conformance_tests

CPOMCPOW_SPEC = SPECS[0]
SMALL = {"n_particles": 50, "samples_per_iteration": 50, "tree_queries": 50}
# a query descends at most max_depth = 10 levels (one gen each); a bootstrap update costs one per particle
TestConformance = conformance_tests("cpomcpow", overrides=SMALL, gen_per_query=10, gen_allowance=50)
# and on a constrained variant, whose steps carry costs
ICAPS_PROBLEM = variant_problem("cpomdp-icaps23")
TestVariantConformance = conformance_tests(
    "cpomcpow", problems=[ICAPS_PROBLEM], overrides=SMALL, gen_per_query=10, gen_allowance=50
)


def _search(pomdp, budget, **config):
    settings = {"tree_queries": 300, "enable_action_pw": False, "init_lambda": 0.0, "dual_step": 0.5} | config
    planner = CPOMCPOW(pomdp, CPOMCPOWConfig(**settings))
    return planner.search(["start"], None, budget, np.random.default_rng(0))


def test_dual_ascent_keeps_the_risky_action_out_when_the_budget_forbids_it():
    # λ grows while the greedy root action is risky (cv = 1 > 0) until 1 − λ < 0: then safe wins
    constrained = _search(Gamble(0.0), (0.0,))
    assert constrained.action == "safe" and constrained.lam[0] > 1.0
    assert constrained.cost_memory == (0.0,)
    # a budget of 1 admits the cost 1: λ falls to 0 and the return decides
    loose = _search(Gamble(1.0), (1.0,))
    assert loose.action == "risky" and loose.lam == (0.0,) and loose.cost_memory == (1.0,)
    # without a constraint it is POMCPOW with the MaxCUCB rule
    free = _search(Gamble(None), ())
    assert free.action == "risky" and free.lam == ()


def test_max_cucb_scores_by_hand():
    tree = CPOMCPOWTree(["a", "b", "c", "d"], n_costs=1)
    for label in "abcd":
        tree.add_action(0, label)
    tree.total_n[0] = 10
    tree.n[:] = [4, 5, 1, 0]
    tree.v[:] = [2.0, 1.0, 0.5, 0.0]
    tree.cv[:] = [(0.01,), (0.0,), (0.0,), (0.0,)]
    lam, c = [100.0], 2.0
    chosen, scores = select_best(tree, 0, lam, c, 0.0)
    by_hand = [
        2.0 + c * math.sqrt(math.log(10) / 4) - 1.0,
        1.0 + c * math.sqrt(math.log(10) / 5),
        0.5 + c * math.sqrt(math.log(10) / 1),
        math.inf,
    ]
    assert scores == pytest.approx(by_hand) and chosen == [3]
    # c = 0 and the unvisited node removed: a - λ·cv = 1.0 ties b = 1.0; ν = 0.6 adds c (0.5 below)
    tree.tried[0] = [0, 1, 2]
    chosen, _ = select_best(tree, 0, lam, 0.0, 0.0)
    assert chosen == [0, 1]
    chosen, _ = select_best(tree, 0, lam, 0.0, 0.6)
    assert chosen == [0, 1, 2]


def test_budget_update_by_hand():
    assert updated_budget((0.01,), (0.004,), 0.9) == pytest.approx(((0.01 - 0.004) / 0.9 + 2.220446e-16,))
    assert updated_budget((0.0,), (0.5,), 0.9) == (BUDGET_FLOOR,)
    assert BUDGET_FLOOR == 2.0**-52


def test_lambda_clip_is_the_references():
    """(r_max − r_min)/(1 − γ)/β0 with r_max = 100·0.07·0.1 = 0.7 and r_min = −0.7 (7 sensors)."""
    cobets = SpillpointPOMDP(CCSConfig.preset("cobets-icra24"))
    assert reward_span(cobets) == pytest.approx(1.4)
    assert CPOMCPOW(cobets, CPOMCPOWConfig()).lambda_max == pytest.approx((1.4 / 0.1 / 1e-6,))
    icaps = SpillpointPOMDP(CCSConfig.preset("cpomdp-icaps23"))
    assert CPOMCPOW(icaps, CPOMCPOWConfig()).lambda_max == (math.inf,)  # budget 0: Julia's 1.4 / 0 = Inf
    assert reward_span(Tiger()) is None


def test_defaults_are_the_icaps_experiments():
    """sisl/CPOMDPExperiments experiments/run_spillpoint.jl, lines 11-40."""
    d = CPOMCPOW_SPEC.defaults()
    expected = {
        "tree_queries": 1000, "k_observation": 10.0, "alpha_observation": 0.3, "max_depth": 10,
        "c": 30.0, "nu": 0.0, "dual_step": 1e4, "init_lambda": 1000.0, "check_repeat_obs": False,
        "enable_action_pw": True, "k_action": 10.0, "alpha_action": 0.5, "final_nu": 0.1,
        "n_particles": 200, "samples_per_iteration": 100, "max_cpu_seconds": 20.0, "budget_update": True,
        "leaf_scale": 0.1,
    }  # fmt: skip
    assert {k: d[k] for k in expected} == expected


def test_agent_updates_its_budget_from_the_expected_cost():
    pomdp = SpillpointPOMDP(CCSConfig.preset("cobets-icra24"))
    agent = CPOMCPOW_SPEC.build(pomdp, {**SMALL, "tree_queries": 100}, Budget(), np.random.default_rng(3))
    first = agent.act()
    assert isinstance(first, Drill) and agent.info["remaining_budget"] == [1e-6]
    memory = agent.info["search"]["cost_memory"]
    state = pomdp.state_from_realization(0.11, 0.24, 0.063, 1.0)
    observation = pomdp.gen(state, first, np.random.default_rng(4)).observation
    agent.observe(first, observation)
    agent.act()
    assert agent.info["remaining_budget"] == [max(0.0, (1e-6 - memory[0]) / 0.9) + 2.0**-52]


def test_agent_without_budget_update_keeps_the_budget():
    pomdp = SpillpointPOMDP(CCSConfig.preset("cpomdp-icaps23"))
    agent = CPOMCPOW_SPEC.build(pomdp, {**SMALL, "budget_update": False}, Budget(), np.random.default_rng(5))
    action = agent.act()
    state = pomdp.state_from_realization(0.11, 0.24, 0.063, 1.0)
    agent.observe(action, pomdp.gen(state, action, np.random.default_rng(6)).observation)
    agent.act()
    assert agent.info["remaining_budget"] == [0.0]


def test_the_solver_is_discovered():
    names = {entry.spec.name: entry.distribution for entry in discover().entries}
    assert names.get("cpomcpow") == names.get("cpft-dpw") == "ccsbench-constrained"


def test_bad_configuration_names_the_parameter():
    with pytest.raises(ValueError, match="dual_step"):
        CPOMCPOWConfig(dual_step=-1.0)
    with pytest.raises(ValueError, match="budget"):
        CPOMCPOW(Gamble(0.0), CPOMCPOWConfig()).search(["start"], None, (), np.random.default_rng(0))


def _max_cucb_by_definition(n, v, cv, tried, total_n, lam, c, nu):
    """MaxCUCB written from the definition, one node at a time (the oracle of the vectorised path)."""
    ltn = math.log(total_n) if total_n > 0 else 0.0
    scores = []
    for node in tried:
        if math.isinf(v[node]):
            scores.append(v[node])
        elif n[node] == 0:
            scores.append(math.inf)
        else:
            penalty = 0.0
            for lk, ck in zip(lam, cv[node], strict=True):
                penalty += lk * ck
            scores.append(v[node] + c * math.sqrt(ltn / n[node]) - penalty)
    best = max(scores)
    chosen = [node for node, s in zip(tried, scores, strict=True) if s == best]
    if nu > 2.0**-23:
        chosen += [node for node, s in zip(tried, scores, strict=True) if 0 < best - s < nu]
    return chosen


@pytest.mark.parametrize("n_costs", [0, 1, 2])
def test_max_cucb_on_many_children_chooses_as_the_definition(n_costs):
    """Nodes with many children (numpy scoring) choose the same nodes, in the same order, as the
    definition; values and costs on a coarse grid make exact ties, some nodes are unvisited or ±inf."""
    rng = np.random.default_rng(11 + n_costs)
    for trial in range(300):
        size = int(rng.integers(1, 120))
        tree = CPOMCPOWTree(["a"], n_costs=n_costs)
        for _ in range(size):
            tree.add_action(0, "a")
        tree.n[:] = rng.integers(0, 4, size).tolist() if trial % 3 else rng.integers(1, 50, size).tolist()
        tree.total_n[0] = int(sum(tree.n)) if trial % 5 else 0
        v = (rng.integers(-3, 4, size) * 0.5).astype(float)
        v[rng.random(size) < 0.03] = math.inf
        v[rng.random(size) < 0.03] = -math.inf
        tree.v[:] = v.tolist()
        for ha in range(size):
            tree.set_cost(ha, tuple((rng.integers(0, 3, n_costs) * 0.25).tolist()))
        lam = (rng.integers(0, 3, n_costs) * 2.0).tolist()
        c = float(rng.choice([0.0, 1.0, 30.0]))
        nu = float(rng.choice([0.0, 0.1, 0.6]))
        chosen, scores = select_best(tree, 0, lam, c, nu)
        expected = _max_cucb_by_definition(
            tree.n, tree.v, tree.cv, tree.tried[0], tree.total_n[0], lam, c, nu
        )
        assert chosen == expected
        assert len(scores) == size


def test_tree_cost_columns_follow_the_cost_tuples():
    tree = CPOMCPOWTree(["a", "b"], n_costs=2)
    tree.add_action(0, "a")
    tree.add_action(0, "b")
    tree.set_cost(1, (0.5, 2.0))
    assert tree.cv == [(0.0, 0.0), (0.5, 2.0)]
    assert tree.cv_columns == [[0.0, 0.5], [0.0, 2.0]]
