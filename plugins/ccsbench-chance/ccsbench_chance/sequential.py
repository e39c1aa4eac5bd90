"""Sequential injection on the predictive distribution of remaining capacity: inject or stop, looking ahead.

The break-even rule values an Inject as if the planner stopped after it. Injecting also keeps the option of
going on: a step that does not leak tells the planner that the capacity is larger, and the next step is
judged on that. With F the predictive CDF of the remaining capacity r (:class:`ccsbench_chance.risk.
PredictiveTail`, F(0) := 0: the history has seen no leak), U the volume injected from now on, and step
volumes v_1..v_K, the value of injecting optimally for at most n more steps is the Bellman recursion

    V_0(U) = 0,
    V_n(U) = max(0, max_k Q_{n,k}(U)),
    Q_{n,k}(U) = p_k(U)·(λ_trapped·v_k + γ·V_{n-1}(U + v_k)) + (1 − p_k(U))·(λ_leak + λ_exited·v_k),
    p_k(U) = (1 − F(U + v_k)) / (1 − F(U))    (the step does not leak, given no leak so far),

where 0 is stopping, and a leaking step costs the penalty and, at worst, its whole volume exiting (as
:func:`ccsbench_chance.agent.break_even_risk` counts it; a leak ends the injection). Q_{n,k}(0) > 0 exactly
when the step's leak probability δ_k = F(v_k) is below δ*(v_k, C_k) = (g_k + C_k) / (g_k + C_k − c_k), with
g_k = λ_trapped·v_k, c_k = λ_leak + λ_exited·v_k and C_k = γ·V_{n-1}(v_k) the value of going on afterwards:
the break-even rule is the case n = 1. Future observations are not modelled (they can only add value), so
V is the value of injecting on what is known now.

Volumes reached by different orders of the same steps are one state (keyed by depth and U rounded to
1e-12), so with K volumes the recursion visits at most C(n + K, K) states, and far fewer when the volumes
are commensurate (n = 50 steps of the paper's two rates: 1,326).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["SequentialValues", "sequential_values"]


@dataclass(frozen=True)
class SequentialValues:
    """Q_{n,k}(0) (``values``) and C_k = γ·V_{n-1}(v_k) (``continuation``) per step volume, the leak
    probability δ_k = F(v_k) of each first step (``risks``), and the number of states visited."""

    values: np.ndarray
    continuation: np.ndarray
    risks: np.ndarray
    states: int

    def limits(self, gains: np.ndarray, costs: np.ndarray) -> np.ndarray:
        """δ*(v_k, C_k) = (g_k + C_k) / (g_k + C_k − c_k): the first step's risk at which Q_{n,k}(0) = 0."""
        gain = np.asarray(gains, dtype=float) + self.continuation
        cost = np.asarray(costs, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.where(cost >= 0.0, 1.0, gain / (gain - cost))
        return np.where(gain <= 0.0, 0.0, out)


def sequential_values(
    cdf: Callable[[float], float],
    volumes: Sequence[float],
    steps: int,
    lambda_trapped: float,
    lambda_leak: float,
    lambda_exited: float,
    discount: float = 1.0,
) -> SequentialValues:
    """The recursion of the module docstring for a first step of each volume, ``steps`` = n steps left.

    ``cdf(v)`` is F(v) = P(r < v), non-decreasing in v with values in [0, 1].
    """
    volumes = np.asarray(volumes, dtype=float)
    if volumes.ndim != 1 or volumes.size == 0 or not np.all(np.isfinite(volumes)) or np.any(volumes <= 0):
        raise ValueError(f"volumes: expected a non-empty 1-d array of finite volumes > 0, got {volumes!r}")
    if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 1:
        raise ValueError(f"steps: expected an integer >= 1, got {steps!r}")
    if not (math.isfinite(discount) and 0.0 <= discount <= 1.0):
        raise ValueError(f"discount: expected a value in [0, 1], got {discount!r}")
    gains = lambda_trapped * volumes
    costs = lambda_leak + lambda_exited * volumes
    memo: dict[tuple[int, float], float] = {}
    survival: dict[float, float] = {}

    def alive(u: float) -> float:
        """1 − F(u), with F(0) = 0."""
        key = round(u, 12)
        if key not in survival:
            survival[key] = 1.0 if key <= 0.0 else 1.0 - min(max(float(cdf(u)), 0.0), 1.0)
        return survival[key]

    def q(n: int, u: float) -> np.ndarray:
        here = alive(u)
        out = np.empty(volumes.size)
        for k, v in enumerate(volumes):
            p = alive(u + v) / here if here > 0.0 else 0.0
            out[k] = p * (gains[k] + discount * value(n - 1, u + v)) + (1.0 - p) * costs[k]
        return out

    def value(n: int, u: float) -> float:
        if n == 0 or alive(u) <= 0.0:
            return 0.0
        key = (n, round(u, 12))
        if key not in memo:
            memo[key] = max(0.0, float(q(n, u).max()))
        return memo[key]

    first = q(steps, 0.0)
    continuation = np.array([discount * value(steps - 1, float(v)) for v in volumes])
    risks = np.array([1.0 - alive(float(v)) for v in volumes])
    return SequentialValues(values=first, continuation=continuation, risks=risks, states=len(memo))
