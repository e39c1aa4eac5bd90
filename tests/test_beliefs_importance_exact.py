"""Defensive importance sampling checked against independent computations (ccsbench_core.beliefs.importance).

The toy model has three parameters, a Gaussian prior N(0, diag(S²)) and a population whose covariance is
far from diagonal, so a covariance factor used the wrong way round changes every answer. The references:

* the mixture density against scipy's multivariate Student-t densities (``scipy.stats.multivariate_t``),
  averaged over centres and bandwidths;
* the draws' distribution along several directions u against the mixture's CDF of uᵀθ in closed form, the
  prior share α of N(0, uᵀS²u) and the kernels' one-dimensional Student-t laws t_ν((x − uᵀc)/(h·√(uᵀΣu))),
  by a Kolmogorov-Smirnov distance;
* the log importance ratios against log p0 + ℓ − log(α·p0 + (1 − α)·q_t) with q_t from scipy;
* the kernels' centres by counting the draws next to each particle (a tiny bandwidth).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from scipy.special import logsumexp

from ccsbench_core.beliefs.importance import _log_mixture_density, _mixture_kernel, defensive_importance

PRIOR_SD = np.array([3.0, 2.0, 4.0])
PARTICLES = np.array(
    [[0.3, 1.1, -0.4], [1.4, 2.0, 0.9], [-0.8, -0.2, -1.7], [0.9, 1.9, 1.2], [2.1, 2.6, 0.1]]
)  # correlated: cov has off-diagonal terms of the size of its diagonal
FLOOR = np.array([0.01, 0.02, 0.03])


class ToyModel:
    """A three-parameter replay model: θ ~ N(0, diag(PRIOR_SD²)); the history's log-likelihood is a
    Gaussian reading of θ0 + θ1 (σ = 0.5) at 1.0, NaN where θ1 < −2 (an impossible state) and the prior
    is zero where θ0 > ``cut`` (None: nowhere). Records the rows ``history_loglik`` is asked about."""

    param_names = ("a", "b", "c")

    def __init__(self, cut: float | None = None) -> None:
        self.cut = cut
        self.asked: list[np.ndarray] = []

    def sample_prior_params(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return rng.standard_normal((n, 3)) * PRIOR_SD

    def prior_logpdf(self, params: np.ndarray) -> np.ndarray:
        log_p = stats.norm.logpdf(params, scale=PRIOR_SD).sum(axis=1)
        return log_p if self.cut is None else np.where(params[:, 0] > self.cut, -np.inf, log_p)

    def history_loglik(self, params: np.ndarray, history) -> np.ndarray:
        self.asked.append(params.copy())
        ll = stats.norm.logpdf(params[:, 0] + params[:, 1], loc=1.0, scale=0.5)
        return np.where(params[:, 1] < -2.0, np.nan, ll)


def _kernel_covariance(particles: np.ndarray) -> np.ndarray:
    """Σ = the population's covariance plus the floor (a single particle: the floor alone)."""
    if particles.shape[0] == 1:
        return np.diag(FLOOR)
    return np.cov(particles, rowvar=False) + np.diag(FLOOR)


def _scipy_log_t_mixture(theta, centres, sigma, h, dof) -> np.ndarray:
    """log mean_{i,k} t_ν(θ; c_i, h_k² Σ) by scipy, one density per centre and bandwidth."""
    terms = [
        stats.multivariate_t(loc=c, shape=hk**2 * sigma, df=dof).logpdf(theta) for c in centres for hk in h
    ]
    return logsumexp(np.stack(terms), axis=0) - np.log(len(terms))


@pytest.mark.parametrize(("h", "dof"), [((0.5, 1.0, 2.0), 4.0), ((1.3,), 7.5), ((0.2, 3.0), 1.0)])
def test_the_mixture_density_is_the_mean_of_scipys_student_t_densities(h, dof) -> None:
    rng = np.random.default_rng(4)
    sigma = _kernel_covariance(PARTICLES)
    chol = np.linalg.cholesky(sigma)
    assert abs(chol[2, 0]) > 0.1 and abs(chol[1, 0]) > 0.1  # a factor that differs from its transpose
    far = [[60.0, -80.0, 40.0], [1e50, -2e50, 1e50]]  # the last: every kernel's density below 1e-323
    theta = np.concatenate([PARTICLES[:2] + 0.01, rng.standard_normal((40, 3)) * 3.0, far])
    for centres in (PARTICLES, PARTICLES[3:4]):
        got = _log_mixture_density(theta, centres, chol, np.asarray(h, dtype=float), dof)
        np.testing.assert_allclose(got, _scipy_log_t_mixture(theta, centres, sigma, h, dof), rtol=1e-10)


