"""CPOMCPOW: POMCPOW with dual ascent on the Lagrange multipliers of a cost constraint.

Jamgochian, Corso & Kochenderfer (ICAPS 2023), with the semantics of CPOMCPOW.jl as committed in
sisl/CPOMDPExperiments (``CPOMCPOW.jl/src/planner.jl``, ``types.jl``, ``updater.jl``). The tree is
POMCPOW's (see :mod:`ccsbench_pomcpow.search`): belief nodes h, action nodes ha, progressive widening on
actions and observations, weighted particle beliefs at observation nodes. Every action node keeps, next to
the value estimate v(ha), a cost estimate cv(ha) ∈ R^m (the running mean of the discounted cost totals
C = c + γ_c·C' backed up like the returns R = r + γ·R').

One search, from the root belief and the current budget β̂:

* λ ← λ_0 (``init_lambda``; the multipliers restart at every decision);
* each tree query samples s ~ b (terminal samples are skipped, without a dual step) and descends from
  the root with depth d = min(max_depth, ceil(log ε / log γ)):

  - return (0, 0) when s is terminal or d <= 0;
  - action widening: if |C(h)| <= k_a · N(h)^α_a, add a node for an action drawn uniformly from the legal
    ones; like the reference (``check_repeat_act = false``) a repeated draw gets a node of its own;
    without widening, every legal action is added at the first visit;
  - selection by MaxCUCB(c, ν): score(ha) = v(ha) + c·sqrt(log N(h) / n(ha)) − λ·cv(ha), +inf for
    n(ha) = 0; the maximisers and every node within ν of the maximum, one drawn uniformly;
  - observation widening as POMCPOW (``check_repeat_obs`` false in the reference: every widening makes
    a new node); a new node's value is (r + γ·V̂(s'), c + γ_c·0), V̂ = the leaf estimate, called on s' even
    when s' is terminal, as the reference does;
  - running means of n, v and cv; at the root also the running mean of the immediate cost c of each
    action (``top_level_costs``);

  then one **dual ascent** step: ha* = a maximiser of v − λ·cv at the root (ties at random, +inf for an
  unvisited node), λ ← clip(λ + α·(cv(ha*) − β̂), 0, λ_max), with λ_max = (r_max − r_min) / (1 − γ) / β_0
  (β_0 the initial budget; infinite for β_0 = 0, as Julia's x / 0);
* the decision: a draw from MaxCUCB(0, ν_final) at the root with the final λ (ν_final = 0.1, the
  reference's default final criterion), and the expected immediate cost of that choice,
  ``cost_memory`` = Σ_a π(a) · top_level_cost(a).

The agent's budget update after each step (CPOMCPOWBudgetUpdateWrapper): β̂ ← max(0, (β̂ − cost_memory) /
γ_c) + 2.2e-16 (eps(Float64)). The costs are discounted with the constraint's γ_c, which is γ for the
expected-cost variants (as the reference) and 1 for a chance constraint.

The tree is kept in flat lists indexed by node id, as ccsbench's POMCPOW (``ccsbench_pomcpow.search``,
whose structure this module follows without depending on that distribution); the block-drawn uniforms,
the root sampler and the depth cap are :mod:`ccsbench_core.planning`'s, shared with it. The search loop,
the dual ascent and the budget update are :mod:`ccsbench_constrained.dual_ascent`'s, shared with CPOMCP-DPW
and CPFT-DPW (this module re-exports the helpers).
"""

from __future__ import annotations

import math
import time
from bisect import bisect_right
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from operator import itemgetter
from typing import Any, ClassVar

import numpy as np

from ccsbench_constrained.dual_ascent import (
    BUDGET_FLOOR,
    DualAscentConfig,
    check_search_config,
    check_search_inputs,
    constraint_terms,
    dual_step,
    grow_with_dual_ascent,
    lambda_clip,
    policy_cost,
    reward_span,
    root_sample_query,
    updated_budget,
)
from ccsbench_core.planning import (
    AllSamplesTerminalError,
    LeafEstimator,
    max_depth_from_eps,
    root_sampler,
    search_budget,
    uniform_stream,
)
from ccsbench_core.pomdp import POMDP, constraint_of, step_cost

