"""record_tree: the constrained planners keep a bounded copy of each decision's tree, with the cost
estimates of its action nodes, the root policy and the multipliers, and decide as without it."""

from __future__ import annotations

import json

import numpy as np
import pytest
from ccsbench_constrained.agent import recorded_tree
from ccsbench_constrained.cpomcpow import CPOMCPOW, CPOMCPOWConfig
from ccsbench_constrained.plugin import SPECS
from ccsbench_constrained.problems import Gamble

from ccsbench_core.agent import Budget
from ccsbench_core.ccs import CCSConfig, SpillpointPOMDP
from ccsbench_core.planning import TREE_INFO
from ccsbench_core.simulate import simulate

SMALL = {"tree_queries": 60, "n_particles": 20, "samples_per_iteration": 20}
# COBeTS searches with its bootstrap search filter here (its default SIR filter is slow for a unit test)
OWN = {"cobets": {"search_filter": "bootstrap", "search_particles": 10, "depth": 4}}


def _action_nodes(node):
    for child in node["children"]:
        if child["kind"] == "action":
            yield child
        yield from _action_nodes(child)


@pytest.mark.parametrize("spec", SPECS, ids=[spec.name for spec in SPECS])
def test_recording_the_tree_changes_no_decision_and_keeps_the_cost_estimates(spec):
    """On the ICAPS 2023 variant: the actions of record_tree=200 are those of record_tree=0 (which records
    nothing); each tree holds at most 200 nodes, one cost estimate per cost at every action node, the
    search's final λ at the root, at the root's action nodes the search's statistics, the probabilities
    of the policy the decision was drawn from and the belief nodes below them."""
    pomdp = SpillpointPOMDP(CCSConfig.preset("cpomdp-icaps23"))
    truth = pomdp.state_from_realization(0.3, 0.5, 0.2, 1.0)
    episodes = {}
    for record in (0, 200):
        overrides = SMALL | OWN.get(spec.name, {}) | {"record_tree": record}
        agent = spec.build(pomdp, overrides, Budget(), np.random.default_rng(0))
        episodes[record] = simulate(pomdp, agent, truth, np.random.default_rng(1), max_steps=4)
    assert episodes[0].actions == episodes[200].actions
    assert all(TREE_INFO not in info for info in episodes[0].agent_info)
    # COBeTS searches only when it starts an option; the steps of a running option record nothing
    searched = [info for info in episodes[200].agent_info if "search" in info]
    assert searched and all(
        TREE_INFO not in info for info in episodes[200].agent_info if "search" not in info
    )
    for info in searched:
        tree, search = info[TREE_INFO], info["search"]
        assert tree["kind"] == "belief" and 1 < tree["nodes"] <= 200 and tree["lambda"] == search["lambda"]
        assert all(len(a["qc"]) == 1 for a in _action_nodes(tree))
        visited = [(r["action"], r["n"], r["q"], r["qc"]) for r in search["root"] if r["n"]]
        shown = [(a["label"], a["n"], a["q"], a["qc"]) for a in tree["children"]]
        assert shown == sorted(visited, key=lambda r: -r[1])
        drawn = sorted((a["label"], a["p"]) for a in tree["children"] if a["p"] > 0)
        assert drawn == sorted((label, 1 / len(search["policy"])) for label in search["policy"])
        assert all("p" not in a for root in tree["children"] for a in _action_nodes(root))
        if tree["nodes"] < 200:  # room for the level below: each visited root action made a belief node
            assert all(a["children"] and a["children"][0]["kind"] == "belief" for a in tree["children"])
        json.dumps(tree, allow_nan=False)


def test_the_policy_probabilities_follow_the_decision():
    """A budget that forbids the risky action: the policy is the safe node alone (π = 1), the risky one
    has π = 0 and its cost estimate 1; the root holds λ."""
    planner = CPOMCPOW(Gamble(0.0), CPOMCPOWConfig(tree_queries=300, enable_action_pw=False, dual_step=0.5))
    result = planner.search(["start"], None, (0.0,), np.random.default_rng(0))
    tree = recorded_tree(result, 50)
    by_label = {a["label"]: a for a in tree["children"]}
    assert (by_label["'safe'"]["p"], by_label["'risky'"]["p"]) == (1.0, 0.0)
    assert by_label["'risky'"]["qc"] == [1.0] and by_label["'safe'"]["qc"] == [0.0]
    assert tree["lambda"] == list(result.lam) and result.lam[0] > 1.0
