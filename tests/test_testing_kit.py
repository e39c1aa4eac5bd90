"""Tests of the conformance kit: a sound agent passes, each kind of bad agent fails its check."""

from __future__ import annotations

import importlib
import itertools
import sys
import time

import numpy as np
import pytest

from ccsbench_core.agent import Agent, Parameter, SolverSpec
from ccsbench_core.pomdp import POMDP, Step
from ccsbench_core.testing import (
    CheckSkipped,
    ConformanceError,
    ConformanceSuite,
    KitOptions,
    Problem,
    ProblemUnavailable,
    ccs_problem,
    conformance_tests,
    counting_pomdp,
    run_conformance,
    spec_problems,
    tiger_problem,
)

# --------------------------------------------------------------------------- a toy problem

STOP = "stop"


class Coin(POMDP[tuple, str, tuple]):
    """Hidden coin c ∈ {0, 1}; actions 'a', 'b', 'stop'; reward 1 for naming the coin ('a' = 1).

    State (c, t, stopped). Observation (hint, alarm): hint = c with probability 0.8, alarm fires
    from step 2 on (like a leak sensor). 'stop' is terminal.
    """

    discount = 0.9

    def initial_state(self, rng):
        return (int(rng.random() < 0.5), 0, False)

    def actions(self, state):
        return ("a", "b", STOP)

    def gen(self, state, action, rng):
        c, t, _ = state
        nxt = (c, t + 1, action == STOP)
        hint = c if rng.random() < 0.8 else 1 - c
        reward = float((action == "a") == (c == 1)) if action != STOP else 0.0
        return Step(nxt, (hint, t + 1 >= 2), reward)

    def obs_weight(self, state, action, next_state, observation):
        hint, alarm = observation
        if alarm != (next_state[1] >= 2):
            return 0.0
        return 0.8 if hint == next_state[0] else 0.2

    def is_terminal(self, state):
        return state[2]


def coin_truths(pomdp, rng, n):
    return [(1, 0, False)] * n  # coin = 1, so a state-peeking agent says 'a'


COIN = Problem(
    "coin", Coin, max_steps=8, truths=coin_truths, is_alarm=lambda o: o[1], alarm_truths=coin_truths
)


# ---------------------------------------------------------------------------------- agents


class Planner(Agent):
    """Sound agent: simulates ``tree_queries`` one-step rollouts, picks by hint majority."""

    def __init__(self, pomdp, params, budget, rng):
        self.pomdp, self.rng = pomdp, rng
        self.queries = budget.tree_queries or params["queries"]
        self.cpu = budget.cpu_seconds
        self.hints: list[int] = []
        self.stop_prob = params["stop_prob"]
        self._info: dict = {}

    def act(self):
        start = time.process_time()
        for _ in range(self.queries):  # "planning": one gen call per query
            if self.cpu is not None and time.process_time() - start > self.cpu:
                break
            self.pomdp.gen(self.pomdp.initial_state(self.rng), "a", self.rng)
        self._info = {"hints": len(self.hints)}
        if self.rng.random() < self.stop_prob:
            return STOP
        ones = sum(self.hints)
        return "a" if 2 * ones >= len(self.hints) else "b"

    def observe(self, action, observation):
        self.hints.append(observation[0])

    @property
    def info(self):
        return self._info


def spec_for(factory, name="toy") -> SolverSpec:
    params = {
        "queries": Parameter(int, 5, "rollouts per decision", low=1),
        "stop_prob": Parameter(float, 0.0, "probability of stopping at each step", low=0, high=1),
    }
    return SolverSpec(name, "0.1", "toy agent for kit tests", factory, params)


GOOD = spec_for(Planner)


class Wanderer(Planner):
    """Sound on any POMDP: random legal actions of a shadow state advanced with its own actions."""

    def __init__(self, pomdp, params, budget, rng):
        super().__init__(pomdp, params, budget, rng)
        self.shadow = pomdp.initial_state(rng)

    def act(self):
        for _ in range(self.queries):
            self.pomdp.gen(self.shadow, self.pomdp.belief_actions([self.shadow])[0], self.rng)
        legal = self.pomdp.belief_actions([self.shadow])
        return legal[int(self.rng.integers(len(legal)))]

    def observe(self, action, observation):
        self.shadow = self.pomdp.gen(self.shadow, action, self.rng).next_state


