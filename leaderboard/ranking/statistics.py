"""Elementary statistics of the ranking: bootstrap resampling weights and percentile CIs (mean ± sample std,
Wilson intervals and the confidence check are the core's, :mod:`ccsbench_core.metrics`)."""

from __future__ import annotations

import math

import numpy as np

from ccsbench_core.metrics import check_confidence, mean_std, wilson_interval

__all__ = ["bootstrap_ci", "bootstrap_weights", "check_confidence", "mean_std", "wilson_interval"]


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
