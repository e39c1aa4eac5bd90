"""COBeTS: constrained options belief tree search (Jamgochian et al., ICRA 2024, arXiv 2310.20054).

The semantics of ``COTS.jl`` in sisl/COBTSExperiments (``cots_solver.jl``, ``cots_types.jl``,
``cobts.jl``, ``option_gen.jl``), with the options of :mod:`ccsbench_constrained.options`. The search is
DPW on the belief MDP whose states are particle beliefs of the search filter, with options for actions:

* simulate(b, d): (0, 0) when every particle of b is terminal; (V̂(b), 0) at d <= 0;
* the options of b: without action widening all of :func:`~ccsbench_constrained.options.
  generate_options` at the first visit; with it, one drawn uniformly while |C(b)| <= k_a · N(b)^α_a;
* the option by the UCB rule of CPFT-DPW (:func:`~ccsbench_constrained.cpft.action_policy_ucb`):
  q − λ·qc + c·sqrt(log N / n), a uniform draw among the maximisers (and those within ν);
* state widening: while the transitions of (b, o) number <= k_s · n(b, o)^α_s (or there is none), the
  option runs from b on the belief MDP: b_1 = τ(b, a_1) with its reward r_1 and cost c_1 (s ~ b,
  (s', z, r, c) ~ G(s, a), b' the search filter's update of b by (a, z)), then while the option has
  not terminated, d − k >= 0 and b_k is not terminal, a_{k+1} at b_k and b_{k+1} = τ(b_k, a_{k+1});
  the option's reward and cost are R = Σ_{j<k} γ^j r_{j+1} and C = Σ_{j<k} γ^j c_{j+1} over its k
  steps; the new node b_k is valued V̂(b_k) and stored with (R, C, k); otherwise a stored
  (b_k, R, C, k) is drawn uniformly and the search recurses on simulate(b_k, d − k);
* the backup q = R + γ^k·v, qc = C + γ^k·cv, running means of n, q and qc;
* after each iteration one dual ascent step at the root, λ ← clip(λ + α·(qc(o*) − β̂), 0, λ_max), o*
  a uniform draw among the greedy (c = 0, ν = 0) maximisers; λ starts at ``init_lambda`` (0 in the
  reference: ``init_λ = nothing``) and λ_max is infinite (``max_clip = Inf``);
* the decision (``return_safe_action = true`` in the experiment, ``final = "safe"``): the root option
  of largest q among those with qc <= β̂ (all costs), the first in order on ties; when none is
  feasible, the one of least Σ_k max(qc_k − β̂_k, 0); ``final = "ucb"`` draws from the greedy rule
  with ν instead (the stochastic mixture of CPFT-DPW).

The leaf value V̂ is the reference's ``QMDP_V`` on a belief: λ_trapped · 0.9 · min over b's particles
of max(0, C(s) − V_trapped(s) − V_exited(s)) on the CCS POMDP (``leaf="qmdp"``), else 0.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ccsbench_constrained.cpft import ActionNodes, action_policy_ucb, tree_structure
from ccsbench_constrained.dual_ascent import (
    DualAscentConfig,
    check_search_inputs,
    constraint_terms,
    grow_with_dual_ascent,
)
from ccsbench_constrained.options import SAFE_FRACTION, Option, OptionRun, generate_options, state_room
from ccsbench_core.beliefs import BeliefUpdater, ParticleBelief
from ccsbench_core.ccs import SpillpointPOMDP
from ccsbench_core.planning import LazySequence, search_budget, uniform_stream
from ccsbench_core.pomdp import POMDP, step_cost

__all__ = [
    "FINALS",
    "LEAVES",
    "COBeTS",
    "COBeTSConfig",
    "COBeTSResult",
    "OptionTree",
    "qmdp_leaf",
    "safe_action_policy",
]

#: The decision rules at the root: the reference's safe action, or a draw from the greedy λ-rule.
FINALS = ("safe", "ucb")
#: The leaf values: the reference's QMDP_V on a belief, or zero (``zero_V``).
LEAVES = ("qmdp", "zero")


@dataclass(frozen=True)
class COBeTSConfig(DualAscentConfig):
    """Search parameters (COTSSolver names; defaults are sisl/COBTSExperiments'
    ``experiments/run_spillpoint.jl`` l. 23-32 and 168-176: 100 iterations, depth 25, c 30, ν 0,
    k_s 5, α_s 0.25, no action widening, constant dual step 1e4, λ_0 = 0, no clip, the safe final
    rule, the QMDP leaf). The fields every dual-ascent planner has are
    :class:`~ccsbench_constrained.dual_ascent.DualAscentConfig`'s."""

    budget_field: ClassVar[str] = "n_iterations"
    nonnegative: ClassVar[tuple[str, ...]] = (
        "exploration_constant", "nu", "k_action", "k_state", "dual_step", "init_lambda",
    )  # fmt: skip
    exponents: ClassVar[tuple[str, ...]] = ("alpha_action", "alpha_state")

    n_iterations: int | None = 100
    depth: int = 25
    exploration_constant: float = 30.0
    k_state: float = 5.0
    alpha_state: float = 0.25
    enable_action_pw: bool = False
    init_lambda: float = 0.0
    lambda_max: float | None = math.inf
    final: str = "safe"
    leaf: str = "qmdp"

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.depth, int) or self.depth < 1:
            raise ValueError(f"depth: expected an integer >= 1, got {self.depth!r}")
        if self.final not in FINALS:
            raise ValueError(f"final: expected one of {list(FINALS)}, got {self.final!r}")
        if self.leaf not in LEAVES:
            raise ValueError(f"leaf: expected one of {list(LEAVES)}, got {self.leaf!r}")


