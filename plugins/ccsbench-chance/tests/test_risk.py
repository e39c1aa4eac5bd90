"""The predictive tail of ccsbench_chance.risk against known distributions (independent of the code)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from ccsbench_chance.risk import PredictiveTail


@pytest.mark.parametrize("dist", [stats.norm(0.0, 1.0), stats.gamma(2.0), stats.uniform(0.0, 1.0)])
@pytest.mark.parametrize("q", [0.001, 0.005, 0.02])
def test_tail_probability_is_conservative_and_close_in_the_tail(dist, q):
    """E[F̂(v)] over samples of M = 200 draws: at least F(v) (no hidden risk below the lowest particle),
    at most F(v) plus one predictive atom 1/(M+1) plus 15% (the interpolation's half-atom bias)."""
    rng = np.random.default_rng(7)
    v = float(dist.ppf(q))
    estimates = [PredictiveTail(dist.rvs(200, random_state=rng)).probability_below(v) for _ in range(1000)]
    mean = float(np.mean(estimates))
    assert 0.95 * q <= mean <= 1.15 * q + 1.0 / 201


def test_the_truth_below_the_lowest_particle_has_the_predictive_probability():
    """For one more exchangeable draw r*, P(r* < r_(1)) = 1/(M+1): F̂ at the lowest draw says exactly that,
    and the PIT F̂(r*) is uniform (coverage of [0, 0.05) within binomial error)."""
    rng = np.random.default_rng(11)
    m, reps = 50, 4000
    samples = rng.gamma(2.0, size=(reps, m + 1))
    pit = np.array([PredictiveTail(s[:m]).probability_below(s[m]) for s in samples])
    assert PredictiveTail(samples[0, :m]).probability_below(samples[0, :m].min()) == pytest.approx(
        1 / (m + 1)
    )
    assert abs(np.mean(pit < 0.05) - 0.05) < 3 * np.sqrt(0.05 * 0.95 / reps)
    assert abs(np.mean(pit < 0.5) - 0.5) < 3 * np.sqrt(0.25 / reps)


def test_weights_and_duplicates_are_pooled():
    """Two copies of a value weigh as one value of twice the weight; zero weights are ignored."""
    r = np.array([1.0, 1.0, 2.0, 3.0, 9.0])
    w = np.array([0.25, 0.25, 0.25, 0.25, 0.0])
    pooled = PredictiveTail(np.array([1.0, 2.0, 3.0]), np.array([0.5, 0.25, 0.25]))
    tail = PredictiveTail(r, w)
    for v in (0.5, 1.0, 1.5, 2.5, 3.5):
        # the same distinct values and masses; M differs (4 draws against 3) only in the factor M/(M+1)
        assert tail.probability_below(v) * 5 / 4 == pytest.approx(pooled.probability_below(v) * 4 / 3)


@pytest.mark.parametrize("q", [0.002, 0.01, 0.05])
def test_importance_weighted_draws_with_their_effective_size(q):
    """Draws of a wider Student-t weighted to N(0, 1), with n = their ESS: E[F̂(v)] is at least F(v) and at
    most F(v) plus one predictive atom 1/(n+1) plus 15%, as for exchangeable draws."""
    rng = np.random.default_rng(3)
    proposal, target = stats.t(4, scale=1.5), stats.norm()
    v = float(target.ppf(q))
    estimates, sizes = [], []
    for _ in range(400):
        x = proposal.rvs(2000, random_state=rng)
        w = np.exp(target.logpdf(x) - proposal.logpdf(x))
        ess = w.sum() ** 2 / np.sum(w**2)
        estimates.append(PredictiveTail(x, w, size=ess).probability_below(v))
        sizes.append(ess)
    mean, n = float(np.mean(estimates)), float(np.mean(sizes))
    assert 0.95 * q <= mean <= 1.15 * q + 1.0 / (n + 1)


def test_a_light_lowest_draw_keeps_one_predictive_atom():
    """However small the weight of the lowest draw, F̂ there is at least 1/(n+1)."""
    r = np.array([0.0, 1.0, 2.0, 3.0])
    tail = PredictiveTail(r, np.array([1e-12, 1.0, 1.0, 1.0]), size=9.0)
    assert tail.probability_below(0.0) == pytest.approx(0.1)
    assert tail.probability_below(-1.0) < 0.1


@pytest.mark.parametrize(
    "args, match",
    [
        ((np.array([]),), "two 1-d arrays of one non-zero size"),  # empty
        ((np.array(1.0),), "two 1-d arrays"),  # 0-d
        ((np.array([1.0, 2.0, 3.0]), np.array([1.0, 1.0])), "one non-zero size"),  # fewer weights
        ((np.array([1.0, np.nan]),), "finite"),
        ((np.array([1.0, 2.0]), np.array([-1.0, 1.0])), "weights"),
        ((np.array([1.0, 2.0]), None, 1), "tail_points"),
        ((np.array([1.0, 2.0]), None, 5, 0.5), "size"),
        ((np.array([[1.0, 2.0]]),), "1-d"),  # a 2-d array
        ((np.array([1.0, 2.0]), np.array([1.0, 1.0, 1.0])), "one non-zero size"),  # shapes differ
        ((np.array([1.0, 2.0]), np.array([0.0, 0.0])), "positive sum"),  # no weight at all
        ((np.array([1.0, 2.0]), np.array([-0.5, 1.0])), "weights >= 0"),
        ((np.array([1.0, 2.0]), None, True), "tail_points"),  # a bool is no count
        ((np.array([1.0, 2.0]), None, 2.0), "tail_points"),  # nor a float
    ],
)
def test_bad_input_names_the_argument(args, match):
    with pytest.raises(ValueError, match=match):
        PredictiveTail(*args)


@pytest.mark.parametrize(
    "dist", [stats.norm(0.0, 1.0), stats.gamma(2.0), stats.expon(), stats.uniform(0.0, 1.0)]
)
def test_the_per_mille_tail_is_extrapolated_and_bounded_both_ways(dist):
    """At q = 0.001 with M = 200 draws the truth lies below the lowest draw in 18% of the samples, so the
    exponential extrapolation decides: E[F̂(v)] lies in [0.95 q, 3.5 q] (measured 1.9 q to 3.1 q on these
    four shapes). Without extrapolation (F̂ = 1/(M+1) below the lowest draw) it would be 5 q."""
    rng = np.random.default_rng(7)
    q = 0.001
    v = float(dist.ppf(q))
    estimates = [PredictiveTail(dist.rvs(200, random_state=rng)).probability_below(v) for _ in range(2000)]
    mean = float(np.mean(estimates))
    assert 0.95 * q <= mean <= 3.5 * q, mean / q


def test_below_the_lowest_draw_the_tail_is_the_exponential_of_the_mean_spacing():
    """By hand: draws 1, 2, 4, 8, 16, 32 (M = 6), tail_points 5: s = (16 - 1) / 4 = 3.75 and, below the
    lowest draw, F(v) = (1/7)·exp(-(1 - v)/s); at the lowest draw 1/7, between draws linear in the
    predictive CDF j/7."""
    tail = PredictiveTail(np.array([32.0, 1.0, 16.0, 2.0, 8.0, 4.0]))
    for v in (0.9, 0.0, -5.0):
        assert tail.probability_below(v) == pytest.approx(np.exp(-(1.0 - v) / 3.75) / 7)
    assert tail.probability_below(1.0) == pytest.approx(1 / 7)
    assert tail.probability_below(3.0) == pytest.approx(2 / 7 + 0.5 / 7)  # halfway from 2 to 4
    assert tail.probability_below(20.0) == pytest.approx(5 / 7 + 0.25 / 7)  # a quarter from 16 to 32
    assert tail.probability_below(100.0) == pytest.approx(6 / 7)
    # one distinct value: no spacing to extrapolate with, so nothing below it
    single = PredictiveTail(np.array([2.0, 2.0, 2.0]))
    assert single.probability_below(1.0) == 0.0 and single.probability_below(2.0) == pytest.approx(3 / 4)


def test_the_smallest_accepted_settings_work():
    """tail_points = 2 and size = 1 are accepted (the lower ends of their ranges)."""
    tail = PredictiveTail(np.array([1.0, 3.0, 9.0]), tail_points=2, size=1.0)
    # s = (3 - 1) / 1 = 2, n = 1: F(1) = 1/2, F(v < 1) = exp(-(1 - v)/2) / 2
    assert tail.probability_below(0.0) == pytest.approx(np.exp(-0.5) / 2)
    assert tail.probability_below(1.0) == pytest.approx(0.5)


def test_two_distinct_values_and_a_small_spacing_extrapolate_too():
    """Draws 0.1 and 0.3 (M = 2): s = 0.2, below 0.1 F(v) = (1/3)·exp(-(0.1 - v)/0.2); between them the
    predictive CDF runs from 1/3 to 2/3: it doubles (F(0.3) = 2·F(0.1)), as from 1 to 2 below."""
    tail = PredictiveTail(np.array([0.3, 0.1]))
    assert tail.probability_below(0.0) == pytest.approx(np.exp(-0.5) / 3)
    assert tail.probability_below(0.15) == pytest.approx(1 / 3 + 0.25 / 3)
    many = PredictiveTail(np.array([32.0, 1.0, 16.0, 2.0, 8.0, 4.0]))
    assert many.probability_below(1.5) == pytest.approx(1 / 7 + 0.5 / 7)  # F doubles from 1 to 2


def test_one_draw_is_enough():
    """A single draw (M = 1): F(r_1) = 1/2, nothing to extrapolate with below it."""
    tail = PredictiveTail(np.array([0.4]))
    assert tail.probability_below(0.4) == pytest.approx(0.5) and tail.probability_below(0.1) == 0.0
