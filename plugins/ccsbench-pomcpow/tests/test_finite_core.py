"""The compiled finite search core against its oracle, the generic pure-Python POMCPOW.

Equivalence, as defined in ``ccsbench_core._compiled.finite``: for the same seed both paths consume the
same random stream (the search's block uniforms, one ``random()`` per ``gen``, the rollout's own block
stream), so they must build the same tree (every visit count, Q value, child list, observation label,
particle state, reward and weight, compared exactly), make the same decision and leave the generator,
and a rollout estimator's stream, in the same state.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ccsbench_pomcpow import POMCPOW, POMCPOWConfig
from ccsbench_pomcpow.estimators import RolloutEstimator, rollout_estimator
from ccsbench_pomcpow.search import uniform_stream

from ccsbench_core._compiled import finite as compiled
from ccsbench_core.finite import POMDPTables, draw_table
from ccsbench_core.models import Tiger
from ccsbench_core.models.tiger import LISTEN, STATES, TIGER_LEFT, TIGER_RIGHT
from ccsbench_core.pomdp import POMDP, Step

POMCP_LIKE = {"enable_action_pw": False, "k_observation": math.inf}


class Corridor(POMDP[int, str, str]):
    """Positions 0..4 of a noisy corridor with the goal at 4 (terminal): to exercise terminal states
    and rewards that depend on s'.

    ``right`` moves one step w.p. 0.7 (else stays), ``left`` one step back w.p. 0.9 (at 0 it bumps into
    the wall: stays); the observation is ``near`` w.p. 0.2 + 0.2·s' else ``far``; reward -1 per step,
    +10 on reaching 4. ``gen`` draws one uniform: the move first (by its probability), then the
    observation within it. (Both actions are legal everywhere: a belief's actions are its first
    particle's, so legality may only depend on what all particles of a belief share.)
    """

    discount = 0.9
    N = 5

    def initial_state(self, rng: np.random.Generator) -> int:
        return int(rng.integers(0, 3))

    def actions(self, state: int) -> tuple[str, ...]:
        return ("left", "right")

    def _moves(self, s: int, a: str) -> list[tuple[int, float]]:
        if a == "right":
            return [(s + 1, 0.7), (s, 0.3)]
        return [(max(s - 1, 0), 0.9), (s, 0.1)]

    def _near(self, s: int) -> float:
        return 0.2 + 0.2 * s

    def gen(self, state: int, action: str, rng: np.random.Generator) -> Step[int, str]:
        u = rng.random()
        low = 0.0
        for sp, p in self._moves(state, action):
            near = low + p * self._near(sp)
            if u < near:
                return Step(sp, "near", self._reward(sp))
            low += p
            if u < low:
                return Step(sp, "far", self._reward(sp))
        sp = self._moves(state, action)[-1][0]
        return Step(sp, "far", self._reward(sp))

    def _reward(self, sp: int) -> float:
        return 10.0 if sp == self.N - 1 else -1.0

    def obs_weight(self, state: int, action: str, next_state: int, observation: str) -> float:
        near = self._near(next_state)
        return near if observation == "near" else 1.0 - near

    def is_terminal(self, state: int) -> bool:
        return state == self.N - 1

    def tables(self) -> POMDPTables:
        n, actions, observations = self.N, ("left", "right"), ("near", "far")
        transition = np.zeros((n, 2, n))
        observation = np.zeros((2, n, 2))
        reward = np.zeros((n, 2, n))
        outcomes: list[list[list[tuple[int, int, float]]]] = [[[], []] for _ in range(n)]
        for s in range(n):
            for a, action in enumerate(actions):
                for sp in range(n):
                    observation[a, sp] = [self.obs_weight(s, action, sp, o) for o in observations]
                    reward[s, a, sp] = self._reward(sp)
                if self.is_terminal(s):
                    transition[s, a, s] = 1.0
                    continue
                low = 0.0
                for sp, p in self._moves(s, action):
                    transition[s, a, sp] += p
                    outcomes[s][a].append((sp, 0, low + p * self._near(sp)))
                    low += p
                    outcomes[s][a].append((sp, 1, low))
                outcomes[s][a][-1] = (outcomes[s][a][-1][0], 1, 1.0)
        legal = np.array([[a in self.actions(s) for a in actions] for s in range(n)])
        nxt, obs, cum, count = draw_table(outcomes, n, 2)
        return POMDPTables(
            states=tuple(range(n)), actions=actions, observations=observations, transition=transition,
            observation=observation, reward=reward, discount=self.discount,
            terminal=np.array([self.is_terminal(s) for s in range(n)]), legal=legal, outcome_next=nxt,
            outcome_obs=obs, outcome_cum=cum, outcome_count=count,
        )  # fmt: skip


def _generic_lists(tree):
    fields = (
        "total_n",
        "tried",
        "n",
        "v",
        "a_labels",
        "generated",
        "o_labels",
        "b_states",
        "b_rewards",
        "b_cumw",
    )
    return {name: getattr(tree, name) for name in fields}


def _search(pomdp, core, particles, weights, seed, queries, rollout=None, **options):
    config = POMCPOWConfig(
        tree_queries=queries,
        search_core=core,
        **({"c": 20.0, "max_depth": 8} | options),
    )
    rng = np.random.default_rng(seed)
    leaf = rollout_estimator(pomdp, rng, rollout) if rollout else None
    planner = POMCPOW(pomdp, config, leaf)
    return planner.search(particles, weights, rng), rng.random()


TIGER_ROOT = (list(STATES), None)
CORRIDOR_ROOT = ([0, 1, 1, 2, 3, 4], [0.1, 0.3, 0.2, 0.2, 0.1, 0.1])
CASES = [
    ("tiger", {}),
    ("tiger", {"rollout": 10, **POMCP_LIKE}),
    ("tiger", {"rollout": 3}),
    (
        "tiger",
        {"check_repeat_obs": False, "k_observation": 2.0, "alpha_observation": 0.1},
    ),
    ("tiger", {"k_action": 1.0, "alpha_action": 0.2, "max_depth": 20}),
    ("corridor", {}),
    ("corridor", {"rollout": 4}),
    ("corridor", {"enable_action_pw": False, "check_repeat_obs": False}),
]


@pytest.mark.parametrize(("model", "options"), CASES)
@pytest.mark.parametrize("seed", [1, 2])
def test_the_compiled_tree_is_the_generic_tree(model, options, seed):
    pomdp, (particles, weights) = (Tiger(), TIGER_ROOT) if model == "tiger" else (Corridor(), CORRIDOR_ROOT)
    generic, generic_next = _search(pomdp, "generic", particles, weights, seed, 600, **options)
    fast, fast_next = _search(pomdp, "compiled", particles, weights, seed, 600, **options)
    assert generic.stats["search_core"] == "generic" and fast.stats["search_core"] == "compiled"
    assert fast.tree.as_lists() == _generic_lists(generic.tree)
    assert fast.action == generic.action
    for key in (
        "tree_queries",
        "terminal_root_samples",
        "belief_nodes",
        "action_nodes",
        "max_depth_reached",
    ):
        assert fast.stats[key] == generic.stats[key]
    assert fast.stats["root"] == generic.stats["root"]
    assert fast_next == generic_next  # the generator advanced by the same draws


def test_the_corridor_exercises_terminal_states():
    result, _ = _search(Corridor(), "compiled", *CORRIDOR_ROOT, 3, 600)
    lists = result.tree.as_lists()
    assert result.stats["terminal_root_samples"] > 0
    # the goal is reached inside the tree, with its reward +10 on the step that reaches it
    reached = [
        r for states, rewards in zip(lists["b_states"], lists["b_rewards"], strict=True)
        for s, r in zip(states, rewards, strict=True) if s == 4
    ]  # fmt: skip
    assert reached and set(reached) == {10.0}


def test_a_rollout_stream_carries_across_searches_and_cores():
    """Three searches sharing one estimator: generic, compiled, generic against generic three times."""
    tiger = Tiger()
    runs = {}
    for cores in (
        ("generic", "generic", "generic"),
        ("generic", "compiled", "generic"),
    ):
        rng = np.random.default_rng(5)
        leaf = rollout_estimator(tiger, rng, 10)
        trees = []
        for core in cores:
            config = POMCPOWConfig(tree_queries=700, c=50.0, max_depth=10, search_core=core, **POMCP_LIKE)
            result = POMCPOW(tiger, config, leaf).search(list(STATES), None, rng)
            trees.append(result.tree.as_lists() if core == "compiled" else _generic_lists(result.tree))
        runs[cores] = (trees, leaf.position, leaf.block[:3], rng.random())
    assert runs[("generic", "compiled", "generic")] == runs[("generic", "generic", "generic")]


def test_the_rollout_estimator_draws_as_the_block_stream():
    """RolloutEstimator against the rollout written out with ``uniform_stream`` (one stream per estimator)."""
    tiger = Tiger()
    rng, reference_rng = np.random.default_rng(8), np.random.default_rng(8)
    estimate = RolloutEstimator(tiger, rng, 7)
    uniform = uniform_stream(reference_rng)

    def reference(state):
        total, scale = 0.0, 1.0
        for _ in range(7):
            legal = tiger.actions(state)
            state, _, r = tiger.gen(state, legal[int(uniform() * len(legal))], reference_rng)
            total += scale * r
            scale *= tiger.discount
        return total

    for i in range(1500):  # 10,500 action picks: three blocks of 4096
        start = TIGER_LEFT if i % 2 else TIGER_RIGHT
        assert estimate(start) == reference(start)
    assert rng.random() == reference_rng.random()


def test_the_compiled_search_matches_the_exact_tiger_optimum():
    """Root Q of LISTEN within 0.15 of the exact 2-step value, and the optimal first action."""
    tiger = Tiger()
    exact = tiger.optimal_value(0.5, 2)
    result, _ = _search(tiger, "compiled", *TIGER_ROOT, 3, 20_000, c=20.0, max_depth=2)
    q = {row["action"]: row["q"] for row in result.stats["root"]}
    assert result.action == LISTEN
    assert q[repr(LISTEN)] == pytest.approx(exact[LISTEN], abs=0.15)


class _TerminalLeftTiger(Tiger):
    def is_terminal(self, state: str) -> bool:
        return state == TIGER_LEFT


class _TwoDrawTiger(Tiger):
    def gen(self, state, action, rng):
        rng.random()
        return super().gen(state, action, rng)


class _StartDependentTiger(Tiger):
    """Z depends on the state a step starts from (the tables hold Z for tiger-left only)."""

    def obs_weight(self, state, action, next_state, observation):
        return super().obs_weight(state, action, next_state, observation) if state == TIGER_LEFT else 0.5


class _BeliefActionsTiger(Tiger):
    def belief_actions(self, particles):
        return (LISTEN,)


@pytest.mark.parametrize(
    ("pomdp", "reason"),
    [
        (_TerminalLeftTiger(), "terminal"),
        (_TwoDrawTiger(), "draw table"),
        (_StartDependentTiger(), "obs_weight"),
        (_BeliefActionsTiger(), "belief_actions"),
    ],
)
def test_tables_that_disagree_with_the_model_fall_back(pomdp, reason):
    planner = POMCPOW(pomdp, POMCPOWConfig(tree_queries=50))
    assert reason in planner.unsupported_reason
    assert planner.search(list(STATES), None, np.random.default_rng(0)).stats["search_core"] == "generic"
    with pytest.raises(ValueError, match="search_core"):
        POMCPOW(pomdp, POMCPOWConfig(tree_queries=50, search_core="compiled"))


def test_auto_picks_the_compiled_core_only_for_its_leaf_values():
    tiger, rng = Tiger(), np.random.default_rng(0)
    assert POMCPOW(tiger, POMCPOWConfig()).unsupported_reason is None
    assert POMCPOW(tiger, POMCPOWConfig(), rollout_estimator(tiger, rng, 3)).unsupported_reason is None
    for leaf in (
        lambda s: 1.0,
        rollout_estimator(Tiger(), rng, 3),
    ):  # another POMDP's rollout included
        planner = POMCPOW(tiger, POMCPOWConfig(tree_queries=20), leaf)
        assert "leaf estimate" in planner.unsupported_reason
        assert planner.search(list(STATES), None, rng).stats["search_core"] == "generic"
    generic = POMCPOW(tiger, POMCPOWConfig(search_core="generic"))
    assert generic.unsupported_reason == "search_core is 'generic'"


def test_particles_outside_the_tables_take_the_generic_path():
    tiger = Tiger()
    planner = POMCPOW(tiger, POMCPOWConfig(tree_queries=20))
    # a label the tables do not know: only the generic path can represent the belief
    result = planner.search(["tiger-left", "tiger-nowhere"], [1.0, 0.0], np.random.default_rng(0))
    assert result.stats["search_core"] == "generic"
    forced = POMCPOW(tiger, POMCPOWConfig(tree_queries=20, search_core="compiled"))
    with pytest.raises(ValueError, match="cannot represent"):
        forced.search(["tiger-nowhere"], None, np.random.default_rng(0))


def test_a_cpu_budget_stops_the_compiled_search():
    config = POMCPOWConfig(tree_queries=None, cpu_seconds=0.05, c=50.0, max_depth=10)
    result = POMCPOW(Tiger(), config).search(list(STATES), None, np.random.default_rng(0))
    stats = result.stats
    assert stats["search_core"] == "compiled" and stats["tree_queries"] > compiled.CLOCK_CHECK_QUERIES
    assert 0.05 <= stats["cpu_seconds"] < 0.5
    assert sum(r["n"] for r in stats["root"]) == stats["tree_queries"]


def test_arrays_grown_mid_search_hold_the_same_tree():
    """Arrays that start with room for one belief node grow many times; the tree is still the generic one."""
    tiger = Tiger()
    generic, generic_next = _search(tiger, "generic", *TIGER_ROOT, 4, 800, rollout=5)
    model = compiled.FiniteArrays(tiger)
    rng = np.random.default_rng(4)
    leaf = rollout_estimator(tiger, rng, 5)
    stream = compiled.RolloutStream(rng, np.zeros(compiled.UNIFORM_BLOCK), compiled.UNIFORM_BLOCK)
    scalars = compiled.search_scalars(20.0, 10.0, 0.5, 10.0, 0.5, True, True, 8, leaf.depth)
    root = model.root(list(STATES), None, tiger.actions(TIGER_LEFT))
    tree, done, _, _ = compiled.grow_tree(model, root, scalars, rng, 800, None, 0.0, stream, initial_nodes=1)
    assert done == 800 and tree.arrays[0].shape[0] >= 64
    assert tree.as_lists() == _generic_lists(generic.tree)
    assert rng.random() == generic_next


def test_root_weights_steer_the_compiled_search():
    result, _ = _search(
        Tiger(),
        "compiled",
        [TIGER_LEFT, TIGER_RIGHT],
        [1.0, 0.0],
        0,
        300,
        c=50.0,
        max_depth=1,
    )
    assert result.action == "open-right"
    assert all(
        states == [] or set(states) <= {TIGER_LEFT, TIGER_RIGHT}
        for states in result.tree.as_lists()["b_states"]
    )
    assert {row["action"]: row["q"] for row in result.stats["root"]}["'open-right'"] == 10.0
