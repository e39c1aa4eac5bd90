"""CPOMCP-DPW: the reference's visit counting and transition replay, the dual ascent, the spec and the
conformance kit."""

from __future__ import annotations

import numpy as np
import pytest
from ccsbench_constrained.cpomcp import CPOMCPDPW, CPOMCPDPWConfig
from ccsbench_constrained.plugin import SPECS
from ccsbench_constrained.problems import Gamble, variant_problem

from ccsbench_core.ccs import CCSConfig, SpillpointPOMDP
from ccsbench_core.testing import conformance_tests

CPOMCP_SPEC = next(spec for spec in SPECS if spec.name == "cpomcp-dpw")
SMALL = {"n_particles": 50, "samples_per_iteration": 50, "tree_queries": 30}
# a query descends at most max_depth = 10 levels with one gen each; a bootstrap update costs 50
TestConformance = conformance_tests("cpomcp-dpw", overrides=SMALL, gen_per_query=10, gen_allowance=50)
TestVariantConformance = conformance_tests(
    "cpomcp-dpw", problems=[variant_problem("cpomdp-icaps23")], overrides=SMALL, gen_per_query=10,
    gen_allowance=50,
)  # fmt: skip


def _search(pomdp, budget, **config):
    settings = {"tree_queries": 300, "enable_action_pw": False, "init_lambda": 0.0, "dual_step": 0.5} | config
    planner = CPOMCPDPW(pomdp, CPOMCPDPWConfig(**settings))
    return planner, planner.search(["start"], None, budget, np.random.default_rng(0))


def test_dual_ascent_keeps_the_risky_action_out_when_the_budget_forbids_it():
    _, constrained = _search(Gamble(0.0), (0.0,))
    assert constrained.action == "safe" and constrained.lam[0] > 1.0 and constrained.cost_memory == (0.0,)
    _, loose = _search(Gamble(1.0), (1.0,))
    assert loose.action == "risky" and loose.lam == (0.0,) and loose.cost_memory == (1.0,)


def test_root_visits_are_counted_twice_per_query_as_the_reference():
    # CPOMCP.jl's DPW simulate adds 1 to N(h) before the selection and again in the backup
    _, result = _search(Gamble(None), (), tree_queries=40)
    root = result.stats["root"]
    assert sum(node["n"] for node in root) == 40 and result.stats["root_visits"] == 80
    assert result.stats["observation_nodes"] == 1 + 40  # every draw of a one-step problem is a new node


def test_replays_use_r_of_the_current_state_where_the_pomdp_offers_it():
    """The CCS POMDP's reward(s, a, s') scores replayed transitions (the reference's R(s, a, s')); Gamble
    has no such method, so its replays take the stored edge's reward."""
    pomdp = SpillpointPOMDP(CCSConfig.preset("cpomdp-icaps23"))
    planner = CPOMCPDPW(pomdp, CPOMCPDPWConfig(tree_queries=5))
    assert planner.transition_reward == pomdp.reward
    assert CPOMCPDPW(Gamble(0.0), CPOMCPDPWConfig()).transition_reward is None  # reward() not R(s, a, s')


def test_defaults_are_the_icaps_experiments():
    """sisl/CPOMDPExperiments experiments/run_spillpoint.jl, the POMCP block, with CPOMCPDPWSolver's
    defaults for the action widening."""
    d = CPOMCP_SPEC.defaults()
    expected = {
        "tree_queries": 100, "max_depth": 10, "c": 30.0, "nu": 0.0, "k_observation": 10.0,
        "alpha_observation": 0.3, "k_action": 10.0, "alpha_action": 0.5, "enable_action_pw": True,
        "dual_step": 1e4, "init_lambda": 1000.0, "budget_update": True, "n_particles": 200,
    }  # fmt: skip
    assert {k: d[k] for k in expected} == expected


def test_bad_configuration_names_the_parameter():
    with pytest.raises(ValueError, match="max_depth"):
        CPOMCPDPWConfig(max_depth=0)
    with pytest.raises(ValueError, match="budget"):
        CPOMCPDPW(Gamble(0.0), CPOMCPDPWConfig()).search(["start"], None, (), np.random.default_rng(0))
