"""The POMCPOW agent: a particle-filter belief plus one POMCPOW search per decision.

The deferred belief update and its CPU accounting are :class:`~ccsbench_core.planning.BeliefTrackingAgent`'s:
``observe(a, o)`` records the pair, the next ``act()`` first updates the belief with it (so the CPU budget of
a decision covers its belief update, as :class:`~ccsbench_core.agent.Budget` requires), then searches from
the updated belief with what is left of the budget: root states are drawn from the belief by weight.
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import Any

import numpy as np

from ccsbench_core.agent import Budget
from ccsbench_core.beliefs import BeliefUpdater
from ccsbench_core.planning import TREE_INFO, BeliefTrackingAgent, bounded_tree, tree_bytes
from ccsbench_pomcpow.search import POMCPOW

__all__ = ["POMCPOWAgent"]


class POMCPOWAgent(BeliefTrackingAgent):
    """Acts by POMCPOW from a particle belief maintained by ``updater``.

    ``budget.tree_queries`` / ``budget.cpu_seconds``, when given, replace the planner's configured
    budget for every decision; the CPU budget is shared by the belief update and the search.
    ``record_tree`` > 0 keeps that many nodes of each decision's search tree in its info
    (``info["tree"]``, :func:`ccsbench_core.planning.bounded_tree`), after the search: it changes no
    decision, and 0 costs nothing.
    """

    def __init__(
        self,
        planner: POMCPOW,
        updater: BeliefUpdater,
        budget: Budget,
        rng: np.random.Generator,
        record_tree: int = 0,
    ) -> None:
        super().__init__(updater, budget, rng)
        self.planner = planner
        self.record_tree = int(record_tree)

    def decide(self) -> tuple[Hashable, dict[str, Any]]:
        """POMCPOW's choice from the updated belief, with the belief's health and the tree statistics."""
        result = self.planner.search(
            self.belief.particles,
            self.belief.weights,
            self.rng,
            tree_queries=self.budget.tree_queries,
            cpu_seconds=self.search_cpu_seconds(),
        )
        info = {
            "action": repr(result.action),
            "belief_update_seconds": self.update_seconds,
            "belief": self.belief_info(),
            "belief_particles": len(self.belief),
            "search": result.stats,
        }
        if self.record_tree:
            info[TREE_INFO] = self.tree_record(result, tree_bytes(info))
        return result.action, info

    def tree_record(self, result: Any, max_bytes: int | None = None) -> dict[str, Any]:
        """The bounded copy of a search ``result``'s tree that a decision keeps when ``record_tree`` > 0:
        :func:`~ccsbench_core.planning.bounded_tree` of its nodes, read lazily, within ``max_bytes`` of JSON
        (the decision passes :func:`~ccsbench_core.planning.tree_bytes` of the rest of its info)."""
        return bounded_tree(
            **result.tree.structure(lazy=True), max_nodes=self.record_tree, max_bytes=max_bytes
        )
