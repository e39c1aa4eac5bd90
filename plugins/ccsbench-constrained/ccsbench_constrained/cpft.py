"""CPFT-DPW: particle-filter-tree double progressive widening with dual ascent on the cost multipliers.

Jamgochian, Corso & Kochenderfer (ICAPS 2023), with the semantics of ``CMCTS.jl`` as committed in
sisl/CPOMDPExperiments (``CMCTS.jl/src/cdpw_solver.jl``, ``belief_cmcts.jl`` and
``CPOMDPs.jl/src/CPOMDPTools/gbcmdp.jl``). The search runs DPW on the belief MDP whose states are small
particle beliefs:

* the generative model of a belief node b and action a: draw s ~ b, (s', o, r, c) ~ G(s, a), and b' = the
  bootstrap update of b by (a, o) with ``search_particles`` particles (every particle of b propagated
  through G, weighted by Z(o | s_i, a, s'_i), low-variance resampled); the reward and cost of the edge
  are those of the drawn s;
* simulate(b, d): (0, 0) when every particle of b is terminal; (V̂(b), 0) at d = 0, V̂(b) the mean leaf
  estimate of b's particles; action progressive widening |C(b)| <= k_a·N(b)^α_a with a uniformly drawn
  legal action (repeats allowed, ``check_repeat_action = false``); the action by the UCB rule below;
  state progressive widening: while |children(ba)| <= k_s·n(ba)^α_s (or there is none) a new belief
  node is generated (``check_repeat_state = false``) and valued (r + γ·V̂(b'), c); otherwise a stored
  transition is drawn uniformly and the search recurses; running means of n, q and qc; the root keeps the
  running mean of each action's immediate cost;
* the UCB rule (``action_policy_UCB``): q − λ·qc + c·sqrt(log N / n); an unvisited action scores
  q − λ·qc = 0 while log N <= 0 and +inf afterwards (only when c > 0); the maximisers and the actions
  within ν of the maximum, drawn uniformly;
* one dual ascent step after every iteration at the root, with the greedy rule (c = 0, ν = 0):
  λ ← clip(λ + α·(qc(a*) − β̂), 0, λ_max), λ_max = (r_max − r_min)/(1 − γ)/β_0;
* the decision: a draw from the rule with c = 0 and ν = ``nu`` at the root, and its expected immediate
  cost for the budget update (the same CMCTSBudgetUpdateWrapper as CPOMCPOW's).

One deliberate difference: where every particle weight of a search update is zero (no particle explains
the observation) the propagated particles are kept with equal weights; ParticleFilters.jl has no defined
recovery there (docs/calibration.md).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ccsbench_constrained.dual_ascent import (
    DualAscentConfig,
    check_search_inputs,
    constraint_terms,
    grow_with_dual_ascent,
    lambda_clip,
    policy_cost,
)
from ccsbench_core.planning import LazySequence, LeafEstimator, root_sampler, search_budget, uniform_stream
from ccsbench_core.pomdp import POMDP, BatchTransitionModel, step_cost

__all__ = ["CPFTDPW", "CPFTConfig", "CPFTResult", "action_policy_ucb", "tree_structure"]


@dataclass(frozen=True)
class CPFTConfig(DualAscentConfig):
    """Search parameters (CMCTS.jl names; defaults are sisl/CPOMDPExperiments'
    ``experiments/run_spillpoint.jl``: 100 iterations, depth 10, c 30, ν 0, k_s 10, α_s 0.3, a
    10-particle search filter, constant dual step 1e4, λ_0 = 1000); the fields every dual-ascent planner
    has are :class:`~ccsbench_constrained.dual_ascent.DualAscentConfig`'s. ``k_state`` and
    ``alpha_state`` are the belief widening, ``search_particles`` the size of the search's filter."""

    budget_field: ClassVar[str] = "n_iterations"
    nonnegative: ClassVar[tuple[str, ...]] = (
        "exploration_constant", "nu", "k_action", "k_state", "dual_step", "init_lambda",
    )  # fmt: skip
    exponents: ClassVar[tuple[str, ...]] = ("alpha_action", "alpha_state")

    n_iterations: int | None = 100
    depth: int = 10
    exploration_constant: float = 30.0
    k_state: float = 10.0
    alpha_state: float = 0.3
    search_particles: int = 10

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.depth, int) or self.depth < 1:
            raise ValueError(f"depth: expected an integer >= 1, got {self.depth!r}")
        if not isinstance(self.search_particles, int) or self.search_particles < 1:
            raise ValueError(f"search_particles: expected an integer >= 1, got {self.search_particles!r}")


