"""The compiled search core of POMCPOW on the CCS POMDP: when it applies, and the search over it.

The kernels, the packed model and the random-stream contract are :mod:`ccsbench_core._compiled.ccs`'s
(compiled code lives in the core so that the leaderboard's agent server compiles it once, before it forks
sandboxed agents), and so is the test whether a planner can use it (:func:`unsupported_reason`, shared with
the compiled UCT core). This module runs its searches (:class:`CompiledSearch`); the generic path of
:mod:`ccsbench_pomcpow.search` is the oracle.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ccsbench_core._compiled import ccs as compiled
from ccsbench_core._compiled.ccs import leaf_factor, unsupported_reason
from ccsbench_core.ccs import SpillpointPOMDP

__all__ = ["CompiledSearch", "leaf_factor", "unsupported_reason"]


class CompiledSearch:
    """POMCPOW searches on the CCS POMDP by the kernel of :mod:`ccsbench_core._compiled.ccs`."""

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
