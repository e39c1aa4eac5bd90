"""Elementary statistics of the ranking: Wilson intervals, bootstrap resampling weights and percentile CIs
(mean ± sample std is the core's :func:`ccsbench_core.metrics.mean_std`)."""

from __future__ import annotations

import math

import numpy as np
from scipy.stats import norm

from ccsbench_core.metrics import mean_std

__all__ = ["bootstrap_ci", "bootstrap_weights", "check_confidence", "mean_std", "wilson_interval"]


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n; (NaN, NaN) for n = 0.

    ((p̂ + z²/2n) ± z·sqrt(p̂(1 − p̂)/n + z²/4n²)) / (1 + z²/n) with p̂ = k/n and z the
    (1 − (1 − confidence)/2) standard normal quantile.
    """
    if not isinstance(n, int | np.integer) or n < 0:
        raise ValueError(f"n: expected an integer >= 0, got {n!r}")
    if not isinstance(successes, int | np.integer) or not 0 <= successes <= n:
        raise ValueError(f"successes: expected an integer in [0, n={n}], got {successes!r}")
    check_confidence(confidence)
    if n == 0:
        return math.nan, math.nan
    z = float(norm.ppf(0.5 + confidence / 2))
    p = successes / n
    denominator = 1 + z * z / n
    center = (p + z * z / (2 * n)) / denominator
    half = z / denominator * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    # the exact ends are 0 for k = 0 and 1 for k = n; elsewhere clamp rounding noise into [0, 1]
    low = 0.0 if successes == 0 else max(0.0, center - half)
    high = 1.0 if successes == n else min(1.0, center + half)
    return low, high


def bootstrap_weights(n_scenarios: int, n_bootstrap: int, rng: np.random.Generator) -> np.ndarray:
    """(n_bootstrap, n_scenarios) multiplicities of the scenarios in each resample with replacement.

    Row b ~ Multinomial(S, (1/S, ..., 1/S)): the counts of S indices drawn uniformly with replacement.
    """
    if n_scenarios < 1:
        raise ValueError(f"n_scenarios: expected an integer >= 1, got {n_scenarios}")
    return rng.multinomial(n_scenarios, np.full(n_scenarios, 1.0 / n_scenarios), size=n_bootstrap).astype(
        float
    )


def bootstrap_ci(weights: np.ndarray, vectors: np.ndarray, confidence: float) -> np.ndarray:
    """Percentile CIs, shape (2, K), of the mean of each column of ``vectors`` (S, K; NaN = undefined)."""
    defined = np.isfinite(vectors)
    totals = weights @ np.where(defined, vectors, 0.0)
    counts = weights @ defined.astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        replicates = totals / counts  # NaN where a resample holds none of the column's scenarios
    alpha = 1.0 - confidence
    ci = np.full((2, vectors.shape[1]), math.nan)
    for k in np.flatnonzero(defined.sum(axis=0) >= 2):
        finite = replicates[:, k][np.isfinite(replicates[:, k])]
        ci[:, k] = np.percentile(finite, [100 * alpha / 2, 100 * (1 - alpha / 2)])
    return ci


def check_confidence(confidence: float) -> None:
    if not (isinstance(confidence, float | int) and 0 < confidence < 1):
        raise ValueError(f"confidence: expected a number in (0, 1), got {confidence!r}")
