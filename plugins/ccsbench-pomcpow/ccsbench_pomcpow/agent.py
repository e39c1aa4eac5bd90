"""The POMCPOW agent: a particle-filter belief plus one POMCPOW search per decision.

``observe(a, o)`` records the pair; the next ``act()`` first updates the belief with it (so the CPU
budget of a decision covers its belief update, as :class:`~ccsbench_core.agent.Budget` requires), then
searches from the updated belief with what is left of the budget: root states are drawn from the
belief by weight.
"""

from __future__ import annotations

import time
from collections.abc import Hashable
from typing import Any

import numpy as np

from ccsbench_core.agent import Agent, Budget
from ccsbench_core.beliefs import BeliefUpdater
from ccsbench_pomcpow.search import POMCPOW


class POMCPOWAgent(Agent):
    """Acts by POMCPOW from a particle belief maintained by ``updater``.

    ``budget.tree_queries`` / ``budget.cpu_seconds``, when given, replace the planner's configured
    budget for every decision; the CPU budget is shared by the belief update and the search.
    """

    def __init__(
        self,
        planner: POMCPOW,
        updater: BeliefUpdater,
        budget: Budget,
        rng: np.random.Generator,
    ) -> None:
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
        if not isinstance(budget, Budget):
            raise ValueError(f"budget: expected a ccsbench Budget, got {type(budget).__name__}")
        self.planner = planner
        self.updater = updater
        self.budget = budget
        self.rng = rng
        self.belief = updater.initial_belief(rng)
        self._pending: tuple[Hashable, Hashable] | None = None
        self._info: dict[str, Any] = {}

    def act(self) -> Hashable:
        """Update the belief with the last observation, then return POMCPOW's choice."""
        start = time.process_time()
        if self._pending is not None:
            action, observation = self._pending
            self._pending = None
            self.belief = self.updater.update(self.belief, action, observation, self.rng)
        update_seconds = time.process_time() - start
        seconds = self.budget.cpu_seconds
        if seconds is not None:
            seconds = max(seconds - update_seconds, 1e-6)
        result = self.planner.search(
            self.belief.particles,
            self.belief.weights,
            self.rng,
            tree_queries=self.budget.tree_queries,
            cpu_seconds=seconds,
        )
        self._info = {
            "action": repr(result.action),
            "belief_update_seconds": update_seconds,
            "belief": _jsonable(self.belief.info),
            "belief_particles": len(self.belief),
            "search": result.stats,
        }
        return result.action

    def observe(self, action: Hashable, observation: Hashable) -> None:
        """Record (action, observation); the belief is updated at the start of the next act()."""
        self._pending = (action, observation)

    @property
    def info(self) -> dict[str, Any]:
        """Belief health (filter info, update time) and tree statistics of the last decision."""
        return self._info


def _jsonable(value: Any) -> Any:
    """``value`` with numpy scalars and tuples turned into JSON types (info must serialise)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value
