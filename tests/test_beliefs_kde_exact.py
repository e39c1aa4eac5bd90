"""The weighted Gaussian KDE against scipy and closed forms (ccsbench_core.beliefs.kde).

The references: ``scipy.stats.gaussian_kde`` with the same weights and the Silverman factor scaled by the
bandwidth scale (in four and five dimensions, where Silverman's exponent −1/(d + 4) differs from
other expressions that agree in low dimension), on enough queries to take several evaluation chunks; the
draws' law along several directions against the mixture's CDF Σ_j w_j Φ((x − uᵀθ_j)/√(uᵀΣu)).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from ccsbench_core.beliefs import WeightedGaussianKDE

TINY = 1e-12


def _scipy_kde(points: np.ndarray, weights: np.ndarray, scale: float) -> stats.gaussian_kde:
    return stats.gaussian_kde(points.T, bw_method=lambda k: scale * k.silverman_factor(), weights=weights)


@pytest.mark.parametrize("d", [4, 5])
def test_kde_matches_scipy_in_four_and_five_dimensions(d: int) -> None:
    rng = np.random.default_rng(d)
    mix = rng.normal(size=(d, d)) + 2 * np.eye(d)
    points = rng.normal(size=(80, d)) @ mix
    weights = rng.uniform(0.1, 1.0, 80)
    ours = WeightedGaussianKDE(points, weights, 0.7, np.full(d, TINY))
    x = rng.normal(size=(30, d)) @ mix
    np.testing.assert_allclose(ours.logpdf(x), _scipy_kde(points, weights, 0.7).logpdf(x.T), rtol=1e-9)


def test_kde_matches_scipy_on_queries_spread_over_several_chunks() -> None:
    """1,100 points: the queries are evaluated 953 at a time, so 3,000 take four chunks."""
    rng = np.random.default_rng(5)
    points = rng.normal(size=(1_100, 1))
    weights = rng.uniform(0.1, 1.0, 1_100)
    x = np.linspace(-4.0, 4.0, 3_000)[:, None]
    ours = WeightedGaussianKDE(points, weights, 0.5, np.array([TINY]))
    np.testing.assert_allclose(ours.logpdf(x), _scipy_kde(points, weights, 0.5).logpdf(x.T), rtol=1e-9)


def test_kde_renormalises_the_weights_it_keeps() -> None:
    """One point of weight 1 and 1,000 of 1e-13 (each below 1e-12 of the largest, 1e-10 in all): the
    kept point weighs exactly 1 and the density is N(θ_1, diag φ²)."""
    points = np.concatenate([[[0.5, -0.5]], np.random.default_rng(0).normal(size=(1_000, 2))])
    weights = np.concatenate([[1.0], np.full(1_000, 1e-13)])
    kde = WeightedGaussianKDE(points, weights, 0.5, np.array([0.2, 0.1]))
    assert kde.points.tolist() == [[0.5, -0.5]]
    assert kde.weights.tolist() == [1.0] and kde.n_eff == 1.0
    expected = stats.multivariate_normal([0.5, -0.5], np.diag([0.04, 0.01])).logpdf([[0.6, -0.3]])
    assert kde.logpdf(np.array([[0.6, -0.3]]))[0] == pytest.approx(expected, rel=1e-12)


def test_kde_draws_follow_the_mixture_along_every_direction() -> None:
    """Kolmogorov-Smirnov distance of uᵀθ to Σ_j w_j Φ((x − uᵀθ_j)/√(uᵀΣu)) below 1.95/√M (p ≈ 0.001)."""
    rng = np.random.default_rng(8)
    points = rng.normal(size=(6, 3)) @ np.array([[1.0, 0.9, 0.0], [0.0, 0.5, 0.8], [0.0, 0.0, 0.3]])
    weights = np.array([0.3, 0.1, 0.2, 0.05, 0.25, 0.1])
    kde = WeightedGaussianKDE(points, weights, 1.0, np.array([0.05, 0.1, 0.02]))
    m = 20_000
    draws = kde.sample(np.random.default_rng(1), m)
    assert draws.shape == (m, 3)
    for u in (np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, -1.0, 0.5])):
        scale = np.sqrt(u @ kde.covariance @ u)
        centres = points @ u

        def cdf(x, centres=centres, scale=scale):
            return np.sum(weights[:, None] * stats.norm.cdf((x[None, :] - centres[:, None]) / scale), axis=0)

        assert stats.kstest(draws @ u, cdf).statistic < 1.95 / np.sqrt(m), u


def test_kde_of_a_single_point_is_the_floor_gaussian() -> None:
    kde = WeightedGaussianKDE(np.array([[1.0, 2.0]]), None, 0.5, np.array([0.1, 0.3]))
    np.testing.assert_allclose(kde.covariance, np.diag([0.01, 0.09]), rtol=1e-15, atol=0)
    expected = stats.multivariate_normal([1.0, 2.0], np.diag([0.01, 0.09])).logpdf([[1.1, 1.5]])
    assert kde.logpdf(np.array([[1.1, 1.5]]))[0] == pytest.approx(expected, rel=1e-12)


def test_kde_of_more_than_a_chunk_of_points_evaluates_one_query_at_a_time() -> None:
    """2²⁰ + 1 points: a single query's row is already more than one chunk of elements."""
    points = np.linspace(-1.0, 1.0, (1 << 20) + 1)[:, None]
    kde = WeightedGaussianKDE(points, None, 1.0, np.array([0.5]))
    got = kde.logpdf(np.array([[0.0], [3.0]]))
    sd = np.sqrt(kde.covariance[0, 0])
    expected = [np.log(np.mean(stats.norm.pdf(x, loc=points[:, 0], scale=sd))) for x in (0.0, 3.0)]
    np.testing.assert_allclose(got, expected, rtol=1e-9)


