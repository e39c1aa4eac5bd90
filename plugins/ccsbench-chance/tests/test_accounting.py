"""Accounting lines tested on cases where they matter: the episode risk after several Injects, the risk
budget left after each, and the observation worth with unsorted tail draws and a history likelihood that
is not zero."""

import numpy as np
import pytest
from ccsbench_core.ccs import CCSObservation, Inject, Observe, Stop

from .test_agent import NO_LEAK, build, drilled, stub_loglik


def test_the_claimed_episode_risk_compounds_the_step_risks():
    """1 - Π(1 - δ_t): after steps of risk 0.1, 0.2 and 0.3, 1 - 0.9·0.8·0.7 = 0.496 (adding them would
    claim 0.6, the largest step alone 0.3)."""
    agent = build()
    drilled(agent, 0.5)
    for delta in (0.1, 0.2, 0.3):
        agent._inject(0.01, delta, "test")
    assert agent.claimed_risk == pytest.approx(1 - 0.9 * 0.8 * 0.7)
    assert agent.info["claimed_episode_risk"] == pytest.approx(0.496)


def test_the_risk_budget_left_after_each_inject_is_the_conditional_one():
    """ε' = (ε - δ) / (1 - δ) after each Inject without a leak: P(leak ever) = δ + (1 - δ)·ε' <= ε holds
    with equality over the whole episode."""
    agent = build({"eps": 0.05})
    drilled(agent, 0.5)
    eps, deltas = agent.risk_budget, (0.01, 0.02, 0.005)
    expected = eps
    survive = 1.0
    for delta in deltas:
        agent._inject(0.01, delta, "test")
        agent.observe(Inject(0.01), NO_LEAK)
        expected = (expected - delta) / (1 - delta)
        survive *= 1 - delta
        assert agent.risk_budget == pytest.approx(expected)
    # the episode's leak probability if the rest of the budget is spent: exactly eps
    assert 1 - survive * (1 - agent.risk_budget) == pytest.approx(eps)


def test_the_observation_worth_sorts_unsorted_draws_and_subtracts_the_base_likelihood(monkeypatch):
    """As the known-reweighting case (every draw below 0.05 ruled out), but with the tail draws in random
    order and a history log-likelihood that varies from draw to draw: the worth reads the budget's
    quantile of the sorted survivors, weighted by the observation's likelihood alone (the base cancels)."""
    agent = build({"observe_at_stop": "posterior"})
    drilled(agent, 0.5)
    rng = np.random.default_rng(5)
    n, budget = 1000, 0.01
    remaining = rng.permutation(np.linspace(0.0, 0.1, n))
    base = rng.normal(0.0, 3.0, n)  # a base the worth must subtract, or it reweights the draws by exp(base)
    theta = np.tile(agent.pomdp.state_params(agent.belief.particles[0]), (n, 1))
    agent._tail_sample = (theta, np.full(n, 1.0 / n), remaining)
    agent.risk_budget = budget
    known = len(agent.belief.history)
    ruled_out = np.where(remaining >= 0.05, 0.0, -np.inf)
    stub_loglik(
        monkeypatch,
        agent.pomdp,
        lambda params, history: base if len(history) == known else base + ruled_out,
    )
    worth = agent._observation_worth(np.sort(remaining)[:40], np.full(40, 1 / 40), None)
    alive = np.sort(remaining[remaining >= 0.05])
    volume = alive[int(budget * alive.size)]
    config = agent.pomdp.config
    for c, locations in enumerate(agent.configurations):
        expected = config.lambda_trapped * agent.pomdp.discount * volume + config.lambda_obs * len(locations)
        assert worth[c] == pytest.approx(expected)


# ---------------------------------------------------------------------------------------------------------
# what the first mutation pass left alive (benchmarks/RESULTS.md, "Test power")

LEAK = CCSObservation(True, False)


def test_a_leak_is_remembered_and_ends_the_risk_accounting_and_the_belief_updates(monkeypatch):
    agent = build()
    drilled(agent, 0.5)
    budget = agent.risk_budget
    calls = []
    monkeypatch.setattr(agent.updater, "update", lambda *a: calls.append(a))
    agent._inject(0.01, 0.2, "test")
    agent.observe(Inject(0.01), LEAK)
    agent.observe(Inject(0.01), NO_LEAK)  # a later quiet reading does not forget the leak
    assert agent.act() == Stop()
    assert agent.leak_seen and agent.risk_budget == budget and calls == []


