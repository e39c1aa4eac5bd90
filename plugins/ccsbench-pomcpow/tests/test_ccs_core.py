"""The compiled CCS search core against its oracle, the generic pure-Python POMCPOW.

Equivalence, as defined in ``ccsbench_core._compiled.ccs``: for the same seed both paths consume the same
random stream, so they must build the same tree (every visit count, Q value, child list and particle
weight, compared exactly), make the same decision and leave the generator in the same state.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ccsbench_pomcpow import POMCPOW, POMCPOWConfig
from ccsbench_pomcpow.estimators import rollout_estimator

from ccsbench_core._compiled import ccs as compiled
from ccsbench_core.beliefs import BootstrapFilter, SIRFilter
from ccsbench_core.ccs import CCSConfig, Drill, Inject, Observe, SpillpointPOMDP
from ccsbench_core.models import LightDark1D
from ccsbench_core.planning import capacity_estimator

PAPER = {"c": 20.0, "k_observation": 10.0, "alpha_observation": 0.3, "k_action": 10.0}


@pytest.fixture(scope="module")
def pomdp():
    return SpillpointPOMDP()


@pytest.fixture(scope="module")
def beliefs(pomdp):
    """Root beliefs: the SIR prior (undrilled), its posterior after Drill(0.5), and after some injection
    (particles with CO2 in place, some of them leaking); a weighted bootstrap belief after Drill(0.3)
    whose resampled particles share fill curves."""
    rng = np.random.default_rng(0)
    truth = pomdp.state_from_realization(0.15, 0.3, 0.25, 1.0)
    sir = SIRFilter(pomdp, n_particles=60)
    prior = sir.initial_belief(rng)
    step = pomdp.gen(truth, Drill(0.5), rng)
    drilled = sir.update(prior, Drill(0.5), step.observation, rng)
    injected = [p for p in drilled.particles]
    for _ in range(4):
        injected = [pomdp.gen(s, Inject(0.07), rng)[0] for s in injected]
    bootstrap = BootstrapFilter(pomdp, 300)
    booted = bootstrap.update(
        bootstrap.initial_belief(rng), Drill(0.3), pomdp.gen(truth, Drill(0.3), rng)[1], rng
    )
    return {"prior": (prior.particles, None), "drilled": (drilled.particles, drilled.weights),
            "injected": (injected, None), "bootstrap": (booted.particles, booted.weights)}  # fmt: skip


def _search(pomdp, core, particles, weights, seed, queries, estimate="capacity", **overrides):
    config = POMCPOWConfig(tree_queries=queries, search_core=core, **(PAPER | overrides))
    leaf = capacity_estimator(pomdp, 0.1) if estimate == "capacity" else None
    rng = np.random.default_rng(seed)
    result = POMCPOW(pomdp, config, leaf).search(particles, weights, rng)
    return result, rng.random()


def _generic_lists(tree):
    return {
        "total_n": tree.total_n,
        "tried": tree.tried,
        "n": tree.n,
        "v": tree.v,
        "a_labels": tree.a_labels,
        "generated": tree.generated,
        "b_rewards": tree.b_rewards,
        "b_cumw": tree.b_cumw,
    }


CASES = [
    ("drilled", {}),
    ("prior", {}),
    ("injected", {}),
    ("bootstrap", {}),
    ("drilled", {"enable_action_pw": False}),
    ("drilled", {"check_repeat_obs": False, "estimate": None}),
    ("injected", {"k_observation": 2.0, "alpha_observation": 0.1, "max_depth": 6}),
]


@pytest.mark.parametrize(("belief", "options"), CASES)
@pytest.mark.parametrize("seed", [1, 2])
def test_the_compiled_tree_is_the_generic_tree(pomdp, beliefs, belief, options, seed):
    particles, weights = beliefs[belief]
    generic, generic_next = _search(pomdp, "generic", particles, weights, seed, 400, **options)
    fast, fast_next = _search(pomdp, "compiled", particles, weights, seed, 400, **options)
    assert generic.stats["search_core"] == "generic" and fast.stats["search_core"] == "compiled"
    assert fast.tree.as_lists() == _generic_lists(generic.tree)
    assert fast.action == generic.action
    for key in ("tree_queries", "terminal_root_samples", "belief_nodes", "action_nodes", "max_depth_reached"):
        assert fast.stats[key] == generic.stats[key]
    assert fast.stats["root"] == generic.stats["root"]
    assert fast_next == generic_next  # the generator advanced by the same draws


def test_the_trees_agree_at_the_papers_budget(pomdp, beliefs):
    particles, weights = beliefs["drilled"]
    generic, _ = _search(pomdp, "generic", particles, weights, 7, 5000)
    fast, _ = _search(pomdp, "compiled", particles, weights, 7, 5000)
    assert fast.stats["root"] == generic.stats["root"] and fast.action == generic.action
    assert fast.tree.n_belief_nodes == generic.tree.n_belief_nodes > 1000


def test_weighted_root_beliefs_draw_by_weight(pomdp, beliefs):
    particles, _ = beliefs["drilled"]
    weights = np.random.default_rng(3).uniform(0.0, 1.0, len(particles))
    weights[::4] = 0.0  # particles that must never be drawn
    generic, _ = _search(pomdp, "generic", particles, weights, 4, 300)
    fast, _ = _search(pomdp, "compiled", particles, weights, 4, 300)
    assert fast.tree.as_lists() == _generic_lists(generic.tree)


@pytest.mark.parametrize("packing", ["kernel", "fill-curves"])
def test_packed_curves_are_the_fill_curves(pomdp, beliefs, packing):
    """Every packed array equals the one of the POMDP's own FillCurve of the same surface and injector,
    whether packed by the kernels (no tables) or from FillCurve objects (tables included)."""
    particles, _ = beliefs["prior"]
    H = np.array([pomdp.surface(s.params) for s in particles[:5]])
    rows = np.repeat(np.arange(5), 3)
    x_inj = np.tile([0.1, 0.5, 0.9], 5)
    tabulated = packing == "fill-curves"
    if packing == "fill-curves":
        own = [pomdp.fill_curve(particles[int(r)].params, float(x)) for r, x in zip(rows, x_inj, strict=True)]
        curves = compiled.PackedCurves.from_fill_curves(own)
    else:
        curves = compiled.PackedCurves(pomdp.x, H, rows, x_inj)
    assert curves.seg_ints.flags.c_contiguous and curves.seg_floats.flags.c_contiguous
    for c in range(rows.shape[0]):
        fc = pomdp.fill_curve(particles[int(rows[c])].params, float(x_inj[c]))
        s0, s1 = curves.seg_lo[c], curves.seg_lo[c + 1]
        for packed, own in zip(curves.seg_ints, (fc.seg_a, fc.seg_b, fc.head), strict=True):
            np.testing.assert_array_equal(packed[s0:s1], own)
        for packed, own in zip(curves.seg_floats, (fc.end, fc.area0, fc.cum0, fc.cum1, fc.top), strict=True):
            np.testing.assert_array_equal(packed[s0:s1], own)
        l0, l1 = curves.lake_lo[c], curves.lake_lo[c + 1]
        for packed, own in zip(curves.lake_ints, (fc.lake_a, fc.lake_b, fc.lake_parent), strict=True):
            np.testing.assert_array_equal(packed[l0:l1], own)
        np.testing.assert_array_equal(curves.lake_level[l0:l1], fc.lake_level)
        if tabulated:
            t0, t1 = curves.tab_lo[c], curves.tab_lo[c + 1]
            for f in range(4):
                np.testing.assert_array_equal(curves.tables[f, t0:t1], fc._tables[1 + f])
            np.testing.assert_array_equal(curves.offsets[s0 + c : s1 + c + 1], fc._tables[0])
        assert curves.pore[c] == fc.pore_capacity
        assert {-1: "left", 1: "right"}[int(curves.side[c])] == fc.exit_side


def test_auto_picks_the_compiled_core_only_where_it_applies(pomdp, beliefs):
    particles, weights = beliefs["drilled"]
    rng = np.random.default_rng(0)
    auto = POMCPOW(pomdp, POMCPOWConfig(tree_queries=50), capacity_estimator(pomdp))
    assert auto.search(particles, weights, rng).stats["search_core"] == "compiled"
    forced = POMCPOW(pomdp, POMCPOWConfig(tree_queries=50, search_core="generic"), capacity_estimator(pomdp))
    assert forced.search(particles, weights, rng).stats["search_core"] == "generic"
    rollout = POMCPOW(pomdp, POMCPOWConfig(tree_queries=50), rollout_estimator(pomdp, rng, 3))
    assert rollout.search(particles, weights, rng).stats["search_core"] == "generic"
    lightdark = LightDark1D()
    other_model = POMCPOW(lightdark, POMCPOWConfig(tree_queries=50))
    start = [lightdark.initial_state(rng) for _ in range(5)]
    assert other_model.search(start, None, rng).stats["search_core"] == "generic"
    assert "not the CCS POMDP" in other_model.unsupported_reason
    # another POMDP's capacity estimator is not this one's leaf value
    other = SpillpointPOMDP(CCSConfig(lambda_trapped=50.0))
    borrowed = POMCPOW(pomdp, POMCPOWConfig(tree_queries=50), capacity_estimator(other))
    assert borrowed.search(particles, weights, rng).stats["search_core"] == "generic"


def test_forcing_the_compiled_core_where_it_does_not_apply_is_an_error():
    with pytest.raises(ValueError, match="search_core"):
        POMCPOW(LightDark1D(), POMCPOWConfig(tree_queries=10, search_core="compiled"))
    with pytest.raises(ValueError, match="search_core"):
        POMCPOWConfig(search_core="fast")


def test_a_model_extended_beyond_the_compiled_one_falls_back(pomdp):
    class Extended(SpillpointPOMDP):
        pass

    assert compiled.unsupported_config_reason(pomdp) is None
    assert "not the CCS POMDP" in compiled.unsupported_config_reason(Extended())


def test_a_cpu_budget_stops_the_compiled_search(pomdp, beliefs):
    particles, weights = beliefs["drilled"]
    config = POMCPOWConfig(tree_queries=None, cpu_seconds=0.05, **PAPER)
    result = POMCPOW(pomdp, config, capacity_estimator(pomdp)).search(
        particles, weights, np.random.default_rng(0)
    )
    stats = result.stats
    assert stats["search_core"] == "compiled" and stats["tree_queries"] > compiled.CLOCK_CHECK_QUERIES
    assert 0.05 <= stats["cpu_seconds"] < 0.5
    assert sum(r["n"] for r in stats["root"]) == stats["tree_queries"] - stats["terminal_root_samples"]


def test_arrays_grown_mid_search_hold_the_same_tree(pomdp, beliefs):
    """Arrays that start with room for 4 nodes double many times; the tree is still the generic one."""
    particles, weights = beliefs["drilled"]
    generic, generic_next = _search(pomdp, "generic", particles, weights, 5, 600)
    model = compiled.CCSModel(pomdp)
    depth = generic.stats["max_depth"]
    scalars = compiled.search_scalars(20.0, 10.0, 0.5, 10.0, 0.3, 10.0, True, True, depth)
    rng = np.random.default_rng(5)
    packed = compiled.PackedBelief(model, particles, weights)
    tree, done, _, _ = compiled.grow_tree(model, packed, scalars, rng, 600, None, 0.0, initial_nodes=4)
    assert done == 600 and tree.arrays[0].shape[0] >= 64 * 4
    assert tree.as_lists() == _generic_lists(generic.tree)
    assert rng.random() == generic_next


def test_sensor_noise_reaches_the_tree(pomdp, beliefs):
    """Observe children carry noisy readings: distinct observations, each with a finite positive weight."""
    particles, weights = beliefs["injected"]
    result, _ = _search(pomdp, "compiled", particles, weights, 0, 300, enable_action_pw=False)
    lists = result.tree.as_lists()
    observe = [ha for ha, a in enumerate(lists["a_labels"]) if type(a) is Observe and lists["n"][ha] > 5]
    assert observe
    for ha in observe:
        children = set(lists["generated"][ha])
        assert len(children) > 1
        assert all(math.isfinite(w[0]) and w[0] >= 0 for w in (lists["b_cumw"][h] for h in children))


def test_a_belief_of_stopped_states_has_nothing_to_plan(pomdp, beliefs):
    from ccsbench_pomcpow import AllSamplesTerminalError

    from ccsbench_core.ccs import Stop

    particles, _ = beliefs["drilled"]
    stopped = [pomdp.gen(s, Stop(), np.random.default_rng(0))[0] for s in particles[:5]]
    planner = POMCPOW(
        pomdp, POMCPOWConfig(tree_queries=20, search_core="compiled"), capacity_estimator(pomdp)
    )
    with pytest.raises(AllSamplesTerminalError):
        planner.search(stopped, None, np.random.default_rng(0))


def test_the_recorded_tree_of_the_compiled_core_is_the_generic_ones(pomdp, beliefs):
    """bounded_tree of the compiled tree's lazy structure equals that of the generic tree of the same
    search (same decisions, same random numbers)."""
    from ccsbench_core.planning import bounded_tree

    particles, weights = beliefs["drilled"]
    generic, _ = _search(pomdp, "generic", particles, weights, 3, 400)
    fast, _ = _search(pomdp, "compiled", particles, weights, 3, 400)
    for nodes in (5, 60, 2000):
        expected = bounded_tree(**generic.tree.structure(), max_nodes=nodes)
        assert bounded_tree(**fast.tree.structure(lazy=True), max_nodes=nodes) == expected
        assert bounded_tree(**fast.tree.structure(), max_nodes=nodes) == expected
