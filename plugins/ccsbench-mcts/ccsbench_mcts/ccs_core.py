"""The compiled UCT core on the CCS POMDP: when it applies, and the search over it.

The kernel, the packed model and the random-stream contract are :mod:`ccsbench_core._compiled.ccs_uct`'s
(compiled code lives in the core so that the leaderboard's agent server compiles it once, before it forks
sandboxed agents), and so is the test whether a planner can use it (:func:`unsupported_reason`, shared with
POMCPOW's compiled core). This module runs its searches (:class:`CompiledUCT`); the generic path of
:mod:`ccsbench_mcts.uct` is the oracle.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ccsbench_core._compiled import ccs as compiled
from ccsbench_core._compiled import ccs_uct as compiled_uct
from ccsbench_core._compiled.ccs import leaf_factor, unsupported_reason
from ccsbench_core.ccs import SpillpointPOMDP

__all__ = ["CompiledUCT", "leaf_factor", "unsupported_reason"]


class CompiledUCT:
    """UCT searches on the MDP of a CCS state by the kernel of :mod:`ccsbench_core._compiled.ccs_uct`.

    ``factor`` is the capacity leaf value's factor (None: the zero leaf value).
    """

    def __init__(self, pomdp: SpillpointPOMDP, factor: float | None) -> None:
        self.model = compiled.CCSModel(pomdp)
        self.factor = factor

    def pack(self, state: Any) -> compiled.PackedBelief | None:
        """The packed state, or None when the compiled model cannot represent it (generic path)."""
        try:
            return compiled_uct.pack_state(self.model, state)
        except compiled.UnpackableBeliefError:
            return None

    def run(
        self,
        packed: compiled.PackedBelief,
        config: Any,
        rng: np.random.Generator,
        iterations: int | None,
        seconds: float | None,
        start: float,
    ) -> tuple[compiled_uct.CompiledUCTTree, int, int]:
        """Grow a tree from ``packed``; returns (tree, simulations, deepest path)."""
        scalars = compiled_uct.uct_scalars(config.c, self.factor, config.depth, config.share_across_depths)
        return compiled_uct.grow_tree(self.model, packed, scalars, rng, iterations, seconds, start)
