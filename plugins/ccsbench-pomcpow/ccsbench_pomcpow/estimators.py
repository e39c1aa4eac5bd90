"""Leaf value estimators V̂(s) for tree search: zero, the paper's optimistic CCS bound, random rollouts.

A leaf estimator is any callable ``estimate(state) -> float``; it is only called on non-terminal states.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ccsbench_core.pomdp import POMDP
from ccsbench_pomcpow.search import uniform_stream

#: Leaf estimate kinds accepted by :func:`make_estimator`.
ESTIMATOR_KINDS = ("auto", "zero", "capacity", "rollout")


def offers_capacity_bound(pomdp: POMDP) -> bool:
    """Whether ``pomdp`` offers what the capacity estimate needs (the CCS POMDP does)."""
    config = getattr(pomdp, "config", None)
    return callable(getattr(pomdp, "remaining_capacity", None)) and hasattr(config, "lambda_trapped")


def capacity_estimator(pomdp: POMDP, scale: float = 0.1) -> Callable[[Any], float]:
    """The paper's optimistic leaf value V̂(s) = scale · λ_trapped · (capacity − trapped).

    ``pomdp.remaining_capacity(s)`` is the CO2 volume still injectable at the state's injector before
    any leak; with scale 0.1 this is the leaf estimate of Corso et al. (2022).
    """
    if not offers_capacity_bound(pomdp):
        raise ValueError(
            "leaf_estimate: 'capacity' needs a POMDP with remaining_capacity(state) and "
            f"config.lambda_trapped (such as the CCS POMDP); got {type(pomdp).__name__}"
        )
    factor = scale * pomdp.config.lambda_trapped  # type: ignore[attr-defined]
    remaining = pomdp.remaining_capacity  # type: ignore[attr-defined]

    def estimate(state: Any) -> float:
        return factor * remaining(state)

    return estimate


def rollout_estimator(pomdp: POMDP, rng: np.random.Generator, depth: int) -> Callable[[Any], float]:
    """V̂(s) = Σ_{t<depth} γ^t r_t along a uniformly random policy from s (stops at terminal states).

    One sample per call; the draws come from ``rng`` (the planner's generator), so searches stay
    reproducible. This is POMCP's default leaf evaluation.
    """
    if not isinstance(depth, int) or depth < 1:
        raise ValueError(f"rollout_depth: expected an integer >= 1, got {depth!r}")
    gen, actions, is_terminal, gamma = pomdp.gen, pomdp.actions, pomdp.is_terminal, pomdp.discount
    uniform = uniform_stream(rng)  # block draws: one numpy call per 4096 action picks

    def estimate(state: Any) -> float:
        total, scale, s = 0.0, 1.0, state
        for _ in range(depth):
            if is_terminal(s):
                break
            legal = actions(s)
            a = legal[int(uniform() * len(legal))]
            s, _, r = gen(s, a, rng)
            total += scale * r
            scale *= gamma
        return total

    return estimate


def make_estimator(
    kind: str,
    pomdp: POMDP,
    rng: np.random.Generator,
    scale: float = 0.1,
    rollout_depth: int = 10,
) -> Callable[[Any], float] | None:
    """The leaf estimator of ``kind``; ``None`` stands for the zero estimate.

    ``"auto"`` is the capacity bound when the POMDP offers it (CCS) and zero otherwise.
    """
    if kind not in ESTIMATOR_KINDS:
        raise ValueError(f"leaf_estimate: expected one of {list(ESTIMATOR_KINDS)}, got {kind!r}")
    if kind == "auto":
        kind = "capacity" if offers_capacity_bound(pomdp) else "zero"
    if kind == "zero":
        return None
    if kind == "capacity":
        return capacity_estimator(pomdp, scale)
    return rollout_estimator(pomdp, rng, rollout_depth)
