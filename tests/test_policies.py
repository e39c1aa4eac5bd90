"""The omniscient reference policy: the ceiling every leaderboard report shows."""

from __future__ import annotations

import numpy as np
import pytest

from ccsbench_core import spillpoint
from ccsbench_core.ccs import SpillpointPOMDP
from ccsbench_core.ccs.policies import OmniscientAgent, omniscient_return, omniscient_returns
from ccsbench_core.scenarios import registered
from ccsbench_core.simulate import simulate


@pytest.mark.parametrize("index", range(10))
def test_it_fills_the_best_injector_to_its_capacity_without_a_leak(index):
    scenario_set = registered()["paper-v1"]
    pomdp = SpillpointPOMDP(scenario_set.config)
    r = scenario_set.realizations[index]
    truth = pomdp.state_from_realization(r.lobe, r.center, r.elev, r.porosity)
    agent = OmniscientAgent(pomdp, truth, np.random.default_rng(0))
    episode = simulate(pomdp, agent, truth, np.random.default_rng(1))
    # independent: the capacities by the one-shot spillpoint function on the surface itself
    x, h = pomdp.x, pomdp.surface(truth.params)
    capacities = {xi: spillpoint.capacity(x, h, xi, r.porosity) for xi in pomdp.config.drill_locations}
    best = max(capacities, key=capacities.get)
    assert episode.actions[0].x == best
    final = episode.state_records[-1]
    smallest = min(pomdp.config.injection_rates) * pomdp.config.dt
    assert final["exited"] == 0.0 and episode.metrics["leaked"] == 0.0
    assert capacities[best] - smallest <= final["trapped"] <= capacities[best]
    assert episode.undiscounted_return == pytest.approx(pomdp.config.lambda_trapped * final["trapped"])
    assert omniscient_return(pomdp, truth) == episode.undiscounted_return  # no noise enters it


def test_the_bounds_of_the_registered_sets():
    """The figures quoted in the docs (7.39 on paper-v1, 10.62 on dev-v1)."""
    for name, mean in (("paper-v1", 7.39), ("dev-v1", 10.618)):
        scenario_set = registered()[name]
        bounds = omniscient_returns(SpillpointPOMDP(scenario_set.config), scenario_set.realizations)
        assert len(bounds) == len(scenario_set) and min(bounds) > 0
        assert np.mean(bounds) == pytest.approx(mean, abs=5e-4)
