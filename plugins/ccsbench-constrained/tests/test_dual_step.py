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