@dataclass(frozen=True)
class COBeTSResult:
    """The decision of one search: the ``option`` to start, the root ``policy`` it was chosen from (one
    node for the safe rule), the final multipliers ``lam``, the ``tree`` and its ``stats``."""

    option: Option
    policy: tuple[int, ...]
    lam: tuple[float, ...]
    tree: OptionTree
    stats: dict[str, Any]


class OptionTree(ActionNodes):
    """Belief nodes (search-filter beliefs, visit count N, option children) and option nodes
    (:class:`~ccsbench_constrained.cpft.ActionNodes` labelled with their option; stored transitions
    (child, R, C, k)); the fields :func:`action_policy_ucb` reads."""

    def __init__(self, n_costs: int) -> None:
        super().__init__(n_costs)
        self.beliefs: list[ParticleBelief] = []
        self.total_n: list[int] = []
        self.children: list[list[int]] = []

    def add_belief(self, belief: ParticleBelief) -> int:
        self.beliefs.append(belief)
        self.total_n.append(0)
        self.children.append([])
        return len(self.beliefs) - 1

    def structure(self) -> dict[str, Any]:
        """The tree as the arguments of :func:`ccsbench_core.planning.bounded_tree`."""
        transitions = self.transitions
        return tree_structure(self, LazySequence(lambda a: [t[0] for t in transitions[a]], len(transitions)))


def safe_action_policy(tree: OptionTree, b: int, budget: Sequence[float]) -> int:
    """``safe_action_policy``: argmax q over the children of b with qc_k <= β̂_k for every k (the first
    on ties), else argmin Σ_k max(qc_k − β̂_k, 0) (the first on ties)."""
    nodes = tree.children[b]
    feasible = [a for a in nodes if all(c <= beta for c, beta in zip(tree.qc[a], budget, strict=True))]
    if feasible:
        return max(feasible, key=lambda a: (tree.q[a], -nodes.index(a)))
    excess = [sum(max(c - beta, 0.0) for c, beta in zip(tree.qc[a], budget, strict=True)) for a in nodes]
    return nodes[excess.index(min(excess))]


def qmdp_leaf(pomdp: POMDP) -> Callable[[ParticleBelief], float] | None:
    """The reference's ``QMDP_V`` on a belief: λ_trapped · 0.9 · min_i max(0, C(s_i) − V_trapped(s_i) −
    V_exited(s_i)) over the belief's particles on the CCS POMDP; None (V̂ = 0) elsewhere."""
    if not isinstance(pomdp, SpillpointPOMDP):
        return None
    factor = pomdp.config.lambda_trapped * SAFE_FRACTION

    def estimate(belief: ParticleBelief) -> float:
        return factor * min(state_room(pomdp, s) for s in belief.particles)

    return estimate


