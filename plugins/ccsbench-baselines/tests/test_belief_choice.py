"""The ``belief`` parameter of fixed-schedule: default unchanged, every updater usable.

The observation schedule is open-loop, but each injection is tested on samples of the belief, so the
belief decides how much is injected and when the expert stops.
"""

from __future__ import annotations

import numpy as np
import pytest
from ccsbench_core.agent import Budget
from ccsbench_core.beliefs import POSTERIORS, BootstrapFilter, SIRFilter, SMCPosterior
from ccsbench_core.ccs import Drill, Inject, Observe, SpillpointPOMDP, Stop
from ccsbench_core.simulate import simulate

from ccsbench_baselines.plugin import FIXED_SCHEDULE

REALIZATIONS = {
    0: (0.11, 0.24, 0.063, 1.0),
    1: (0.051, 0.051, 0.499, 0.51),  # leaks at the first high-rate injection
    3: (0.08, 0.15, 0.35, 0.8),
}
# Actions of the default configuration (N = 400, 100 samples per iteration, 60 s cap), agent seed s,
# environment seed s + 100, recorded before the belief parameter existed.
# Codes: D<x> drill, I<rate> inject, O<n> observe with n sensors, S stop.
RECORDED = {
    (0, 3): "D0.5 I0.07 I0.01 O7 I0.07 I0.07 O7 I0.07 I0.07 O7 I0.07 I0.07 O7 I0.07 I0.07 O7 I0.07 "
    "I0.01 O7 I0.01 I0.01 O7 I0.01 I0.01 O7 I0.01 S",
    (1, 3): "D0.5 I0.07 S",
    (3, 3): "D0.5 I0.07 I0.01 O7 I0.07 I0.01 O7 I0.01 I0.01 O7 I0.01 I0.01 O7 I0.01 S",
    (3, 4): "D0.5 I0.07 I0.07 O7 I0.07 I0.01 S",
}


def _code(action) -> str:
    if isinstance(action, Drill):
        return f"D{action.x}"
    if isinstance(action, Inject):
        return f"I{action.rate}"
    if isinstance(action, Observe):
        return f"O{len(action.locations)}"
    assert isinstance(action, Stop)
    return "S"


@pytest.mark.parametrize(("realization", "seed"), sorted(RECORDED))
def test_default_belief_plays_the_recorded_actions(realization: int, seed: int) -> None:
    pomdp = SpillpointPOMDP()
    agent = FIXED_SCHEDULE.build(pomdp, {}, Budget(), np.random.default_rng(seed))
    truth = pomdp.state_from_realization(*REALIZATIONS[realization])
    episode = simulate(pomdp, agent, truth, np.random.default_rng(seed + 100))
    assert " ".join(_code(a) for a in episode.actions) == RECORDED[(realization, seed)]


#: The updaters this version offers (each a kind of ``ccsbench_core.beliefs.POSTERIORS``).
KINDS = ("paper-sir", "sir-corrected", "paper-bootstrap", "bootstrap", "smc")


def test_the_choices_are_the_cores_posteriors() -> None:
    assert set(KINDS) <= set(FIXED_SCHEDULE.parameters["belief"].choices) <= set(POSTERIORS)
    assert FIXED_SCHEDULE.defaults()["belief"] == "paper-sir"


@pytest.mark.parametrize(
    ("belief", "kind", "filter_name"),
    [
        ("paper-bootstrap", BootstrapFilter, "bootstrap"),
        ("bootstrap", BootstrapFilter, "bootstrap"),
        ("paper-sir", SIRFilter, "sir"),
        ("sir-corrected", SIRFilter, "sir"),
        ("smc", SMCPosterior, "smc"),
    ],
)
def test_every_belief_drives_the_schedule(belief: str, kind: type, filter_name: str) -> None:
    pomdp = SpillpointPOMDP()
    params = {"belief": belief, "belief_particles": 60, "samples_per_iteration": 40}
    agent = FIXED_SCHEDULE.build(pomdp, params, Budget(cpu_seconds=3.0), np.random.default_rng(1))
    assert isinstance(agent.updater, kind) and agent.updater.n_particles == 60
    if kind is SIRFilter:
        assert agent.updater.max_cpu_seconds == 3.0  # the whole budget: no search shares it
        assert agent.updater.mode == ("corrected" if belief == "sir-corrected" else "paper")
    truth = pomdp.state_from_realization(*REALIZATIONS[0])
    episode = simulate(pomdp, agent, truth, np.random.default_rng(2), max_steps=6)
    assert episode.actions[0] == Drill(0.5)
    assert all(info["belief"]["filter"] == filter_name for info in episode.agent_info[1:])
