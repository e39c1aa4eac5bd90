"""Tests of the episode simulator and the JSON conversion of its records."""

from __future__ import annotations

import enum
import json
import math
from dataclasses import dataclass

import numpy as np
import pytest

from ccsbench_core.agent import Agent
from ccsbench_core.models import Tiger
from ccsbench_core.pomdp import POMDP, Step
from ccsbench_core.simulate import IllegalActionError, simulate, to_jsonable


@dataclass(frozen=True)
class Move:
    size: int


@dataclass(frozen=True)
class Seen:
    position: int
    noisy: float


class Walk(POMDP[int, Move, Seen]):
    """Walk right from 0; reward = step size; terminal at position >= goal; noisy reading."""

    discount = 0.5

    def __init__(self, goal: int = 3) -> None:
        self.goal = goal

    def initial_state(self, rng):
        return 0

    def actions(self, state):
        return (Move(1), Move(2))

    def gen(self, state, action, rng):
        nxt = state + action.size
        return Step(nxt, Seen(nxt, float(rng.normal())), float(action.size))

    def obs_weight(self, state, action, next_state, observation):
        return float(observation.position == next_state)

    def is_terminal(self, state):
        return state >= self.goal

    def state_record(self, state):
        return {"position": state, "half": state / 2}


class WalkWithMetrics(Walk):
    def episode_metrics(self, initial_state, episode):
        return {"start": initial_state, "final": episode.state_records[-1]["position"]}


class Scripted(Agent):
    """Plays a fixed list of actions, remembers what it saw, exposes a mutable info dict."""

    def __init__(self, actions):
        self.script = list(actions)
        self.seen = []
        self._info = {"decisions": 0, "values": np.array([1.5, 2.5])}

    def act(self):
        self._info["decisions"] += 1
        return self.script[len(self.seen)]

    def observe(self, action, observation):
        self.seen.append((action, observation))

    @property
    def info(self):
        return self._info


def _rng(seed=0):
    return np.random.default_rng(seed)


def test_episode_until_terminal_records_everything():
    agent = Scripted([Move(1), Move(2)])
    ep = simulate(Walk(), agent, 0, _rng())
    assert ep.actions == (Move(1), Move(2))
    assert [o.position for o in ep.observations] == [1, 3]
    assert agent.seen == list(zip(ep.actions, ep.observations, strict=True))
    assert ep.rewards == (1.0, 2.0)
    assert ep.state_records == (
        {"position": 0.0, "half": 0.0},
        {"position": 1.0, "half": 0.5},
        {"position": 3.0, "half": 1.5},
    )
    assert ep.terminated and not ep.truncated
    assert ep.steps == 2
    assert ep.metrics == {"return": 3.0, "discounted_return": 1.0 + 0.5 * 2.0, "steps": 2}
    for times in (ep.act_wall_seconds, ep.act_cpu_seconds, ep.observe_wall_seconds):
        assert len(times) == 2 and all(t >= 0 for t in times)
    assert len(ep.observe_cpu_seconds) == 2


def test_agent_info_is_snapshotted_per_step():
    ep = simulate(Walk(), Scripted([Move(1), Move(2)]), 0, _rng())
    assert [i["decisions"] for i in ep.agent_info] == [1, 2]
    assert ep.agent_info[0]["values"] == [1.5, 2.5]


def test_truncation_and_environment_randomness():
    tiger = Tiger()
    agent = Scripted(["listen"] * 5)
    ep = simulate(tiger, agent, "tiger-left", _rng(3), max_steps=5)
    assert ep.truncated and not ep.terminated and ep.steps == 5
    assert ep.state_records == ()
    assert ep.metrics["return"] == -5.0
    assert math.isclose(ep.metrics["discounted_return"], -sum(0.95**t for t in range(5)))
    again = simulate(tiger, Scripted(["listen"] * 5), "tiger-left", _rng(3), max_steps=5)
    assert again.observations == ep.observations


def test_terminal_initial_state_asks_nothing():
    agent = Scripted([])
    ep = simulate(Walk(goal=0), agent, 0, _rng())
    assert ep.steps == 0 and ep.terminated and ep.metrics["steps"] == 0
    assert agent._info["decisions"] == 0