__all__ = [
    "BUDGET_FLOOR",
    "CPOMCPOW",
    "CPOMCPOWConfig",
    "CPOMCPOWResult",
    "CPOMCPOWTree",
    "check_search_config",
    "check_search_inputs",
    "constraint_terms",
    "dual_step",
    "lambda_clip",
    "policy_cost",
    "reward_span",
    "select_best",
    "updated_budget",
]


@dataclass(frozen=True)
class CPOMCPOWConfig(DualAscentConfig):
    """Search parameters (CPOMCPOW.jl names; defaults are sisl/CPOMDPExperiments'
    ``experiments/run_spillpoint.jl`` for the ICAPS 2023 CCS experiment); the fields every dual-ascent
    planner has are :class:`~ccsbench_constrained.dual_ascent.DualAscentConfig`'s.

    ``tree_queries`` and ``cpu_seconds`` bound one search (at least one must be set); ``c`` is the
    exploration constant of MaxCUCB and ``final_nu`` the ν of the final decision; ``k_observation`` and
    ``alpha_observation`` the observation widening; ``check_repeat_obs`` merges repeated observations;
    the depth is min(``max_depth``, ceil(log ``eps`` / log γ)).
    """

    budget_field: ClassVar[str] = "tree_queries"
    nonnegative: ClassVar[tuple[str, ...]] = (
        "c", "nu", "final_nu", "k_action", "k_observation", "dual_step", "init_lambda",
    )  # fmt: skip
    exponents: ClassVar[tuple[str, ...]] = ("alpha_action", "alpha_observation")

    tree_queries: int | None = 1000
    c: float = 30.0
    final_nu: float = 0.1
    k_observation: float = 10.0
    alpha_observation: float = 0.3
    check_repeat_obs: bool = False
    eps: float = 0.01
    max_depth: int | None = 10

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 < self.eps < 1.0:
            raise ValueError(f"eps: expected a value in (0, 1), got {self.eps!r}")
        if self.max_depth is not None and (not isinstance(self.max_depth, int) or self.max_depth < 1):
            raise ValueError(f"max_depth: expected an integer >= 1 or None, got {self.max_depth!r}")


