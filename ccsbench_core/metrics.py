"""Metrics of any POMDP episode and their aggregation (the CCS metrics: :mod:`ccsbench_core.ccs.metrics`)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

import numpy as np


def discounted_return(rewards: Sequence[float], discount: float) -> float:
    """Σ_t γ^t r_t."""
    total = 0.0
    for reward in reversed(rewards):
        total = reward + discount * total
    return total


def mean_std(values: Iterable[float]) -> tuple[float, float]:
    """Mean and sample std (ddof = 1, as Julia's ``std`` and the paper's Table 1) of the finite values;
    NaN mean for none, NaN std for one."""
    a = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
    if a.size == 0:
        return math.nan, math.nan
    std = float(np.std(a, ddof=1)) if a.size > 1 else math.nan
    return float(np.mean(a)), std


def aggregate(per_episode: Iterable[Mapping[str, float]]) -> dict[str, tuple[float, float]]:
    """:func:`mean_std` of every metric over episodes (``leaked`` averages to the leak fraction)."""
    rows = list(per_episode)
    if not rows:
        raise ValueError("per_episode: expected at least one episode's metrics")
    return {name: mean_std(float(row[name]) for row in rows) for name in rows[0]}
