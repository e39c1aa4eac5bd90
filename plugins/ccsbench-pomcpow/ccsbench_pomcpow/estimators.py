"""Leaf value estimators V̂(s) for tree search: zero and the paper's optimistic CCS bound (both owned by
:mod:`ccsbench_core.planning`), and random rollouts.

A leaf estimator is any callable ``estimate(state) -> float``; it is only called on non-terminal states.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ccsbench_core.planning import LEAF_KINDS, LeafEstimator, capacity_estimator, leaf_estimator
from ccsbench_core.pomdp import POMDP

#: uniforms per numpy call of a rollout's action picks (as ``search.uniform_stream``'s blocks)
UNIFORM_BLOCK = 4096

# capacity_estimator stays importable from here (benchmarks/bench_search.py); its owner is the core.
__all__ = ["ESTIMATOR_KINDS", "RolloutEstimator", "capacity_estimator", "make_estimator", "rollout_estimator"]

#: Leaf estimate kinds accepted by :func:`make_estimator`: the core's and POMCP's random rollouts.
ESTIMATOR_KINDS = (*LEAF_KINDS, "rollout")


class RolloutEstimator:
    """V̂(s) = Σ_{t<depth} γ^t r_t along a uniformly random policy from s (stops at terminal states).

    One sample per call; the draws come from ``rng`` (the planner's generator), so searches stay
    reproducible. This is POMCP's default leaf evaluation. The action picks come from a stream of
    uniforms drawn from ``rng`` in blocks of 4096 (one numpy call per block); ``block`` and ``position``
    are that stream's state, which the compiled search cores continue exactly where this object left it.
    """

    def __init__(self, pomdp: POMDP, rng: np.random.Generator, depth: int) -> None:
        if not isinstance(depth, int) or depth < 1:
            raise ValueError(f"rollout_depth: expected an integer >= 1, got {depth!r}")
        self.pomdp = pomdp
        self.rng = rng
        self.depth = depth
        self.block: list[float] = []
        self.position = 0  # the next draw is block[position]; a new block when position == len(block)

    def __call__(self, state: Any) -> float:
        pomdp, rng, gamma = self.pomdp, self.rng, self.pomdp.discount
        gen, actions, is_terminal = pomdp.gen, pomdp.actions, pomdp.is_terminal
        block, position = self.block, self.position
        total, scale, s = 0.0, 1.0, state
        for _ in range(self.depth):
            if is_terminal(s):
                break
            legal = actions(s)
            if position == len(block):
                block, position = rng.random(UNIFORM_BLOCK).tolist(), 0
            a = legal[int(block[position] * len(legal))]
            position += 1
            s, _, r = gen(s, a, rng)
            total += scale * r
            scale *= gamma
        self.block, self.position = block, position
        return total


def rollout_estimator(pomdp: POMDP, rng: np.random.Generator, depth: int) -> LeafEstimator:
    """A :class:`RolloutEstimator` of ``depth`` steps drawing from ``rng``."""
    return RolloutEstimator(pomdp, rng, depth)


def make_estimator(
    kind: str,
    pomdp: POMDP,
    rng: np.random.Generator,
    scale: float = 0.1,
    rollout_depth: int = 10,
) -> LeafEstimator | None:
    """The leaf estimator of ``kind``; ``None`` stands for the zero estimate.

    ``"rollout"`` is :func:`rollout_estimator`; the other kinds are
    :func:`ccsbench_core.planning.leaf_estimator`'s (``"auto"``: the capacity bound where the POMDP is a
    :class:`~ccsbench_core.pomdp.CapacityModel`, zero otherwise).
    """
    if kind not in ESTIMATOR_KINDS:
        raise ValueError(f"leaf_estimate: expected one of {list(ESTIMATOR_KINDS)}, got {kind!r}")
    if kind == "rollout":
        return rollout_estimator(pomdp, rng, rollout_depth)
    return leaf_estimator(kind, pomdp, scale)
