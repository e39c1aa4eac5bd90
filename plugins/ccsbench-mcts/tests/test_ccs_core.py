"""The compiled UCT core on the CCS POMDP against its oracle, the generic pure-Python UCT.

Equivalence, as defined in ``ccsbench_core._compiled.ccs_uct``: for the same seed both paths consume the
same random stream, so they must build the same tree (every state node's key and visit count, every
action node's visits, Q value and action, in creation order, compared exactly), make the same decision
and leave the generator in the same state.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from ccsbench_mcts import UCT, UCTConfig
from ccsbench_mcts.plugin import SPEC

from ccsbench_core import spillpoint
from ccsbench_core._compiled import ccs_uct as compiled_uct
from ccsbench_core.agent import Budget
from ccsbench_core.ccs import CCSConfig, CCSState, Drill, Inject, Observe, SpillpointPOMDP, Stop
from ccsbench_core.models import Tiger
from ccsbench_core.planning import MAX_TREE_NODES, bounded_tree, capacity_estimator
from ccsbench_core.simulate import simulate

PAPER = {"iterations": 5000, "depth": 20, "c": 20.0}


@pytest.fixture(scope="module")
def pomdp():
    return SpillpointPOMDP()


@pytest.fixture(scope="module")
def states(pomdp):
    """Guesses: undrilled; drilled at 0.5; after injecting most of the capacity (an Inject then leaks);
    leaking already (CO2 exited); drilled at 0.3 on a shallow surface."""
    rng = np.random.default_rng(0)
    undrilled = pomdp.state_from_realization(0.15, 0.3, 0.25, 1.0)
    drilled = pomdp.gen(undrilled, Drill(0.5), rng)[0]
    full = drilled
    while pomdp.remaining_capacity(full) > 0.1:
        full = pomdp.gen(full, Inject(0.07), rng)[0]
    leaking = full
    while leaking.exited <= 0.0:
        leaking = pomdp.gen(leaking, Inject(0.07), rng)[0]
    shallow = pomdp.gen(pomdp.state_from_realization(0.05, 0.6, 0.1, 0.8), Drill(0.3), rng)[0]
    return {"undrilled": undrilled, "drilled": drilled, "full": full, "leaking": leaking, "shallow": shallow}


def _search(pomdp, core, state, seed, leaf="capacity", keep_successors=False, **overrides):
    config = UCTConfig(search_core=core, **(PAPER | {"iterations": 400} | overrides))
    estimate = capacity_estimator(pomdp, 0.1) if leaf == "capacity" else None
    rng = np.random.default_rng(seed)
    result = UCT(pomdp, config, estimate).search(state, rng, keep_successors=keep_successors)
    return result, rng.random()


def _generic_lists(pomdp, tree):
    """The generic tree in the compiled tree's layout; state keys from the generic state map."""
    keys = [None] * len(tree.total_n)
    for key, sid in tree.state_map.items():
        keys[sid] = key
    states = []
    for key in keys:
        state, steps = key if type(key) is tuple and type(key[0]) is CCSState else (key, -1)
        j = -1 if state.x_inj is None else pomdp.config.drill_locations.index(state.x_inj)
        states.append((j, state.injected, state.trapped, state.exited, state.stopped, steps))
    return {
        "total_n": tree.total_n,
        "children": tree.children,
        "n": tree.n,
        "q": tree.q,
        "a_labels": tree.a_labels,
        "states": states,
    }


CASES = [
    ("drilled", {}),
    ("undrilled", {}),
    ("full", {}),
    ("leaking", {}),
    ("shallow", {}),
    ("drilled", {"share_across_depths": False}),
    ("undrilled", {"share_across_depths": False, "depth": 6}),
    ("full", {"leaf": None}),
    ("drilled", {"c": 0.0, "depth": 3}),
    ("leaking", {"c": 1.0, "share_across_depths": False, "leaf": None}),
]


@pytest.mark.parametrize(("state", "options"), CASES)
@pytest.mark.parametrize("seed", [1, 2])
def test_the_compiled_tree_is_the_generic_tree(pomdp, states, state, options, seed):
    generic, generic_next = _search(pomdp, "generic", states[state], seed, **options)
    fast, fast_next = _search(pomdp, "compiled", states[state], seed, **options)
    assert generic.stats["search_core"] == "generic" and fast.stats["search_core"] == "compiled"
    assert fast.tree.as_lists() == _generic_lists(pomdp, generic.tree)
    assert fast.action == generic.action
    for key in ("iterations", "state_nodes", "action_nodes", "max_depth_reached", "depth", "root"):
        assert fast.stats[key] == generic.stats[key]
    assert fast_next == generic_next  # the generator advanced by the same draws