@pytest.mark.parametrize(
    ("weights", "floor", "name"),
    [
        (np.ones(2), np.array([0.1, 0.1]), "weights"),
        (np.ones(4), np.array([0.1, 0.1]), "weights"),
        (np.array([1.0, -0.5, 1.0]), np.array([0.1, 0.1]), "weights"),
        (np.zeros(3), np.array([0.1, 0.1]), "weights"),
        (None, np.array([0.1, 0.1, 0.1]), "floor_std"),
        (None, np.array([0.1]), "floor_std"),
        (None, np.array([0.1, -0.1]), "floor_std"),
    ],
)
def test_kde_refuses_weights_or_a_floor_of_the_wrong_shape_or_sign(weights, floor, name) -> None:
    with pytest.raises(ValueError, match=name):
        WeightedGaussianKDE(np.zeros((3, 2)), weights, 0.5, floor)


@pytest.mark.parametrize(
    ("points", "name"),
    [(np.zeros(3), "points"), (np.zeros((3, 2, 1)), "points"), (np.zeros((0, 2)), "points")],
)
def test_kde_refuses_points_that_are_not_a_non_empty_matrix(points, name) -> None:
    with pytest.raises(ValueError, match=f"^{name}: expected a non-empty"):
        WeightedGaussianKDE(points, None, 0.5, np.array([0.1, 0.1]))


@pytest.mark.parametrize("scale", [0.0, -0.5, -1.0])
def test_kde_refuses_a_bandwidth_scale_that_is_not_positive(scale) -> None:
    with pytest.raises(ValueError, match=r"^bandwidth_scale: expected a value > 0"):
        WeightedGaussianKDE(np.zeros((3, 2)), None, scale, np.array([0.1, 0.1]))


def test_kde_refuses_a_zero_floor_and_takes_a_zero_weight() -> None:
    with pytest.raises(ValueError, match=r"^floor_std: expected 2 values > 0"):
        WeightedGaussianKDE(np.zeros((3, 2)), None, 0.5, np.array([0.1, 0.0]))
    points = np.array([[0.0, 0.0], [1.0, 1.0], [5.0, 5.0]])
    kde = WeightedGaussianKDE(points, np.array([1.0, 1.0, 0.0]), 0.5, np.array([0.1, 0.1]))
    assert kde.points.shape == (2, 2)  # the zero-weight point carries no kernel


@pytest.mark.parametrize("x", [np.zeros(2), np.zeros((3, 2, 1)), np.zeros((3, 3)), np.zeros((3, 1))])
def test_kde_refuses_queries_of_another_shape(x) -> None:
    kde = WeightedGaussianKDE(np.array([[0.0, 0.0], [1.0, 1.0]]), None, 0.5, np.array([0.1, 0.1]))
    with pytest.raises(ValueError, match=r"^x: expected shape \(n, 2\)"):
        kde.logpdf(x)


def test_kde_drops_weights_below_a_fraction_of_the_largest_not_below_a_fixed_level() -> None:
    """With two weights of 1/2, a third of 7e-13 is above 1e-12 of the largest (5e-13): it is kept, although
    it lies below 1e-12 itself."""
    points = np.array([[0.0, 0.0], [1.0, 1.0], [5.0, 5.0]])
    kde = WeightedGaussianKDE(points, np.array([0.5, 0.5, 7e-13]), 0.5, np.array([0.1, 0.1]))
    assert kde.points.shape == (3, 2)
    kde = WeightedGaussianKDE(points, np.array([0.5, 0.5, 3e-13]), 0.5, np.array([0.1, 0.1]))
    assert kde.points.shape == (2, 2)
