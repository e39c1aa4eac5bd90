"""The reward rule (``risk_source="reward"``): each Inject is held to the leak probability at which its
expected return is zero, computed here from the reward itself; no episode budget is spent."""

import dataclasses

import numpy as np
import pytest
from ccsbench_core import Budget
from ccsbench_core.ccs import CCSConfig, CCSObservation, Inject, SpillpointPOMDP, Stop

from ccsbench_chance.agent import MIN_RISK_LEVEL, break_even_risk
from ccsbench_chance.plugin import CHANCE_CONSTRAINED
from ccsbench_chance.program import ProgramResult

from .test_agent import NO_LEAK, SMALL, _plan_worth, build, drilled


def step_return(config: CCSConfig, volume: float, delta: float) -> float:
    """The expected reward of one Inject of ``volume`` that leaks with probability ``delta``: without a
    leak the volume is trapped; with one, the penalty and, at worst, the whole volume exits."""
    safe = config.lambda_trapped * volume
    leak = config.lambda_leak + config.lambda_exited * volume
    return (1.0 - delta) * safe + delta * leak


@pytest.mark.parametrize(
    "config", [CCSConfig(), CCSConfig(lambda_leak=-10.0, lambda_exited=-10000.0)], ids=["paper", "exit-heavy"]
)
@pytest.mark.parametrize("volume", [0.001, 0.007, 0.05])
def test_the_break_even_risk_zeroes_the_step_return(config: CCSConfig, volume: float) -> None:
    delta = break_even_risk(config, volume)
    assert 0.0 < delta < 1.0
    assert step_return(config, volume, delta) == pytest.approx(0.0, abs=1e-9)
    assert step_return(config, volume, delta * 0.99) > 0.0 > step_return(config, volume, delta * 1.01)


def test_the_paper_rewards_allow_about_seven_leaks_in_ten_thousand_full_steps() -> None:
    """λ_trapped 100, λ_leak −1000, λ_exited −1000: a full step (0.007) breaks even at
    0.7 / (0.7 + 1000 + 7) = 6.95e-4, a small one (0.001) at 0.1 / 1001.1 = 9.99e-5."""
    config = CCSConfig()
    assert break_even_risk(config, 0.007) == pytest.approx(0.7 / 1007.7)
    assert break_even_risk(config, 0.001) == pytest.approx(0.1 / 1001.1)


def test_the_break_even_risk_at_its_edges() -> None:
    free = CCSConfig(lambda_leak=0.0, lambda_exited=0.0)
    assert break_even_risk(free, 0.007) == 1.0  # a leak costs nothing: any risk pays
    assert break_even_risk(CCSConfig(), 0.0) == 0.0  # nothing to gain: no risk pays
    assert break_even_risk(CCSConfig(lambda_trapped=-1.0), 0.007) == 0.0


def test_the_reward_rule_is_the_default() -> None:
    assert CHANCE_CONSTRAINED.resolve({})["risk_source"] == "reward"
    agent = CHANCE_CONSTRAINED.build(SpillpointPOMDP(), {}, Budget(), np.random.default_rng(0))
    assert agent.risk_source == "reward" and agent.risk_budget == pytest.approx(0.7 / 1007.7)


def _tail_agent(monkeypatch, risks: dict[float, float]):
    """A reward-rule agent after drilling whose step check sees the given leak probability per volume."""
    agent = build({"voi_samples": 0, "risk_source": "reward"})
    drilled(agent, 0.5)
    _plan_worth(agent, 100.0, monkeypatch)  # a program whose first volume is a full step

    class Tail:
        def probability_below(self, volume: float) -> float:
            return risks[round(float(volume), 6)]

    seen = []

    def tail(r, w, allowed, volumes, limits=None):
        seen.append(allowed)
        return Tail(), {"draws": 0}

    monkeypatch.setattr(agent, "_step_tail", tail)
    return agent, seen


