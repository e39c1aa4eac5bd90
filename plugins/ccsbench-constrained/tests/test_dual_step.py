"""The dual ascent step at its clips: λ never leaves [0, λ_max], and inside it moves by α·(cost − budget)."""

import pytest
from ccsbench_constrained.cpomcpow import dual_step


@pytest.mark.parametrize(
    ("lam", "cost", "budget", "lam_max", "expected"),
    [
        (0.5, 0.3, 0.1, 10.0, 0.5 + 2.0 * 0.2),  # inside: λ + α·(cost − budget)
        (0.9, 10.0, 0.0, 1.0, 1.0),  # above λ_max: clipped to it
        (0.1, 0.0, 1.0, 10.0, 0.0),  # below 0: clipped to 0
        (3.0, 5.0, 0.0, float("inf"), 13.0),  # no upper clip
    ],
)
def test_dual_step_moves_lambda_and_clips_it(lam, cost, budget, lam_max, expected):
    values = [lam, 7.0]
    dual_step(values, [cost, 0.0], [budget, 0.0], 2.0, [lam_max, 100.0])
    assert values == [pytest.approx(expected), 7.0]


def test_lambda_clip_by_hand_for_any_discount_and_a_configured_clip():
    """(r_max - r_min) / (1 - γ) / β0 exactly (no rounding) at γ = 0.3, where 1 % γ is not 1 - γ; a
    configured λ_max holds for every cost; a budget of 0 or γ = 1 clips nothing (inf)."""
    import math
    from types import SimpleNamespace

    from ccsbench_constrained.cpomcpow import lambda_clip

    config = SimpleNamespace(
        lambda_trapped=100.0, injection_rates=(0.01, 0.07), dt=0.1, lambda_obs=-0.1,
        observation_configurations=((0.5,), (0.25, 0.5, 0.75)),
    )  # fmt: skip
    pomdp = SimpleNamespace(config=config, discount=0.3)
    span = 100.0 * 0.07 * 0.1 + 0.1 * 3  # r_max = 0.7, r_min = -0.3
    assert lambda_clip(pomdp, (0.2, 0.0), None) == (pytest.approx(span / 0.7 / 0.2), math.inf)
    assert lambda_clip(SimpleNamespace(config=config, discount=1.0), (0.2,), None) == (math.inf,)
    assert lambda_clip(pomdp, (0.2, 0.0, 0.5), 5.0) == (5.0, 5.0, 5.0)


def test_one_cost_per_budget_value_or_an_error():
    from ccsbench_constrained.cpomcpow import updated_budget

    with pytest.raises(ValueError):
        dual_step([0.0], [1.0, 2.0], [0.5], 1.0, [10.0])
    with pytest.raises(ValueError):
        updated_budget([0.5, 0.5], [0.1], 0.9)
    assert updated_budget([0.5], [0.1], 0.5) == ((0.5 - 0.1) / 0.5 + 2**-52,)  # plus eps(Float64)
    assert updated_budget([0.1], [0.5], 0.9) == (2**-52,)  # never below 0


def test_policy_cost_is_the_mean_immediate_cost_of_the_policys_actions():
    """Σ_a c(a) / |π| per cost, a node never backed up counting 0: (1 + 3 + 0) / 3 and (2 + 0 + 0) / 3."""
    from ccsbench_constrained.cpomcpow import policy_cost

    costs = {0: (1.0, 2.0), 1: (3.0, 0.0)}
    assert policy_cost([0, 1, 7], costs, (0.0, 0.0)) == (pytest.approx(4 / 3), pytest.approx(2 / 3))
    assert policy_cost([1], costs, (0.0, 0.0)) == (3.0, 0.0)
