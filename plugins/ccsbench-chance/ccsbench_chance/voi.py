"""Value of information of an observation, computed with the injection program itself.

For the current weighted particles (s_i, w_i) with remaining capacities r_i, let V(w, ū) be the optimal
value of the injection program (:mod:`ccsbench_chance.program`). Observing with configuration c takes one
step, costs λ_obs·|c| and changes the weights; the capacities do not change (an observation moves no
CO2). Its value is

    VOI(c) = γ·E_o[V(w'(o), ū')] + λ_obs·|c| - V(w, ū),

with ū' the step bounds one step later and w'_i(o) ∝ w_i·Z(o | Observe(c), s_i) the particle posterior after
outcome o. The expectation is a Monte-Carlo average over K outcomes o_k ~ Z(· | Observe(c), s_{j_k}),
j_k ~ w; the same particles j_1..j_K serve every configuration (common random numbers, so configurations are
compared on the same draws). Weights below ``weight_floor`` × max w' are set to exactly 0, which the program
treats exactly (a particle of zero weight has no kink in F and does not constrain). An outcome that leaves the
weights unchanged (every sensor dry in every particle) has the value V(w, ū') of waiting, solved once.
"""

from __future__ import annotations

import math
import time
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ccsbench_chance.program import InjectionProgram

__all__ = ["VOIResult", "group_particles", "posterior_weights", "value_of_information"]


@dataclass
class VOIResult:
    """VOI per configuration (−inf where it could not be computed), with diagnostics."""

    voi: dict[int, float] = field(default_factory=dict)
    expected_value: dict[int, float] = field(default_factory=dict)
    samples: int = 0
    solves: int = 0
    budget_stopped: bool = False
    errors: list[str] = field(default_factory=list)

    def best(self) -> tuple[int | None, float]:
        """(index, VOI) of the configuration with the largest VOI, (None, -inf) if there is none."""
        finite = {c: v for c, v in self.voi.items() if math.isfinite(v)}
        if not finite:
            return None, -math.inf
        index = max(finite, key=lambda c: (finite[c], -c))
        return index, finite[index]

    def summary(self) -> dict[str, Any]:
        return {
            "voi": {str(c): v for c, v in self.voi.items()},
            "expected_value": {str(c): v for c, v in self.expected_value.items()},
            "samples": self.samples,
            "solves": self.solves,
            "budget_stopped": self.budget_stopped,
            "errors": list(self.errors),
        }


def posterior_weights(
    pomdp: Any,
    action: Hashable,
    observation: Hashable,
    groups: Sequence[tuple[Hashable, np.ndarray]],
    weights: np.ndarray,
    weight_floor: float,
) -> np.ndarray:
    """w'_i ∝ w_i·Z(o | a, s_i), one likelihood per distinct state; weights < floor·max set to 0."""
    loglik = np.full(weights.shape, -np.inf)
    for state, members in groups:
        loglik[members] = pomdp.obs_logweight(action, state, observation)
    logw = np.where(weights > 0, np.log(np.where(weights > 0, weights, 1.0)), -np.inf) + loglik
    finite = np.isfinite(logw)
    if not finite.any():
        return np.zeros_like(weights)
    out = np.zeros_like(weights)
    out[finite] = np.exp(logw[finite] - logw[finite].max())
    out[out < weight_floor] = 0.0
    return out / out.sum()


def group_particles(particles: Sequence[Hashable]) -> list[tuple[Hashable, np.ndarray]]:
    """(state, indices of its copies) for each distinct state, in order of first appearance."""
    index: dict[Hashable, list[int]] = {}
    for i, state in enumerate(particles):
        index.setdefault(state, []).append(i)
    return [(state, np.array(members)) for state, members in index.items()]


def value_of_information(
    pomdp: Any,
    program: InjectionProgram,
    particles: Sequence[Hashable],
    capacities: np.ndarray,
    weights: np.ndarray,
    configurations: Sequence[tuple[float, ...]],
    samples: int,
    value_now: float,
    next_bounds: np.ndarray,
    rng: np.random.Generator,
    deadline: float | None = None,
    weight_floor: float = 1e-12,
    eps: float | None = None,
    discount: float | None = None,
) -> VOIResult:
    """VOI(c) for every configuration (see the module docstring).

    ``deadline`` (process CPU time) ends the sampling early: configurations then use the outcomes simulated
    so far, and one without any outcome gets VOI −inf. ``eps`` is the risk level of every solve (default:
    the program's). ``discount`` is the γ of the formula (default: the POMDP's); with a program of
    discount 1 and ``discount=1`` the VOI compares undiscounted returns.
    """
    from ccsbench_core.ccs import Observe

    result = VOIResult()
    if samples < 1 or not configurations:
        return result
    gamma = pomdp.discount if discount is None else float(discount)
    groups = group_particles(particles)
    draws = rng.choice(len(particles), size=samples, p=weights)
    waiting: list[float] = []  # V(w, ū') once solved
    totals = {c: [] for c in range(len(configurations))}
    for k in range(samples):
        if deadline is not None and k > 0 and time.process_time() >= deadline:
            result.budget_stopped = True
            break
        for c, locations in enumerate(configurations):
            action = Observe(tuple(locations))
            observation = pomdp.gen(particles[draws[k]], action, rng).observation
            posterior = posterior_weights(pomdp, action, observation, groups, weights, weight_floor)
            value = _posterior_value(
                program, capacities, weights, posterior, next_bounds, waiting, result, eps
            )
            if value is not None:
                totals[c].append(value)
        result.samples = k + 1
    for c, locations in enumerate(configurations):
        cost = pomdp.config.lambda_obs * len(locations)
        if totals[c]:
            expected = float(np.mean(totals[c]))
            result.expected_value[c] = expected
            result.voi[c] = gamma * expected + cost - value_now
        else:
            result.voi[c] = -math.inf
    return result


def _posterior_value(
    program: InjectionProgram,
    capacities: np.ndarray,
    weights: np.ndarray,
    posterior: np.ndarray,
    next_bounds: np.ndarray,
    waiting: list[float],
    result: VOIResult,
    eps: float | None,
) -> float | None:
    """V(w', ū'), reusing the value of waiting when the outcome left the weights unchanged."""
    if not posterior.any():
        result.errors.append("an outcome had zero likelihood under every particle")
        return None
    unchanged = np.allclose(posterior, weights, rtol=1e-9, atol=1e-15)
    if unchanged and waiting:
        return waiting[0]
    solved = program.solve(capacities, weights if unchanged else posterior, next_bounds, eps)
    result.solves += 1
    if not solved.ok:
        result.errors.append(solved.reason)
        return None
    if unchanged:
        waiting.append(solved.value)
    return solved.value