def test_only_an_inject_under_episode_allocation_spends_the_budget_and_only_its_own_risk():
    agent = build({"eps": 0.05})
    drilled(agent, 0.5)
    agent._inject(0.01, 0.02, "test")
    agent.observe(Observe(agent.configurations[0]), NO_LEAK)  # not an Inject: nothing is spent
    assert agent.risk_budget == pytest.approx(0.05)
    agent.observe(Inject(0.01), NO_LEAK)  # the risk of an Inject the agent did not choose is 0 (reset)
    assert agent.risk_budget == pytest.approx(0.05)
    agent._inject(0.01, 1.0, "test")  # a certain leak that did not happen leaves nothing
    agent.observe(Inject(0.01), NO_LEAK)
    assert agent.risk_budget == 0.0
    per_decision = build({"eps": 0.05, "risk_allocation": "decision"})
    drilled(per_decision, 0.5)
    per_decision._inject(0.01, 0.02, "test")
    per_decision.observe(Inject(0.01), NO_LEAK)
    assert per_decision.risk_budget == pytest.approx(0.05)


def test_a_failed_belief_update_is_a_planner_error_and_its_time_is_measured(monkeypatch):
    """The update runs at the start of the next act(), timed there, and its failure stops the episode."""
    import itertools

    from ccsbench_core import planning
    from ccsbench_core.agent import PLANNER_ERROR

    agent = build()
    drilled(agent, 0.5)

    def broken(*_):
        raise RuntimeError("no particle explains the reading")

    monkeypatch.setattr(agent.updater, "update", broken)
    agent.observe(Inject(0.01), NO_LEAK)
    assert agent.failure is None  # observe() only records the pair
    clock = itertools.chain([3.0, 10.5], itertools.count(11.0))
    monkeypatch.setattr(planning.time, "process_time", lambda: next(clock))
    assert agent.act() == Stop()
    monkeypatch.undo()
    assert agent.info["belief_cpu_seconds"] == pytest.approx(7.5)
    assert agent.info[PLANNER_ERROR] == "belief update failed: RuntimeError: no particle explains the reading"


def test_the_budget_quantile_at_its_edges():
    from ccsbench_chance.agent import _budget_quantile

    values = np.array([0.1, 0.2, 0.3])
    ones = np.ones(3)
    assert _budget_quantile(values, np.zeros(3), np.zeros(3), 0.5) == 0.0  # no weight left
    assert _budget_quantile(values, ones, np.zeros(3), 1.0) == 0.3  # a level of 1 allows the largest
    assert _budget_quantile(np.arange(4.0), np.ones(4), np.zeros(4), 1.0) == 3.0
    # log factors far from 0 neither overflow nor underflow: only their differences count
    big = np.array([700.0, 700.0, 800.0])
    assert _budget_quantile(values, ones, big, 0.1) == _budget_quantile(values, ones, big - 800.0, 0.1) == 0.3
    assert _budget_quantile(values, ones, np.array([800.0, 0.0, 0.0]), 0.5) == 0.1


def _worth_agent(monkeypatch, remaining, **overrides):
    """An agent whose tail draws are ``remaining`` (equal weights) and whose observations tell nothing."""
    agent = build({"observe_at_stop": "posterior", **overrides})
    drilled(agent, 0.5)
    n = len(remaining)
    theta = np.tile(agent.pomdp.state_params(agent.belief.particles[0]), (n, 1))
    agent._tail_sample = (theta, np.full(n, 1.0 / n), np.asarray(remaining, dtype=float))
    agent.risk_budget = 0.01
    stub_loglik(monkeypatch, agent.pomdp, lambda params, history: np.zeros(n))
    return agent


def test_the_worth_counts_a_volume_equal_to_the_smallest_step_and_needs_outcomes(monkeypatch):
    smallest = float(build().step_volumes[0])
    agent = _worth_agent(monkeypatch, np.full(50, smallest))
    config = agent.pomdp.config
    worth = agent._observation_worth(np.full(5, 1.0), np.full(5, 0.2), None)
    gain = config.lambda_trapped * agent.pomdp.discount * smallest
    assert worth == {
        c: pytest.approx(gain + config.lambda_obs * len(loc)) for c, loc in enumerate(agent.configurations)
    }
    assert (
        _worth_agent(monkeypatch, np.full(50, smallest), voi_samples=0)._observation_worth(
            np.full(5, 1.0), np.full(5, 0.2), None
        )
        == {}
    )  # no outcome to simulate: no worth


