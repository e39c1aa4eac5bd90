"""UCT validation against exact MDP values, and its semantics (by-value nodes, MCTS.jl's UCB)."""

from __future__ import annotations

import json
from functools import cache

import numpy as np
import pytest
from ccsbench_mcts import UCT, UCTConfig

from ccsbench_core.models import Tiger
from ccsbench_core.models.tiger import LISTEN, OPEN_RIGHT, STATES, TIGER_LEFT
from ccsbench_core.pomdp import POMDP, Step


class SlipperyWalk(POMDP[int, str, int]):
    """A fully observed chain where greed is wrong: ``grab`` pays +1 and ends the episode, ``walk``
    costs 1 and moves one cell right w.p. 0.7 (else stays: a self-loop for the by-value tree); walking
    off the last cell pays +20 and ends. γ = 0.95. States 0..2 and the terminal state -1."""

    discount = 0.95
    LENGTH = 3

    def initial_state(self, rng: np.random.Generator) -> int:
        return 0

    def actions(self, state: int) -> tuple[str, ...]:
        return () if state < 0 else ("grab", "walk")

    def transitions(self, state: int, action: str) -> list[tuple[float, int, float]]:
        """[(probability, next state, reward)]."""
        if action == "grab":
            return [(1.0, -1, 1.0)]
        if state == self.LENGTH - 1:
            return [(0.7, -1, 20.0), (0.3, state, -1.0)]
        return [(0.7, state + 1, -1.0), (0.3, state, -1.0)]

    def gen(self, state: int, action: str, rng: np.random.Generator) -> Step[int, int]:
        u, total = rng.random(), 0.0
        for p, sp, r in self.transitions(state, action):
            total += p
            if u < total:
                return Step(sp, sp, r)
        return Step(sp, sp, r)

    def obs_weight(self, state: int, action: str, next_state: int, observation: int) -> float:
        return float(observation == next_state)

    def is_terminal(self, state: int) -> bool:
        return state < 0


def exact_q(pomdp, state, horizon: int) -> dict:
    """Finite-horizon Q_H(s, a) of an explicit MDP by value iteration (terminal states worth 0)."""

    @cache
    def value(s, steps):
        if steps == 0 or pomdp.is_terminal(s):
            return 0.0
        return max(q(s, a, steps) for a in pomdp.actions(s))

    def q(s, a, steps):
        return sum(p * (r + pomdp.discount * value(sp, steps - 1)) for p, sp, r in trans(s, a))

    def trans(s, a):
        return pomdp.transitions(s, a)

    return {a: q(state, a, horizon) for a in pomdp.actions(state)}


class TigerMDP(Tiger):
    """Tiger with its transition model spelled out, for the exact MDP recursion."""

    def transitions(self, state, action):
        r = self.reward(state, action)
        if action == LISTEN:
            return [(1.0, state, r)]
        return [(0.5, s, r) for s in STATES]


@pytest.mark.parametrize("share", [True, False], ids=["state-keys", "state-depth-keys"])
def test_uct_value_and_policy_on_the_slippery_walk(share):
    walk = SlipperyWalk()
    exact = exact_q(walk, 0, 20)
    assert exact["walk"] > exact["grab"] == 1.0  # greed loses
    config = UCTConfig(iterations=2000, depth=20, c=20.0, share_across_depths=share)
    result = UCT(walk, config).search(0, np.random.default_rng(0))
    q = {row["action"]: row["q"] for row in result.stats["root"]}
    assert result.action == "walk"
    # Running means include the exploration; within 10% of the exact value (13.875).
    assert q[repr("walk")] == pytest.approx(exact["walk"], rel=0.1)
    if share:  # one node per cell and the terminal state, however often the walk slips
        assert result.stats["state_nodes"] == walk.LENGTH + 1
    else:  # one per (cell, steps to go) reached
        assert walk.LENGTH + 1 < result.stats["state_nodes"] <= (walk.LENGTH + 1) * 21


@pytest.mark.parametrize("share", [True, False], ids=["state-keys", "state-depth-keys"])
def test_uct_policy_is_optimal_on_fully_observed_tiger(share):
    """The exact value of UCT's policy over 5 steps equals the optimum (c = R_max - R_min)."""
    tiger = TigerMDP()
    exact = exact_q(tiger, TIGER_LEFT, 5)
    assert max(exact, key=exact.get) == OPEN_RIGHT

    @cache
    def policy_value(s, steps):
        if steps == 0:
            return 0.0
        config = UCTConfig(iterations=500, depth=steps, c=110.0, share_across_depths=share)
        rng = np.random.default_rng([steps, STATES.index(s)])
        a = UCT(tiger, config).search(s, rng).action
        return sum(
            p * (r + tiger.discount * policy_value(sp, steps - 1)) for p, sp, r in tiger.transitions(s, a)
        )

    assert policy_value(TIGER_LEFT, 5) == pytest.approx(max(exact.values()), abs=1e-9)