def test_the_mixture_kernel_run_as_python_gives_the_compiled_values() -> None:
    """The compiled kernel does not check its indices; its source run as Python does (one centre, three
    bandwidths: the smallest scratch buffer)."""
    rng = np.random.default_rng(6)
    y, centres = rng.standard_normal((7, 3)), rng.standard_normal((1, 3))
    log_norm, inv_scale = np.array([-1.0, -2.0, -3.5]), np.array([4.0, 1.0, 0.25])
    compiled = _mixture_kernel(y, centres, log_norm, inv_scale, 3.5)
    np.testing.assert_allclose(
        _mixture_kernel.py_func(y, centres, log_norm, inv_scale, 3.5), compiled, rtol=1e-12
    )


def _mixture_cdf(x, u, particles, h, dof, prior_share) -> np.ndarray:
    """P(uᵀθ <= x) under α·N(0, diag(S²)) + (1 − α)·mean_{i,k} t_ν(c_i, h_k² Σ), in closed form."""
    sigma = _kernel_covariance(particles)
    scale = np.sqrt(u @ sigma @ u)
    kernels = np.mean([stats.t.cdf((x - u @ c) / (hk * scale), dof) for c in particles for hk in h], axis=0)
    prior = stats.norm.cdf(x, scale=np.sqrt(u @ np.diag(PRIOR_SD**2) @ u))
    return prior_share * prior + (1.0 - prior_share) * kernels


DIRECTIONS = [np.array(u, dtype=float) for u in ([1, 0, 0], [0, 0, 1], [1, -1, 0], [1, 1, 1], [0.3, -1, 2])]


@pytest.mark.parametrize(
    ("particles", "h", "dof", "prior_share"),
    [
        (PARTICLES, (0.5, 1.0, 2.0), 4.0, 0.0),
        (PARTICLES, (0.5, 1.0, 2.0), 4.0, 0.3),
        (PARTICLES, (1.5,), 9.0, 0.1),
        (PARTICLES[1:2], (1.0, 2.0), 3.0, 0.0),  # one particle: the floor alone spreads it
        (PARTICLES[2:4], (1.0,), 5.0, 0.0),  # two particles: their covariance already counts
    ],
)
def test_the_draws_follow_the_mixture_along_every_direction(particles, h, dof, prior_share) -> None:
    """Kolmogorov-Smirnov distance of uᵀθ to the mixture's CDF below 1.95/√M (p ≈ 0.001) for five u."""
    m = 20_000
    draws = defensive_importance(
        ToyModel(), particles, (), np.random.default_rng(7), m, FLOOR, centres=None, bandwidths=h, dof=dof,
        prior_share=prior_share,
    )  # fmt: skip
    assert draws.theta.shape == (m, 3)
    for u in DIRECTIONS:
        result = stats.kstest(
            draws.theta @ u, lambda x, u=u: _mixture_cdf(x, u, particles, h, dof, prior_share)
        )
        assert result.statistic < 1.95 / np.sqrt(m), (u, result)


def test_the_prior_share_of_the_draws_is_alpha() -> None:
    """Kernels of width 1e-3 around one point, a prior of width 2 to 4: the draws farther than 0.5 from
    the point are the prior's, a share α (binomial: within four standard errors)."""
    m, alpha = 20_000, 0.1
    draws = defensive_importance(
        ToyModel(), np.zeros((1, 3)), (), np.random.default_rng(3), m, np.full(3, 1e-12),
        bandwidths=(1e-3,), prior_share=alpha,
    )  # fmt: skip
    far = np.linalg.norm(draws.theta, axis=1) > 0.5
    assert abs(far.mean() - alpha) < 4.0 * np.sqrt(alpha * (1 - alpha) / m)


