"""Solver specs, the agent, and the conformance kit for pomcpow-basic and pomcpow-sir."""

from __future__ import annotations

import json

import numpy as np
import pytest
from ccsbench_pomcpow.plugin import SPECS

from ccsbench_core.agent import Budget
from ccsbench_core.ccs import Drill, SpillpointPOMDP
from ccsbench_core.models import Tiger
from ccsbench_core.plugins import discover, parse_solver
from ccsbench_core.simulate import simulate
from ccsbench_core.testing import conformance_tests

BASIC, SIR = SPECS
SMALL = {"n_particles": 50, "tree_queries": 50}

# A tree query calls gen once per level it descends, and it can descend at most one level below the
# nodes earlier queries created: with the kit's 20 queries, at most 20 gen calls per query. A
# bootstrap update adds at most one per particle (50).
BOUNDS = {"gen_per_query": 20, "gen_allowance": 50}
TestBasicConformance = conformance_tests("pomcpow-basic", overrides=SMALL, **BOUNDS)
TestSIRConformance = conformance_tests(
    "pomcpow-sir", overrides={**SMALL, "samples_per_iteration": 50}, **BOUNDS
)


def test_both_solvers_are_discovered():
    registry = discover()
    names = {entry.spec.name: entry.distribution for entry in registry.entries}
    assert names.get("pomcpow-basic") == "ccsbench-pomcpow"
    assert names.get("pomcpow-sir") == "ccsbench-pomcpow"


def test_defaults_are_the_papers():
    for spec in SPECS:
        d = spec.defaults()
        assert (d["tree_queries"], d["c"], d["k_observation"], d["alpha_observation"]) == (
            5000,
            20.0,
            10.0,
            0.3,
        )
        assert (d["k_action"], d["alpha_action"], d["leaf_scale"]) == (10.0, 0.5, 0.1)
    assert BASIC.defaults()["n_particles"] == 2000
    assert SIR.defaults()["n_particles"] == 200


def test_overrides_from_a_solver_string():
    name, overrides = parse_solver("pomcpow-sir[tree_queries=1000,c=5]")
    params = SIR.resolve(overrides)
    assert name == "pomcpow-sir" and params["tree_queries"] == 1000 and params["c"] == 5.0
    with pytest.raises(ValueError, match="alpha_observation"):
        SIR.resolve({"alpha_observation": 2})
    with pytest.raises(ValueError, match="unknown parameter"):
        BASIC.resolve({"depth": 3})


def test_agent_info_has_tree_statistics_and_belief_health():
    agent = BASIC.build(Tiger(), {"n_particles": 20, "tree_queries": 100}, Budget(), _rng(0))
    action = agent.act()
    agent.observe(action, "hear-left")
    agent.act()
    info = agent.info
    json.dumps(info)
    assert info["search"]["tree_queries"] == 100
    assert {"belief_nodes", "max_depth_reached", "root", "cpu_seconds"} <= set(info["search"])
    assert info["belief"]["filter"] == "bootstrap"
    assert info["belief_particles"] == 20


def test_budget_replaces_the_configured_queries():
    agent = BASIC.build(Tiger(), {"n_particles": 20}, Budget(tree_queries=30), _rng(1))
    agent.act()
    assert agent.info["search"]["tree_queries"] == 30


def test_ccs_agent_drills_first_and_uses_the_capacity_leaf():
    pomdp = SpillpointPOMDP()
    agent = SIR.build(pomdp, {"n_particles": 30, "tree_queries": 200}, Budget(), _rng(2))
    action = agent.act()
    assert isinstance(action, Drill)
    # The optimistic capacity estimate makes drilling worth something before any injection.
    assert max(row["q"] for row in agent.info["search"]["root"]) > 0.0


def test_sir_agent_plays_a_paper_realization_to_the_end():
    pomdp = SpillpointPOMDP()
    truth = pomdp.state_from_realization(0.15, 0.3, 0.3, 1.0)
    agent = SIR.build(
        pomdp,
        {"n_particles": 40, "samples_per_iteration": 40, "tree_queries": 100},
        Budget(),
        _rng(3),
    )
    episode = simulate(pomdp, agent, truth, _rng(4), max_steps=pomdp.config.max_steps)
    assert episode.actions and isinstance(episode.actions[0], Drill)
    assert episode.terminated or len(episode.actions) == pomdp.config.max_steps


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


def test_recording_the_tree_changes_no_decision_and_bounds_the_record():
    """record_tree=N keeps at most N nodes of each decision's tree in its info; the actions are those of
    record_tree=0, which records nothing."""
    import numpy as np

    from ccsbench_core.agent import Budget
    from ccsbench_core.ccs import SpillpointPOMDP
    from ccsbench_core.plugins import discover
    from ccsbench_core.simulate import simulate

    pomdp = SpillpointPOMDP()
    spec = discover().spec("pomcpow-sir")
    episodes = {}
    for record in (0, 50):
        agent = spec.build(pomdp, {"record_tree": record, "tree_queries": 150, "n_particles": 50}, Budget(),
                           np.random.default_rng(0))  # fmt: skip
        state = pomdp.state_from_realization(0.3, 0.5, 0.2, 1.0)
        episodes[record] = simulate(pomdp, agent, state, np.random.default_rng(1), max_steps=3)
    assert episodes[0].actions == episodes[50].actions
    assert all("tree" not in info for info in episodes[0].agent_info)
    trees = [info["tree"] for info in episodes[50].agent_info]
    assert all(1 < t["nodes"] <= 50 and t["children"] for t in trees)
