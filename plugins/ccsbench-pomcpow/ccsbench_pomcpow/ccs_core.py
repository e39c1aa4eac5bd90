"""The compiled search core of POMCPOW on the CCS POMDP: when it applies, and the search over it.

The kernels, the packed model and the random-stream contract are :mod:`ccsbench_core.ccs.compiled`'s
(compiled code lives in the core so that the leaderboard's agent server compiles it once, before it forks
sandboxed agents). This module decides whether a planner can use it (:func:`unsupported_reason`) and runs
its searches (:class:`CompiledSearch`); the generic path of :mod:`ccsbench_pomcpow.search` is the oracle.
"""

from __future__ import annotations

from collections.abc import Sequence
from types import CodeType
from typing import Any

import numpy as np

from ccsbench_core.ccs import SpillpointPOMDP, compiled
from ccsbench_core.planning import capacity_estimator


def leaf_factor(pomdp: Any, estimate: Any) -> float | None:
    """The factor of ``estimate`` when it is ``capacity_estimator(pomdp, scale)`` of this very POMDP
    (V̂ = factor · remaining_capacity), 0.0 for the zero estimate (None), else None (not compiled)."""
    if estimate is None:
        return 0.0
    code = getattr(estimate, "__code__", None)
    if code is not _CAPACITY_CODE or estimate.__closure__ is None:
        return None
    cells = dict(zip(code.co_freevars, (cell.cell_contents for cell in estimate.__closure__), strict=True))
    remaining = cells.get("remaining")
    if getattr(remaining, "__self__", None) is not pomdp or getattr(remaining, "__func__", None) is not (
        SpillpointPOMDP.remaining_capacity
    ):
        return None
    return float(cells["factor"])


def unsupported_reason(pomdp: Any, estimate: Any) -> str | None:
    """Why the compiled core cannot run this POMDP and leaf estimate (None: it can)."""
    reason = compiled.unsupported_config_reason(pomdp)
    if reason is None and leaf_factor(pomdp, estimate) is None:
        return "leaf estimate other than zero or the capacity bound"
    return reason


class CompiledSearch:
    """POMCPOW searches on the CCS POMDP by the kernel of :mod:`ccsbench_core.ccs.compiled`."""

    def __init__(self, pomdp: SpillpointPOMDP, factor: float) -> None:
        self.model = compiled.CCSModel(pomdp)
        self.factor = factor

    def pack(self, particles: Sequence[Any], weights: Any) -> compiled.PackedBelief | None:
        """The packed root belief, or None when some particle cannot be packed (generic path)."""
        try:
            return compiled.PackedBelief(self.model, particles, weights)
        except compiled.UnpackableBeliefError:
            return None

    def run(
        self,
        belief: compiled.PackedBelief,
        config: Any,
        max_depth: int,
        rng: np.random.Generator,
        queries: int | None,
        seconds: float | None,
        start: float,
    ) -> tuple[compiled.CompiledTree, int, int, int]:
        """Grow a tree from ``belief``; returns (tree, queries, terminal root samples, depth reached)."""
        scalars = compiled.search_scalars(
            config.c, config.k_action, config.alpha_action, config.k_observation, config.alpha_observation,
            self.factor, config.enable_action_pw, config.check_repeat_obs, max_depth,
        )  # fmt: skip
        return compiled.grow_tree(self.model, belief, scalars, rng, queries, seconds, start)


#: the code of the estimator closure that ``capacity_estimator`` returns
_CAPACITY_CODE = next(
    c for c in capacity_estimator.__code__.co_consts if isinstance(c, CodeType) and c.co_name == "estimate"
)
