"""Simple CCS policies that need no belief (the demo's, and a reference for tests)."""

from __future__ import annotations

from collections.abc import Hashable

from ccsbench_core.agent import Agent
from ccsbench_core.ccs.config import CCSObservation, Drill, Inject, Observe, Stop
from ccsbench_core.ccs.model import SpillpointPOMDP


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
