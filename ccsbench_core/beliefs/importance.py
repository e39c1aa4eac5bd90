"""Independent weighted posterior draws around a particle population: defensive importance sampling.

Given rows θ_1..θ_N of (approximate) draws of p(θ | h) for a :class:`~ccsbench_core.pomdp.ReplayModel`, the
proposal is the defensive mixture (Hesterberg 1995) of the prior and multivariate Student-t kernels around
C of the particles (a random subset, ``centres``, default 32),

    q(θ) = α·p0(θ) + (1 - α)·(1/C) Σ_i (1/K) Σ_k t_ν(θ; θ_i, h_k² Σ),

with α the prior's share (``prior_share``, default 0.1), Σ the whole population's covariance plus a
per-dimension floor (so a collapsed population still spreads), bandwidths h_k (default 0.5, 1, 2: local,
population-wide and wider) and ν = 4 degrees of freedom (polynomial tails). M draws θ'_j ~ q get the
importance weights

    w_j ∝ p0(θ'_j) · L(θ'_j; h) / q(θ'_j),

so Σ_j w_j f(θ'_j) / Σ_j w_j is a consistent estimate of E[f(θ) | h] whatever errors the particles carry,
as long as q covers the posterior. The kernels are wider than the population in every direction and
heavy-tailed; the prior component bounds every weight by L(θ; h)/α (p0 must be the normalised density, as
``prior_logpdf`` of a ReplayModel is), so a mode the particles missed altogether still gets draws, at the
rate α·P_0(mode), and cannot make the estimate's variance explode. Unlike Metropolis-Hastings moves
started at the particles, the draws are independent of each other: a tail probability of 1/M_eff is
resolved by about one effective draw, M_eff = (Σ w)² / Σ w² the effective sample size, reported with the
draws. The drill reading's thin ridge (lobe + center + elev/2 pinned to σ = 0.001) lies along a direction
of small variance of Σ, so the kernels follow it.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence

import numpy as np
from numba import njit

from ccsbench_core import kernels
from ccsbench_core.pomdp import ReplayModel

__all__ = [
    "DEFAULT_BANDWIDTHS",
    "DEFAULT_CENTRES",
    "DEFAULT_DOF",
    "DEFAULT_PRIOR_SHARE",
    "ImportanceDraws",
    "defensive_importance",
]

#: Bandwidths h_k of the mixture, in units of the population's covariance.
DEFAULT_BANDWIDTHS = (0.5, 1.0, 2.0)
#: Degrees of freedom ν of the Student-t kernels.
DEFAULT_DOF = 4.0
#: Particles that carry kernels (a random subset of the population).
DEFAULT_CENTRES = 32
#: Share α of the prior in the proposal.
DEFAULT_PRIOR_SHARE = 0.1


class ImportanceDraws:
    """Draws ``theta`` (rows) with their log importance ratios ``log_ratio`` = log p0 + ℓ - log q
    (-inf where the posterior is 0); ``weights`` the normalised weights and ``ess`` the effective sample
    size (Σ w)² / Σ w². Draws of several proposals of one posterior pool into one estimate
    (:meth:`concatenate`): each ratio is an unbiased estimate of the posterior's normalising constant."""

    def __init__(self, theta: np.ndarray, log_ratio: np.ndarray) -> None:
        self.theta = theta
        self.log_ratio = log_ratio
        finite = np.isfinite(log_ratio)
        self.weights = np.zeros(log_ratio.shape)
        if finite.any():
            w = np.exp(log_ratio[finite] - log_ratio[finite].max())
            self.weights[finite] = w / w.sum()
        self.ess = float(1.0 / np.sum(self.weights**2)) if finite.any() else 0.0

    @classmethod
    def concatenate(cls, parts: Sequence[ImportanceDraws]) -> ImportanceDraws:
        """The pooled draws of ``parts`` (importance draws of one posterior)."""
        return cls(np.concatenate([p.theta for p in parts]), np.concatenate([p.log_ratio for p in parts]))


