"""``random``: uniformly random legal actions, stopping once a leak sensor fires.

The agent does not know the state, but which actions are legal depends only on the observable part
of the state (on CCS: drilled or not, stopped or not), and that part is determined by the actions
taken. So the agent keeps one *shadow* state s̃ drawn from b0 and advances it with the generative
model on every action it takes, s̃ <- gen(s̃, a) (observation and reward ignored), and picks

    a ~ Uniform(belief_actions([s̃])).

This works for any POMDP whose legality is observable. On problems with leak sensors (observations
that raise :func:`ccsbench_core.planning.leak_alarm`) it plays ``Stop()`` once a sensor has fired,
as in the paper's experiment.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping
from typing import Any

import numpy as np
from ccsbench_core.agent import Agent, Budget, Parameter
from ccsbench_core.planning import leak_alarm
from ccsbench_core.pomdp import POMDP

__all__ = ["PARAMETERS", "RandomAgent", "build_random", "stop_action"]

PARAMETERS: dict[str, Parameter] = {
    "stop_on_leak": Parameter(bool, True, "play Stop once a leak sensor has fired"),
}


def stop_action(legal: tuple[Hashable, ...] | list[Hashable]) -> Hashable | None:
    """The CCS ``Stop()`` action if it is among ``legal``, else None."""
    from ccsbench_core.ccs import Stop  # only problems with leak sensors get here

    stop = Stop()
    return stop if stop in legal else None


class RandomAgent(Agent):
    """Uniformly random legal actions of a shadow state; see the module docstring."""

    def __init__(self, pomdp: POMDP, rng: np.random.Generator, stop_on_leak: bool = True) -> None:
        self.pomdp = pomdp
        self.rng = rng
        self.stop_on_leak = stop_on_leak
        self.shadow = pomdp.initial_state(rng)
        self.leak_seen = False
        self._info: dict[str, Any] = {}

    def act(self) -> Hashable:
        legal = list(self.pomdp.belief_actions([self.shadow]))
        if not legal:
            raise RuntimeError("random: no legal action left; the episode should have ended")
        if self.leak_seen and self.stop_on_leak:
            stop = stop_action(legal)
            if stop is not None:
                self._info = {"n_legal": len(legal), "reason": "leak"}
                return stop
        self._info = {"n_legal": len(legal), "reason": "random"}
        return legal[int(self.rng.integers(len(legal)))]

    def observe(self, action: Hashable, observation: Hashable) -> None:
        self.shadow = self.pomdp.gen(self.shadow, action, self.rng).next_state
        self.leak_seen = self.leak_seen or leak_alarm(observation)

    @property
    def info(self) -> dict[str, Any]:
        return dict(self._info)


def build_random(
    pomdp: POMDP, params: Mapping[str, Any], budget: Budget, rng: np.random.Generator
) -> RandomAgent:
    """Factory of the ``random`` solver (it plans nothing, so any budget is respected)."""
    return RandomAgent(pomdp, rng, stop_on_leak=bool(params["stop_on_leak"]))