def test_each_rate_is_held_to_its_own_break_even_risk(monkeypatch) -> None:
    """A full step at 8e-4 (above its 6.95e-4) is refused, the small one at 9e-5 (below its 9.99e-5) taken;
    the tail is asked for the smaller limit."""
    agent, seen = _tail_agent(monkeypatch, {0.007: 8e-4, 0.001: 9e-5})
    assert agent.risk_source == "reward"
    assert agent.act() == Inject(0.01)
    assert seen == [pytest.approx(break_even_risk(agent.pomdp.config, 0.001))]
    checks = {c["rate"]: c for c in agent.info["step_checks"]}
    assert checks[0.07]["limit"] == pytest.approx(0.7 / 1007.7)
    agent, _ = _tail_agent(monkeypatch, {0.007: 6e-4, 0.001: 0.0})
    assert agent.act() == Inject(0.07)
    agent, _ = _tail_agent(monkeypatch, {0.007: 8e-4, 0.001: 1.1e-4})
    assert agent.act() == Stop()
    assert agent.info["reason"] == "no rate within the risk budget"


def test_the_reward_rule_spends_no_episode_budget(monkeypatch) -> None:
    agent, _ = _tail_agent(monkeypatch, {0.007: 6e-4, 0.001: 0.0})
    level = agent.risk_budget
    assert level == pytest.approx(0.7 / 1007.7)  # the program's level: a full step's break-even risk
    for _ in range(3):
        assert agent.act() == Inject(0.07)
        agent.observe(Inject(0.07), NO_LEAK)
        agent.update_belief()
    assert agent.risk_budget == level
    assert agent.claimed_risk == pytest.approx(1 - (1 - 6e-4) ** 3)


def test_a_constrained_variant_keeps_its_constraint_under_the_reward_rule() -> None:
    """On a variant with a constraint, ``reward`` is ``constraint``: the stated level rules."""
    pomdp = SpillpointPOMDP(CCSConfig.preset("ccpomdp-ijcai24"))
    agent, reference = (
        CHANCE_CONSTRAINED.build(pomdp, SMALL | {"risk_source": source}, Budget(), np.random.default_rng(0))
        for source in ("reward", "constraint")
    )
    assert agent.risk_source == reference.risk_source != "reward"
    assert agent.risk_budget == reference.risk_budget
    assert agent.risk_budget >= MIN_RISK_LEVEL


def test_a_leak_under_the_reward_rule_still_ends_the_episode() -> None:
    agent = build({"voi_samples": 0, "risk_source": "reward"})
    drilled(agent, 0.5)
    agent.observe(Inject(0.07), CCSObservation(True, False))
    assert agent.act() == Stop()


@pytest.mark.parametrize(
    ("config", "expected"),
    [
        (CCSConfig(lambda_trapped=0.0, lambda_leak=0.0, lambda_exited=0.0), 0.0),  # nothing to gain
        (CCSConfig(lambda_leak=5.0, lambda_exited=0.0), 1.0),  # a leak that pays: any risk is fine
        (CCSConfig(lambda_leak=0.5, lambda_exited=0.0), 1.0),  # even a leak that pays less than a unit
        (CCSConfig(lambda_leak=-0.5, lambda_exited=0.0), 0.7 / 1.2),  # a cost of −0.5 against a gain of 0.7
    ],
)
def test_the_break_even_risk_where_the_gain_or_the_cost_is_small(config: CCSConfig, expected: float) -> None:
    assert break_even_risk(config, 0.007) == pytest.approx(expected)


@pytest.mark.parametrize(
    ("preset", "description"),
    [("ccpomdp-ijcai24", "chance constraint P(failure) <= "), ("cpomdp-icaps23", "expected-cost budget ")],
)
def test_the_risk_level_names_the_kind_of_the_variants_constraint(preset: str, description: str) -> None:
    from ccsbench_chance.agent import risk_level

    pomdp = SpillpointPOMDP(CCSConfig.preset(preset))
    assert risk_level(pomdp, 0.03, "reward")[1].startswith(description)
    # a kind read at run time (from a file, say) is compared by value
    pomdp.constraint = dataclasses.replace(pomdp.constraint, kind="".join(list(pomdp.constraint.kind)))
    assert risk_level(pomdp, 0.03, "constraint")[1].startswith(description)