def defensive_importance(
    model: ReplayModel,
    particles: np.ndarray,
    history: Sequence[tuple[Hashable, Hashable]],
    rng: np.random.Generator,
    size: int,
    floor_var: np.ndarray,
    centres: int | None = DEFAULT_CENTRES,
    bandwidths: Sequence[float] = DEFAULT_BANDWIDTHS,
    dof: float = DEFAULT_DOF,
    prior_share: float = DEFAULT_PRIOR_SHARE,
) -> ImportanceDraws:
    """``size`` independent draws from the defensive mixture of the prior and Student-t kernels around
    ``particles`` (rows θ_i), weighted by p0 · L(·; ``history``) / q (module docstring). ``floor_var``: the
    per-dimension variance added to the particles' covariance; ``centres``: kernels around at most this
    many particles (a random subset; None: all), since q's cost grows with them and the kernels of a
    population overlap."""
    particles = np.asarray(particles, dtype=float)
    if particles.ndim != 2 or particles.shape[0] < 1:
        raise ValueError(
            f"particles: expected a 2-d array with at least one row, got shape {particles.shape}"
        )
    if isinstance(size, bool) or not isinstance(size, int) or size < 1:
        raise ValueError(f"size: expected an integer >= 1, got {size!r}")
    if centres is not None and (isinstance(centres, bool) or not isinstance(centres, int) or centres < 1):
        raise ValueError(f"centres: expected None or an integer >= 1, got {centres!r}")
    h = np.asarray(bandwidths, dtype=float)
    if h.ndim != 1 or h.size == 0 or not np.all(h > 0):
        raise ValueError(f"bandwidths: expected a non-empty sequence of positive numbers, got {bandwidths!r}")
    if not dof > 0:
        raise ValueError(f"dof: expected a positive number, got {dof!r}")
    if not 0.0 <= prior_share < 1.0:
        raise ValueError(f"prior_share: expected a number in [0, 1), got {prior_share!r}")
    n, d = particles.shape
    cov = np.cov(particles, rowvar=False).reshape(d, d) if n > 1 else np.zeros((d, d))
    chol = np.linalg.cholesky(cov + np.diag(np.asarray(floor_var, dtype=float)))
    if centres is not None and centres < n:
        particles = particles[rng.choice(n, centres, replace=False)]
    centre = rng.integers(0, particles.shape[0], size=size)
    kernel = rng.integers(0, h.size, size=size)
    radial = np.sqrt(rng.chisquare(dof, size=size) / dof)
    z = rng.standard_normal((size, d)) @ chol.T
    theta = particles[centre] + (h[kernel] / radial)[:, None] * z
    from_prior = rng.uniform(size=size) < prior_share
    if from_prior.any():
        theta[from_prior] = np.asarray(model.sample_prior_params(rng, int(from_prior.sum())), dtype=float)
    log_prior = np.asarray(model.prior_logpdf(theta), dtype=float)
    log_q = np.log1p(-prior_share) + _log_mixture_density(theta, particles, chol, h, dof)
    if prior_share > 0.0:
        log_q = np.logaddexp(log_q, math.log(prior_share) + log_prior)
    log_ratio = log_prior - log_q
    inside = np.isfinite(log_ratio)
    if inside.any():
        ll = np.asarray(model.history_loglik(theta[inside], tuple(history)), dtype=float)
        log_ratio[inside] += np.where(np.isnan(ll), -np.inf, ll)
    return ImportanceDraws(theta, log_ratio)


def _log_mixture_density(
    theta: np.ndarray, centres: np.ndarray, chol: np.ndarray, h: np.ndarray, dof: float
) -> np.ndarray:
    """log q(θ) of the equally weighted mixture of t_ν(·; c_i, h_k² L Lᵀ) over centres c_i and h_k."""
    d = centres.shape[1]
    inv = np.linalg.inv(chol)
    log_norm = (
        math.lgamma((dof + d) / 2)
        - math.lgamma(dof / 2)
        - 0.5 * d * math.log(dof * math.pi)
        - float(np.sum(np.log(np.diag(chol))))
        - d * np.log(h)
    )  # per bandwidth
    y = np.ascontiguousarray(theta @ inv.T)
    y_centres = np.ascontiguousarray(centres @ inv.T)
    return _mixture_kernel(y, y_centres, log_norm, 1.0 / (h**2 * dof), 0.5 * (dof + d))


@njit(cache=True)
def _mixture_kernel(
    y: np.ndarray, y_centres: np.ndarray, log_norm: np.ndarray, inv_scale: np.ndarray, power: float
) -> np.ndarray:  # pragma: no cover - compiled
    """log mean_{i,k} exp(log_norm_k - power·log(1 + |y_j - c_i|²·inv_scale_k)) per row j (whitened)."""
    m, d = y.shape
    n, kernels = y_centres.shape[0], log_norm.size
    out = np.empty(m)
    terms = np.empty(n * kernels)
    for j in range(m):
        top = -np.inf
        for i in range(n):
            maha = 0.0
            for c in range(d):
                diff = y[j, c] - y_centres[i, c]
                maha += diff * diff
            for k in range(kernels):
                term = log_norm[k] - power * math.log1p(maha * inv_scale[k])
                terms[i * kernels + k] = term
                top = max(top, term)
        total = 0.0
        for t in range(n * kernels):
            total += math.exp(terms[t] - top)
        out[j] = top + math.log(total / (n * kernels))
    return out


@kernels.warm_up
def warm_up() -> None:
    """Compile (or load from numba's cache) the mixture density's kernel, with the types every call
    passes it (whitened C-contiguous rows, one log normaliser and scale per bandwidth)."""
    rng = np.random.default_rng(0)
    centres = rng.standard_normal((3, 4))
    chol = np.linalg.cholesky(np.cov(centres.T, bias=True) + np.eye(4))
    _log_mixture_density(
        rng.standard_normal((5, 4)), centres, chol, np.asarray(DEFAULT_BANDWIDTHS), DEFAULT_DOF
    )