@dataclass(frozen=True)
class CPFTResult:
    """The decision of one search (as :class:`~ccsbench_constrained.cpomcpow.CPOMCPOWResult`); ``tree``
    is the search's tree (a ``structure()`` for :func:`ccsbench_core.planning.bounded_tree`)."""

    action: Hashable
    policy: tuple[int, ...]
    cost_memory: tuple[float, ...]
    lam: tuple[float, ...]
    tree: Any
    stats: dict[str, Any]


class ActionNodes:
    """The action nodes of a dual-ascent search tree (CPFT-DPW's, CPOMCP-DPW's, COBeTS'): visit count n,
    value q, cost estimates qc, label and stored transitions per node, each listed in its parent's
    ``children`` (which the tree keeps with its parent nodes); the fields :func:`action_policy_ucb` reads."""

    children: list[list[int]]

    def __init__(self, n_costs: int) -> None:
        self.zero: tuple[float, ...] = (0.0,) * n_costs
        self.n: list[int] = []
        self.q: list[float] = []
        self.qc: list[tuple[float, ...]] = []
        self.a_labels: list[Any] = []
        self.transitions: list[list[Any]] = []

    def add_action(self, parent: int, label: Any) -> int:
        """A new action node for ``label`` under node ``parent``; its index."""
        self.n.append(0)
        self.q.append(0.0)
        self.qc.append(self.zero)
        self.a_labels.append(label)
        self.transitions.append([])
        self.children[parent].append(len(self.n) - 1)
        return len(self.n) - 1

    def widen(
        self,
        parent: int,
        visits: int,
        labels: Callable[[], Sequence[Any]],
        enabled: bool,
        k: float,
        alpha: float,
        uniform: Callable[[], float],
    ) -> None:
        """Action widening at node ``parent`` after ``visits`` visits: when ``enabled``, one label drawn
        uniformly from ``labels()`` while the node has at most k·visits^α children; otherwise every label
        of ``labels()`` at the first visit (``labels`` is called only when a node is added)."""
        children = self.children[parent]
        if enabled:
            if len(children) <= k * visits**alpha:
                candidates = labels()
                self.add_action(parent, candidates[int(uniform() * len(candidates))])
        elif not children:
            for label in labels():
                self.add_action(parent, label)

    def update(self, node: int, q: float, qc: tuple[float, ...]) -> int:
        """One more visit of action node ``node`` with return ``q`` and cost returns ``qc``: n ← n + 1 and
        the running means q ← q + (q_new − q)/n, qc likewise; the new n."""
        n = self.n[node] + 1
        self.n[node] = n
        self.q[node] += (q - self.q[node]) / n
        self.qc[node] = tuple(old + (new - old) / n for old, new in zip(self.qc[node], qc, strict=True))
        return n


class _Tree(ActionNodes):
    """Belief nodes (particles, weights, visit count N, action children) and action nodes
    (:class:`ActionNodes`; stored transitions (child, r, c))."""

    def __init__(self, n_costs: int) -> None:
        super().__init__(n_costs)
        self.particles: list[list[Any]] = []
        self.weights: list[list[float] | None] = []
        self.total_n: list[int] = []
        self.children: list[list[int]] = []
        self.top_level_costs: dict[int, tuple[float, ...]] = {}

    def structure(self) -> dict[str, Any]:
        """The tree as the arguments of :func:`ccsbench_core.planning.bounded_tree` (:func:`tree_structure`;
        a transition's child read when indexed)."""
        transitions = self.transitions
        return tree_structure(
            self, LazySequence(lambda a: [child for child, _, _ in transitions[a]], len(transitions))
        )

    def add_belief(self, particles: list[Any], weights: list[float] | None) -> int:
        self.particles.append(particles)
        self.weights.append(weights)
        self.total_n.append(0)
        self.children.append([])
        return len(self.particles) - 1


def tree_structure(tree: Any, generated: Sequence[Sequence[int]]) -> dict[str, Any]:
    """The arguments of :func:`ccsbench_core.planning.bounded_tree` for a tree with the fields
    :func:`action_policy_ucb` reads (CPFT-DPW's, CPOMCP-DPW's) and the child nodes ``generated[a]`` of
    each action node, with the cost estimates qc as the action nodes' ``"qc"``."""
    return {
        "total_n": tree.total_n, "tried": tree.children, "n": tree.n, "v": tree.q, "a_labels": tree.a_labels,
        "generated": generated, "action_values": {"qc": tree.qc},
    }  # fmt: skip