@pytest.mark.parametrize(("state", "options"), CASES)
def test_the_compiled_trees_successors_are_the_generic_ones(pomdp, states, state, options):
    """The successor of every action node, which the compiled tree derives after the search, is the state
    node the generic search's steps reached (none for an unvisited node); the bounded trees agree at any
    size, and keeping the successors changes neither the generic tree nor the random stream."""
    generic, generic_next = _search(pomdp, "generic", states[state], 3, keep_successors=True, **options)
    fast, fast_next = _search(pomdp, "compiled", states[state], 3, **options)
    assert fast.tree.as_lists() == _generic_lists(pomdp, generic.tree) and fast_next == generic_next
    expected, got = generic.tree.structure(), fast.tree.structure()
    assert expected["kind"] == got["kind"] == "state"
    actions = range(len(generic.tree.n))
    assert [got["generated"][a] for a in actions] == [expected["generated"][a] for a in actions]
    assert [len(expected["generated"][a]) for a in actions] == [min(1, n) for n in generic.tree.n]
    for nodes in (5, 60, MAX_TREE_NODES):
        want = bounded_tree(**expected, max_nodes=nodes, max_depth=25)
        assert bounded_tree(**got, max_nodes=nodes, max_depth=25) == want


def test_the_trees_agree_at_the_papers_settings(pomdp, states):
    for state in ("drilled", "undrilled"):
        generic, generic_next = _search(pomdp, "generic", states[state], 7, **PAPER)
        fast, fast_next = _search(pomdp, "compiled", states[state], 7, **PAPER)
        assert fast.tree.as_lists() == _generic_lists(pomdp, generic.tree)
        assert fast.action == generic.action and fast_next == generic_next
        assert fast.stats["max_depth_reached"] == 20 and fast.stats["state_nodes"] > 100


def test_root_values_are_the_one_step_model(pomdp, states):
    """Depth 1, six simulations: Stop twice (N ≤ 1 scores Q, first on ties), then each other action once;
    Q(a) = r + γ·0.1·λ_trapped·(capacity − trapped'), the capacity from the one-shot physics."""
    state = states["drilled"]
    result, _ = _search(pomdp, "compiled", state, 0, iterations=6, depth=1)
    cfg = pomdp.config
    rho = state.params[3]
    capacity = spillpoint.capacity(pomdp.x, pomdp.surface(state.params), state.x_inj, rho)
    leaf = 0.1 * cfg.lambda_trapped
    expected = {repr(Stop()): (2, 0.0)}
    for rate in cfg.injection_rates:
        trapped = state.trapped + rate * cfg.dt  # far from the capacity: all of it is trapped
        assert trapped < capacity
        q = cfg.lambda_trapped * rate * cfg.dt + cfg.discount * leaf * (capacity - trapped)
        expected[repr(Inject(rate))] = (1, q)
    for locations in cfg.observation_configurations:
        q = cfg.lambda_obs * len(locations) + cfg.discount * leaf * (capacity - state.trapped)
        expected[repr(Observe(locations))] = (1, q)
    got = {row["action"]: (row["n"], row["q"]) for row in result.stats["root"]}
    assert got.keys() == expected.keys()
    for action, (n, q) in expected.items():
        assert got[action][0] == n and got[action][1] == pytest.approx(q, rel=1e-12, abs=1e-12)


def test_tables_grown_mid_search_hold_the_same_tree(pomdp, states):
    """Arrays and the hash table that start with room for 2 state nodes double many times."""
    generic, generic_next = _search(pomdp, "generic", states["undrilled"], 3, iterations=600)
    model = compiled_uct.compiled.CCSModel(pomdp)
    scalars = compiled_uct.uct_scalars(20.0, 0.1 * pomdp.config.lambda_trapped, 20, True)
    rng = np.random.default_rng(3)
    packed = compiled_uct.pack_state(model, states["undrilled"])
    tree, done, _ = compiled_uct.grow_tree(model, packed, scalars, rng, 600, None, 0.0, initial_nodes=2)
    assert done == 600 and tree.s_int.shape[0] >= 64 and tree.table.shape[0] >= 128
    assert tree.as_lists() == _generic_lists(pomdp, generic.tree)
    assert rng.random() == generic_next


