"""CPFT-DPW: the UCB rule, the search-filter resampling, the dual ascent, the spec and the conformance kit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ccsbench_constrained.cpft import CPFTDPW, CPFTConfig, _low_variance, _Tree, action_policy_ucb
from ccsbench_constrained.plugin import SPECS
from ccsbench_constrained.problems import Gamble, variant_problem

from ccsbench_core.agent import Budget
from ccsbench_core.ccs import CCSConfig, Drill, SpillpointPOMDP
from ccsbench_core.testing import conformance_tests

CPFT_SPEC = SPECS[1]
SMALL = {"n_particles": 50, "samples_per_iteration": 50, "tree_queries": 30}
# a query generates at most one new belief node: one gen for the drawn state plus one per particle
# propagated (at most the agent's 50); a bootstrap update of the agent's belief costs 50 more
BOUNDS = {"gen_per_query": 51, "gen_allowance": 50}
TestConformance = conformance_tests("cpft-dpw", overrides=SMALL, **BOUNDS)
TestVariantConformance = conformance_tests(
    "cpft-dpw", problems=[variant_problem("cpomdp-icaps23")], overrides=SMALL, **BOUNDS
)


def test_ucb_rule_by_hand():
    tree = _Tree(1)
    b = tree.add_belief(["s"], None)
    for label in "abc":
        tree.add_action(b, label)
    tree.n[:] = [3, 1, 0]
    tree.q[:] = [1.0, 0.2, 0.0]
    tree.qc[:] = [(0.002,), (0.0,), (0.0,)]
    tree.total_n[b] = 4
    lam = [100.0]
    # c = 0: q − λ·qc = 0.8, 0.2, and 0 for the unvisited node (no +inf without exploration)
    assert action_policy_ucb(tree, b, lam, 0.0, 0.0) == [0]
    assert action_policy_ucb(tree, b, lam, 0.0, 0.7) == [0, 1]
    # c > 0: the unvisited node scores +inf once log N > 0
    assert action_policy_ucb(tree, b, lam, 1.0, 0.0) == [2]
    tree.n[2] = 2
    scores = [0.8 + math.sqrt(math.log(4) / 3), 0.2 + math.sqrt(math.log(4) / 1), math.sqrt(math.log(4) / 2)]
    assert action_policy_ucb(tree, b, lam, 1.0, 0.0) == [int(np.argmax(scores))]


def test_low_variance_resampling_by_hand():
    # weights 1, 3 over 4 pointers at (u + k)/4 · 4 with u = 0.5: 0.5, 1.5, 2.5, 3.5 -> a, b, b, b
    assert _low_variance(["a", "b"], [1.0, 3.0], 4, lambda: 0.5) == ["a", "b", "b", "b"]
    # all weights zero: equal weights
    assert _low_variance(["a", "b"], [0.0, 0.0], 2, lambda: 0.5) == ["a", "b"]


def test_dual_ascent_respects_the_budget():
    settings = {"n_iterations": 300, "enable_action_pw": False, "init_lambda": 0.0, "dual_step": 0.5}
    tight = CPFTDPW(Gamble(0.0), CPFTConfig(**settings)).search(
        ["start"], None, (0.0,), np.random.default_rng(0)
    )
    assert tight.action == "safe" and tight.lam[0] > 1.0
    loose = CPFTDPW(Gamble(1.0), CPFTConfig(**settings)).search(
        ["start"], None, (1.0,), np.random.default_rng(0)
    )
    assert loose.action == "risky" and loose.cost_memory == (1.0,)


def test_defaults_are_the_icaps_experiments():
    """sisl/CPOMDPExperiments experiments/run_spillpoint.jl, lines 16-25 and 91-104."""
    d = CPFT_SPEC.defaults()
    expected = {
        "tree_queries": 100, "depth": 10, "c": 30.0, "nu": 0.0, "k_state": 10.0, "alpha_state": 0.3,
        "search_particles": 10, "dual_step": 1e4, "init_lambda": 1000.0, "k_action": 10.0,
        "alpha_action": 0.5, "n_particles": 200, "budget_update": True,
    }  # fmt: skip
    assert {k: d[k] for k in expected} == expected


def test_agent_drills_first_on_a_variant():
    pomdp = SpillpointPOMDP(CCSConfig.preset("cpomdp-icaps23"))
    agent = CPFT_SPEC.build(pomdp, SMALL, Budget(), np.random.default_rng(1))
    assert isinstance(agent.act(), Drill)
    assert agent.info["search"]["tree_queries"] == 30 and agent.info["remaining_budget"] == [0.0]


def test_bad_configuration_names_the_parameter():
    with pytest.raises(ValueError, match="search_particles"):
        CPFTConfig(search_particles=0)