class COBeTS:
    """COBeTS over any ccsbench POMDP (module docstring); ``search_filter`` is the belief updater of the
    belief MDP (the reference's 100-particle SIR filter)."""

    def __init__(self, pomdp: POMDP, config: COBeTSConfig, search_filter: BeliefUpdater) -> None:
        if not isinstance(pomdp, POMDP):
            raise ValueError(f"pomdp: expected a ccsbench POMDP, got {type(pomdp).__name__}")
        self.pomdp = pomdp
        self.config = config
        self.search_filter = search_filter
        self.estimate = qmdp_leaf(pomdp) if config.leaf == "qmdp" else None
        self.n_costs, self.cost_discount, self.initial_budget = constraint_terms(pomdp)
        clip = math.inf if config.lambda_max is None else config.lambda_max
        self.lambda_max = (clip,) * self.n_costs

    def search(
        self,
        belief: ParticleBelief,
        budget: Sequence[float],
        rng: np.random.Generator,
        tree_queries: int | None = None,
        cpu_seconds: float | None = None,
    ) -> COBeTSResult:
        """Plan from ``belief`` under the remaining ``budget`` β̂ (one per cost): the option to start."""
        check_search_inputs(belief.particles, budget, self.n_costs)
        if self._terminal(belief):
            raise ValueError("belief: every particle of the root belief is terminal: nothing to plan")
        queries, seconds = search_budget(
            tree_queries, cpu_seconds, self.config.n_iterations, self.config.cpu_seconds
        )
        tree = OptionTree(self.n_costs)
        root = tree.add_belief(belief)
        uniform = uniform_stream(rng)
        lam = [self.config.init_lambda] * self.n_costs
        start = time.process_time()

        def query() -> bool:
            self._simulate(tree, root, self.config.depth, rng, uniform, lam)
            return True

        done, _ = grow_with_dual_ascent(
            query,
            lambda: action_policy_ucb(tree, root, lam, 0.0, 0.0),  # type: ignore[arg-type]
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
        policy = self._final(tree, root, lam, budget)
        chosen = policy[int(uniform() * len(policy))] if len(policy) > 1 else policy[0]
        stats = {
            "tree_queries": done,
            "belief_nodes": len(tree.beliefs),
            "option_nodes": len(tree.n),
            "cpu_seconds": time.process_time() - start,
            "lambda": list(lam),
            "budget": list(budget),
            "option": tree.a_labels[chosen].label,
            "policy": [tree.a_labels[node].label for node in policy],
            "root": [
                {"action": tree.a_labels[i].label, "n": tree.n[i], "q": tree.q[i], "qc": list(tree.qc[i])}
                for i in tree.children[root]
            ],
        }
        return COBeTSResult(tree.a_labels[chosen], tuple(policy), tuple(lam), tree, stats)

    def _final(self, tree: OptionTree, root: int, lam: Sequence[float], budget: Sequence[float]) -> list[int]:
        """The root nodes the decision is drawn from: the safe action, or the greedy λ-rule with ν."""
        if self.config.final == "safe":
            return [safe_action_policy(tree, root, budget)]
        return action_policy_ucb(tree, root, lam, 0.0, self.config.nu)  # type: ignore[arg-type]

    def _terminal(self, belief: ParticleBelief) -> bool:
        return all(self.pomdp.is_terminal(s) for s in belief.particles)

    def _leaf(self, belief: ParticleBelief) -> float:
        return 0.0 if self.estimate is None else self.estimate(belief)

    def _simulate(
        self,
        tree: OptionTree,
        b: int,
        d: int,
        rng: np.random.Generator,
        uniform: Callable[[], float],
        lam: Sequence[float],
    ) -> tuple[float, tuple[float, ...]]:
        cfg = self.config
        belief = tree.beliefs[b]
        if self._terminal(belief):
            return 0.0, tree.zero
        if d <= 0:
            return self._leaf(belief), tree.zero
        self._widen(tree, b, uniform)
        acts = action_policy_ucb(tree, b, lam, cfg.exploration_constant, cfg.nu)  # type: ignore[arg-type]
        sa = acts[int(uniform() * len(acts))]
        transitions = tree.transitions[sa]
        if not transitions or len(transitions) <= cfg.k_state * tree.n[sa] ** cfg.alpha_state:
            end, r, c, k = self._run_option(tree.a_labels[sa], belief, d, rng)
            child = tree.add_belief(end)
            transitions.append((child, r, c, k))
            value, cost_value = self._leaf(end), tree.zero
        else:
            child, r, c, k = transitions[int(uniform() * len(transitions))]
            value, cost_value = self._simulate(tree, child, d - k, rng, uniform, lam)
        discount_k = self.pomdp.discount**k
        q = r + discount_k * value
        qc = tuple(ck + self.cost_discount**k * cvk for ck, cvk in zip(c, cost_value, strict=True))
        tree.update(sa, q, qc)
        tree.total_n[b] += 1
        return q, qc

    def _widen(self, tree: OptionTree, b: int, uniform: Callable[[], float]) -> None:
        """Add options to b: all at the first visit, or one drawn uniformly under action widening."""
        cfg, particles = self.config, tree.beliefs[b].particles
        tree.widen(
            b, tree.total_n[b], lambda: generate_options(self.pomdp, particles),
            cfg.enable_action_pw, cfg.k_action, cfg.alpha_action, uniform,
        )  # fmt: skip

    def _run_option(
        self, option: Option, belief: ParticleBelief, d: int, rng: np.random.Generator
    ) -> tuple[ParticleBelief, float, tuple[float, ...], int]:
        """(b_k, R, C, k): the option run from ``belief`` on the belief MDP (module docstring)."""
        run = OptionRun(option, self.pomdp)
        gamma, gamma_c = self.pomdp.discount, self.cost_discount
        current, r, c = self._belief_step(belief, run.next_action(belief, rng), rng)
        k = 1
        while not run.terminated and d - k >= 0 and not self._terminal(current):
            current, r_add, c_add = self._belief_step(current, run.next_action(current, rng), rng)
            r += r_add * gamma**k
            c = tuple(ck + add * gamma_c**k for ck, add in zip(c, c_add, strict=True))
            k += 1
        return current, r, c, k

    def _belief_step(
        self, belief: ParticleBelief, action: Hashable, rng: np.random.Generator
    ) -> tuple[ParticleBelief, float, tuple[float, ...]]:
        """τ(b, a): s ~ b, (s', z, r, c) ~ G(s, a), b' = the search filter's update of b by (a, z)."""
        state = belief.sample(rng)
        step = self.pomdp.gen(state, action, rng)
        cost = step_cost(step) or (0.0,) * self.n_costs
        after = self.search_filter.update(belief, action, step.observation, rng)
        return after, step.reward, cost