def test_a_stated_eps_is_the_risk_limit_unless_a_source_is_named_too() -> None:
    """`chance-constrained[eps=0.01]` means what it says: ε = 0.01 over the episode, not the reward rule."""
    assert CHANCE_CONSTRAINED.resolve({"eps": 0.01})["risk_source"] == "eps"
    assert CHANCE_CONSTRAINED.resolve({"eps": 0.01, "risk_source": "reward"})["risk_source"] == "reward"
    agent = CHANCE_CONSTRAINED.build(SpillpointPOMDP(), {"eps": 0.01}, Budget(), np.random.default_rng(0))
    assert agent.risk_source == "eps" and agent.risk_budget == 0.01


def _cdf_agent(monkeypatch, continuation: str, cdf, decision_steps: int = 0, extra=None):
    """A reward-rule agent after drilling whose step check reads the predictive CDF ``cdf``."""
    params = {"voi_samples": 0, "risk_source": "reward", "continuation": continuation}
    agent = build(params | (extra or {}))
    drilled(agent, 0.5)
    _plan_worth(agent, 100.0, monkeypatch)

    class Tail:
        def probability_below(self, volume: float) -> float:
            return cdf(float(volume))

    monkeypatch.setattr(agent, "_step_tail", lambda r, w, allowed, volumes, _=None: (Tail(), {"draws": 0}))
    return agent


def _tail_and_bulk(v: float) -> float:
    """1.2e-4 of the mass below 0.001 (above a small step's break-even 9.99e-5), the rest uniform on
    [0.02, 0.2]: the full step's risk is the same 1.2e-4 (below its 6.95e-4)."""
    return 1.2e-4 * min(v / 0.001, 1.0) + (1 - 1.2e-4) * min(max((v - 0.02) / 0.18, 0.0), 1.0)


def test_the_sequential_rule_counts_the_value_of_going_on(monkeypatch) -> None:
    """Where the break-even rule refuses a small step at a risk of 1.2e-4 (the program's first volume
    below a full step), the sequential rule takes it: after it the planner fills to 0.02 safely, worth
    λ_trapped·0.019 = 1.9 more. With a full step fitting too, the break-even rule takes the largest rate
    within its limit; the sequential rule takes the small one: both reach 0.02 for the same gain, and a
    leak in the small step lets less CO2 exit (Q larger by 1.2e-4·λ_exited·0.006 = 7.2e-4)."""
    assert _cdf_agent(monkeypatch, "stop", _tail_and_bulk).act() == Inject(0.07)
    both = _cdf_agent(monkeypatch, "sequential", _tail_and_bulk)
    assert both.act() == Inject(0.01)
    values = both.info["sequential"]["values"]
    assert values["0.01"] - values["0.07"] == pytest.approx(1.2e-4 * 1000 * 0.006, rel=1e-6)

    def small_first(agent):
        horizon = agent.program.horizon
        plan = ProgramResult(True, "optimal", 2.0, np.full(horizon, 0.001))
        monkeypatch.setattr(agent.program, "solve", lambda *a, **k: plan)

    stop = _cdf_agent(monkeypatch, "stop", _tail_and_bulk)
    small_first(stop)
    assert stop.act() == Stop()
    sequential = _cdf_agent(monkeypatch, "sequential", _tail_and_bulk)
    small_first(sequential)
    assert sequential.act() == Inject(0.01)
    check = sequential.info["step_checks"][0]
    assert check["risk"] == pytest.approx(1.2e-4)
    assert check["limit"] == pytest.approx((0.1 + 1.9) / (0.1 + 1.9 + 1001.0))
    assert sequential.info["sequential"]["continuation"]["0.01"] == pytest.approx(1.9, abs=1e-9)
    assert sequential.claimed_risk == pytest.approx(1.2e-4)


