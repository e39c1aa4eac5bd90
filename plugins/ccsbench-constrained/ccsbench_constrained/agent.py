"""The agents of the dual-ascent planners: :class:`ConstrainedSearchAgent` (CPOMCPOW, CPFT-DPW, CPOMCP-DPW: a
particle-filter belief, the remaining cost budget, one search per decision) and :class:`COBeTSAgent`
(COBeTS: one search per option, the option run until it terminates).

The belief update is deferred to the next ``act()`` as in every :class:`~ccsbench_core.planning.
BeliefTrackingAgent`. With ``budget_update`` (the reference's CPOMCPOWBudgetUpdateWrapper) the remaining
budget β̂ is updated at the same moment, before the belief: β̂ ← max(0, (β̂ − E[c]) / γ_c) + eps(Float64),
E[c] the expected immediate cost of the policy the last search drew its action from.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Hashable
from typing import Any, Protocol

import numpy as np

from ccsbench_constrained.cpomcpow import updated_budget
from ccsbench_constrained.dual_ascent import BUDGET_FLOOR, constraint_terms
from ccsbench_constrained.options import OptionRun
from ccsbench_core.agent import Budget
from ccsbench_core.beliefs import BeliefUpdater
from ccsbench_core.planning import TREE_INFO, BeliefTrackingAgent, bounded_tree, tree_bytes
from ccsbench_core.pomdp import POMDP, step_cost

__all__ = [
    "COST_DRAWS",
    "COBeTSAgent",
    "ConstrainedPlanner",
    "ConstrainedSearchAgent",
    "expected_step_cost",
    "options_budget",
    "recorded_tree",
]

#: Draws from the belief behind the expected cost of a step (``cspillpoint.jl`` l. 48-52).
COST_DRAWS = 100


class ConstrainedPlanner(Protocol):
    """What the agent needs of a planner: the constraint's initial budgets and cost discount, and a search
    from a weighted particle belief under a remaining budget whose result has ``action``, ``cost_memory``
    (the expected immediate cost of the decision), ``policy`` (the root action nodes the action was drawn
    from, uniformly), the final multipliers ``lam``, the ``tree`` (its ``structure()``) and ``stats``."""

    initial_budget: tuple[float, ...]
    cost_discount: float

    def search(
        self,
        particles: Any,
        weights: Any,
        budget: Any,
        rng: np.random.Generator,
        tree_queries: int | None = None,
        cpu_seconds: float | None = None,
    ) -> Any: ...


class ConstrainedSearchAgent(BeliefTrackingAgent):
    """Acts by a dual-ascent planner from a particle belief maintained by ``updater`` and a remaining cost
    budget. ``record_tree`` > 0 keeps that many nodes of each decision's search tree in its info
    (``info["tree"]``, :func:`recorded_tree`: the cost estimates, the root policy and λ included), after
    the search: it changes no decision, and 0 costs nothing."""

    def __init__(
        self,
        planner: ConstrainedPlanner,
        updater: BeliefUpdater,
        budget: Budget,
        rng: np.random.Generator,
        budget_update: bool = True,
        record_tree: int = 0,
    ) -> None:
        super().__init__(updater, budget, rng)
        self.planner = planner
        self.budget_update = budget_update
        self.remaining: tuple[float, ...] = planner.initial_budget
        self._cost_memory: tuple[float, ...] | None = None
        self.record_tree = int(record_tree)

    def absorb(self, action: Hashable, observation: Hashable) -> None:
        """Update the remaining budget (when enabled, after a search), then the belief."""
        if self.budget_update and self._cost_memory is not None:
            self.remaining = updated_budget(self.remaining, self._cost_memory, self.planner.cost_discount)
        super().absorb(action, observation)

    def decide(self) -> tuple[Hashable, dict[str, Any]]:
        """The planner's draw from the updated belief under the remaining budget, with its statistics."""
        result = self.planner.search(
            self.belief.particles,
            self.belief.weights,
            self.remaining,
            self.rng,
            tree_queries=self.budget.tree_queries,
            cpu_seconds=self.search_cpu_seconds(),
        )
        self._cost_memory = result.cost_memory
        info = {
            "action": repr(result.action),
            "belief_update_seconds": self.update_seconds,
            "belief": self.belief_info(),
            "belief_particles": len(self.belief),
            "remaining_budget": list(self.remaining),
            "search": result.stats,
        }
        if self.record_tree:
            info[TREE_INFO] = self.tree_record(result, tree_bytes(info))
        return result.action, info

    def tree_record(self, result: Any, max_bytes: int | None = None) -> dict[str, Any]:
        """The bounded copy of a search ``result``'s tree that a decision keeps when ``record_tree`` > 0
        (:func:`recorded_tree`), within ``max_bytes`` of JSON (the decision passes
        :func:`~ccsbench_core.planning.tree_bytes` of the rest of its info)."""
        return recorded_tree(result, self.record_tree, max_bytes)


