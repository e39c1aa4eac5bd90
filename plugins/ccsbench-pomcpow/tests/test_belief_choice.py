"""The ``belief`` parameter of pomcpow-basic and pomcpow-sir: defaults unchanged, every updater usable."""

from __future__ import annotations

import numpy as np
import pytest
from ccsbench_pomcpow.plugin import SPECS

from ccsbench_core.agent import Budget
from ccsbench_core.beliefs import POSTERIORS, BootstrapFilter, SIRFilter, SMCPosterior
from ccsbench_core.ccs import Drill, Inject, Observe, SpillpointPOMDP, Stop
from ccsbench_core.simulate import simulate

BASIC, SIR = SPECS
REALIZATIONS = {
    0: (0.11, 0.24, 0.063, 1.0),
    2: (0.2, 0.4, 0.2, 1.2),
    3: (0.08, 0.15, 0.35, 0.8),
}
# Actions of the default configurations (tree_queries=40, all belief settings at their defaults), agent
# seed s, environment seed s + 100, recorded before the belief parameter of pomcpow-basic existed.
# Codes: D<x> drill, I<rate> inject, O<n> observe with n sensors, S stop.
RECORDED = {
    ("pomcpow-basic", 0, 3): "D0.2 I0.07 I0.01 I0.07 O3 I0.07 I0.07 I0.07 I0.07 I0.07 I0.07 S",
    ("pomcpow-basic", 2, 4): "D0.6 I0.07 I0.07 I0.07 I0.07 I0.07 I0.07 I0.07 I0.07 I0.07 I0.07 I0.07 "
    "I0.07 I0.01 I0.01 I0.01 I0.07 O3 I0.01 I0.07 O3 S",
    ("pomcpow-basic", 3, 4): "D0.6 I0.07 I0.07 I0.07 I0.01 S",
    ("pomcpow-sir", 0, 3): "D0.3 I0.07 O3 I0.07 I0.01 I0.01 S",
    ("pomcpow-sir", 3, 3): "D0.3 I0.07 I0.07 O3 I0.01 I0.01 O3 I0.07 S",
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


@pytest.mark.parametrize(("name", "realization", "seed"), sorted(RECORDED))
def test_default_beliefs_play_the_recorded_actions(name: str, realization: int, seed: int) -> None:
    pomdp = SpillpointPOMDP()
    spec = BASIC if name == "pomcpow-basic" else SIR
    agent = spec.build(pomdp, {"tree_queries": 40}, Budget(), np.random.default_rng(seed))
    truth = pomdp.state_from_realization(*REALIZATIONS[realization])
    episode = simulate(pomdp, agent, truth, np.random.default_rng(seed + 100))
    assert " ".join(_code(a) for a in episode.actions) == RECORDED[(name, realization, seed)]


#: The updaters this version offers (each a kind of ``ccsbench_core.beliefs.POSTERIORS``).
KINDS = ("paper-sir", "sir-corrected", "paper-bootstrap", "bootstrap", "smc")


def test_the_choices_are_the_cores_posteriors() -> None:
    for spec in SPECS:
        assert set(spec.parameters["belief"].choices) <= set(POSTERIORS)
        assert set(spec.parameters["belief"].choices) >= set(KINDS)
    assert BASIC.defaults()["belief"] == "paper-bootstrap"
    assert SIR.defaults()["belief"] == "paper-sir"


@pytest.mark.parametrize(
    ("belief", "kind", "detail"),
    [
        ("paper-bootstrap", BootstrapFilter, ("recover_near_degenerate", False)),
        ("bootstrap", BootstrapFilter, ("recover_near_degenerate", True)),
        ("paper-sir", SIRFilter, ("mode", "paper")),
        ("sir-corrected", SIRFilter, ("mode", "corrected")),
        ("smc", SMCPosterior, ("n_particles", 30)),
    ],
)
def test_every_solver_takes_every_belief(belief: str, kind: type, detail: tuple) -> None:
    pomdp = SpillpointPOMDP()
    for spec in SPECS:
        params = {"belief": belief, "n_particles": 30, "samples_per_iteration": 30, "tree_queries": 20}
        agent = spec.build(pomdp, params, Budget(cpu_seconds=4.0), np.random.default_rng(0))
        assert isinstance(agent.updater, kind) and agent.updater.n_particles == 30
        assert getattr(agent.updater, detail[0]) == detail[1]
        if kind is SIRFilter:
            assert agent.updater.max_cpu_seconds == 2.0  # half the decision budget


def test_pomcpow_basic_on_the_corrected_sir_plays_an_episode() -> None:
    pomdp = SpillpointPOMDP()
    params = {"belief": "sir-corrected", "n_particles": 40, "samples_per_iteration": 40, "tree_queries": 30}
    agent = BASIC.build(pomdp, params, Budget(), np.random.default_rng(5))
    truth = pomdp.state_from_realization(*REALIZATIONS[0])
    episode = simulate(pomdp, agent, truth, np.random.default_rng(6), max_steps=8)
    assert isinstance(episode.actions[0], Drill)
    beliefs = [info["belief"] for info in episode.agent_info[1:]]
    assert beliefs and all(b["filter"] == "sir" and b["mode"] == "corrected" for b in beliefs)