def test_ucb_follows_mcts_jl_and_backup_is_a_running_mean():
    walk = SlipperyWalk()
    tree = UCT(walk, UCTConfig(iterations=3, depth=1, c=1.0)).search(0, np.random.default_rng(0)).tree
    # N = 0: scores are Q (all 0), the first action wins; N = 1: "grab" (Q = 1) beats the unvisited
    # "walk" (Q = 0, MCTS.jl scores it by Q while N <= 1); N = 2: the unvisited scores +inf.
    assert [tree.n[i] for i in tree.children[0]] == [2, 1]
    tiger = Tiger()
    full = UCT(tiger, UCTConfig(iterations=300, depth=1, c=100.0)).search(
        TIGER_LEFT, np.random.default_rng(0)
    )
    q = {row["action"]: row["q"] for row in full.stats["root"]}
    assert q == {repr(LISTEN): -1.0, repr("open-left"): -100.0, repr(OPEN_RIGHT): 10.0}
    assert full.action == OPEN_RIGHT
    assert sum(row["n"] for row in full.stats["root"]) == 300


def test_budget_determinism_and_stats():
    walk = SlipperyWalk()
    planner = UCT(walk, UCTConfig(iterations=200, depth=10, c=5.0))
    a = planner.search(0, np.random.default_rng(4))
    b = planner.search(0, np.random.default_rng(4))
    assert a.tree.q == b.tree.q and a.stats["iterations"] == 200
    assert planner.search(0, np.random.default_rng(4), iterations=17).stats["iterations"] == 17
    timed = UCT(walk, UCTConfig(iterations=None, cpu_seconds=1e-9)).search(0, np.random.default_rng(0))
    assert timed.stats["iterations"] >= 1
    json.dumps(a.stats)


def test_leaf_estimate_is_used_at_new_nodes_and_depth_zero():
    walk = SlipperyWalk()
    result = UCT(walk, UCTConfig(iterations=1, depth=1), estimate=lambda s: 100.0).search(
        0, np.random.default_rng(0)
    )
    ((action, q),) = [(row["action"], row["q"]) for row in result.stats["root"] if row["n"]]
    # First simulation: "grab" (first action) ends in the terminal state, worth 0, not 100.
    assert action == repr("grab") and q == 1.0
    walked = UCT(walk, UCTConfig(iterations=3, depth=1), estimate=lambda s: 100.0).search(
        0, np.random.default_rng(0)
    )
    q_walk = {row["action"]: row["q"] for row in walked.stats["root"]}[repr("walk")]
    assert q_walk == pytest.approx(-1.0 + 0.95 * 100.0)


def test_the_structure_lists_every_successor_the_search_reached():
    """With keep_successors each action node lists the state nodes its steps reached, once each, in the
    order first reached: both cells a walk can end in (it slips back onto its own node w.p. 0.3), the
    terminal state for a grab, none for a node never visited. Without it structure() is refused."""
    walk = SlipperyWalk()
    planner = UCT(walk, UCTConfig(iterations=300, depth=6, c=30.0))
    tree = planner.search(0, np.random.default_rng(8), keep_successors=True).tree
    structure = tree.structure()
    node_of = tree.state_map  # keyed by the state alone: cell -> node id
    root = {tree.a_labels[a]: a for a in tree.children[0]}
    assert sorted(structure["generated"][root["walk"]]) == sorted([node_of[0], node_of[1]])
    assert structure["generated"][root["grab"]] == [node_of[-1]]
    assert all(bool(structure["generated"][a]) == (n > 0) for a, n in enumerate(tree.n))
    assert structure["kind"] == "state" and structure["tried"] is tree.children and structure["v"] is tree.q
    with pytest.raises(ValueError, match="keep_successors: the search did not keep"):
        planner.search(0, np.random.default_rng(8)).tree.structure()


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="iterations"):
        UCTConfig(iterations=0)
    with pytest.raises(ValueError, match="depth"):
        UCTConfig(depth=0)
    with pytest.raises(ValueError, match="at least one budget"):
        UCTConfig(iterations=None)
    with pytest.raises(ValueError, match="c"):
        UCTConfig(c=-1.0)
    with pytest.raises(ValueError, match="terminal"):
        UCT(SlipperyWalk(), UCTConfig()).search(-1, np.random.default_rng(0))
    with pytest.raises(ValueError, match="pomdp"):
        UCT("tiger", UCTConfig())  # type: ignore[arg-type]