def recorded_tree(result: Any, max_nodes: int, max_bytes: int | None = None) -> dict[str, Any]:
    """The bounded tree (:func:`ccsbench_core.planning.bounded_tree`) of a constrained search's
    ``result``: each action node with its cost estimates ``"qc"``, each root action node with its
    probability ``"p"`` under the policy the decision was drawn from (uniform over ``result.policy``),
    and the root with the final multipliers ``"lambda"``; at most ``max_nodes`` nodes and ``max_bytes``
    bytes of JSON."""
    structure = result.tree.structure()
    draws = Counter(result.policy)
    probability: list[float | None] = [None] * len(structure["n"])
    for node in structure["tried"][0]:
        probability[node] = draws[node] / len(result.policy)
    structure["action_values"] = structure["action_values"] | {"p": probability}
    return bounded_tree(
        **structure, max_nodes=max_nodes, root_values={"lambda": list(result.lam)}, max_bytes=max_bytes
    )


def expected_step_cost(
    pomdp: POMDP, belief: Any, action: Hashable, rng: np.random.Generator, draws: int = COST_DRAWS
) -> tuple[float, ...]:
    """E_b[c(s, a, s')] by ``draws`` draws s ~ b with replacement and s' ~ T(s, a): the cost of a step of
    the belief MDP that COBeTS charges against its budget (the reference's ``costs(m, b, a)``)."""
    total = [0.0] * constraint_terms(pomdp)[0]
    for state in belief.sample_many(rng, draws):
        cost = step_cost(pomdp.gen(state, action, rng))
        for k, ck in enumerate(cost):
            total[k] += ck
    return tuple(t / draws for t in total)


def options_budget(
    budget: tuple[float, ...], cost: tuple[float, ...], cost_discount: float
) -> tuple[float, ...]:
    """COTSPlanner's update after each executed step: β̂ ← max(eps(Float64), (β̂ − E_b[c]) / γ_c)."""
    return tuple(max(BUDGET_FLOOR, (b - c) / cost_discount) for b, c in zip(budget, cost, strict=True))


class COBeTSAgent(BeliefTrackingAgent):
    """Acts by COBeTS (:class:`~ccsbench_constrained.cobets.COBeTS`): a search from the updated belief
    chooses an option whenever none runs or the running one has terminated (``OptionsPolicy``); the
    option gives the primitive action at the current belief. After every step, with ``budget_update``,
    the remaining budget β̂ ← max(eps, (β̂ − E_b[c(s, a, s')]) / γ_c) (:func:`expected_step_cost`
    with ``cost_draws`` draws). ``record_tree`` > 0 keeps that many nodes of each search's tree in the
    info of the decision that ran it."""

    def __init__(
        self,
        planner: Any,
        updater: BeliefUpdater,
        budget: Budget,
        rng: np.random.Generator,
        budget_update: bool = True,
        cost_draws: int = COST_DRAWS,
        record_tree: int = 0,
    ) -> None:
        super().__init__(updater, budget, rng)
        self.planner = planner
        self.budget_update = budget_update
        self.cost_draws = int(cost_draws)
        self.record_tree = int(record_tree)
        self.remaining: tuple[float, ...] = planner.initial_budget
        self.run: OptionRun | None = None

    def decide(self) -> tuple[Hashable, dict[str, Any]]:
        """A new option when none runs (a search), then the running option's action at the belief."""
        info: dict[str, Any] = {"belief_update_seconds": self.update_seconds, "belief": self.belief_info()}
        info["remaining_budget"] = list(self.remaining)
        new_option = self.run is None or self.run.terminated
        if new_option:
            result = self.planner.search(
                self.belief,
                self.remaining,
                self.rng,
                tree_queries=self.budget.tree_queries,
                cpu_seconds=self.search_cpu_seconds(),
            )
            self.run = OptionRun(result.option, self.planner.pomdp)
            info["search"] = result.stats
        assert self.run is not None
        action = self.run.next_action(self.belief, self.rng)
        if self.budget_update and self.remaining:
            cost = expected_step_cost(self.planner.pomdp, self.belief, action, self.rng, self.cost_draws)
            self.remaining = options_budget(self.remaining, cost, self.planner.cost_discount)
            info["expected_cost"] = list(cost)
        info |= {
            "action": repr(action),
            "option": self.run.option.label,
            "new_option": new_option,
            "option_step": self.run.steps,
        }
        if new_option and self.record_tree:  # last, so that it fits what the rest of the info leaves
            info[TREE_INFO] = recorded_tree(result, self.record_tree, tree_bytes(info))
        return action, info
