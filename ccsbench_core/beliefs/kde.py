"""Weighted Gaussian kernel density estimate with a scaled Silverman bandwidth and a floor.

For points θ_j (j = 1..m, in R^d) with normalised weights w_j the estimate is

    K(θ) = Σ_j w_j N(θ; θ_j, Σ),   Σ = (s · f_S)² · C_w + diag(φ_1², ..., φ_d²),

where C_w is the weighted covariance of the points (unbiased for reliability weights:
Σ_j w_j (θ_j - θ̄)(θ_j - θ̄)ᵀ / (1 - Σ_j w_j²)), f_S = (n_eff (d + 2) / 4)^(-1 / (d + 4)) is Silverman's
factor with the effective number of points n_eff = 1 / Σ_j w_j² (the convention of scipy's
``gaussian_kde``), s is the bandwidth scale and φ the per-dimension floor. Following the covariance of the
data (rather than a diagonal bandwidth) lets the kernels align with elongated posteriors, such as the
slab of surfaces that match one drill height; the floor keeps Σ positive definite when the points
collapse onto one (then K is N(θ_1, diag φ²)).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import logsumexp

__all__ = ["WeightedGaussianKDE"]

# Points whose weight is below this fraction of the largest carry no mass worth a kernel.
_NEGLIGIBLE_WEIGHT = 1e-12
# Queries are evaluated in chunks so that the (queries x points) matrix stays small.
_CHUNK_ELEMENTS = 1 << 20


class WeightedGaussianKDE:
    """K(θ) = Σ_j w_j N(θ; θ_j, Σ) with Σ as in the module docstring."""

    def __init__(
        self,
        points: np.ndarray,
        weights: np.ndarray | None,
        bandwidth_scale: float,
        floor_std: np.ndarray,
    ) -> None:
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[0] == 0:
            raise ValueError(f"points: expected a non-empty (m, d) array, got shape {pts.shape}")
        m, d = pts.shape
        w = np.full(m, 1.0 / m) if weights is None else np.asarray(weights, dtype=float)
        if w.shape != (m,) or not np.all(np.isfinite(w)) or np.any(w < 0.0) or not w.sum() > 0.0:
            raise ValueError("weights: expected m finite values >= 0 with a positive sum")
        floor = np.asarray(floor_std, dtype=float)
        if floor.shape != (d,) or not np.all(floor > 0.0):
            raise ValueError(f"floor_std: expected {d} values > 0, got {floor!r}")
        if not bandwidth_scale > 0.0:
            raise ValueError(f"bandwidth_scale: expected a value > 0, got {bandwidth_scale!r}")
        w = w / w.sum()
        keep = w >= _NEGLIGIBLE_WEIGHT * w.max()
        self.points = pts[keep]
        self.weights = w[keep] / w[keep].sum()
        self.n_eff = 1.0 / float(np.dot(self.weights, self.weights))
        factor = bandwidth_scale * (self.n_eff * (d + 2) / 4.0) ** (-1.0 / (d + 4))
        self.covariance = factor**2 * _weighted_covariance(self.points, self.weights)
        self.covariance += np.diag(floor**2)
        self._chol = np.linalg.cholesky(self.covariance)
        self._log_norm = float(np.sum(np.log(np.diag(self._chol)))) + 0.5 * d * math.log(2 * math.pi)
        self._whitened = self._whiten(self.points)
        self._log_w = np.log(self.weights)

    @property
    def dim(self) -> int:
        """Dimension d of θ."""
        return self.points.shape[1]

    def _whiten(self, x: np.ndarray) -> np.ndarray:
        """L^{-1} x for each row x, with Σ = L Lᵀ."""
        return np.linalg.solve(self._chol, x.T).T

    def logpdf(self, x: np.ndarray) -> np.ndarray:
        """log K(θ) for each row θ of ``x`` (shape (n, d)) -> shape (n,)."""
        q = np.asarray(x, dtype=float)
        if q.ndim != 2 or q.shape[1] != self.dim:
            raise ValueError(f"x: expected shape (n, {self.dim}), got {q.shape}")
        zq = self._whiten(q)
        out = np.empty(q.shape[0])
        chunk = max(1, _CHUNK_ELEMENTS // max(1, self._whitened.shape[0] * self.dim))
        for start in range(0, q.shape[0], chunk):
            diff = zq[start : start + chunk, None, :] - self._whitened[None, :, :]
            sq = np.einsum("ijk,ijk->ij", diff, diff)
            out[start : start + chunk] = logsumexp(self._log_w - 0.5 * sq, axis=1)
        return out - self._log_norm

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` draws θ ~ K: pick kernel j with probability w_j, then add L·z, z ~ N(0, I)."""
        centres = rng.choice(self.points.shape[0], size=n, p=self.weights)
        noise = rng.standard_normal((n, self.dim))
        return self.points[centres] + noise @ self._chol.T


def _weighted_covariance(points: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Σ_j w_j (θ_j - θ̄)(θ_j - θ̄)ᵀ / (1 - Σ_j w_j²); zero for a single effective point."""
    mean = weights @ points
    centred = points - mean
    biased = (centred * weights[:, None]).T @ centred
    denom = 1.0 - float(np.dot(weights, weights))
    if denom <= 1e-12:
        return np.zeros_like(biased)
    return biased / denom
