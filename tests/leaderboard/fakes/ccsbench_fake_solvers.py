"""Deliberately faulty solvers for the fault-isolation tests (registered without entry points)."""

from __future__ import annotations

import os
import time

from ccsbench_core.agent import Agent, SolverSpec
from ccsbench_core.ccs import Inject
from ccsbench_core.ccs.policies import ScheduleAgent
from ccsbench_core.plugins import hookimpl


class _Faulty(ScheduleAgent):
    """The demo's schedule, failing in one way at its third decision."""

    failure = "none"

    def act(self):
        action = super().act()
        if self.steps == 3:
            if self.failure == "raise":
                raise RuntimeError("deliberate failure in act()")
            if self.failure == "hang":
                time.sleep(3600)
            if self.failure == "exit":
                os._exit(7)
            if self.failure == "illegal":
                return Inject(0.5)
            if self.failure == "malformed":
                return "not an action"
        return action


def _spec(name: str, failure: str) -> SolverSpec:
    def factory(pomdp, params, budget, rng) -> Agent:
        agent = _Faulty(pomdp)
        agent.failure = failure
        return agent

    return SolverSpec(name, "0.0.1", f"schedule policy that fails with {failure!r}", factory)


@hookimpl
def ccsbench_solvers():
    return [
        _spec("fake-good", "none"),
        _spec("fake-raise", "raise"),
        _spec("fake-hang", "hang"),
        _spec("fake-exit", "exit"),
        _spec("fake-illegal", "illegal"),
        _spec("fake-malformed", "malformed"),
    ]