def action_policy_ucb(tree: _Tree, b: int, lam: Sequence[float], c: float, nu: float) -> list[int]:
    """The nodes ``action_policy_UCB`` draws from (see the module docstring)."""
    N = tree.total_n[b]
    ltn = math.log(N) if N > 0 else -math.inf
    scores = []
    for node in tree.children[b]:
        n = tree.n[node]
        value = tree.q[node] - sum(lk * ck for lk, ck in zip(lam, tree.qc[node], strict=True))
        if n == 0 and ltn <= 0.0:
            score = value
        elif n == 0 and tree.q[node] == -math.inf:
            score = math.inf
        elif c > 0:
            score = value + c * math.sqrt(ltn / n) if n > 0 else math.inf
        else:
            score = value
        scores.append(score)
    best = max(scores)
    chosen = [node for node, s in zip(tree.children[b], scores, strict=True) if s == best]
    if nu > 0.0:
        chosen += [node for node, s in zip(tree.children[b], scores, strict=True) if 0 < best - s < nu]
    return chosen


class CPFTDPW:
    """CPFT-DPW over any ccsbench POMDP (module docstring); ``estimate`` is the per-state leaf value."""

    def __init__(self, pomdp: POMDP, config: CPFTConfig, estimate: LeafEstimator | None = None) -> None:
        if not isinstance(pomdp, POMDP):
            raise ValueError(f"pomdp: expected a ccsbench POMDP, got {type(pomdp).__name__}")
        self.pomdp = pomdp
        self.config = config
        self.estimate = estimate
        self.n_costs, self.cost_discount, self.initial_budget = constraint_terms(pomdp)
        self.lambda_max = lambda_clip(pomdp, self.initial_budget, config.lambda_max)
        # the search filter moves all particles of a node at once where the POMDP can (same draws as gen)
        self.batch_transitions = isinstance(pomdp, BatchTransitionModel)

    def search(
        self,
        particles: Sequence[Any],
        weights: Sequence[float] | np.ndarray | None,
        budget: Sequence[float],
        rng: np.random.Generator,
        tree_queries: int | None = None,
        cpu_seconds: float | None = None,
    ) -> CPFTResult:
        """Plan from the weighted particle belief under the remaining ``budget`` β̂ (one per cost)."""
        check_search_inputs(particles, budget, self.n_costs)
        queries, seconds = search_budget(
            tree_queries, cpu_seconds, self.config.n_iterations, self.config.cpu_seconds
        )
        if all(self.pomdp.is_terminal(s) for s in particles):
            raise ValueError("particles: every particle of the root belief is terminal: nothing to plan")
        tree = _Tree(self.n_costs)
        w = None if weights is None else [float(x) for x in np.asarray(weights, dtype=float)]
        root = tree.add_belief(list(particles), w)
        uniform = uniform_stream(rng)
        lam = [self.config.init_lambda] * self.n_costs
        start = time.process_time()

        def query() -> bool:
            self._simulate(tree, root, self.config.depth, rng, uniform, lam)
            return True

        done, _ = grow_with_dual_ascent(
            query,
            lambda: action_policy_ucb(tree, root, lam, 0.0, 0.0),
            tree.qc,
            lam,
            budget,
            alpha=self.config.dual_step,
            lam_max=self.lambda_max,
            uniform=uniform,
            queries=queries,
            seconds=seconds,
            start=start,
        )
        elapsed = time.process_time() - start
        policy = action_policy_ucb(tree, root, lam, 0.0, self.config.nu)
        chosen = policy[int(uniform() * len(policy))]
        cost_memory = policy_cost(policy, tree.top_level_costs, tree.zero)
        stats = {
            "tree_queries": done,
            "belief_nodes": len(tree.particles),
            "action_nodes": len(tree.n),
            "cpu_seconds": elapsed,
            "lambda": list(lam),
            "budget": list(budget),
            "policy": [repr(tree.a_labels[node]) for node in policy],
            "cost_memory": list(cost_memory),
            "root": [
                {"action": repr(tree.a_labels[i]), "n": tree.n[i], "q": tree.q[i], "qc": list(tree.qc[i])}
                for i in tree.children[root]
            ],
        }
        return CPFTResult(tree.a_labels[chosen], tuple(policy), cost_memory, tuple(lam), tree, stats)

    def _simulate(
        self,
        tree: _Tree,
        b: int,
        d: int,
        rng: np.random.Generator,
        uniform: Callable[[], float],
        lam: Sequence[float],
    ) -> tuple[float, tuple[float, ...]]:
        cfg, pomdp = self.config, self.pomdp
        particles = tree.particles[b]
        if all(pomdp.is_terminal(s) for s in particles):
            return 0.0, tree.zero
        if d == 0:
            return self._leaf(particles, tree.weights[b]), tree.zero
        tree.widen(
            b, tree.total_n[b], lambda: pomdp.belief_actions(particles),
            cfg.enable_action_pw, cfg.k_action, cfg.alpha_action, uniform,
        )  # fmt: skip
        acts = action_policy_ucb(tree, b, lam, cfg.exploration_constant, cfg.nu)
        sa = acts[int(uniform() * len(acts))]
        a = tree.a_labels[sa]
        transitions = tree.transitions[sa]
        if not transitions or len(transitions) <= cfg.k_state * tree.n[sa] ** cfg.alpha_state:
            bp_particles, bp_weights, r, c = self._belief_gen(particles, tree.weights[b], a, rng, uniform)
            child = tree.add_belief(bp_particles, bp_weights)
            transitions.append((child, r, c))
            value, cost_value = self._leaf(bp_particles, bp_weights), tree.zero
        else:
            child, r, c = transitions[int(uniform() * len(transitions))]
            value, cost_value = self._simulate(tree, child, d - 1, rng, uniform, lam)
        q = r + pomdp.discount * value
        qc = tuple(ck + self.cost_discount * cvk for ck, cvk in zip(c, cost_value, strict=True))
        n = tree.update(sa, q, qc)
        tree.total_n[b] += 1
        if d == cfg.depth:
            previous = tree.top_level_costs.get(sa)
            tree.top_level_costs[sa] = (
                c if previous is None else tuple(p + (ck - p) / n for p, ck in zip(previous, c, strict=True))
            )
        return q, qc

    def _leaf(self, particles: Sequence[Any], weights: Sequence[float] | None) -> float:
        """V̂(b): the (weighted) mean of the per-state leaf estimate over b's particles."""
        if self.estimate is None:
            return 0.0
        values = [self.estimate(s) for s in particles]
        if weights is None:
            return sum(values) / len(values)
        return sum(v * w for v, w in zip(values, weights, strict=True)) / sum(weights)

    def _belief_gen(
        self,
        particles: Sequence[Any],
        weights: Sequence[float] | None,
        action: Hashable,
        rng: np.random.Generator,
        uniform: Callable[[], float],
    ) -> tuple[list[Any], None, float, tuple[float, ...]]:
        """(b', r, c): s ~ b, (s', o, r, c) ~ G(s, a), b' = the bootstrap update of b by (a, o)."""
        pomdp = self.pomdp
        # terminal particles have no transition: the belief continues on the others (the caller made sure
        # there is one)
        live = [i for i, particle in enumerate(particles) if not pomdp.is_terminal(particle)]
        live_particles = [particles[i] for i in live]
        live_weights = None if weights is None else [weights[i] for i in live]
        if live_weights is not None and not sum(live_weights) > 0:
            live_weights = None
        s = root_sampler(live_particles, live_weights)(uniform())
        step = pomdp.gen(s, action, rng)
        observation, reward = step.observation, step.reward
        cost = step_cost(step) or (0.0,) * self.n_costs
        if self.batch_transitions:
            propagated = pomdp.propagate(live_particles, action, rng)  # type: ignore[attr-defined]
        else:
            propagated = [pomdp.gen(particle, action, rng).next_state for particle in live_particles]
        obs_weight = pomdp.obs_weight
        new_weights = [
            obs_weight(particle, action, sp, observation)
            for particle, sp in zip(live_particles, propagated, strict=True)
        ]
        if live_weights is not None:
            new_weights = [prior * w for prior, w in zip(live_weights, new_weights, strict=True)]
        return (
            _low_variance(propagated, new_weights, self.config.search_particles, uniform),
            None,
            reward,
            cost,
        )


def _low_variance(states: list[Any], weights: list[float], n: int, uniform: Callable[[], float]) -> list[Any]:
    """n states by low-variance resampling (one offset, n evenly spaced pointers); equal weights when
    every weight is zero."""
    total = sum(weights)
    if not total > 0.0:
        weights, total = [1.0] * len(states), float(len(states))
    step = total / n
    pointer = uniform() * step
    out, cumulative, i = [], weights[0], 0
    for _ in range(n):
        while pointer > cumulative and i < len(states) - 1:
            i += 1
            cumulative += weights[i]
        out.append(states[i])
        pointer += step
    return out
