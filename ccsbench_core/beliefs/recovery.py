"""Recovery from particle depletion: refill from the prior, weighted by the whole history.

When every particle of a filter has zero (or non-finite) weight, the observation history is explained by
none of them. For a :class:`~ccsbench_core.pomdp.ReplayModel` the posterior is still
p(θ | h) ∝ p0(θ) · L(θ; h) with L(θ; h) = Π_k Z(o_k | a_k, s_k(θ)), so fresh prior samples θ ~ p0
weighted by L(θ; h) (self-normalised importance sampling with the prior as proposal) are a consistent
estimate of it. Batches of prior samples are drawn until the pooled weights reach an effective sample
size or the sample budget is spent.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from typing import Any

import numpy as np

from ccsbench_core.beliefs.particles import (
    effective_sample_size,
    low_variance_resample,
    normalised_log_weights,
)
from ccsbench_core.pomdp import ReplayModel

__all__ = ["prior_refill"]


def prior_refill(
    model: ReplayModel,
    history: Sequence[tuple[Hashable, Hashable]],
    n: int,
    rng: np.random.Generator,
    batch_size: int,
    max_samples: int,
    target_ess: float,
) -> tuple[list[Hashable] | None, dict[str, Any]]:
    """``n`` states resampled from prior samples weighted by L(θ; history), and a diagnostics dict.

    Draws batches of ``batch_size`` θ ~ p0, evaluates log L(θ; history) with one ``history_loglik``
    call per batch, and stops once the pooled self-normalised weights have ESS >= ``target_ess`` or
    ``max_samples`` prior samples have been drawn. Returns ``(None, info)`` when no sample drawn has
    positive likelihood (the history is impossible under every sample drawn).
    """
    params: list[np.ndarray] = []
    logliks: list[np.ndarray] = []
    drawn = 0
    ess = 0.0
    while drawn < max_samples:
        size = min(batch_size, max_samples - drawn)
        theta = model.sample_prior_params(rng, size)
        params.append(theta)
        logliks.append(np.asarray(model.history_loglik(theta, history), dtype=float))
        drawn += size
        ess = effective_sample_size(normalised_log_weights(np.concatenate(logliks)))
        if ess >= target_ess:
            break
    weights = normalised_log_weights(np.concatenate(logliks))
    info: dict[str, Any] = {
        "recovery": "prior-refill",
        "refill_samples": drawn,
        "refill_ess": ess,
        "refill_positive": int(np.count_nonzero(weights)),
    }
    if not weights.any():
        return None, info
    idx = low_variance_resample(weights, n, rng)
    info["refill_unique"] = int(np.unique(idx).size)
    states = model.states_from_params(np.concatenate(params)[idx], history)
    return list(states), info