def test_auto_picks_the_compiled_core_only_where_it_applies(pomdp, states):
    state = states["drilled"]
    rng = np.random.default_rng(0)
    auto = UCT(pomdp, UCTConfig(iterations=50), capacity_estimator(pomdp))
    assert auto.search(state, rng).stats["search_core"] == "compiled"
    assert UCT(pomdp, UCTConfig(iterations=50)).search(state, rng).stats["search_core"] == "compiled"
    forced = UCT(pomdp, UCTConfig(iterations=50, search_core="generic"), capacity_estimator(pomdp))
    assert forced.search(state, rng).stats["search_core"] == "generic"
    other_leaf = UCT(pomdp, UCTConfig(iterations=50), lambda s: 1.0)
    assert other_leaf.search(state, rng).stats["search_core"] == "generic"
    tiger = UCT(Tiger(), UCTConfig(iterations=50)).search("tiger-left", rng).stats
    assert tiger["search_core"] == "generic" and "not the CCS POMDP" in tiger["search_core_reason"]
    assert "search_core_reason" not in auto.search(state, rng).stats
    # another POMDP's capacity estimator is not this one's leaf value
    other = SpillpointPOMDP(CCSConfig(lambda_trapped=50.0))
    borrowed = UCT(pomdp, UCTConfig(iterations=50), capacity_estimator(other))
    assert borrowed.search(state, rng).stats["search_core"] == "generic"


def test_a_state_off_the_drill_locations_takes_the_generic_path(pomdp, states):
    params = states["drilled"].params
    odd = CCSState(params=params, x_inj=0.55, curve=pomdp.fill_curve(params, 0.55))
    rng = np.random.default_rng(0)
    result = UCT(pomdp, UCTConfig(iterations=50), capacity_estimator(pomdp)).search(odd, rng)
    assert result.stats["search_core"] == "generic"
    assert result.stats["search_core_reason"] == "the compiled model cannot represent this state"
    with pytest.raises(ValueError, match="search_core"):
        UCT(pomdp, UCTConfig(iterations=50, search_core="compiled")).search(odd, rng)


def test_forcing_the_compiled_core_where_it_does_not_apply_is_an_error():
    with pytest.raises(ValueError, match="search_core: 'compiled' does not apply here: not the CCS"):
        UCT(Tiger(), UCTConfig(iterations=10, search_core="compiled"))
    with pytest.raises(ValueError, match="leaf estimate"):
        UCT(SpillpointPOMDP(), UCTConfig(search_core="compiled"), lambda s: 0.0)
    with pytest.raises(ValueError, match="search_core"):
        UCTConfig(search_core="fast")


def test_a_cpu_budget_stops_the_compiled_search(pomdp, states):
    # nodes keyed by steps to go: no loop leads back to the root, so its visits are the simulations
    config = UCTConfig(iterations=None, cpu_seconds=0.05, depth=20, c=20.0, share_across_depths=False)
    result = UCT(pomdp, config, capacity_estimator(pomdp)).search(states["drilled"], np.random.default_rng(0))
    stats = result.stats
    assert stats["search_core"] == "compiled" and stats["iterations"] > 32
    assert 0.05 <= stats["cpu_seconds"] < 0.5
    assert sum(row["n"] for row in stats["root"]) == stats["iterations"]


@pytest.mark.parametrize(("realization", "seed"), [((0.11, 0.24, 0.063, 1.0), 4), ((0.2, 0.4, 0.2, 1.2), 3)])
def test_best_guess_episodes_are_the_same_on_either_core(realization, seed):
    """Whole episodes of best-guess-mdp (SIR update, guess, UCT each step, default search core): the same
    actions, rewards and root statistics of every decision as with the generic core."""
    runs = {}
    for core in ("generic", "auto"):
        pomdp = SpillpointPOMDP()
        agent = SPEC.build(pomdp, {"iterations": 300}, Budget(), np.random.default_rng(seed))
        if core == "generic":
            config = dataclasses.replace(agent.planner.config, search_core="generic")
            agent.planner = UCT(pomdp, config, agent.planner.estimate)
        truth = pomdp.state_from_realization(*realization)
        episode = simulate(pomdp, agent, truth, np.random.default_rng(seed + 100))
        searches = [info["search"] for info in episode.agent_info if info.get("phase") == "uct"]
        runs[core] = (episode.actions, episode.rewards, [s["root"] for s in searches])
        assert {s["search_core"] for s in searches} == {"compiled" if core == "auto" else "generic"}
    assert runs["generic"] == runs["auto"] and len(runs["auto"][0]) > 3