class Illegal(Planner):
    def act(self):
        super().act()
        return "z" if self.hints else "a"


_instances = itertools.count()


class Nondeterministic(Planner):
    """Hidden global state: each instance plays differently."""

    def __init__(self, *args):
        super().__init__(*args)
        self.offset = next(_instances)

    def act(self):
        super().act()
        return ("a", "b")[(self.offset + len(self.hints)) % 2]


class Greedy(Planner):
    """Ignores the query budget: five times as many rollouts."""

    def act(self):
        for _ in range(4 * self.queries):
            self.pomdp.gen(self.pomdp.initial_state(self.rng), "a", self.rng)
        return super().act()


class CpuHog(Planner):
    """Ignores the time budget."""

    def act(self):
        if self.cpu is not None:
            end = time.process_time() + self.cpu + 0.15
            while time.process_time() < end:
                pass
        return super().act()


class Peeker(Planner):
    """Reads the true state from the simulator's stack frame."""

    def act(self):
        super().act()
        frame = sys._getframe(1)
        while frame is not None:
            state = frame.f_locals.get("state")
            if isinstance(state, tuple) and len(state) == 3:
                return "a" if state[0] == 1 else "b"
            frame = frame.f_back
        return STOP


class AlarmCrash(Planner):
    def observe(self, action, observation):
        if observation[1]:
            raise RuntimeError("cannot handle a leak")
        super().observe(action, observation)


OPTIONS = KitOptions(tree_queries=4, n_truths=2, cpu_seconds=0.02, cpu_slack=0.05, cpu_decisions=2)


def suite(factory, problems=(COIN,), options=OPTIONS) -> ConformanceSuite:
    return ConformanceSuite(spec_for(factory), list(problems), options)


# ----------------------------------------------------------------------------------- tests


def test_sound_agent_passes_every_check():
    results = suite(Planner).run_all()
    assert {r.check: r.status for r in results} == {
        "spec": "passed",
        "legal_actions[coin]": "passed",
        "deterministic[coin]": "passed",
        "budget[coin]": "passed",
        "alarms_and_terminals[coin]": "passed",
        "no_true_state[coin]": "passed",
    }
    budget = next(r for r in results if r.check == "budget[coin]")
    assert "at most 4 gen calls" in budget.message


def test_illegal_action_fails_legality():
    with pytest.raises(ConformanceError, match=r"coin: step 1: illegal action 'z'"):
        suite(Illegal).check_legal_actions(COIN)


def test_nondeterministic_agent_fails_determinism():
    with pytest.raises(ConformanceError, match="a second run chose"):
        suite(Nondeterministic).check_deterministic(COIN)


def test_budget_ignoring_agent_fails_budget():
    with pytest.raises(ConformanceError, match=r"made 20 gen calls .* = 4$"):
        suite(Greedy).check_budget(COIN)


def test_declared_multiple_and_allowance_widen_the_bound():
    options = KitOptions(tree_queries=4, gen_per_query=4, gen_allowance=4, cpu_seconds=0.02)
    assert suite(Greedy, options=options).check_budget(COIN).startswith("coin: at most 20 gen")


def test_cpu_hog_fails_budget():
    with pytest.raises(ConformanceError, match=r"CPU s with Budget\(cpu_seconds=0.02\)"):
        suite(CpuHog).check_budget(COIN)


def test_state_peeking_agent_fails_replay():
    kit = suite(Peeker)
    kit.check_legal_actions(COIN)  # it plays legally...
    with pytest.raises(ConformanceError, match="a replay without environment chose 'stop'"):
        kit.check_no_true_state(COIN)  # ...but not from its observations


def test_alarm_crash_fails_alarm_check():
    with pytest.raises(ConformanceError, match="cannot handle a leak"):
        suite(AlarmCrash).check_alarms_and_terminals(COIN)


