"""CPOMCP-DPW: POMCP with double progressive widening and dual ascent on the cost multipliers.

Jamgochian, Corso & Kochenderfer (ICAPS 2023), the third planner of their CCS experiment, with the
semantics of ``CPOMCP.jl`` as committed in sisl/CPOMDPExperiments (``src/solver.jl``, ``simulate`` of
``CPOMCPDPWPlanner``; ``src/types.jl``). The tree alternates observation nodes h, each holding the states
that created it, and action nodes ha. One tree query samples s ~ b (a terminal sample is skipped without a
dual step) and descends with ``steps`` = ``max_depth``:

* (0, 0) when s is terminal or no steps are left;
* action widening: if |C(h)| <= k_a · N(h)^α_a, add a node for an action drawn uniformly from A(s)
  (repeats allowed, ``check_repeat_act = false``); without widening, all of A(s) at the first visit;
* N(h) += 1, then the action by the UCB rule of CPFT-DPW (:func:`~ccsbench_constrained.cpft.
  action_policy_ucb`, the same ``action_policy_UCB`` in the reference): q − λ·qc + c·sqrt(log N/n);
* observation widening: if the node has no transitions or |transitions(ha)| <= k_o · n(ha)^α_o, draw
  (s', o, r, c) ~ G(s, a) and add a new observation node holding s' (``check_repeat_obs = false``: every
  draw makes a node), valued by the leaf estimate (V̂(s'), 0); otherwise draw a stored transition h'
  uniformly, s' uniformly from its states, r = R(s, a, s'), c = c(s, a, s') and recurse (on a POMDP
  without ``reward(s, a, s')``, such as Tiger, the r and c of the draw that made h');
* R = r + γ·v, C = c + γ_c·cv; N(h) += 1 again (the reference counts a visit of h twice, before the
  selection and in the backup; kept, because N(h) enters the widening test and the exploration bonus),
  running means of n, q and qc; at the root the running mean of the immediate cost of each action.

Then, after every query, one dual ascent step at the root with the greedy rule and the decision, its
expected immediate cost and the budget update are those of CPOMCPOW and CPFT-DPW. Two consequences of the
reference's semantics worth knowing: a stored transition is replayed with its own s' whatever the current
s is (so R(s, a, s') and c(s, a, s') pair states of different histories; c can be negative on the CCS),
and an observation node never gathers more than the state that created it. Defaults are
``experiments/run_spillpoint.jl``'s: 100 tree queries, depth 10, c 30, ν 0, k_o 10, α_o 0.3, k_a 10,
α_a 0.5 (CPOMCPDPWSolver's defaults), dual step 1e4, λ_0 = 1000.
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ccsbench_constrained.cpft import ActionNodes, CPFTResult, action_policy_ucb, tree_structure
from ccsbench_constrained.dual_ascent import (
    DualAscentConfig,
    check_search_inputs,
    constraint_terms,
    grow_with_dual_ascent,
    lambda_clip,
    policy_cost,
    root_sample_query,
)
from ccsbench_core.planning import (
    AllSamplesTerminalError,
    LeafEstimator,
    root_sampler,
    search_budget,
    uniform_stream,
)
from ccsbench_core.pomdp import POMDP, step_cost

__all__ = ["CPOMCPDPW", "CPOMCPDPWConfig", "CPOMCPDPWTree"]


@dataclass(frozen=True)
class CPOMCPDPWConfig(DualAscentConfig):
    """Search parameters (CPOMCPDPWSolver names; defaults are ``experiments/run_spillpoint.jl``'s); the
    fields every dual-ascent planner has are :class:`~ccsbench_constrained.dual_ascent.DualAscentConfig`'s.
    ``c`` is the UCB exploration constant, ``k_observation`` and ``alpha_observation`` the observation
    widening."""

    budget_field: ClassVar[str] = "tree_queries"
    nonnegative: ClassVar[tuple[str, ...]] = (
        "c",
        "nu",
        "k_action",
        "k_observation",
        "dual_step",
        "init_lambda",
    )
    exponents: ClassVar[tuple[str, ...]] = ("alpha_action", "alpha_observation")

    tree_queries: int | None = 100
    max_depth: int = 10
    c: float = 30.0
    k_observation: float = 10.0
    alpha_observation: float = 0.3

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.max_depth, int) or self.max_depth < 1:
            raise ValueError(f"max_depth: expected an integer >= 1, got {self.max_depth!r}")


class CPOMCPDPWTree(ActionNodes):
    """Observation nodes (``states``, the ``edge_reward``/``edge_cost`` of the draw that made the node, visit
    count ``total_n``, action ``children``) and action nodes (:class:`~ccsbench_constrained.cpft.
    ActionNodes`; stored ``transitions`` to observation nodes), in flat lists; the field names are those
    :func:`~ccsbench_constrained.cpft.action_policy_ucb` reads."""

    def __init__(self, n_costs: int) -> None:
        super().__init__(n_costs)
        self.states: list[list[Any]] = [[]]
        self.edge_reward: list[float] = [0.0]
        self.edge_cost: list[tuple[float, ...]] = [self.zero]
        self.total_n: list[int] = [0]
        self.children: list[list[int]] = [[]]
        self.top_level_costs: dict[int, tuple[float, ...]] = {}

    def structure(self) -> dict[str, Any]:
        """The tree as the arguments of :func:`ccsbench_core.planning.bounded_tree` (observation nodes as
        its belief nodes), with the cost estimates qc as the action nodes' ``"qc"``."""
        return tree_structure(self, self.transitions)

    def add_observation(self, ha: int, state: Any, reward: float, cost: tuple[float, ...]) -> int:
        """A new observation node under ``ha`` holding ``state``, and the (r, c) of the edge that made it."""
        self.states.append([state])
        self.edge_reward.append(reward)
        self.edge_cost.append(cost)
        self.total_n.append(0)
        self.children.append([])
        self.transitions[ha].append(len(self.states) - 1)
        return len(self.states) - 1


class CPOMCPDPW:
    """CPOMCP-DPW over any ccsbench POMDP (module docstring); ``estimate`` is the leaf value V̂(s)."""

    def __init__(self, pomdp: POMDP, config: CPOMCPDPWConfig, estimate: LeafEstimator | None = None) -> None:
        if not isinstance(pomdp, POMDP):
            raise ValueError(f"pomdp: expected a ccsbench POMDP, got {type(pomdp).__name__}")
        self.pomdp = pomdp
        self.config = config
        self.estimate = estimate
        self.n_costs, self.cost_discount, self.initial_budget = constraint_terms(pomdp)
        self.lambda_max = lambda_clip(pomdp, self.initial_budget, config.lambda_max)
        self.transition_reward = _transition_reward(pomdp)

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
            tree_queries, cpu_seconds, self.config.tree_queries, self.config.cpu_seconds
        )
        sample_root = root_sampler(particles, weights)
        tree = CPOMCPDPWTree(self.n_costs)
        uniform = uniform_stream(rng)
        lam = [self.config.init_lambda] * self.n_costs
        start = time.process_time()
        done, terminal = grow_with_dual_ascent(
            root_sample_query(
                sample_root,
                self.pomdp.is_terminal,
                lambda s: self._simulate(tree, 0, s, self.config.max_depth, rng, uniform, lam),
                uniform,
            ),
            lambda: action_policy_ucb(tree, 0, lam, 0.0, 0.0),  # type: ignore[arg-type]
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
        if done == terminal:
            raise AllSamplesTerminalError(f"all {done} states sampled from the root belief were terminal")
        policy = action_policy_ucb(tree, 0, lam, 0.0, self.config.nu)  # type: ignore[arg-type]
        chosen = policy[int(uniform() * len(policy))]
        cost_memory = policy_cost(policy, tree.top_level_costs, tree.zero)
        stats = {
            "tree_queries": done,
            "terminal_root_samples": terminal,
            "observation_nodes": len(tree.states),
            "root_visits": tree.total_n[0],
            "action_nodes": len(tree.n),
            "cpu_seconds": elapsed,
            "lambda": list(lam),
            "budget": list(budget),
            "policy": [repr(tree.a_labels[node]) for node in policy],
            "cost_memory": list(cost_memory),
            "root": [
                {"action": repr(tree.a_labels[i]), "n": tree.n[i], "q": tree.q[i], "qc": list(tree.qc[i])}
                for i in tree.children[0]
            ],
        }
        return CPFTResult(tree.a_labels[chosen], tuple(policy), cost_memory, tuple(lam), tree, stats)

    def _simulate(
        self,
        tree: CPOMCPDPWTree,
        h: int,
        s: Any,
        steps: int,
        rng: np.random.Generator,
        uniform: Callable[[], float],
        lam: Sequence[float],
    ) -> tuple[float, tuple[float, ...]]:
        """One descent from observation node h with state s: (R, C) of the path below."""
        cfg, pomdp = self.config, self.pomdp
        if steps == 0 or pomdp.is_terminal(s):
            return 0.0, tree.zero
        tree.widen(
            h, tree.total_n[h], lambda: pomdp.actions(s),
            cfg.enable_action_pw, cfg.k_action, cfg.alpha_action, uniform,
        )  # fmt: skip
        tree.total_n[h] += 1
        acts = action_policy_ucb(tree, h, lam, cfg.c, cfg.nu)  # type: ignore[arg-type]
        ha = acts[int(uniform() * len(acts))]
        a = tree.a_labels[ha]
        transitions = tree.transitions[ha]
        if not transitions or len(transitions) <= cfg.k_observation * tree.n[ha] ** cfg.alpha_observation:
            step = pomdp.gen(s, a, rng)
            sp, r = step.next_state, step.reward
            c = step_cost(step) or tree.zero
            tree.add_observation(ha, sp, r, c)
            value = self.estimate(sp) if self.estimate is not None else 0.0
            cost_value = tree.zero
        else:
            child = transitions[int(uniform() * len(transitions))]
            held = tree.states[child]
            sp = held[int(uniform() * len(held))]
            if self.transition_reward is not None:
                r = self.transition_reward(s, a, sp)
                c = tuple(pomdp.costs(s, a, sp)) if self.n_costs else tree.zero  # type: ignore[attr-defined]
            else:
                r, c = tree.edge_reward[child], tree.edge_cost[child]
            value, cost_value = self._simulate(tree, child, sp, steps - 1, rng, uniform, lam)
        R = r + pomdp.discount * value
        C = tuple(ck + self.cost_discount * cvk for ck, cvk in zip(c, cost_value, strict=True))
        tree.total_n[h] += 1
        n = tree.update(ha, R, C)
        if steps == cfg.max_depth:
            previous = tree.top_level_costs.get(ha)
            tree.top_level_costs[ha] = (
                c if previous is None else tuple(p + (ck - p) / n for p, ck in zip(previous, c, strict=True))
            )
        return R, C


def _transition_reward(pomdp: POMDP) -> Callable[[Any, Any, Any], float] | None:
    """R(s, a, s') where the POMDP offers it as ``reward(s, a, s')`` (the CCS POMDP), else None."""
    reward = getattr(pomdp, "reward", None)
    if reward is None:
        return None
    try:
        parameters = inspect.signature(reward).parameters
    except (TypeError, ValueError):
        return None
    return reward if len(parameters) == 3 else None