def test_the_worth_makes_its_own_tail_draws_when_no_step_check_made_any(monkeypatch):
    agent = _worth_agent(monkeypatch, np.full(50, 0.05))
    sample = agent._tail_sample
    agent._tail_sample = None
    calls = []

    def step_tail(r, w, allowed, volumes, limits=None):
        calls.append((allowed, list(volumes)))
        agent._tail_sample = sample

    monkeypatch.setattr(agent, "_step_tail", step_tail)
    worth = agent._observation_worth(np.full(5, 1.0), np.full(5, 0.2), None)
    assert calls == [(0.01, [float(agent.step_volumes[0])])] and len(worth) == len(agent.configurations)


def test_past_its_cpu_deadline_the_worth_simulates_one_outcome_per_configuration(monkeypatch):
    agent = _worth_agent(monkeypatch, np.full(50, 0.05), voi_samples=6)
    outcomes = []
    real = agent.pomdp.gen

    def gen(state, action, rng):
        outcomes.append(action)
        return real(state, action, rng)

    monkeypatch.setattr(agent.pomdp, "gen", gen)
    agent._observation_worth(np.full(5, 1.0), np.full(5, 0.2), deadline=0.0)  # long past
    assert len(outcomes) == len(agent.configurations) and agent.info.get("budget_stopped") is True
    outcomes.clear()
    agent._observation_worth(np.full(5, 1.0), np.full(5, 0.2), deadline=None)
    assert len(outcomes) == 6 * len(agent.configurations)


def test_the_worth_with_one_outcome_and_none_and_a_deadline_still_ahead(monkeypatch):
    agent = _worth_agent(monkeypatch, np.full(50, 0.05), voi_samples=1)
    sample, agent._tail_sample = agent._tail_sample, None
    calls = []

    def step_tail(r, w, allowed, volumes, limits=None):
        calls.append(allowed)
        agent._tail_sample = sample

    monkeypatch.setattr(agent, "_step_tail", step_tail)
    assert len(agent._observation_worth(np.full(5, 1.0), np.full(5, 0.2), None)) == len(agent.configurations)
    assert len(calls) == 1  # one outcome is enough to be worth drawing the tail
    none = _worth_agent(monkeypatch, np.full(50, 0.05), voi_samples=0)
    none._tail_sample = None
    monkeypatch.setattr(none, "_step_tail", lambda *a: calls.append("drawn"))
    assert none._observation_worth(np.full(5, 1.0), np.full(5, 0.2), None) == {} and len(calls) == 1
    ahead = _worth_agent(monkeypatch, np.full(50, 0.05), voi_samples=6)
    outcomes = []
    real = ahead.pomdp.gen
    monkeypatch.setattr(ahead.pomdp, "gen", lambda s, a, rng: outcomes.append(a) or real(s, a, rng))
    ahead._observation_worth(np.full(5, 1.0), np.full(5, 0.2), deadline=1e12)  # far ahead: every outcome
    assert len(outcomes) == 6 * len(ahead.configurations) and "budget_stopped" not in ahead.info


def test_the_risk_allocation_is_compared_by_value():
    """A risk_allocation string that is equal but not the same object as the literal still allocates."""
    agent = build({"eps": 0.05, "risk_allocation": "".join(["epi", "sode"])})
    drilled(agent, 0.5)
    agent._inject(0.01, 0.02, "test")
    agent.observe(Inject(0.01), NO_LEAK)
    assert agent.risk_budget == pytest.approx((0.05 - 0.02) / 0.98)


# ---------------------------------------------------------------------------------------------------------
# what the mutation run of the step check, the break-even risk and the risk level left alive


def test_a_risk_source_named_at_run_time_is_compared_by_value():
    """A solver string's value is a string built at run time, not the interned literal."""
    from ccsbench_core import Budget
    from ccsbench_core.ccs import CCSConfig, SpillpointPOMDP

    from ccsbench_chance.plugin import CHANCE_CONSTRAINED

    from .test_agent import SMALL

    def built(pomdp, source):
        params = SMALL | {"risk_source": "".join(source), "eps": 0.03}
        return CHANCE_CONSTRAINED.build(pomdp, params, Budget(), np.random.default_rng(0))

    assert built(SpillpointPOMDP(), ["re", "ward"]).risk_source == "reward"
    variant = SpillpointPOMDP(CCSConfig.preset("ccpomdp-ijcai24"))
    on_variant = built(variant, ["e", "ps"])
    assert on_variant.risk_source == "eps" and on_variant.risk_budget == pytest.approx(0.03)
    assert built(variant, ["con", "straint"]).risk_source.startswith("chance constraint P(failure) <= ")