@pytest.mark.parametrize("prior_share", [0.0, 0.25])
def test_log_ratios_are_prior_times_likelihood_over_the_mixture(prior_share) -> None:
    """log w = log p0 + ℓ − log(α·p0 + (1 − α)·q_t) draw by draw (q_t by scipy); −inf outside the prior's
    support (where ℓ is not evaluated) and where ℓ is NaN."""
    model = ToyModel(cut=1.5)
    h = (0.5, 1.0, 2.0)
    draws = defensive_importance(
        model, PARTICLES, ("reading",), np.random.default_rng(5), 4_000, FLOOR, centres=None,
        prior_share=prior_share,
    )  # fmt: skip
    theta = draws.theta
    log_prior = model.prior_logpdf(theta)
    log_t = _scipy_log_t_mixture(theta, PARTICLES, _kernel_covariance(PARTICLES), h, 4.0)
    q = prior_share * np.exp(log_prior) + (1 - prior_share) * np.exp(log_t)
    ll = stats.norm.logpdf(theta[:, 0] + theta[:, 1], loc=1.0, scale=0.5)
    possible = (theta[:, 0] <= 1.5) & (theta[:, 1] >= -2.0)
    assert 0.1 < possible.mean() < 0.9  # both kinds of impossible draw, and possible ones, occur
    np.testing.assert_allclose(draws.log_ratio[possible], (log_prior + ll - np.log(q))[possible], rtol=1e-9)
    assert np.all(draws.log_ratio[~possible] == -np.inf)
    (asked,) = model.asked  # one batched call, with the draws inside the prior's support only
    np.testing.assert_array_equal(asked, theta[theta[:, 0] <= 1.5])
    assert draws.weights[~possible].sum() == 0.0 and draws.weights.sum() == pytest.approx(1.0)


@pytest.mark.parametrize(("centres", "hit"), [(None, 5), (5, 5), (7, 5), (2, 2), (1, 1)])
def test_kernels_sit_on_a_random_subset_of_centres(centres, hit) -> None:
    """With a tiny bandwidth every draw lies next to its centre: the particles with draws next to them
    are min(centres, n) of the n = 5, and with all of them each gets about a fifth of the draws."""
    m = 5_000
    draws = defensive_importance(
        ToyModel(), PARTICLES, (), np.random.default_rng(2), m, FLOOR, centres=centres, bandwidths=(1e-4,),
        prior_share=0.0,
    )  # fmt: skip
    distance = np.linalg.norm(draws.theta[:, None, :] - PARTICLES[None], axis=2)
    assert np.all(distance.min(axis=1) < 0.01)
    counts = np.bincount(distance.argmin(axis=1), minlength=5)
    assert np.count_nonzero(counts) == hit
    if hit == 5:
        assert np.all(np.abs(counts / m - 0.2) < 4 * np.sqrt(0.16 / m))


def test_the_smallest_accepted_arguments() -> None:
    """One particle, one draw, one centre, one bandwidth, a dof below 1, a prior share of 0 are valid."""
    draws = defensive_importance(
        ToyModel(), np.ones((1, 3)), (), np.random.default_rng(0), 1, FLOOR, centres=1, bandwidths=(0.1,),
        dof=0.5, prior_share=0.0,
    )  # fmt: skip
    assert draws.theta.shape == (1, 3) and draws.weights.tolist() == [1.0] and draws.ess == 1.0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"particles": np.zeros(5)}, "particles"),
        ({"particles": np.zeros((0, 3))}, "particles"),
        ({"particles": np.zeros((1, 1, 3))}, "particles"),
        ({"size": True}, "size"),
        ({"size": 2.0}, "size"),
        ({"size": -1}, "size"),
        ({"centres": True}, "centres"),
        ({"centres": 2.0}, "centres"),
        ({"centres": -3}, "centres"),
        ({"bandwidths": [[1.0]]}, "bandwidths"),
        ({"bandwidths": 1.0}, "bandwidths"),
        ({"bandwidths": (1.0, 0.0)}, "bandwidths"),
        ({"dof": -1.0}, "dof"),
        ({"dof": float("nan")}, "dof"),
        ({"prior_share": -0.1}, "prior_share"),
        ({"prior_share": 1.5}, "prior_share"),
    ],
)
def test_every_bad_argument_is_named(kwargs, message) -> None:
    args = {"particles": np.zeros((5, 3)), "size": 10} | kwargs
    with pytest.raises(ValueError, match=message):
        defensive_importance(ToyModel(), history=(), rng=np.random.default_rng(0), floor_var=FLOOR, **args)
