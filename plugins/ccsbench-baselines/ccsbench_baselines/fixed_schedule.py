"""``fixed-schedule``: the paper's expert policy with a fixed observation schedule (CCS only).

Decision t = 0, 1, 2, ... (b_t the SIR belief after the first t observations):

* t = 0: ``Drill(drill_location)``;
* once a leak sensor has fired: ``Stop()``;
* t > 0 and t mod ``observe_every`` = 0: ``Observe`` with the sensor configuration
  ``observe_configuration`` (default: the last one, the 7-location configuration of the paper);
* otherwise the highest rate u in the configuration's injection rates (tried from highest to
  lowest) for which ``safety_samples`` states s_1..s_K ~ b_t all give R(s_k, Inject(u), s_k') >= 0,
  i.e. no sample predicts a leak; if no rate passes, ``Stop()``.

The schedule of observations is open-loop, but every injection decision is a test on samples of the
belief, so the belief matters. Every observation updates it with the posterior updater ``belief`` of
:mod:`ccsbench_core.beliefs` (:data:`~ccsbench_core.beliefs.POSTERIORS`; default ``paper-sir``, the
paper's SIR filter): ``belief_particles`` particles, for SIR ``samples_per_iteration`` samples per
iteration and at most ``belief_cpu_seconds`` CPU seconds, lowered to the decision budget's
``cpu_seconds`` when one is given. The paper used N = 400 for this policy.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping
from typing import Any

import numpy as np
from ccsbench_core.agent import Budget, Parameter
from ccsbench_core.beliefs import belief_parameter
from ccsbench_core.planning import BeliefTrackingAgent, update_cpu_cap
from ccsbench_core.pomdp import POMDP

__all__ = ["PARAMETERS", "FixedScheduleAgent", "build_fixed_schedule"]

PARAMETERS: dict[str, Parameter] = {
    "drill_location": Parameter(float, 0.5, "where to drill the injector", low=0.0, high=1.0),
    "observe_every": Parameter(int, 3, "observe at every k-th decision after drilling", low=1),
    "observe_configuration": Parameter(
        int, -1, "index of the sensor configuration to use (-1: the last, 7 sensors)"
    ),
    "safety_samples": Parameter(
        int, 10, "belief samples that must all predict a non-negative reward", low=1
    ),
    "belief_particles": Parameter(int, 400, "particles of the SIR belief", low=1),
    "samples_per_iteration": Parameter(int, 100, "SIR samples per iteration", low=1),
    "belief_cpu_seconds": Parameter(float, 60.0, "CPU seconds cap of one SIR update", low=1e-3),
    "belief": belief_parameter("paper-sir"),
}


class FixedScheduleAgent(BeliefTrackingAgent):
    """The fixed-schedule expert; see the module docstring. Its belief update runs at the start of
    the next ``act()`` (:class:`~ccsbench_core.planning.BeliefTrackingAgent`), inside the decision's
    budget."""

    def __init__(
        self,
        pomdp: POMDP,
        params: Mapping[str, Any],
        budget: Budget,
        rng: np.random.Generator,
    ) -> None:
        from ccsbench_core.beliefs import posterior_updater
        from ccsbench_core.ccs import Drill, Inject, Observe, Stop

        config = _ccs_config(pomdp)
        self.pomdp = pomdp
        self.drill = Drill(_drill_location(config, params["drill_location"]))
        self.observe_action = Observe(_configuration(config, params["observe_configuration"]))
        self.injects = [Inject(r) for r in sorted(config.injection_rates, reverse=True)]
        self.stop = Stop()
        self.observe_every = int(params["observe_every"])
        self.safety_samples = int(params["safety_samples"])
        # The whole decision budget caps the update (no search shares it): no decision_cpu_seconds.
        updater = posterior_updater(
            str(params["belief"]),
            pomdp,
            n_particles=int(params["belief_particles"]),
            samples_per_iteration=int(params["samples_per_iteration"]),
            max_cpu_seconds=update_cpu_cap(float(params["belief_cpu_seconds"]), budget.cpu_seconds),
        )
        super().__init__(updater, budget, rng)

    def decide(self) -> tuple[Hashable, dict[str, Any]]:
        """The schedule's action for decision t = ``decisions`` − 1 (module docstring), with its
        reason."""
        t = self.decisions - 1
        if t == 0:
            return self._decided(self.drill, "drill")
        if self.alarm:
            return self._decided(self.stop, "leak")
        if t % self.observe_every == 0:
            return self._decided(self.observe_action, "schedule")
        samples = self.belief.sample_many(self.rng, self.safety_samples)
        for inject in self.injects:
            if all(self.pomdp.gen(s, inject, self.rng).reward >= 0.0 for s in samples):
                return self._decided(inject, "safe")
        return self._decided(self.stop, "no safe rate")

    def _decided(self, action: Hashable, reason: str) -> tuple[Hashable, dict[str, Any]]:
        return action, {
            "decision": self.decisions - 1,
            "reason": reason,
            "belief_unique": self.belief.n_unique,
            "belief": dict(self.belief.info),
            "belief_update_seconds": self.update_seconds,
        }


def _ccs_config(pomdp: POMDP) -> Any:
    from ccsbench_core.ccs import SpillpointPOMDP

    if not isinstance(pomdp, SpillpointPOMDP):
        raise ValueError(
            "pomdp: fixed-schedule needs the CCS POMDP (SpillpointPOMDP), "
            f"got {type(pomdp).__name__}"
        )
    return pomdp.config


def _drill_location(config: Any, x: float) -> float:
    for location in config.drill_locations:
        if abs(location - x) <= 1e-9:
            return location
    raise ValueError(f"drill_location: expected one of {list(config.drill_locations)}, got {x!r}")


def _configuration(config: Any, index: int) -> tuple[float, ...]:
    n = len(config.observation_configurations)
    if not -n <= index < n:
        raise ValueError(
            f"observe_configuration: expected an index in [{-n}, {n - 1}], got {index!r}"
        )
    return tuple(config.observation_configurations[index])


def build_fixed_schedule(
    pomdp: POMDP, params: Mapping[str, Any], budget: Budget, rng: np.random.Generator
) -> FixedScheduleAgent:
    """Factory of the ``fixed-schedule`` solver (no tree search: ``tree_queries`` is unused)."""
    return FixedScheduleAgent(pomdp, params, budget, rng)
