"""The cost rule: on a variant with an expected-cost budget β on E[Σ_t γ^t ΔV_exited], every Inject is
charged its expected discounted exited volume, computed here from the predictive CDF independently."""

import numpy as np
import pytest
from ccsbench_core import Budget
from ccsbench_core.ccs import CCSConfig, Inject, SpillpointPOMDP, Stop

from ccsbench_chance.agent import MIN_RISK_LEVEL, expected_cost_budget
from ccsbench_chance.plugin import CHANCE_CONSTRAINED
from ccsbench_chance.program import ProgramResult

from .test_agent import NO_LEAK, SMALL, drilled


@pytest.mark.parametrize(
    ("preset", "source", "expected"),
    [
        ("cobets-icra24", "reward", 1e-6),
        ("cobets-icra24", "constraint", 1e-6),
        ("cpomdp-icaps23", "reward", MIN_RISK_LEVEL * 0.007),  # β = 0: the floor
        ("cobets-icra24", "eps", None),
        ("ccpomdp-ijcai24", "reward", None),  # a chance constraint keeps its probability level
        ("paper", "reward", None),
    ],
)
def test_the_cost_budget_of_each_variant(preset, source, expected) -> None:
    pomdp = SpillpointPOMDP(CCSConfig() if preset == "paper" else CCSConfig.preset(preset))
    budget = expected_cost_budget(pomdp, source, 0.007)
    assert budget == (None if expected is None else pytest.approx(expected))


def _cobets_agent(monkeypatch, a: float):
    """A default agent on cobets-icra24 after drilling, its step check reading F(v) = v / a (remaining
    capacity uniform on [0, a]) and a program whose first volume is a full step."""
    pomdp = SpillpointPOMDP(CCSConfig.preset("cobets-icra24"))
    params = SMALL | {"risk_source": "reward", "voi_samples": 0}
    agent = CHANCE_CONSTRAINED.build(pomdp, params, Budget(), np.random.default_rng(0))
    drilled(agent)  # the agent's own drill decision: the next one is step t = 1
    plan = ProgramResult(True, "optimal", 1.0, np.full(agent.program.horizon, 0.007))
    monkeypatch.setattr(agent.program, "solve", lambda *args, **kwargs: plan)

    class Tail:
        def probability_below(self, volume: float) -> float:
            return min(max(float(volume) / a, 0.0), 1.0)

    monkeypatch.setattr(agent, "_step_tail", lambda r, w, allowed, volumes, _=None: (Tail(), {"draws": 0}))
    return agent


def test_each_step_is_charged_its_expected_exited_volume(monkeypatch) -> None:
    """F(s) = s/a: a step of v lets E[(v − r)^+] = v²/(2a) exit; at step t = 1 the cost discount
    γ = 0.9 applies once. With a = 50 the full step costs 0.9·0.007²/100 = 4.41e-7 <= 1e-6 (taken); the
    budget left is then (1e-6 − 4.41e-7) / (1 − 0.007/50); with a = 20 it costs 1.10e-6 > 1e-6, and the
    small one 0.9·0.001²/40 = 2.25e-8 is taken instead."""
    agent = _cobets_agent(monkeypatch, 50.0)
    assert agent.cost_left == pytest.approx(1e-6)
    assert agent.act() == Inject(0.07)
    check = agent.info["step_checks"][0]
    cost = 0.9 * 0.007**2 / 100.0
    assert check["expected_cost"] == pytest.approx(cost, rel=1e-6)
    agent.observe(Inject(0.07), NO_LEAK)
    assert agent.cost_left == pytest.approx((1e-6 - cost) / (1.0 - 0.007 / 50.0), rel=1e-6)

    agent = _cobets_agent(monkeypatch, 20.0)
    assert agent.act() == Inject(0.01)
    costs = {c["rate"]: c["expected_cost"] for c in agent.info["step_checks"]}
    assert costs[0.07] == pytest.approx(0.9 * 0.007**2 / 40.0, rel=1e-6)
    assert costs[0.01] == pytest.approx(0.9 * 0.001**2 / 40.0, rel=1e-6)


def test_no_rate_within_the_cost_budget_stops(monkeypatch) -> None:
    agent = _cobets_agent(monkeypatch, 0.0005)  # even the small step overfills half the time
    assert agent.act() == Stop()
    assert agent.info["reason"] == "no rate within the cost budget"


def test_a_stated_eps_keeps_the_probability_rule_on_a_cost_variant() -> None:
    pomdp = SpillpointPOMDP(CCSConfig.preset("cobets-icra24"))
    agent = CHANCE_CONSTRAINED.build(pomdp, SMALL | {"eps": 0.01}, Budget(), np.random.default_rng(0))
    assert agent.cost_left is None and agent.risk_budget == 0.01
