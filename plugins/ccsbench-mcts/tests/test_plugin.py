"""The best-guess-mdp spec and agent, and the conformance kit."""

from __future__ import annotations

import json

import numpy as np
import pytest
from ccsbench_mcts.plugin import SPEC

from ccsbench_core.agent import Budget
from ccsbench_core.ccs import CCSObservation, Drill, SpillpointPOMDP, Stop
from ccsbench_core.models import Tiger
from ccsbench_core.planning import TREE_INFO, leaf_estimator, leak_alarm
from ccsbench_core.plugins import discover
from ccsbench_core.simulate import simulate
from ccsbench_core.testing import CCS_LEAKY_REALIZATIONS, conformance_tests

SMALL = {"iterations": 30, "n_particles": 40, "samples_per_iteration": 40}

# Each UCT simulation calls gen once per level, at most ``depth`` (20) levels; one more gen call per
# decision advances the guess, and a bootstrap update (Tiger) calls it at most once per particle.
TestConformance = conformance_tests("best-guess-mdp", overrides=SMALL, gen_per_query=20, gen_allowance=41)


def test_discovered_with_the_papers_defaults():
    names = {e.spec.name: e.distribution for e in discover().entries}
    assert names.get("best-guess-mdp") == "ccsbench-mcts"
    d = SPEC.defaults()
    assert (d["iterations"], d["depth"], d["exploration"], d["drill_location"]) == (
        5000,
        20,
        20.0,
        0.5,
    )
    assert (d["n_particles"], d["leaf_scale"]) == (200, 0.1)


def test_drills_first_then_plans_on_one_guess():
    pomdp = SpillpointPOMDP()
    truth = pomdp.state_from_realization(0.15, 0.3, 0.3, 1.0)
    agent = SPEC.build(pomdp, SMALL, Budget(), np.random.default_rng(0))
    first = agent.act()
    assert first == Drill(0.5)
    step = pomdp.gen(truth, first, np.random.default_rng(1))
    agent.observe(first, step.observation)
    second = agent.act()
    info = agent.info
    json.dumps(info)
    assert info["phase"] == "uct" and info["search"]["iterations"] == 30
    guess = agent.guess
    assert guess.x_inj == 0.5  # the guess is a posterior state after the drill
    assert second in pomdp.actions(guess)
    # After the guess is drawn it follows the model, not the observations.
    agent.observe(second, pomdp.gen(step.next_state, second, np.random.default_rng(2)).observation)
    agent.act()
    assert agent.guess.params == guess.params


def test_stops_when_a_leak_sensor_fires():
    pomdp = SpillpointPOMDP()
    agent = SPEC.build(pomdp, SMALL, Budget(), np.random.default_rng(3))
    drill = agent.act()
    truth = pomdp.state_from_realization(*CCS_LEAKY_REALIZATIONS[0])
    step = pomdp.gen(truth, drill, np.random.default_rng(4))
    agent.observe(drill, step.observation)
    action = agent.act()
    agent.observe(action, CCSObservation(True, False))
    assert agent.act() == Stop()
    assert agent.info["phase"] == "stop-after-leak"
    assert leak_alarm(CCSObservation(False, True)) and not leak_alarm(CCSObservation(False, False))


def test_plays_a_paper_realization_to_the_end():
    pomdp = SpillpointPOMDP()
    truth = pomdp.state_from_realization(0.2, 0.25, 0.2, 0.8)
    agent = SPEC.build(pomdp, SMALL, Budget(), np.random.default_rng(5))
    episode = simulate(pomdp, agent, truth, np.random.default_rng(6), max_steps=pomdp.config.max_steps)
    assert episode.actions[0] == Drill(0.5)
    assert episode.terminated or len(episode.actions) == pomdp.config.max_steps


def test_runs_on_tiger_with_a_guess_from_the_prior():
    agent = SPEC.build(Tiger(), SMALL, Budget(tree_queries=10), np.random.default_rng(7))
    assert agent.act() in Tiger().actions("tiger-left")
    assert agent.info["search"]["iterations"] == 10


def test_recording_the_tree_changes_no_decision_and_bounds_the_record():
    """record_tree=N keeps at most N nodes of each UCT decision's tree, state nodes, as the search ended
    (its root actions are the search's root statistics); the actions are those of record_tree=0, which
    records nothing."""
    pomdp = SpillpointPOMDP()
    truth = pomdp.state_from_realization(0.2, 0.25, 0.2, 0.8)
    episodes = {}
    for record in (0, 200):
        agent = SPEC.build(pomdp, SMALL | {"iterations": 300, "record_tree": record}, Budget(), _rng(9))
        episodes[record] = simulate(pomdp, agent, truth, _rng(10), max_steps=6)
    assert episodes[0].actions == episodes[200].actions
    assert all(TREE_INFO not in info for info in episodes[0].agent_info)
    planned = [info for info in episodes[200].agent_info if info["phase"] == "uct"]
    assert len(planned) >= 3
    for info in planned:
        tree = info[TREE_INFO]
        assert tree["kind"] == "state" and 10 < tree["nodes"] <= 200
        visited = [(r["action"], r["n"], r["q"]) for r in info["search"]["root"] if r["n"]]
        assert [(a["label"], a["n"], a["q"]) for a in tree["children"]] == sorted(
            visited, key=lambda r: -r[1]
        )
        assert all(b["kind"] == "state" for a in tree["children"] for b in a["children"])
        json.dumps(tree, allow_nan=False)


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


def test_bad_parameters_are_rejected():
    with pytest.raises(ValueError, match="drill_location"):
        SPEC.build(SpillpointPOMDP(), {"drill_location": 0.55}, Budget(), np.random.default_rng(0))
    with pytest.raises(ValueError, match="capacity"):
        leaf_estimator("capacity", Tiger())
    assert leaf_estimator("auto", Tiger()) is None
    pomdp = SpillpointPOMDP()
    estimate = leaf_estimator("auto", pomdp)
    s = pomdp.gen(pomdp.state_from_realization(0.15, 0.3, 0.3, 1.0), Drill(0.5), np.random.default_rng(0))
    assert estimate(s.next_state) == pytest.approx(
        0.1 * pomdp.config.lambda_trapped * pomdp.remaining_capacity(s.next_state)
    )
