"""Metrics of any POMDP episode and their aggregation (the CCS metrics: :mod:`ccsbench_core.ccs.metrics`),
and the constraint metrics of constrained POMDPs (discounted cost, budget exceedance, Wilson intervals)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from ccsbench_core.pomdp import ConstraintSpec

__all__ = [
    "aggregate",
    "check_confidence",
    "constraint_metrics",
    "constraint_summary",
    "cost_metric_names",
    "discounted_return",
    "mean_std",
    "normal_quantile",
    "wilson_interval",
]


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


def normal_quantile(confidence: float) -> float:
    """z with P(|Z| <= z) = ``confidence`` for a standard normal Z (scipy.stats loads on first use)."""
    from scipy.stats import norm

    check_confidence(confidence)
    return float(norm.ppf(0.5 + confidence / 2))


def check_confidence(confidence: float) -> None:
    """ValueError unless ``confidence`` is a number in (0, 1)."""
    if not (isinstance(confidence, float | int) and 0 < confidence < 1):
        raise ValueError(f"confidence: expected a number in (0, 1), got {confidence!r}")


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n; (NaN, NaN) for n = 0.

    ((p̂ + z²/2n) ± z·sqrt(p̂(1 − p̂)/n + z²/4n²)) / (1 + z²/n) with p̂ = k/n and z the
    (1 − (1 − confidence)/2) standard normal quantile.
    """
    if not isinstance(n, int | np.integer) or n < 0:
        raise ValueError(f"n: expected an integer >= 0, got {n!r}")
    if not isinstance(successes, int | np.integer) or not 0 <= successes <= n:
        raise ValueError(f"successes: expected an integer in [0, n={n}], got {successes!r}")
    z = normal_quantile(confidence)
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    denominator = 1 + z * z / n
    center = (p + z * z / (2 * n)) / denominator
    half = z / denominator * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    # the exact ends are 0 for k = 0 and 1 for k = n; elsewhere clamp rounding noise into [0, 1]
    low = 0.0 if successes == 0 else max(0.0, center - half)
    high = 1.0 if successes == n else min(1.0, center + half)
    return low, high


def cost_metric_names(spec: ConstraintSpec) -> tuple[str, ...]:
    """Per-episode metric names of the cost totals: ``discounted_cost`` for a single cost, else
    ``discounted_cost_<name>`` per component."""
    if spec.n_costs == 1:
        return ("discounted_cost",)
    return tuple(f"discounted_cost_{name}" for name in spec.cost_names)


def constraint_metrics(spec: ConstraintSpec, costs: Sequence[Sequence[float]]) -> dict[str, float]:
    """One episode's constraint metrics from its per-step cost vectors: the totals Σ_t γ_c^t c_t
    (:func:`cost_metric_names`) and ``constraint_exceeded`` (1.0 if a total exceeds its budget; for a
    chance constraint: the episode failed)."""
    totals = spec.totals(costs)
    out = dict(zip(cost_metric_names(spec), totals, strict=True))
    out["constraint_exceeded"] = float(spec.exceeded(totals))
    return out


def constraint_summary(
    spec: ConstraintSpec, per_episode: Sequence[Mapping[str, float]], confidence: float = 0.95
) -> dict[str, Any]:
    """Constraint statistics over episodes (rows of :func:`constraint_metrics`).

    * ``mean_cost``, ``cost_se``: per component, the mean total and its standard error (sample std/√n);
    * ``exceeded``, ``episodes``, ``exceeded_fraction`` and its Wilson interval ``exceeded_ci``: episodes
      whose total exceeds the budget (for a chance constraint: the failure probability);
    * ``significantly_above``: the constraint is violated beyond sampling noise: for a chance
      constraint the Wilson interval lies above Δ; for an expected-cost budget β some component's mean
      exceeds β by more than z·se (with se = 0, any excess), z the two-sided ``confidence`` quantile.
    """
    z = normal_quantile(confidence)
    n = len(per_episode)
    if n == 0:
        raise ValueError("per_episode: expected at least one episode's constraint metrics")
    names = cost_metric_names(spec)
    means, ses = [], []
    for name in names:
        values = np.asarray([float(row[name]) for row in per_episode])
        means.append(float(values.mean()))
        ses.append(float(values.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan)
    exceeded = int(sum(float(row["constraint_exceeded"]) > 0 for row in per_episode))
    low, high = wilson_interval(exceeded, n, confidence)
    if spec.kind == "chance":
        above = low > spec.budgets[0]
    else:
        above = any(
            m > b + (z * se if math.isfinite(se) else 0.0)
            for m, b, se in zip(means, spec.budgets, ses, strict=True)
        )
    return {
        "kind": spec.kind,
        "budgets": list(spec.budgets),
        "mean_cost": means,
        "cost_se": ses,
        "episodes": n,
        "exceeded": exceeded,
        "exceeded_fraction": exceeded / n,
        "exceeded_ci": (low, high),
        "significantly_above": bool(above),
    }