class CPOMCPOWTree:
    """The search tree as parallel lists indexed by node id (belief nodes: ``total_n``, ``tried``,
    ``o_labels``, the weighted beliefs ``b_states``/``b_rewards``/``b_costs``/``b_cumw``; action nodes:
    ``n``, ``v``, ``cv``, ``a_labels``, ``generated``, ``lookup``, ``n_children``), plus the running mean
    of the immediate cost of each root action (``top_level_costs``). ``cv_columns[k][ha]`` is
    ``cv[ha][k]``, kept by :meth:`set_cost` for the vectorised scoring of nodes with many children."""

    __slots__ = (
        "a_labels", "b_costs", "b_cumw", "b_rewards", "b_states", "cv", "cv_columns", "generated", "lookup",
        "n", "n_children", "o_labels", "root_actions", "top_level_costs", "total_n", "tried", "v", "zero",
    )  # fmt: skip

    def __init__(self, root_actions: Sequence[Hashable], n_costs: int) -> None:
        self.root_actions = list(root_actions)
        self.zero: tuple[float, ...] = (0.0,) * n_costs
        self.total_n: list[int] = [0]
        self.tried: list[list[int]] = [[]]
        self.o_labels: list[Hashable] = [None]
        self.b_states: list[list[Any]] = [[]]
        self.b_rewards: list[list[float]] = [[]]
        self.b_costs: list[list[tuple[float, ...]]] = [[]]
        self.b_cumw: list[list[float]] = [[]]
        self.n: list[int] = []
        self.v: list[float] = []
        self.cv: list[tuple[float, ...]] = []
        self.cv_columns: list[list[float]] = [[] for _ in range(n_costs)]
        self.a_labels: list[Hashable] = []
        self.generated: list[list[int]] = []
        self.lookup: list[dict[Hashable, int] | None] = []
        self.n_children: list[int] = []
        self.top_level_costs: dict[int, tuple[float, ...]] = {}

    def add_action(self, h: int, action: Hashable) -> int:
        """A new action node for ``action`` under belief node ``h`` (n = 0, v = 0, cv = 0)."""
        ha = len(self.n)
        self.n.append(0)
        self.v.append(0.0)
        self.cv.append(self.zero)
        for column in self.cv_columns:
            column.append(0.0)
        self.a_labels.append(action)
        self.generated.append([])
        self.lookup.append(None)
        self.n_children.append(0)
        self.tried[h].append(ha)
        return ha

    def set_cost(self, ha: int, cost: tuple[float, ...]) -> None:
        """cv(ha) ← ``cost`` (in ``cv`` and ``cv_columns``)."""
        self.cv[ha] = cost
        for column, value in zip(self.cv_columns, cost, strict=True):
            column[ha] = value

    def add_belief(
        self, observation: Hashable, state: Any, reward: float, cost: tuple[float, ...], weight: float
    ) -> int:
        """A new belief node holding (state, reward, cost) with ``weight``."""
        h = len(self.total_n)
        self.total_n.append(0)
        self.tried.append([])
        self.o_labels.append(observation)
        self.b_states.append([state])
        self.b_rewards.append([reward])
        self.b_costs.append([cost])
        self.b_cumw.append([weight])
        return h

    def structure(self) -> dict[str, Any]:
        """The tree as the arguments of :func:`ccsbench_core.planning.bounded_tree`, with the cost
        estimates cv(ha) as the action nodes' ``"qc"``."""
        return {
            "total_n": self.total_n, "tried": self.tried, "n": self.n, "v": self.v, "a_labels": self.a_labels,
            "generated": self.generated, "action_values": {"qc": self.cv},
        }  # fmt: skip

    def root_stats(self) -> list[dict[str, Any]]:
        """Per root action node: label (repr), visits n, value v and cost estimate cv."""
        return [
            {"action": repr(self.a_labels[i]), "n": self.n[i], "q": self.v[i], "qc": list(self.cv[i])}
            for i in self.tried[0]
        ]


def select_best(
    tree: CPOMCPOWTree, h: int, lam: Sequence[float], c: float, nu: float
) -> tuple[list[int], list[float]]:
    """MaxCUCB(c, ν) at belief node h: the maximisers of v + c·sqrt(log N(h)/n) − λ·cv (+inf for n = 0,
    the value itself when it is ±inf) and every node whose score is within ν below the maximum (ν > 2⁻²³,
    the reference's eps(Float32) test); returns (nodes, their scores). The caller draws one uniformly.

    Nodes with many children (the root, where widening with repeats adds ~10·sqrt(N) of them) are scored
    by numpy with the same IEEE operations in the same order, so the chosen nodes are those of the scalar
    loop (a score's zero may differ in sign, which no comparison sees)."""
    tried = tree.tried[h]
    N = tree.total_n[h]
    ltn = math.log(N) if N > 0 else 0.0  # N = 0 only while every child is unvisited (+inf)
    if len(tried) >= _VECTOR_MIN_CHILDREN:
        scores_array = _scores_vectorised(tree, tried, ltn, lam, c)
        if scores_array is not None:
            return _chosen_vectorised(tried, scores_array, nu), scores_array.tolist()
    scores = _scores_scalar(tree, tried, ltn, lam, c)
    best = max(scores)
    chosen = [node for node, s in zip(tried, scores, strict=True) if s == best]
    if nu > _NU_TOLERANCE:
        chosen += [node for node, s in zip(tried, scores, strict=True) if 0 < best - s < nu]
    return chosen, scores


