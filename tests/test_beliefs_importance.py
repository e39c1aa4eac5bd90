"""Defensive importance sampling around a particle population (ccsbench_core.beliefs.importance).

The oracle is LightDark1D's exact posterior on a fine grid (as in tests/test_beliefs.py). The particles the
draws start from are deliberately wrong (half the posterior's spread, shifted up by half a standard
deviation), so their lower tail is empty; the posterior also has a far mode (about 2e-4 of its mass below
y0 = -3) that no particle is near. The estimates are checked over independent repetitions against the
exact values with the repetitions' own standard error.
"""

from __future__ import annotations

import numpy as np
import pytest

from ccsbench_core.beliefs import normalised_log_weights
from ccsbench_core.beliefs.importance import ImportanceDraws, defensive_importance
from ccsbench_core.models.lightdark import LightDark1D
from tests.test_beliefs import _episode

FLOOR = np.array([1e-8])
REPEATS = 12
DRAWS = 10_000


def _exact_posterior(model: LightDark1D, history) -> tuple[np.ndarray, np.ndarray]:
    """Grid points (spacing 1e-4) and their posterior probabilities."""
    grid = np.arange(-30.0, 30.0, 1e-4)
    log_post = model.prior_logpdf(grid[:, None]) + model.history_loglik(grid[:, None], history)
    return grid, normalised_log_weights(log_post)


@pytest.fixture(scope="module")
def case():
    model = LightDark1D()
    _, history = _episode(model, seed=3)
    grid, w = _exact_posterior(model, history)
    mean = float(w @ grid)
    std = float(np.sqrt(w @ (grid - mean) ** 2))
    rng = np.random.default_rng(11)
    particles = (mean + 0.5 * std + 0.5 * std * rng.standard_normal(200))[:, None]
    points = np.array([-3.0, *(mean + std * np.array([-2.8, -2.3, -1.5, 0.0, 1.0]))])
    exact = np.interp(points, grid, np.cumsum(w))
    return model, history, particles, points, exact


def _estimates(case, **kwargs) -> np.ndarray:
    model, history, particles, points, _ = case
    out = []
    for seed in range(REPEATS):
        draws = defensive_importance(
            model, particles, history, np.random.default_rng(seed), DRAWS, FLOOR, **kwargs
        )
        out.append([draws.weights[draws.theta[:, 0] < p].sum() for p in points])
    return np.array(out)


def test_tail_probabilities_match_the_exact_posterior_from_wrong_particles(case) -> None:
    _, _, particles, points, exact = case
    estimates = _estimates(case)
    mean = estimates.mean(axis=0)
    se = estimates.std(axis=0, ddof=1) / np.sqrt(REPEATS)
    assert np.all(np.abs(mean - exact) <= 4.0 * se + 1e-3 * exact), (mean, exact, se)
    assert np.all(np.abs(mean[:-2] / exact[:-2] - 1.0) < 0.25)  # the tail, to within 25%
    assert np.all((particles[:, 0, None] < points[:4]).mean(axis=0) == 0.0)  # which the particles miss


def test_the_prior_share_finds_the_mode_no_particle_is_near(case) -> None:
    exact_far = case[4][0]  # P(y0 < -3)
    assert 1e-4 < exact_far < 3e-4
    with_prior = _estimates(case)[:, 0].mean()
    without = _estimates(case, prior_share=0.0)[:, 0].mean()
    assert without < 0.1 * exact_far
    assert abs(with_prior / exact_far - 1.0) < 0.5


def test_weights_are_normalised_deterministic_and_pool(case) -> None:
    model, history, particles, _, _ = case
    draws = defensive_importance(model, particles, history, np.random.default_rng(1), 1_000, FLOOR)
    assert draws.theta.shape == (1_000, 1)
    assert draws.weights.sum() == pytest.approx(1.0)
    assert 1.0 <= draws.ess <= 1_000.0
    again = defensive_importance(model, particles, history, np.random.default_rng(1), 1_000, FLOOR)
    np.testing.assert_array_equal(draws.theta, again.theta)
    other = defensive_importance(model, particles, history, np.random.default_rng(2), 3_000, FLOOR)
    pooled = ImportanceDraws.concatenate([draws, other])
    assert pooled.theta.shape == (4_000, 1)
    assert pooled.weights.sum() == pytest.approx(1.0)
    assert pooled.ess > max(draws.ess, other.ess)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"size": 0}, "size"),
        ({"centres": 0}, "centres"),
        ({"bandwidths": ()}, "bandwidths"),
        ({"bandwidths": (1.0, -1.0)}, "bandwidths"),
        ({"dof": 0.0}, "dof"),
        ({"prior_share": 1.0}, "prior_share"),
    ],
)
def test_bad_arguments_are_named(kwargs, message) -> None:
    model = LightDark1D()
    args = {"size": 10} | kwargs
    with pytest.raises(ValueError, match=message):
        defensive_importance(model, np.zeros((5, 1)), (), np.random.default_rng(0), floor_var=FLOOR, **args)
