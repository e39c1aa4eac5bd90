"""Accounting lines tested on cases where they matter: the episode risk after several Injects, the risk
budget left after each, and the observation worth with unsorted tail draws and a history likelihood that
is not zero."""

import numpy as np
import pytest
from ccsbench_core.ccs import Inject

from .test_agent import NO_LEAK, build, drilled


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
    monkeypatch.setattr(
        agent.pomdp,
        "history_loglik",
        lambda params, history: base if len(history) == known else base + ruled_out,
    )
    worth = agent._observation_worth(np.sort(remaining)[:40], np.full(40, 1 / 40), None)
    alive = np.sort(remaining[remaining >= 0.05])
    volume = alive[int(budget * alive.size)]
    config = agent.pomdp.config
    for c, locations in enumerate(agent.configurations):
        expected = config.lambda_trapped * agent.pomdp.discount * volume + config.lambda_obs * len(locations)
        assert worth[c] == pytest.approx(expected)