#: the reference's eps(Float32): a ν at or below it adds no near-maximal nodes
_NU_TOLERANCE = 2.0**-23
#: from this many children numpy scores a node faster than the scalar loop (about 25 µs fixed cost)
_VECTOR_MIN_CHILDREN = 24


def _scores_scalar(
    tree: CPOMCPOWTree, tried: Sequence[int], ltn: float, lam: Sequence[float], c: float
) -> list[float]:
    """The MaxCUCB score of every node in ``tried`` (see :func:`select_best`), one at a time."""
    n, v, cv = tree.n, tree.v, tree.cv
    sqrt, isinf, inf = math.sqrt, math.isinf, math.inf
    m = len(lam)
    lam0 = lam[0] if m else 0.0
    scores: list[float] = []
    append = scores.append
    for node in tried:
        value, visits = v[node], n[node]
        if isinf(value):
            append(value)
        elif visits == 0:
            append(inf)
        elif m == 1:  # the single product λ·cv (no cost: no penalty, x − 0 = x)
            append(value + c * sqrt(ltn / visits) - lam0 * cv[node][0])
        elif m == 0:
            append(value + c * sqrt(ltn / visits))
        else:
            penalty = sum(lk * ck for lk, ck in zip(lam, cv[node], strict=True))
            append(value + c * sqrt(ltn / visits) - penalty)
    return scores


def _scores_vectorised(
    tree: CPOMCPOWTree, tried: Sequence[int], ltn: float, lam: Sequence[float], c: float
) -> np.ndarray | None:
    """:func:`_scores_scalar` as one numpy evaluation (elementwise, same operation order), or None when
    a score is NaN (the scalar loop's ``max`` then decides by position, which the caller reproduces)."""
    pick = itemgetter(*tried)
    count = len(tried)
    visits = np.fromiter(pick(tree.n), dtype=np.float64, count=count)
    values = np.fromiter(pick(tree.v), dtype=np.float64, count=count)
    with np.errstate(divide="ignore", invalid="ignore"):
        scores = values + c * np.sqrt(ltn / visits)
        if lam:
            columns = tree.cv_columns
            penalty = lam[0] * np.fromiter(pick(columns[0]), dtype=np.float64, count=count)
            for k in range(1, len(lam)):
                penalty = penalty + lam[k] * np.fromiter(pick(columns[k]), dtype=np.float64, count=count)
            scores = scores - penalty
    scores[visits == 0.0] = math.inf
    infinite = np.isinf(values)
    scores[infinite] = values[infinite]
    if np.isnan(scores).any():
        return None
    return scores


def _chosen_vectorised(tried: Sequence[int], scores: np.ndarray, nu: float) -> list[int]:
    """The maximisers of ``scores`` in ``tried`` order, then the nodes within ν below the maximum."""
    best = scores.max()
    chosen = [tried[i] for i in np.flatnonzero(scores == best).tolist()]
    if nu > _NU_TOLERANCE:
        with np.errstate(invalid="ignore"):
            gap = best - scores
            near = np.flatnonzero((gap > 0) & (gap < nu)).tolist()
        chosen += [tried[i] for i in near]
    return chosen


@dataclass(frozen=True)
class CPOMCPOWResult:
    """The decision of one search: the action, the policy it was drawn from (node ids, uniform), the
    expected immediate cost of that policy (``cost_memory``), the final multipliers and statistics."""

    action: Hashable
    policy: tuple[int, ...]
    cost_memory: tuple[float, ...]
    lam: tuple[float, ...]
    tree: CPOMCPOWTree
    stats: dict[str, Any]


