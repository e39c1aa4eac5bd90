"""The best-guess MDP agent of the paper: one posterior sample treated as the truth, planned with UCT.

Episode flow:

1. On the CCS POMDP the first action is ``Drill(drill_location)``; its observation updates the particle
   belief (the SIR filter for a ReplayModel). On other POMDPs the guess comes from the initial belief.
2. The agent then draws one state ŝ from the belief and from then on treats it as the true state: it
   plans every step with UCT from ŝ and advances ŝ through the generative model with the action taken
   (the CCS transitions are deterministic given θ, so ŝ follows the guessed θ exactly). Later
   observations no longer change ŝ.
3. As soon as an observation raises the leak alarm (:func:`~ccsbench_core.planning.leak_alarm`), the agent
   stops, if ``Stop()`` is legal.

The deferred update and its CPU accounting are :class:`~ccsbench_core.planning.BeliefTrackingAgent`'s: the
next ``act`` absorbs the observation, so the CPU budget of a decision covers it.
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import Any

import numpy as np

from ccsbench_core.agent import Budget
from ccsbench_core.beliefs import BeliefUpdater
from ccsbench_core.planning import TREE_INFO, BeliefTrackingAgent, bounded_tree, tree_bytes
from ccsbench_core.pomdp import POMDP
from ccsbench_mcts.uct import UCT

__all__ = ["BestGuessMDPAgent"]


class BestGuessMDPAgent(BeliefTrackingAgent):
    """Drill, update, guess once, then UCT on the guess; see the module docstring.

    ``first_action`` is played before any guess is drawn (``Drill(0.5)`` on CCS; ``None`` to draw the
    guess from the initial belief); ``stop_action`` is played after a leak alarm (``None``: never).
    ``record_tree`` > 0 keeps that many nodes of each UCT decision's tree in its info (``info["tree"]``,
    :func:`ccsbench_core.planning.bounded_tree` with state nodes), after the search: it changes no
    decision, and 0 costs nothing.
    """

    def __init__(
        self,
        pomdp: POMDP,
        planner: UCT,
        updater: BeliefUpdater,
        budget: Budget,
        rng: np.random.Generator,
        first_action: Hashable | None = None,
        stop_action: Hashable | None = None,
        record_tree: int = 0,
    ) -> None:
        super().__init__(updater, budget, rng)
        self.pomdp = pomdp
        self.planner = planner
        self.first_action = first_action
        self.stop_action = stop_action
        self.guess: Hashable | None = None
        self.record_tree = int(record_tree)

    def decide(self) -> tuple[Hashable, dict[str, Any]]:
        """The first action, Stop after an alarm, or UCT's choice on the guess."""
        if self.guess is None and self.first_action is not None and self.decisions == 1:
            return self.first_action, {"phase": "first-action", "action": repr(self.first_action)}
        if self.guess is None:
            self.guess = self.belief.sample(self.rng)
        if self.alarm and self.stop_action is not None and self._legal(self.stop_action):
            return self.stop_action, {"phase": "stop-after-leak", "action": repr(self.stop_action)}
        if self.pomdp.is_terminal(self.guess):
            # The guess ended while the true episode goes on: the model and the truth disagree.
            if self.stop_action is None:
                raise RuntimeError(f"the guessed state {self.guess!r} is terminal: nothing to plan")
            return self.stop_action, {"phase": "stop-guess-terminal", "action": repr(self.stop_action)}
        result = self.planner.search(
            self.guess,
            self.rng,
            iterations=self.budget.tree_queries,
            cpu_seconds=self.search_cpu_seconds(),
            keep_successors=self.record_tree > 0,
        )
        info = {
            "phase": "uct",
            "action": repr(result.action),
            "belief_update_seconds": self.update_seconds,
            "belief": self.belief_info(),
            "guess": repr(self.guess),
            "search": result.stats,
        }
        if self.record_tree:
            info[TREE_INFO] = self.tree_record(result, tree_bytes(info))
        return result.action, info

    def tree_record(self, result: Any, max_bytes: int | None = None) -> dict[str, Any]:
        """The bounded copy of a UCT search ``result``'s tree that a decision keeps when ``record_tree`` >
        0: :func:`~ccsbench_core.planning.bounded_tree` of its state and action nodes, within ``max_bytes``
        of JSON (the decision passes :func:`~ccsbench_core.planning.tree_bytes` of the rest of its info)."""
        return bounded_tree(**result.tree.structure(), max_nodes=self.record_tree, max_bytes=max_bytes)

    def absorb(self, action: Hashable, observation: Hashable) -> None:
        """Belief update before the guess is drawn; afterwards the guess follows the model."""
        if self.guess is None:
            super().absorb(action, observation)
        elif not self.pomdp.is_terminal(self.guess):
            self.guess = self.pomdp.gen(self.guess, action, self.rng).next_state

    def _legal(self, action: Hashable) -> bool:
        particles = [self.guess] if self.guess is not None else list(self.belief.particles[:1])
        return action in self.pomdp.belief_actions(particles)