def test_illegal_action_raises_with_the_action():
    with pytest.raises(IllegalActionError, match=r"step 1: illegal action Move\(size=5\)") as err:
        simulate(Walk(), Scripted([Move(1), Move(5)]), 0, _rng())
    assert err.value.action == Move(5)
    assert err.value.step == 1
    assert err.value.legal == (Move(1), Move(2))


def test_pomdp_metrics_are_used_when_defined():
    ep = simulate(WalkWithMetrics(), Scripted([Move(2), Move(2)]), 0, _rng())
    assert ep.metrics == {"start": 0, "final": 4.0}


def test_to_json_dict_is_json():
    ep = simulate(WalkWithMetrics(), Scripted([Move(1), Move(2)]), 0, _rng())
    data = json.loads(json.dumps(ep.to_json_dict(), allow_nan=False))
    assert data["actions"] == [{"type": "Move", "size": 1}, {"type": "Move", "size": 2}]
    assert data["observations"][0]["type"] == "Seen"
    assert data["steps"] == 2 and data["terminated"] is True
    assert data["metrics"] == {"start": 0, "final": 3.0}


def test_bad_arguments():
    with pytest.raises(ValueError, match=r"rng: expected a numpy\.random\.Generator"):
        simulate(Walk(), Scripted([]), 0, np.random.RandomState(0))
    with pytest.raises(ValueError, match="max_steps: expected an integer >= 0"):
        simulate(Walk(), Scripted([]), 0, _rng(), max_steps=-1)
    with pytest.raises(ValueError, match="max_steps"):
        simulate(Walk(), Scripted([]), 0, _rng(), max_steps=2.0)


def test_non_json_agent_info_is_an_error():
    class Bad(Scripted):
        @property
        def info(self):
            return {"thing": object()}

    with pytest.raises(TypeError, match=r"agent\.info at step 0 is not JSON-serialisable"):
        simulate(Walk(), Bad([Move(1)]), 0, _rng())


class Colour(enum.Enum):
    RED = 1


@dataclass(frozen=True)
class Nested:
    inner: Move
    values: tuple[float, ...]


def test_to_jsonable_conversions():
    assert to_jsonable(Nested(Move(1), (1.0, math.inf))) == {
        "type": "Nested",
        "inner": {"type": "Move", "size": 1},
        "values": [1.0, "Infinity"],
    }
    assert to_jsonable(Colour.RED) == {"type": "Colour", "name": "RED"}
    assert to_jsonable({1: np.float64(2.5), "k": np.int32(3)}) == {"1": 2.5, "k": 3}
    assert to_jsonable([math.nan, -math.inf, None, True, "s"]) == [
        "NaN",
        "-Infinity",
        None,
        True,
        "s",
    ]
    assert to_jsonable(np.arange(3)) == [0, 1, 2]
    assert to_jsonable(frozenset({2, 1})) == [1, 2]
    assert type(to_jsonable(np.bool_(True))) is bool
    with pytest.raises(TypeError, match="cannot convert object"):
        to_jsonable(object())
    with pytest.raises(TypeError, match="JSON key"):
        to_jsonable({(1, 2): 3})


def test_agent_failure_keeps_the_partial_episode():
    class Crashing(Scripted):
        def observe(self, action, observation):
            if len(self.seen) == 1:
                raise RuntimeError("belief update failed")
            super().observe(action, observation)

    with pytest.raises(RuntimeError, match="belief update failed") as err:
        simulate(Walk(goal=10), Crashing([Move(1)] * 5), 0, _rng())
    partial = err.value.partial_episode
    # the second step was applied by the environment before observe() failed: it was played and stays
    assert partial.actions == (Move(1), Move(1)) and partial.rewards == (1.0, 1.0)
    assert len(partial.state_records) == 3 and len(partial.act_cpu_seconds) == 2
    assert len(partial.observe_wall_seconds) == 2
    assert not partial.terminated and not partial.truncated and partial.metrics == {}


def test_a_failure_in_act_leaves_no_step():
    class Failing(Scripted):
        def act(self):
            if len(self.seen) == 2:
                raise RuntimeError("search failed")
            return super().act()

    with pytest.raises(RuntimeError, match="search failed") as err:
        simulate(Walk(goal=10), Failing([Move(1)] * 5), 0, _rng())
    partial = err.value.partial_episode
    assert partial.actions == (Move(1), Move(1)) and len(partial.state_records) == 3
