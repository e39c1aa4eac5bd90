"""The drill book: the race that fills it, the shipped entry, and the agent's use of it."""

import dataclasses
import json

import numpy as np
import pytest
from ccsbench_core.agent import Budget
from ccsbench_core.ccs import CCSConfig, Drill, SpillpointPOMDP, config_hash

from ccsbench_chance import drill_book
from ccsbench_chance.plugin import CHANCE_CONSTRAINED

SMALL = {"belief_particles": 40, "samples_per_iteration": 60, "voi_samples": 3, "horizon": 10}


def build(pomdp=None, overrides=None):
    pomdp = pomdp or SpillpointPOMDP()
    return CHANCE_CONSTRAINED.build(pomdp, SMALL | (overrides or {}), Budget(), np.random.default_rng(0))


def fake_returns(table):
    """A stand-in for the episodes: truth i at location x returns table[x][i]; records every call."""
    calls = []

    def returns(config, seed, indices, locations, overrides, workers):
        calls.append((tuple(indices), tuple(locations)))
        return {x: [table[x][i] for i in indices] for x in locations}

    return returns, calls


def test_the_race_plays_the_finalists_on_more_truths_and_keeps_the_best_of_them(monkeypatch):
    config = CCSConfig.paper()
    rng = np.random.default_rng(3)
    means = {x: 5.0 for x in config.drill_locations} | {0.3: 6.0, 0.5: 5.8, 0.7: 5.9}
    table = {x: list(means[x] + rng.normal(0.0, 0.1, 12)) for x in config.drill_locations}
    table[0.5][:4] = [9.0, 9.0, 9.0, 9.0]  # lucky on the first truths, not on the rest
    returns, calls = fake_returns(table)
    monkeypatch.setattr(drill_book, "_returns", returns)
    entry = drill_book.build_entry(config, seed=1, truths=4, finalists=2, more=8)
    first = [x for x in config.drill_locations if x != 0.5]
    assert calls[0] == ((0, 1, 2, 3), tuple(config.drill_locations))
    finalists = sorted(config.drill_locations, key=lambda x: -np.mean(table[x][:4]))[:2]
    assert 0.5 in finalists and calls[1] == (tuple(range(4, 12)), tuple(finalists))
    other = next(x for x in finalists if x != 0.5)
    chosen = max(finalists, key=lambda x: np.mean(table[x]))
    assert entry.location == chosen
    assert entry.truths["0.5"] == 12 and entry.truths[str(first[-1])] in (4, 12)
    assert entry.means["0.5"] == pytest.approx(np.mean(table[0.5]))
    runner = other if chosen == 0.5 else 0.5
    assert entry.runner_up == runner
    d = np.array(table[chosen]) - np.array(table[runner])
    assert entry.paired_difference == pytest.approx(d.mean())
    assert entry.paired_standard_error == pytest.approx(d.std(ddof=1) / np.sqrt(d.size))
    assert entry.config_hash == config_hash(config)
    json.dumps(entry.to_dict())


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [({"truths": 1}, "truths"), ({"finalists": 0}, "finalists"), ({"more": -1}, "more"),
     ({"workers": 0}, "workers"), ({"locations": (0.15,)}, "locations")],
)  # fmt: skip
def test_the_race_rejects_bad_input(kwargs, name):
    args = {"seed": 1, "truths": 4, "finalists": 2, "more": 0} | kwargs
    with pytest.raises(ValueError, match=name):
        drill_book.build_entry(CCSConfig.paper(), **args)


def test_one_truth_is_the_same_truth_at_every_location(monkeypatch):
    """play_fixed_drill pairs the locations: the truth, the agent's and the environment's seeds depend on
    (seed, index) only."""
    from ccsbench_core import simulate as simulate_module

    seen = []

    def record(pomdp, agent, truth, rng, max_steps):
        seen.append((truth.params, rng.bit_generator.state["state"], agent.rng.bit_generator.state["state"]))
        raise StopIteration

    monkeypatch.setattr(simulate_module, "simulate", record)
    for x in (0.3, 0.5):
        with pytest.raises(StopIteration):
            drill_book.play_fixed_drill((CCSConfig.paper(), 7, 2, x, {}))
    with pytest.raises(StopIteration):
        drill_book.play_fixed_drill((CCSConfig.paper(), 7, 3, 0.3, {}))
    assert seen[0][0] == seen[1][0] and seen[0][1:] == seen[1][1:]
    assert seen[2][0] != seen[0][0]


def test_the_shipped_book_has_the_paper_configuration_and_is_consistent():
    book = drill_book.load_book()
    entry = book[config_hash(CCSConfig.paper())]
    assert entry.location in CCSConfig.paper().drill_locations
    assert entry.parameters == {}  # raced at the planner's defaults
    finalists = [x for x, n in entry.truths.items() if n == max(entry.truths.values())]
    assert str(entry.location) == max(finalists, key=lambda x: entry.means[x])
    assert entry.runner_up is not None and str(entry.runner_up) in finalists


def test_the_agent_drills_where_the_book_says():
    entry = drill_book.book_entry(CCSConfig.paper())
    agent = build()
    action = agent.act()
    assert action == Drill(entry.location)
    assert agent.info["reason"] == "drill book"
    assert agent.info["drill_book"]["means"] == entry.means
    json.dumps(agent.info)


def test_without_an_entry_the_agent_uses_the_program_rule():
    pomdp = SpillpointPOMDP(dataclasses.replace(CCSConfig.paper(), lambda_obs=-0.2))
    assert drill_book.book_entry(pomdp.config) is None
    agent = build(pomdp)
    agent.act()
    assert agent.info["reason"] == "largest program value"
    assert agent.info["drill_book"] == "no entry for this configuration"
    program = build(overrides={"drill": "program"})
    program.act()
    assert program.info["reason"] == "largest program value" and "drill_book" not in program.info


def test_drill_at_takes_the_nearest_listed_location():
    agent = build(overrides={"drill_at": 0.52})
    assert agent.act() == Drill(0.5)
    assert agent.info["reason"] == "drill_at"


def test_a_book_file_round_trips(tmp_path):
    entry = drill_book.DrillBookEntry(
        "abc", 0.3, {"0.3": 1.0}, {"0.3": 0.1}, {"0.3": 2}, None, None, None, "0.0", {}, 1
    )
    path = tmp_path / "book.json"
    path.write_text(json.dumps({"entries": {"abc": entry.to_dict()}}))
    assert drill_book.load_book(path) == {"abc": entry}
    assert drill_book.load_book(tmp_path / "missing.json") == {}


def test_the_shipped_book_was_raced_with_this_minor_version_of_the_planner():
    """A minor release changes the planner's decisions (CHANGELOG), and with them what each drill location
    is worth: such a release races the book again (the command in the plugin README)."""
    from ccsbench_chance import __version__

    entry = drill_book.book_entry(CCSConfig.paper())
    assert entry.planner_version.split(".")[:2] == __version__.split(".")[:2]


def test_a_race_episode_has_the_overrides_and_the_drill_location():
    race = drill_book.race_episode(CCSConfig.paper(), 7, 2, 0.5, {"observation_rule": "voi"})
    assert race.agent.observation_rule == "voi" and race.agent.drill_at == 0.5
    assert race.agent.observe_at_stop == "never"  # the voi rule's default
    again = drill_book.race_episode(CCSConfig.paper(), 7, 2, 0.3, {})
    assert again.truth.params == race.truth.params and again.agent.observation_rule == "at-stop"
    assert again.agent.observe_at_stop == "posterior"  # what at-stop implies