class CPOMCPOW:
    """CPOMCPOW over any ccsbench POMDP; the module docstring states the algorithm.

    The cost vector comes from the steps' ``cost`` (:class:`~ccsbench_core.pomdp.CostStep`); a POMDP
    without a constraint has m = 0 costs and the search is POMCPOW with the MaxCUCB selection rule.
    """

    def __init__(self, pomdp: POMDP, config: CPOMCPOWConfig, estimate: LeafEstimator | None = None) -> None:
        if not isinstance(pomdp, POMDP):
            raise ValueError(f"pomdp: expected a ccsbench POMDP, got {type(pomdp).__name__}")
        self.pomdp = pomdp
        self.config = config
        self.estimate = estimate
        self.constraint = constraint_of(pomdp)
        self.n_costs, self.cost_discount, self.initial_budget = constraint_terms(pomdp)
        depth_from_eps = max_depth_from_eps(pomdp.discount, config.eps)
        self.max_depth = depth_from_eps if config.max_depth is None else min(config.max_depth, depth_from_eps)
        self.lambda_max = lambda_clip(pomdp, self.initial_budget, config.lambda_max)

    def search(
        self,
        particles: Sequence[Any],
        weights: Sequence[float] | np.ndarray | None,
        budget: Sequence[float],
        rng: np.random.Generator,
        tree_queries: int | None = None,
        cpu_seconds: float | None = None,
    ) -> CPOMCPOWResult:
        """Plan from the weighted particle belief under the remaining ``budget`` β̂ (one per cost)."""
        check_search_inputs(particles, budget, self.n_costs)
        queries, seconds = search_budget(
            tree_queries, cpu_seconds, self.config.tree_queries, self.config.cpu_seconds
        )
        sample_root = root_sampler(particles, weights)
        tree = CPOMCPOWTree(self.pomdp.belief_actions(particles), self.n_costs)
        uniform = uniform_stream(rng)
        lam = [self.config.init_lambda] * self.n_costs
        start = time.process_time()
        done, terminal = grow_with_dual_ascent(
            root_sample_query(
                sample_root,
                self.pomdp.is_terminal,
                lambda s: self._simulate(tree, 0, s, self.max_depth, rng, uniform, lam),
                uniform,
            ),
            lambda: select_best(tree, 0, lam, 0.0, 0.0)[0],
            tree.cv,
            lam,
            tuple(budget),
            alpha=self.config.dual_step,
            lam_max=self.lambda_max,
            uniform=uniform,
            queries=queries,
            seconds=seconds,
            start=start,
        )
        elapsed = time.process_time() - start
        if done == terminal:
            raise AllSamplesTerminalError(f"all {done} states sampled from the root belief were terminal")
        policy, _ = select_best(tree, 0, lam, 0.0, self.config.final_nu)
        chosen = policy[int(uniform() * len(policy))]
        cost_memory = policy_cost(policy, tree.top_level_costs, tree.zero)
        stats = {
            "tree_queries": done,
            "terminal_root_samples": terminal,
            "belief_nodes": len(tree.total_n),
            "action_nodes": len(tree.n),
            "max_depth": self.max_depth,
            "cpu_seconds": elapsed,
            "queries_per_second": done / elapsed if elapsed > 0 else None,
            "lambda": list(lam),
            "budget": list(budget),
            "policy": [repr(tree.a_labels[node]) for node in policy],
            "cost_memory": list(cost_memory),
            "root": tree.root_stats(),
        }
        return CPOMCPOWResult(tree.a_labels[chosen], tuple(policy), cost_memory, tuple(lam), tree, stats)

    def _simulate(
        self,
        tree: CPOMCPOWTree,
        h: int,
        s: Any,
        d: int,
        rng: np.random.Generator,
        uniform: Callable[[], float],
        lam: Sequence[float],
    ) -> tuple[float, tuple[float, ...]]:
        """One descent from belief node h with state s and depth budget d: (R, C) of the path below."""
        pomdp, cfg = self.pomdp, self.config
        if d <= 0 or pomdp.is_terminal(s):
            return 0.0, tree.zero
        self._widen_actions(tree, h, uniform)
        if not tree.tried[h]:
            raise ValueError(f"pomdp.belief_actions: no legal action for a non-terminal state {s!r}")
        best, _ = select_best(tree, h, lam, cfg.c, cfg.nu)
        ha = best[int(uniform() * len(best))]
        a = tree.a_labels[ha]
        step = pomdp.gen(s, a, rng)
        sp, o, r = step
        cost = step_cost(step) or tree.zero
        gamma, gamma_c = pomdp.discount, self.cost_discount
        child = None
        if tree.n_children[ha] <= cfg.k_observation * tree.n[ha] ** cfg.alpha_observation:
            table = tree.lookup[ha]
            child = table.get(o) if table is not None and cfg.check_repeat_obs else None
            if child is None:
                child = tree.add_belief(o, sp, r, cost, pomdp.obs_weight(s, a, sp, o))
                if cfg.check_repeat_obs:
                    if table is None:
                        tree.lookup[ha] = table = {}
                    table[o] = child
                tree.n_children[ha] += 1
                tree.generated[ha].append(child)
                leaf = self.estimate(sp) if self.estimate is not None else 0.0
                return self._backup(tree, h, ha, r + gamma * leaf, cost, cost)
            tree.generated[ha].append(child)
        kids = tree.generated[ha]
        child = kids[int(uniform() * len(kids))]
        states, rewards, costs, cumw = (
            tree.b_states[child],
            tree.b_rewards[child],
            tree.b_costs[child],
            tree.b_cumw[child],
        )
        states.append(sp)
        rewards.append(r)
        costs.append(cost)
        cumw.append(cumw[-1] + pomdp.obs_weight(s, a, sp, tree.o_labels[child]))
        total = cumw[-1]
        if total > 0.0:
            k = min(bisect_right(cumw, uniform() * total), len(cumw) - 1)
        else:  # every weight zero: no evidence either way, draw uniformly
            k = int(uniform() * len(states))
        r_k, c_k = rewards[k], costs[k]
        value, cost_value = self._simulate(tree, child, states[k], d - 1, rng, uniform, lam)
        total_cost = tuple(ck + gamma_c * cvk for ck, cvk in zip(c_k, cost_value, strict=True))
        return self._backup(tree, h, ha, r_k + gamma * value, total_cost, c_k)

    def _widen_actions(self, tree: CPOMCPOWTree, h: int, uniform: Callable[[], float]) -> None:
        """Action progressive widening (repeats allowed, as ``check_repeat_act = false``), or every legal
        action at the first visit without widening."""
        cfg = self.config
        tried = tree.tried[h]
        legal = tree.root_actions if h == 0 else None
        if cfg.enable_action_pw:
            if len(tried) <= cfg.k_action * tree.total_n[h] ** cfg.alpha_action:
                legal = legal if legal is not None else list(self.pomdp.belief_actions(tree.b_states[h]))
                tree.add_action(h, legal[int(uniform() * len(legal))])
        elif not tried:
            legal = legal if legal is not None else list(self.pomdp.belief_actions(tree.b_states[h]))
            for a in legal:
                tree.add_action(h, a)

    def _backup(
        self,
        tree: CPOMCPOWTree,
        h: int,
        ha: int,
        R: float,
        C: tuple[float, ...],
        immediate: tuple[float, ...],
    ) -> tuple[float, tuple[float, ...]]:
        """Running means of n, v, cv at ha (and of the immediate cost at the root); returns (R, C)."""
        n = tree.n[ha] + 1
        tree.n[ha] = n
        tree.total_n[h] += 1
        if not math.isinf(tree.v[ha]):
            tree.v[ha] += (R - tree.v[ha]) / n
        tree.set_cost(ha, tuple(cv + (ck - cv) / n for cv, ck in zip(tree.cv[ha], C, strict=True)))
        if h == 0:
            previous = tree.top_level_costs.get(ha)
            tree.top_level_costs[ha] = (
                immediate
                if previous is None
                else tuple(p + (ck - p) / n for p, ck in zip(previous, immediate, strict=True))
            )
        return R, C
