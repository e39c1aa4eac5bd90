"""The leak probability of one injection step, resolved below the lowest particle.

N particles cannot see a probability below 1/N: with r_1..r_N all above a step volume v, the particle
estimate of P(r < v) is 0 whatever the posterior's mass below the lowest particle. For M exchangeable
posterior draws r_(1) <= ... <= r_(M) the predictive probability of lying below the j-th is j / (M + 1)
(the truth is one more draw), so the estimate here is the predictive CDF

    F(v) = j/(M+1) + ((v - r_(j)) / (r_(j+1) - r_(j))) / (M+1)     for r_(j) <= v < r_(j+1),
    F(v) = (1/(M+1)) · exp(-(r_(1) - v) / s)                       for v < r_(1),

linear between order statistics and, below the lowest, an exponential tail whose scale s is the mean
spacing of the lowest ``tail_points`` distinct values (the standard peaks-over-threshold extrapolation with
shape 0). Weighted draws use their cumulative weight W_j · n/(n+1) in place of j/(M+1), n the effective
number of draws (``size``; by default the number of positive weights, for importance draws their effective
sample size), and never less than 1/(n+1) at the lowest draw: a low-weight lowest draw does not thin the
tail below what one more draw would give. More draws sharpen it: the chance-constrained planner uses
independent importance draws of the posterior (:mod:`ccsbench_core.beliefs.importance`) or extra
posterior moves of the SMC belief (:meth:`ccsbench_core.beliefs.SMCPosterior.posterior_moves`).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["PredictiveTail"]


class PredictiveTail:
    """The predictive CDF of remaining capacity from weighted draws (module docstring)."""

    def __init__(
        self, r: np.ndarray, w: np.ndarray | None = None, tail_points: int = 5, size: float | None = None
    ) -> None:
        r = np.asarray(r, dtype=float)
        w = np.full(r.shape, 1.0) if w is None else np.asarray(w, dtype=float)
        if r.ndim != 1 or r.size == 0 or w.shape != r.shape:
            raise ValueError(f"r, w: expected two 1-d arrays of one non-zero size, got {r.shape}, {w.shape}")
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(w)) and np.all(w >= 0) and w.sum() > 0):
            raise ValueError("r, w: expected finite capacities and finite weights >= 0 with a positive sum")
        if isinstance(tail_points, bool) or not isinstance(tail_points, int) or tail_points < 2:
            raise ValueError(f"tail_points: expected an integer >= 2, got {tail_points!r}")
        keep = w > 0
        m = float(keep.sum()) if size is None else float(size)
        if not m >= 1.0:
            raise ValueError(f"size: expected None or an effective number of draws >= 1, got {size!r}")
        values, inverse = np.unique(r[keep], return_inverse=True)  # ties (resampled duplicates) pooled
        mass = np.bincount(inverse, weights=w[keep]) / w[keep].sum()
        self.values = values
        self.cdf = np.maximum(np.cumsum(mass) * m / (m + 1.0), 1.0 / (m + 1.0))  # predictive F per value
        self.lowest = float(self.cdf[0])
        k = min(tail_points, values.size)
        self.scale = (values[k - 1] - values[0]) / (k - 1) if k >= 2 else 0.0

    def probability_below(self, v: float) -> float:
        """F(v) = P(r < v) for one more draw r."""
        v = float(v)
        values = self.values
        if v < values[0]:
            if self.scale <= 0.0:
                return 0.0
            return self.lowest * math.exp(-(values[0] - v) / self.scale)
        j = int(np.searchsorted(values, v, side="right")) - 1
        if j >= values.size - 1:
            return float(self.cdf[-1])
        frac = (v - values[j]) / (values[j + 1] - values[j])
        return float(self.cdf[j] + frac * (self.cdf[j + 1] - self.cdf[j]))
