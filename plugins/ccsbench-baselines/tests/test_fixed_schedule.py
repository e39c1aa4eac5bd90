"""Unit tests of the fixed-schedule baseline."""

from __future__ import annotations

import numpy as np
import pytest
from ccsbench_core.agent import Budget
from ccsbench_core.beliefs import ParticleBelief
from ccsbench_core.ccs import Drill, Inject, Observe, SpillpointPOMDP, Stop
from ccsbench_core.models import Tiger
from ccsbench_core.planning import leak_alarm
from ccsbench_core.simulate import simulate
from ccsbench_core.testing import CCS_LEAKY_REALIZATIONS

from ccsbench_baselines.plugin import FIXED_SCHEDULE

SMALL = {"belief_particles": 40, "samples_per_iteration": 40}


def _agent(pomdp, seed=0, budget=None, **overrides):
    budget = budget or Budget()
    return FIXED_SCHEDULE.build(pomdp, SMALL | overrides, budget, np.random.default_rng(seed))


def test_schedule_on_a_paper_realization():
    pomdp = SpillpointPOMDP()
    truth = pomdp.state_from_realization(0.11, 0.24, 0.063, 1.0)
    ep = simulate(pomdp, _agent(pomdp, 1), truth, np.random.default_rng(1))
    assert ep.actions[0] == Drill(0.5)
    seven = pomdp.config.observation_configurations[-1]
    assert len(seven) == 7
    for t, action in enumerate(ep.actions[1:], start=1):
        if t % 3 == 0 and action != Stop():
            assert action == Observe(seven)
        else:
            assert isinstance(action, Inject | Stop)
    assert ep.actions[-1] == Stop() or ep.truncated
    reasons = {info["reason"] for info in ep.agent_info}
    assert {"drill", "schedule", "safe"} <= reasons
    assert all(info["belief"]["filter"] == "sir" for info in ep.agent_info[1:])


def test_full_paper_realization_with_paper_settings():
    pomdp = SpillpointPOMDP()
    truth = pomdp.state_from_realization(0.11, 0.24, 0.063, 1.0)
    agent = FIXED_SCHEDULE.build(pomdp, {}, Budget(), np.random.default_rng(2))
    assert agent.updater.n_particles == 400
    ep = simulate(pomdp, agent, truth, np.random.default_rng(2))
    # The expert is cautious: on this realization it stores CO2 without leaking.
    assert ep.metrics["leaked"] == 0.0
    assert ep.metrics["trap_efficiency"] > 0.3


def _after_drill(pomdp, agent, truth):
    drill = agent.act()
    step = pomdp.gen(truth, drill, np.random.default_rng(0))
    agent.observe(drill, step.observation)
    return step.next_state


def test_highest_safe_rate_then_stop():
    pomdp = SpillpointPOMDP()
    truth = pomdp.state_from_realization(*CCS_LEAKY_REALIZATIONS[0])
    agent = _agent(pomdp)
    s1 = _after_drill(pomdp, agent, truth)
    # Capacity ≈ 0.0019: a 0.07 step (0.007) leaks, a 0.01 step (0.001) does not.
    assert 0.001 < pomdp.remaining_capacity(s1) < 0.007
    # the pending update of the drill's observation gives this belief
    believed = ParticleBelief.uniform([s1] * 5)
    agent.absorb = lambda action, observation: setattr(agent, "belief", believed)
    assert agent.act() == Inject(0.01)
    s2 = pomdp.gen(s1, Inject(0.01), np.random.default_rng(0)).next_state
    agent.belief = ParticleBelief.uniform([s2] * 5)
    assert agent.act() == Stop()
    assert agent.info["reason"] == "no safe rate"


def test_stops_after_a_leak():
    pomdp = SpillpointPOMDP()
    truth = pomdp.state_from_realization(*CCS_LEAKY_REALIZATIONS[0])
    agent = _agent(pomdp)
    s1 = _after_drill(pomdp, agent, truth)
    agent.act()  # the agent's second decision (whatever it is), then a leak
    step = pomdp.gen(s1, Inject(0.07), np.random.default_rng(0))
    assert leak_alarm(step.observation)
    agent.observe(Inject(0.07), step.observation)
    assert agent.act() == Stop()
    assert agent.info["reason"] == "leak"


def test_cpu_budget_caps_the_belief_update():
    pomdp = SpillpointPOMDP()
    assert _agent(pomdp, budget=Budget(cpu_seconds=0.5)).updater.max_cpu_seconds == 0.5
    assert _agent(pomdp, budget=Budget(cpu_seconds=100.0)).updater.max_cpu_seconds == 60.0


def test_bad_parameters_and_problems():
    pomdp = SpillpointPOMDP()
    with pytest.raises(ValueError, match=r"drill_location: expected one of \[0.1, 0.2"):
        _agent(pomdp, drill_location=0.55)
    with pytest.raises(ValueError, match=r"observe_configuration: expected an index in \[-2, 1\]"):
        _agent(pomdp, observe_configuration=2)
    with pytest.raises(ValueError, match="pomdp: fixed-schedule needs the CCS POMDP"):
        _agent(Tiger())
    with pytest.raises(ValueError, match="safety_samples"):
        FIXED_SCHEDULE.resolve({"safety_samples": 0})


def test_other_drill_location_and_configuration():
    pomdp = SpillpointPOMDP()
    agent = _agent(pomdp, drill_location=0.3, observe_configuration=0, observe_every=1)
    truth = pomdp.state_from_realization(0.11, 0.24, 0.063, 1.0)
    assert agent.act() == Drill(0.3)
    step = pomdp.gen(truth, Drill(0.3), np.random.default_rng(0))
    agent.observe(Drill(0.3), step.observation)
    assert agent.act() == Observe(pomdp.config.observation_configurations[0])
