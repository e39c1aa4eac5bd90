"""Unit tests of the random baseline."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from ccsbench_core.agent import Budget
from ccsbench_core.ccs import Drill, Inject, Observe, SpillpointPOMDP, Stop
from ccsbench_core.models import Tiger
from ccsbench_core.planning import leak_alarm
from ccsbench_core.plugins import discover
from ccsbench_core.simulate import simulate
from ccsbench_core.testing import CCS_LEAKY_REALIZATIONS

from ccsbench_baselines.plugin import RANDOM
from ccsbench_baselines.random_policy import RandomAgent


def _agent(pomdp, seed=0, **overrides):
    return RANDOM.build(pomdp, overrides, Budget(), np.random.default_rng(seed))


def test_is_discovered_through_its_entry_point():
    entry = discover().get("random")
    assert entry.distribution == "ccsbench-baselines"
    assert entry.spec is RANDOM


def test_uniform_over_legal_actions():
    agent = _agent(Tiger(), seed=1)
    counts = Counter(agent.act() for _ in range(3000))
    assert set(counts) == {"listen", "open-left", "open-right"}
    # Each frequency within 5 standard deviations of 1000 (sd = sqrt(3000 * 1/3 * 2/3) ≈ 25.8).
    assert all(abs(n - 1000) < 130 for n in counts.values())


def test_drills_first_then_post_drill_actions():
    pomdp = SpillpointPOMDP()
    agent = _agent(pomdp, seed=3)
    first = agent.act()
    assert isinstance(first, Drill)
    truth = pomdp.state_from_realization(0.11, 0.24, 0.063, 1.0)
    step = pomdp.gen(truth, first, np.random.default_rng(0))
    agent.observe(first, step.observation)
    seen = {type(agent.act()) for _ in range(200)}
    assert seen == {Inject, Observe, Stop}
    assert agent.info["n_legal"] == len(pomdp.actions(step.next_state))


def test_stops_once_a_leak_sensor_fires():
    pomdp = SpillpointPOMDP()
    truth = pomdp.state_from_realization(*CCS_LEAKY_REALIZATIONS[0])
    leaks = 0
    for seed in range(12):
        ep = simulate(pomdp, _agent(pomdp, seed), truth, np.random.default_rng(seed))
        alarms = [t for t, o in enumerate(ep.observations) if leak_alarm(o)]
        if alarms:
            leaks += 1
            assert ep.actions[alarms[0] + 1 :] == (Stop(),)
    assert leaks > 0


def test_can_keep_going_after_a_leak():
    pomdp = SpillpointPOMDP()
    truth = pomdp.state_from_realization(*CCS_LEAKY_REALIZATIONS[0])
    continued = 0
    for seed in range(12):
        agent = _agent(pomdp, seed, stop_on_leak=False)
        ep = simulate(pomdp, agent, truth, np.random.default_rng(seed))
        alarms = [t for t, o in enumerate(ep.observations) if leak_alarm(o)]
        if alarms and ep.actions[alarms[0] + 1 :] != (Stop(),):
            continued += 1
    assert continued > 0


def test_full_paper_realization_end_to_end():
    pomdp = SpillpointPOMDP()
    truth = pomdp.state_from_realization(0.11, 0.24, 0.063, 1.0)
    ep = simulate(pomdp, _agent(pomdp, 5), truth, np.random.default_rng(5))
    assert ep.terminated or ep.steps == 50
    assert set(ep.metrics) >= {"return", "observations", "leaked", "trap_efficiency"}


def test_no_legal_action_is_an_error():
    pomdp = SpillpointPOMDP()
    agent = RandomAgent(pomdp, np.random.default_rng(0))
    agent.shadow = agent.shadow._replace(stopped=True)
    with pytest.raises(RuntimeError, match="no legal action"):
        agent.act()


def test_parameters_are_validated():
    with pytest.raises(ValueError, match="stop_on_leak: expected true or false"):
        RANDOM.resolve({"stop_on_leak": "maybe"})