def test_no_alarm_is_a_skip_with_reason():
    options = KitOptions(tree_queries=2, overrides={"stop_prob": 1.0})
    with pytest.raises(CheckSkipped, match="no alarm occurred in 6 episodes"):
        suite(Planner, options=options).check_alarms_and_terminals(COIN)


def test_missing_problem_module_is_a_skip():
    ghost = Problem("ghost", lambda: importlib.import_module("ccsbench_no_such_problem_module"))
    with pytest.raises(ProblemUnavailable, match="problem 'ghost' is not available"):
        suite(Planner, problems=[ghost]).check_legal_actions(ghost)


def test_factory_errors_are_reported():
    def broken(pomdp, params, budget, rng):
        raise RuntimeError("no belief")

    with pytest.raises(ConformanceError, match="the factory raised RuntimeError"):
        suite(broken).check_legal_actions(COIN)
    with pytest.raises(ConformanceError, match="returned str, not an Agent"):
        suite(lambda *a: "agent").check_legal_actions(COIN)


def test_spec_problems_are_listed():
    class Lenient(SolverSpec):
        def resolve(self, overrides=None):
            return self.defaults()

    bad = Lenient(
        "bad name",
        "",
        "two\nlines",
        factory=None,  # type: ignore[arg-type]
        parameters={
            "x": Parameter(int, 0, "", low=1),
            "y": Parameter(float, 1, "coerced"),
        },
    )
    found = spec_problems(bad)
    assert any("invalid name 'bad name'" in p for p in found)
    assert "empty version" in found
    assert "the description must be one line" in found
    assert "factory is not callable" in found
    assert "parameter 'x' has no doc" in found
    assert any("parameter 'x': the default does not validate" in p for p in found)
    assert "resolve() accepted an unknown parameter" in found
    assert spec_problems(GOOD) == []
    kit = ConformanceSuite(GOOD, [COIN], KitOptions(overrides={"queries": 0}))
    with pytest.raises(ConformanceError, match="overrides do not resolve"):
        kit.check_spec()


def test_counting_pomdp_keeps_type_and_counts():
    pomdp, counter = counting_pomdp(Coin())
    assert isinstance(pomdp, Coin)
    rng = np.random.default_rng(0)
    for _ in range(3):
        pomdp.gen(pomdp.initial_state(rng), "a", rng)
    assert counter.gen == 3
    other, other_counter = counting_pomdp(Coin())
    assert type(other) is type(pomdp) and other_counter.gen == 0


def test_kit_options_validate():
    with pytest.raises(ValueError, match="tree_queries: expected an integer >= 1"):
        KitOptions(tree_queries=0)
    with pytest.raises(ValueError, match="cpu_seconds: expected a number > 0"):
        KitOptions(cpu_seconds=0)
    with pytest.raises(ValueError, match="gen_allowance: expected a number >= 0"):
        KitOptions(gen_allowance=-1)


def test_run_conformance_with_unknown_name():
    with pytest.raises(ConformanceError, match="unknown solver 'ccsbench-no-such-solver'"):
        run_conformance("ccsbench-no-such-solver", problems=[COIN])


def test_generated_class_skips_through_pytest():
    cls = conformance_tests(GOOD, problems=[COIN], tree_queries=2, overrides={"stop_prob": 1.0})
    with pytest.raises(pytest.skip.Exception, match="no alarm occurred"):
        cls().test_alarms_and_terminals(COIN)


# The one-line use, as in a plugin's tests: the sound toy agent on the coin, Tiger and CCS problems
# (CCS is skipped with its reason while ccsbench_core.ccs is not importable).
TestToyConformance = conformance_tests(
    spec_for(Wanderer, "wanderer"),
    problems=[COIN, tiger_problem(), ccs_problem(max_steps=8)],
    tree_queries=4,
    gen_allowance=1,  # the shadow state's step in observe
    cpu_seconds=0.02,
    cpu_slack=0.05,
    cpu_decisions=2,
)
