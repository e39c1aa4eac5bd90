"""Simple CCS policies that need no belief: the demo's schedule, and the omniscient reference policy whose
return is the ceiling every report shows."""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from typing import Any

import numpy as np

from ccsbench_core.agent import Agent
from ccsbench_core.ccs.config import CCSObservation, Drill, Inject, Observe, Stop
from ccsbench_core.ccs.model import CCSState, SpillpointPOMDP

__all__ = ["OmniscientAgent", "ScheduleAgent", "omniscient_return", "omniscient_returns"]


class ScheduleAgent(Agent):
    """Drill at ``drill_x``; inject at the highest rate, observing every ``observe_every``-th step."""

    def __init__(self, pomdp: SpillpointPOMDP, drill_x: float = 0.5, observe_every: int = 3):
        self.config = pomdp.config
        self.drill_x = drill_x
        self.observe_every = observe_every
        self.steps = 0
        self.leak_seen = False

    def act(self) -> Hashable:
        self.steps += 1
        if self.steps == 1:
            return Drill(self.drill_x)
        if self.leak_seen:
            return Stop()
        if (self.steps - 1) % self.observe_every == 0:
            return Observe(self.config.observation_configurations[0])
        return Inject(max(self.config.injection_rates))

    def observe(self, action: Hashable, observation: Hashable) -> None:
        assert isinstance(observation, CCSObservation)  # the agent plays the CCS POMDP
        self.leak_seen = self.leak_seen or observation.leak


class OmniscientAgent(Agent):
    """The reference policy that is *given* the true state (never a solver: the ceiling of every report).

    It drills at the drill location with the largest true capacity, then injects, at every step, at the
    highest available rate whose step leaves no CO2 exiting (checked on the true state with the model's
    deterministic transition), and stops when no rate fits or one step before the episode's end. It never
    observes: the truth is known. Its return is λ_trapped times the volume it traps (no leak, no sensor cost).
    """

    def __init__(self, pomdp: SpillpointPOMDP, truth: CCSState, rng: np.random.Generator):
        self.pomdp, self.rng = pomdp, rng
        config = pomdp.config
        rho = truth.params[3]
        capacities = [pomdp.fill_curve(truth.params, x).capacity(rho) for x in config.drill_locations]
        self.drill_x = config.drill_locations[int(np.argmax(capacities))]
        self.state = truth
        self.steps = 0

    def act(self) -> Hashable:
        self.steps += 1
        if self.steps == 1:
            action: Hashable = Drill(self.drill_x)
        elif self.steps >= self.pomdp.config.max_steps:
            action = Stop()
        else:
            action = next((Inject(r) for r in sorted(self.pomdp.config.injection_rates, reverse=True)
                           if self._safe(r)), Stop())  # fmt: skip
        self.state = self.pomdp.gen(self.state, action, self.rng).next_state  # type: ignore[arg-type]
        return action

    def _safe(self, rate: float) -> bool:
        after = self.pomdp.gen(self.state, Inject(rate), self.rng).next_state
        return after.exited == 0.0 and after.trapped > self.state.trapped

    def observe(self, action: Hashable, observation: Hashable) -> None:
        """Nothing to learn: the truth is known."""


def omniscient_return(pomdp: SpillpointPOMDP, truth: CCSState) -> float:
    """The undiscounted return of :class:`OmniscientAgent` on ``truth`` (deterministic: it never observes,
    so no noise enters its rewards)."""
    from ccsbench_core.simulate import simulate

    rng = np.random.default_rng(0)  # drives only the drill reading, which no reward depends on
    agent = OmniscientAgent(pomdp, truth, np.random.default_rng(1))
    return simulate(pomdp, agent, truth, rng, pomdp.config.max_steps).undiscounted_return


def omniscient_returns(pomdp: SpillpointPOMDP, realizations: Sequence[Any]) -> list[float]:
    """:func:`omniscient_return` of each realization (objects or mappings with lobe, center, elev,
    porosity): the per-scenario ceiling of a scenario set."""
    from ccsbench_core.episode import true_state

    return [omniscient_return(pomdp, true_state(pomdp, r)) for r in realizations]
