"""What the three dual-ascent planners share (CPOMCPOW, CPOMCP-DPW, CPFT-DPW): the configuration fields
they have in common (:class:`DualAscentConfig`), the search loop of tree queries each followed by one dual
ascent step at the root (:func:`grow_with_dual_ascent`), and the helpers of the dual ascent and of the
budget update."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ccsbench_core.pomdp import POMDP, constraint_of

__all__ = [
    "BUDGET_FLOOR",
    "DualAscentConfig",
    "check_search_config",
    "check_search_inputs",
    "constraint_terms",
    "dual_step",
    "grow_with_dual_ascent",
    "lambda_clip",
    "policy_cost",
    "reward_span",
    "root_sample_query",
    "updated_budget",
]

#: eps(Float64): the reference keeps every budget strictly positive after an update.
BUDGET_FLOOR = float(np.finfo(np.float64).eps)


@dataclass(frozen=True, kw_only=True)
class DualAscentConfig:
    """The search parameters every dual-ascent planner has (keyword-only): ``cpu_seconds`` bounds one
    search next to the planner's tree-query budget; ``nu`` widens the selection to the actions within ν of
    the best; ``k_action``, ``alpha_action`` and ``enable_action_pw`` are the action widening
    |C(h)| <= k_a · N(h)^α_a (without widening, every legal action at the first visit); ``dual_step`` is
    the constant α of ``ConstantAlphaSchedule``, ``init_lambda`` λ_0 for every cost component, and
    ``lambda_max`` of ``None`` the reference's clip (r_max − r_min) / (1 − γ) / β_0.

    A subclass names its tree-query field (``budget_field``) and the fields that must be finite and
    >= 0 (``nonnegative``) or in [0, 1] (``exponents``), in the order they are checked."""

    budget_field: ClassVar[str]
    nonnegative: ClassVar[tuple[str, ...]]
    exponents: ClassVar[tuple[str, ...]]

    cpu_seconds: float | None = None
    nu: float = 0.0
    k_action: float = 10.0
    alpha_action: float = 0.5
    enable_action_pw: bool = True
    dual_step: float = 1e4
    init_lambda: float = 1000.0
    lambda_max: float | None = None

    def __post_init__(self) -> None:
        check_search_config(self, self.budget_field, self.nonnegative, self.exponents)


def root_sample_query(
    sample_root: Callable[[float], Any],
    is_terminal: Callable[[Any], bool],
    descend: Callable[[Any], object],
    uniform: Callable[[], float],
) -> Callable[[], bool]:
    """One tree query from a state drawn from the root belief: False, without a descent, for a terminal
    draw (the reference skips the dual step then too), else ``descend(s)`` and True."""

    def query() -> bool:
        s = sample_root(uniform())
        if is_terminal(s):
            return False
        descend(s)
        return True

    return query


def grow_with_dual_ascent(
    query: Callable[[], bool],
    greedy: Callable[[], Sequence[int]],
    cost_estimates: Sequence[Sequence[float]],
    lam: list[float],
    budget: Sequence[float],
    *,
    alpha: float,
    lam_max: Sequence[float],
    uniform: Callable[[], float],
    queries: int | None,
    seconds: float | None,
    start: float,
) -> tuple[int, int]:
    """Tree queries until ``queries`` are done or the CPU clock passes ``start + seconds`` (at least one).
    After each query that ``query()`` counts (True), one dual ascent step on ``lam`` (in place) with the
    cost estimate of a uniform draw from the ``greedy()`` root nodes. Returns (queries, skipped)."""
    limit = queries if queries is not None else math.inf
    deadline = start + seconds if seconds is not None else math.inf
    clock = time.process_time
    done = skipped = 0
    while done < limit and (done == 0 or clock() < deadline):
        done += 1
        if not query():
            skipped += 1
            continue
        nodes = greedy()
        dual_step(lam, cost_estimates[nodes[int(uniform() * len(nodes))]], budget, alpha, lam_max)
    return done, skipped


def reward_span(pomdp: POMDP) -> float | None:
    """r_max − r_min of one step where the POMDP states it (the reference's ``max_reward − min_reward``
    for the CCS: λ_trapped · max rate · Δt minus the dearest observation), else None."""
    config = getattr(pomdp, "config", None)
    needed = ("lambda_trapped", "injection_rates", "dt", "lambda_obs", "observation_configurations")
    if config is None or not all(hasattr(config, name) for name in needed):
        return None
    max_reward = config.lambda_trapped * max(config.injection_rates) * config.dt
    min_reward = min(config.lambda_obs * len(c) for c in config.observation_configurations)
    return float(max_reward - min(min_reward, 0.0))


def check_search_config(
    config: Any, queries_name: str, nonnegative: Sequence[str], exponents: Sequence[str]
) -> None:
    """ValueError naming the field for a search configuration out of range: no budget (``queries_name``
    and ``cpu_seconds`` both None), queries not an integer >= 1, cpu_seconds <= 0, a field of
    ``nonnegative`` not a finite number >= 0, an exponent outside [0, 1], or lambda_max <= 0."""
    queries, seconds = getattr(config, queries_name), config.cpu_seconds
    if queries is None and seconds is None:
        raise ValueError(f"{queries_name}, cpu_seconds: at least one budget must be set")
    if queries is not None and (not isinstance(queries, int) or queries < 1):
        raise ValueError(f"{queries_name}: expected an integer >= 1, got {queries!r}")
    if seconds is not None and not seconds > 0:
        raise ValueError(f"cpu_seconds: expected a number > 0, got {seconds!r}")
    for name in nonnegative:
        value = getattr(config, name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
            raise ValueError(f"{name}: expected a finite number >= 0, got {value!r}")
    for name in exponents:
        value = getattr(config, name)
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"{name}: expected a value in [0, 1], got {value!r}")
    if config.lambda_max is not None and not config.lambda_max > 0:
        raise ValueError(f"lambda_max: expected a number > 0 or None, got {config.lambda_max!r}")


def constraint_terms(pomdp: POMDP) -> tuple[int, float, tuple[float, ...]]:
    """(m, γ_c, β_0) of the POMDP's constraint: the number of costs, their discount and the initial
    budgets; (0, 1.0, ()) without a constraint."""
    constraint = constraint_of(pomdp)
    if constraint is None:
        return 0, 1.0, ()
    return constraint.n_costs, constraint.cost_discount, constraint.budgets


def lambda_clip(pomdp: POMDP, initial_budget: Sequence[float], configured: float | None) -> tuple[float, ...]:
    """λ_max per cost: ``configured``, or the reference's (r_max − r_min) / (1 − γ) / β_0 (inf for
    β_0 = 0, as Julia's x / 0, for γ = 1, and where the reward range is unknown)."""
    if configured is not None:
        return (configured,) * len(initial_budget)
    span, gamma = reward_span(pomdp), pomdp.discount
    return tuple(
        math.inf if span is None or gamma >= 1.0 or beta <= 0.0 else span / (1.0 - gamma) / beta
        for beta in initial_budget
    )


