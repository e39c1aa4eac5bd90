"""The ``belief`` parameter of best-guess-mdp: default unchanged, every updater usable."""

from __future__ import annotations

import numpy as np
import pytest
from ccsbench_mcts.plugin import SPEC

from ccsbench_core.agent import Budget
from ccsbench_core.beliefs import POSTERIORS, BootstrapFilter, SIRFilter, SMCPosterior
from ccsbench_core.ccs import Drill, Inject, Observe, SpillpointPOMDP, Stop
from ccsbench_core.simulate import simulate

REALIZATIONS = {
    0: (0.11, 0.24, 0.063, 1.0),
    2: (0.2, 0.4, 0.2, 1.2),
    3: (0.08, 0.15, 0.35, 0.8),
}
# Actions of the default configuration (iterations=60, all belief settings at their defaults), agent
# seed s, environment seed s + 100, recorded before the belief parameter existed.
# Codes: D<x> drill, I<rate> inject, O<n> observe with n sensors, S stop.
RECORDED = {
    (0, 4): "D0.5 I0.07 I0.07 I0.07 I0.07 I0.07 I0.07 I0.07 I0.07 S",
    (2, 4): "D0.5 I0.07 I0.07 I0.07 I0.07 I0.07 I0.07 I0.07 I0.07 I0.07 I0.07 I0.07 I0.07 S",
    (3, 4): "D0.5 I0.07 I0.07 I0.07 I0.07 S",
    (2, 3): "D0.5 I0.07 I0.07 I0.07 S",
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
    agent = SPEC.build(pomdp, {"iterations": 60}, Budget(), np.random.default_rng(seed))
    truth = pomdp.state_from_realization(*REALIZATIONS[realization])
    episode = simulate(pomdp, agent, truth, np.random.default_rng(seed + 100))
    assert " ".join(_code(a) for a in episode.actions) == RECORDED[(realization, seed)]


#: The updaters this version offers (each a kind of ``ccsbench_core.beliefs.POSTERIORS``).
KINDS = ("paper-sir", "sir-corrected", "paper-bootstrap", "bootstrap", "smc")


def test_the_choices_are_the_cores_posteriors() -> None:
    assert set(KINDS) <= set(SPEC.parameters["belief"].choices) <= set(POSTERIORS)
    assert SPEC.defaults()["belief"] == "paper-sir"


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
def test_the_guess_comes_from_the_chosen_belief(belief: str, kind: type, filter_name: str) -> None:
    """After the drill the guess is a particle of the chosen updater's posterior: its drill height
    (lobe + center + elev/2 at x = 0.5) matches the reading."""
    pomdp = SpillpointPOMDP()
    params = {"belief": belief, "iterations": 20, "n_particles": 300, "samples_per_iteration": 50}
    agent = SPEC.build(pomdp, params, Budget(), np.random.default_rng(1))
    assert isinstance(agent.updater, kind) and agent.updater.n_particles == 300
    truth = pomdp.state_from_realization(*REALIZATIONS[2])
    drill = agent.act()
    step = pomdp.gen(truth, drill, np.random.default_rng(2))
    agent.observe(drill, step.observation)
    agent.act()
    assert agent.guess in agent.belief.particles
    lobe, center, elev, _ = agent.guess.params
    # σ_drill = 0.001; a bootstrap of 300 prior particles keeps only the nearest few (within ~0.01)
    assert abs(lobe + center + 0.5 * elev - step.observation.drill_height) < 0.02
    assert agent.info["belief"]["filter"] == filter_name