def test_a_program_volume_below_every_rate_stops_with_its_reason(monkeypatch):
    from ccsbench_core.agent import PLANNER_ERROR

    from ccsbench_chance.program import ProgramResult

    agent = build({"voi_samples": 0})
    drilled(agent, 0.5)
    result = ProgramResult(True, "optimal", 1.0, np.full(agent.program.horizon, 0.0005))
    monkeypatch.setattr(agent.program, "solve", lambda *a, **k: result)
    assert agent.act() == Stop()
    assert agent.info["reason"] == "program's first volume below the smallest rate; no observation pays"
    assert PLANNER_ERROR not in agent.info


def test_the_value_check_takes_a_step_of_small_positive_expected_return(monkeypatch):
    """A plan worth 0.5 whose full step cannot leak: expected return 0.5 > 0, so the step is taken."""
    from .test_agent import _plan_worth

    agent = build({"voi_samples": 0, "value_check": True})
    drilled(agent, 0.5)
    n = len(agent.belief)
    monkeypatch.setattr(agent, "remaining_capacities", lambda: np.linspace(1.0, 2.0, n))
    monkeypatch.setattr(agent, "_step_tail", lambda r, w, allowed, volumes, _=None: (_NoRisk(), {"draws": 0}))
    _plan_worth(agent, 0.5, monkeypatch)
    assert agent.act() == Inject(0.07)
    assert agent.info["step_checks"][0]["expected_return"] == pytest.approx(0.5)


class _NoRisk:
    def probability_below(self, volume: float) -> float:
        return 0.0


def _fixed_step(agent, monkeypatch, first_volume: float, value: float, risk: float):
    """The program plans ``first_volume`` now, worth ``value``, and every candidate rate risks ``risk``."""
    from ccsbench_chance.program import ProgramResult

    class Tail:
        def probability_below(self, volume: float) -> float:
            return risk

    result = ProgramResult(True, "optimal", value, np.full(agent.program.horizon, first_volume))
    monkeypatch.setattr(agent.program, "solve", lambda *a, **k: result)
    monkeypatch.setattr(agent, "_step_tail", lambda r, w, allowed, volumes, _=None: (Tail(), {"draws": 0}))


def test_a_single_fitting_rate_is_checked_and_taken(monkeypatch):
    """A first volume of 0.003 fits only the small rate (0.001 per step): it is the one candidate."""
    agent = build({"voi_samples": 0})
    drilled(agent, 0.5)
    _fixed_step(agent, monkeypatch, 0.003, 1.0, 0.0)
    assert agent.act() == Inject(0.01)
    assert [c["rate"] for c in agent.info["step_checks"]] == [0.01]


def test_the_value_check_stops_at_an_expected_return_of_exactly_zero(monkeypatch):
    """A plan worth 0 with no risk returns 0 in expectation, no more than stopping: Stop."""
    agent = build({"voi_samples": 0, "value_check": True})
    drilled(agent, 0.5)
    _fixed_step(agent, monkeypatch, 0.007, 0.0, 0.0)
    assert agent.act() == Stop()
    assert agent.info["reason"] == "no rate within the risk budget whose expected return beats stopping"


def test_a_risk_equal_to_its_limit_is_within_it(monkeypatch):
    """Every rate risking exactly the budget ε = 0.05 is within it; with a plan worth 0.01 the value check
    stops it, and says that the return, not the risk, stopped it."""
    agent = build({"voi_samples": 0, "value_check": True, "eps": 0.05})
    drilled(agent, 0.5)
    _fixed_step(agent, monkeypatch, 0.007, 0.01, agent.risk_budget)
    assert agent.act() == Stop()
    assert agent.info["reason"] == "no rate within the risk budget whose expected return beats stopping"


def test_without_the_value_check_a_risk_equal_to_the_budget_is_taken(monkeypatch):
    agent = build({"voi_samples": 0, "eps": 0.05})
    drilled(agent, 0.5)
    _fixed_step(agent, monkeypatch, 0.007, 1.0, agent.risk_budget)
    assert agent.act() == Inject(0.07)
    assert agent.info["step_risk"] == agent.risk_budget