def check_search_inputs(particles: Sequence[Any], budget: Sequence[float], n_costs: int) -> None:
    """ValueError for an empty root belief or a budget without one value per cost."""
    if len(particles) == 0:
        raise ValueError("particles: the root belief needs at least one particle")
    if len(budget) != n_costs:
        raise ValueError(f"budget: expected {n_costs} values (one per cost), got {list(budget)}")


def dual_step(
    lam: list[float],
    cost_estimate: Sequence[float],
    budget: Sequence[float],
    alpha: float,
    lam_max: Sequence[float],
) -> None:
    """One dual ascent step in place: λ_k ← clip(λ_k + α·(cv_k − β̂_k), 0, λ_max,k)."""
    for k, (cost, beta) in enumerate(zip(cost_estimate, budget, strict=True)):
        lam[k] = min(max(lam[k] + alpha * (cost - beta), 0.0), lam_max[k])


def policy_cost(
    policy: Sequence[int], top_level_costs: dict[int, tuple[float, ...]], zero: tuple[float, ...]
) -> tuple[float, ...]:
    """The expected immediate cost of a uniform draw from ``policy`` (root action nodes): Σ_a c(a) / |π|,
    c(a) the running mean of a's immediate cost (0 for a node never backed up)."""
    return tuple(
        sum(top_level_costs.get(node, zero)[k] for node in policy) / len(policy) for k in range(len(zero))
    )


def updated_budget(
    budget: Sequence[float], cost_memory: Sequence[float], cost_discount: float
) -> tuple[float, ...]:
    """The budget-update wrapper after a step: β̂ ← max(0, (β̂ − E[c]) / γ_c) + eps(Float64)."""
    return tuple(
        max(0.0, (b - c) / cost_discount) + BUDGET_FLOOR for b, c in zip(budget, cost_memory, strict=True)
    )