def test_at_stop_the_recursion_decides_only_what_the_break_even_rule_refuses(monkeypatch) -> None:
    """continuation=at-stop: where the break-even rule takes a rate (the full step at 1.2e-4, within its
    6.95e-4) it takes the same one, with no recursion solved; where it refuses every rate (the program's
    first volume a small step, at 1.2e-4 above 9.99e-5) the sequential rule decides, and takes the small
    step for the 1.9 it makes possible. The step checks list both passes."""
    at_stop = _cdf_agent(monkeypatch, "at-stop", _tail_and_bulk)
    assert at_stop.act() == Inject(0.07)
    assert "sequential" not in at_stop.info
    assert [c["rate"] for c in at_stop.info["step_checks"]] == [0.07]

    refused = _cdf_agent(monkeypatch, "at-stop", _tail_and_bulk)
    horizon = refused.program.horizon
    plan = ProgramResult(True, "optimal", 2.0, np.full(horizon, 0.001))
    monkeypatch.setattr(refused.program, "solve", lambda *a, **k: plan)
    assert refused.act() == Inject(0.01)
    first, second = refused.info["step_checks"]
    assert first["limit"] == pytest.approx(0.1 / (0.1 + 1001.0)) and "rule" not in first
    assert second["rule"] == "at stop, sequential"
    assert second["limit"] == pytest.approx((0.1 + 1.9) / (0.1 + 1.9 + 1001.0))
    assert refused.info["reason"].endswith("(at stop, sequential)")
    assert refused.claimed_risk == pytest.approx(1.2e-4)


def test_at_stop_still_stops_where_going_on_is_not_worth_its_risk(monkeypatch) -> None:
    """1% of the mass below a small step and nothing safe beyond it worth the risk (the rest uniform on
    [0.0011, 0.0012]): both passes refuse, and the planner stops."""
    cdf = lambda v: 0.01 * min(v / 0.001, 1.0) + 0.99 * min(max((v - 0.0011) / 0.0001, 0.0), 1.0)  # noqa: E731
    agent = _cdf_agent(monkeypatch, "at-stop", cdf)
    plan = ProgramResult(True, "optimal", 2.0, np.full(agent.program.horizon, 0.001))
    monkeypatch.setattr(agent.program, "solve", lambda *a, **k: plan)
    assert agent.act() == Stop()
    assert agent.info["reason"] == "no rate within the risk budget"
    assert len(agent.info["step_checks"]) == 2


def test_rate_choice_step_check_tries_every_rate_whatever_the_program_says(monkeypatch) -> None:
    """The program's first volume a small step (its lowest particle below a full step): by default only
    the small rate is tried, and at a risk of 1.2e-4 (above its 9.99e-5) the planner stops; with
    rate_choice=step-check the full step is tried first, and its 1.2e-4 is within its 6.95e-4."""

    def act(choice: str):
        agent = _cdf_agent(monkeypatch, "stop", _tail_and_bulk, extra={"rate_choice": choice})
        plan = ProgramResult(True, "optimal", 2.0, np.full(agent.program.horizon, 0.001))
        monkeypatch.setattr(agent.program, "solve", lambda *a, **k: plan)
        return agent.act(), [c["rate"] for c in agent.info["step_checks"]]

    assert act("program") == (Stop(), [0.01])
    assert act("step-check") == (Inject(0.07), [0.07])


def test_the_sequential_rule_breaks_a_tie_towards_the_larger_rate(monkeypatch) -> None:
    """Capacity uniform on [0.0075, 0.2] with 49 steps left: one full step or seven small ones fill the
    0.007 that is certain for the same 0.7 (the next step's risk, 0.0005/0.1925, costs 2.6 and is never
    worth it); the tie goes to the larger rate, which leaves more steps."""
    cdf = lambda v: min(max((v - 0.0075) / 0.1925, 0.0), 1.0)  # noqa: E731
    agent = _cdf_agent(monkeypatch, "sequential", cdf)
    assert agent.act() == Inject(0.07)
    values = agent.info["sequential"]["values"]
    assert values["0.07"] == pytest.approx(0.7) and values["0.01"] == pytest.approx(0.7)
    assert agent.info["sequential"]["continuation"]["0.01"] == pytest.approx(0.6)


def test_the_sequential_rule_is_off_by_default() -> None:
    assert CHANCE_CONSTRAINED.resolve({})["continuation"] == "stop"
