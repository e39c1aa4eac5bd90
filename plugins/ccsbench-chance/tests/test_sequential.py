"""The sequential rule (``continuation="sequential"``): the Bellman recursion of inject-or-stop on the
predictive capacity distribution, checked against an enumeration of every injection sequence."""

import itertools
import math

import numpy as np
import pytest
from ccsbench_core.ccs import CCSConfig

from ccsbench_chance.agent import break_even_risk
from ccsbench_chance.sequential import sequential_values

PAPER = CCSConfig()
VOLUMES = (0.001, 0.007)


def uniform_cdf(low: float, high: float):
    """F(v) = P(r < v) of r uniform on [low, high]."""
    return lambda v: min(max((v - low) / (high - low), 0.0), 1.0)


def sequence_value(cdf, sequence, config=PAPER) -> float:
    """Expected return of injecting ``sequence`` (volumes in order) and stopping at its end or at the first
    leak, computed from the unconditional probabilities: step j leaks with P(U_{j-1} <= r < U_j)."""
    total, before = 0.0, 0.0
    for v in sequence:
        after = before + v
        no_leak = 1.0 - cdf(after)
        leak_now = cdf(after) - (cdf(before) if before > 0 else 0.0)
        total += no_leak * config.lambda_trapped * v + leak_now * (
            config.lambda_leak + config.lambda_exited * v
        )
        before = after
    return total


def best_open_sequence(cdf, first: float, steps: int, config=PAPER) -> float:
    """The best expected return over every sequence of at most ``steps`` volumes starting with ``first``.

    Without observations the only information is "no leak so far", which every continuing path shares, so
    the best closed-loop policy is a fixed sequence: the enumeration is the recursion's exact value."""
    best = -math.inf
    for length in range(steps):
        for rest in itertools.product(VOLUMES, repeat=length):
            best = max(best, sequence_value(cdf, (first, *rest), config))
    return best


@pytest.mark.parametrize("low,high", [(0.0, 0.05), (0.004, 0.03), (0.0005, 0.2)])
@pytest.mark.parametrize("steps", [1, 3, 6])
def test_the_recursion_equals_the_best_sequence(low: float, high: float, steps: int) -> None:
    cdf = uniform_cdf(low, high)
    plan = sequential_values(
        cdf, VOLUMES, steps, PAPER.lambda_trapped, PAPER.lambda_leak, PAPER.lambda_exited
    )
    for k, v in enumerate(VOLUMES):
        assert plan.values[k] == pytest.approx(best_open_sequence(cdf, v, steps), abs=1e-9)
        assert plan.risks[k] == pytest.approx(cdf(v))


def test_one_step_left_is_the_break_even_rule() -> None:
    """n = 1: no continuation, and δ* is the step's break-even risk."""
    plan = sequential_values(uniform_cdf(0.0, 0.05), VOLUMES, 1, 100.0, -1000.0, -1000.0)
    assert np.all(plan.continuation == 0.0)
    gains = 100.0 * np.array(VOLUMES)
    limits = plan.limits(gains, -1000.0 - 1000.0 * np.array(VOLUMES))
    assert limits == pytest.approx([break_even_risk(PAPER, v) for v in VOLUMES])


def test_continuing_raises_the_limit_where_capacity_is_likely_left() -> None:
    """A belief with a small tail near zero and most mass far above: the first small step's risk
    (F(0.001) = 1.2e-4) is above its break-even 9.99e-5, yet injecting on is worth far more than the risk:
    after it, the planner fills safely to 0.02 (λ_trapped·0.019 = 1.9) and no step into the bulk pays."""
    tail, bulk = 1.2e-4, (0.02, 0.2)

    def cdf(v: float) -> float:
        return tail * min(v / 0.001, 1.0) + (1 - tail) * uniform_cdf(*bulk)(v)

    plan = sequential_values(cdf, VOLUMES, 20, 100.0, -1000.0, -1000.0)
    assert plan.risks[0] > break_even_risk(PAPER, 0.001)
    assert plan.values[0] > 0.0
    assert plan.continuation[0] == pytest.approx(1.9, abs=1e-9)
    limits = plan.limits(100.0 * np.array(VOLUMES), -1000.0 - 1000.0 * np.array(VOLUMES))
    assert limits[0] > plan.risks[0]
    # Q > 0 exactly when the risk is below δ*(v, C)
    assert np.all((plan.values > 0) == (plan.risks < limits))


def test_a_certain_leak_is_never_worth_it() -> None:
    plan = sequential_values(lambda v: 1.0, VOLUMES, 10, 100.0, -1000.0, -1000.0)
    assert np.all(plan.values < 0.0) and np.all(plan.continuation == 0.0)


def test_commensurate_volumes_share_states() -> None:
    """50 steps of the paper's two rates: sums a·0.001 + b·0.007 per depth, at most 1,326 states."""
    plan = sequential_values(uniform_cdf(0.0, 1.0), VOLUMES, 50, 100.0, -1000.0, -1000.0)
    assert 0 < plan.states <= 1326


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"volumes": ()}, "volumes"),
        ({"volumes": (0.001, -0.1)}, "volumes"),
        ({"steps": 0}, "steps"),
        ({"steps": True}, "steps"),
        ({"discount": 1.5}, "discount"),
    ],
)
def test_bad_input_names_the_argument(kwargs, match) -> None:
    args = {"volumes": VOLUMES, "steps": 3, "discount": 1.0} | kwargs
    with pytest.raises(ValueError, match=match):
        sequential_values(
            uniform_cdf(0, 1), args["volumes"], args["steps"], 100.0, -1000.0, -1000.0, args["discount"]
        )
