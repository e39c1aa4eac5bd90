"""Calibration of the SMC posterior with the power to reject a wrong likelihood.

300 histories (θ drawn from the prior, drill, inject and observe twice; tests/test_beliefs_smc.py) and the
SMC posterior of each. For every history and each direction a of θ (the four parameters and the drill
ridge lobe + center + elev/2, which the drill reading pins with σ = 0.001), the normalised squared error
z² = (aᵀθ_true − mean)² / var over the posterior's particles has mean 1 when the posterior is calibrated
(the truth is a draw of it), below 1 when the posterior is too wide and above when too narrow. The check
is two-sided: the mean z² of the ridge and the mean over all five directions must lie within three
standard errors (over histories) of 1. A posterior built from the likelihood's square root (tempered) or
from its square (sharpened) fails it (both passed the earlier 20-history, one-sided PIT check).
"""

from __future__ import annotations

import numpy as np
import pytest

from ccsbench_core.beliefs.smc import SMCPosterior
from ccsbench_core.ccs import SpillpointPOMDP
from tests.test_beliefs_smc import _calibration_cases, _params, _update

HISTORIES = 300
#: The directions of θ = (lobe, center, elev, porosity) checked: the parameters, then the drill ridge.
DIRECTIONS = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [1, 1, 0.5, 0]], float).T


class PoweredLikelihood(SpillpointPOMDP):
    """The CCS POMDP with the likelihood raised to ``power`` (a deliberately wrong posterior)."""

    def __init__(self, power: float) -> None:
        super().__init__()
        self.power = power

    def history_loglik(self, theta, history):  # type: ignore[override]
        return self.power * np.asarray(super().history_loglik(theta, history))


@pytest.fixture(scope="module")
def cases():
    return _calibration_cases(SpillpointPOMDP(), HISTORIES)


def squared_errors(pomdp: SpillpointPOMDP, cases) -> np.ndarray:
    """(histories, 5) normalised squared errors of the truth under the SMC posterior of each history."""
    smc = SMCPosterior(pomdp, n_particles=100)
    rows = []
    for k, (theta, history) in enumerate(cases):
        projected = _params(_update(smc, history, seed=100 + k)) @ DIRECTIONS
        truth = np.asarray(theta) @ DIRECTIONS
        rows.append((truth - projected.mean(axis=0)) ** 2 / projected.var(axis=0, ddof=1))
    return np.array(rows)


def calibration_failures(z2: np.ndarray) -> list[str]:
    """The two-sided checks of the module docstring that ``z2`` fails (empty when calibrated)."""
    failures = []
    for name, values in (("ridge", z2[:, -1]), ("all directions", z2.mean(axis=1))):
        mean, se = float(values.mean()), float(values.std(ddof=1) / np.sqrt(values.size))
        if abs(mean - 1.0) > 3.0 * se:
            failures.append(f"{name}: mean z² {mean:.3f}, outside 1 ± {3 * se:.3f}")
    return failures


def test_the_smc_posterior_is_calibrated_two_sided(cases):
    assert calibration_failures(squared_errors(SpillpointPOMDP(), cases)) == []


@pytest.mark.parametrize("power", [0.5, 2.0], ids=["tempered", "sharpened"])
def test_a_tempered_or_sharpened_likelihood_fails_the_check(cases, power):
    assert calibration_failures(squared_errors(PoweredLikelihood(power), cases)) != []
