"""The best-guess MDP agent of the paper: one posterior sample treated as the truth, planned with UCT.

Episode flow:

1. On the CCS POMDP the first action is ``Drill(drill_location)``; its observation updates the particle
   belief (the SIR filter for a ReplayModel). On other POMDPs the guess comes from the initial belief.
2. The agent then draws one state ŝ from the belief and from then on treats it as the true state: it
   plans every step with UCT from ŝ and advances ŝ through the generative model with the action taken
   (the CCS transitions are deterministic given θ, so ŝ follows the guessed θ exactly). Later
   observations no longer change ŝ.
3. As soon as an observation has a leak sensor firing (``leak_left``/``leak_right``), the agent stops,
   if ``Stop()`` is legal.

As for POMCPOW, ``observe`` only records the pair; the next ``act`` does the work, so the CPU budget of a
decision covers the belief update.
"""

from __future__ import annotations

import time
from collections.abc import Hashable
from typing import Any

import numpy as np

from ccsbench_core.agent import Agent, Budget
from ccsbench_core.beliefs import BeliefUpdater
from ccsbench_core.pomdp import POMDP
from ccsbench_mcts.uct import UCT


def leak_alarm(observation: Hashable) -> bool:
    """Whether a leak sensor fired in ``observation`` (False for observations without sensors)."""
    return bool(getattr(observation, "leak_left", False) or getattr(observation, "leak_right", False))


class BestGuessMDPAgent(Agent):
    """Drill, update, guess once, then UCT on the guess; see the module docstring.

    ``first_action`` is played before any guess is drawn (``Drill(0.5)`` on CCS; ``None`` to draw the
    guess from the initial belief); ``stop_action`` is played after a leak alarm (``None``: never).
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
    ) -> None:
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
        if not isinstance(budget, Budget):
            raise ValueError(f"budget: expected a ccsbench Budget, got {type(budget).__name__}")
        self.pomdp = pomdp
        self.planner = planner
        self.updater = updater
        self.budget = budget
        self.rng = rng
        self.first_action = first_action
        self.stop_action = stop_action
        self.belief = updater.initial_belief(rng)
        self.guess: Hashable | None = None
        self._steps = 0
        self._alarm = False
        self._pending: tuple[Hashable, Hashable] | None = None
        self._info: dict[str, Any] = {}

    def act(self) -> Hashable:
        """The next action: the first action, Stop after an alarm, or UCT's choice on the guess."""
        start = time.process_time()
        self._absorb_pending()
        update_seconds = time.process_time() - start
        self._steps += 1
        if self.guess is None and self.first_action is not None and self._steps == 1:
            self._info = {"phase": "first-action", "action": repr(self.first_action)}
            return self.first_action
        if self.guess is None:
            self.guess = self.belief.sample(self.rng)
        if self._alarm and self.stop_action is not None and self._legal(self.stop_action):
            self._info = {"phase": "stop-after-leak", "action": repr(self.stop_action)}
            return self.stop_action
        if self.pomdp.is_terminal(self.guess):
            # The guess ended while the true episode goes on: the model and the truth disagree.
            if self.stop_action is None:
                raise RuntimeError(f"the guessed state {self.guess!r} is terminal: nothing to plan")
            self._info = {"phase": "stop-guess-terminal", "action": repr(self.stop_action)}
            return self.stop_action
        seconds = self.budget.cpu_seconds
        if seconds is not None:
            seconds = max(seconds - update_seconds, 1e-6)
        result = self.planner.search(
            self.guess, self.rng, iterations=self.budget.tree_queries, cpu_seconds=seconds
        )
        self._info = {
            "phase": "uct",
            "action": repr(result.action),
            "belief_update_seconds": update_seconds,
            "belief": self.belief.info,
            "guess": repr(self.guess),
            "search": result.stats,
        }
        return result.action

    def observe(self, action: Hashable, observation: Hashable) -> None:
        """Record the pair; the next act() updates the belief or advances the guess."""
        self._pending = (action, observation)
        self._alarm = self._alarm or leak_alarm(observation)

    @property
    def info(self) -> dict[str, Any]:
        """Phase, belief health, the guessed state and UCT's tree statistics of the last decision."""
        return self._info

    def _absorb_pending(self) -> None:
        """Belief update before the guess is drawn; afterwards the guess follows the model."""
        if self._pending is None:
            return
        action, observation = self._pending
        self._pending = None
        if self.guess is None:
            self.belief = self.updater.update(self.belief, action, observation, self.rng)
        elif not self.pomdp.is_terminal(self.guess):
            self.guess = self.pomdp.gen(self.guess, action, self.rng).next_state

    def _legal(self, action: Hashable) -> bool:
        particles = [self.guess] if self.guess is not None else list(self.belief.particles[:1])
        return action in self.pomdp.belief_actions(particles)
