"""The compiled search core of POMCPOW on finite POMDPs: when it applies, and the search over it.

The kernel, the model's arrays and the random-stream contract are :mod:`ccsbench_core._compiled.finite`'s
(compiled code lives in the core so that the leaderboard's agent server compiles it once, before it forks
sandboxed agents). It applies to a POMDP that states itself as tables
(:class:`~ccsbench_core.finite.FiniteModel`, e.g. Tiger), whose tables agree with its own functions, with
one of two leaf values: zero (no estimator) or a :class:`~ccsbench_pomcpow.estimators.RolloutEstimator`
of this very POMDP (``leaf_estimate="rollout"``: random rollouts of a fixed number of steps from the new
node, as in the generic path). The generic path of :mod:`ccsbench_pomcpow.search` is the oracle.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ccsbench_core._compiled import finite as compiled
from ccsbench_pomcpow.estimators import RolloutEstimator

__all__ = ["CompiledFiniteSearch", "compiled_search", "unsupported_reason"]


def _leaf_reason(pomdp: Any, estimate: Any) -> str | None:
    """Why the kernel cannot compute ``estimate`` (None: zero, or a rollout of this POMDP)."""
    if estimate is None:
        return None
    if type(estimate) is RolloutEstimator and estimate.pomdp is pomdp:
        return None
    return "leaf estimate other than zero or a random rollout of this POMDP"


def compiled_search(pomdp: Any, estimate: Any) -> tuple[CompiledFiniteSearch | None, str | None]:
    """(the compiled search, None) where the core applies, else (None, the reason why not)."""
    reason = _leaf_reason(pomdp, estimate)
    if reason is not None:
        return None, reason
    try:
        model = compiled.FiniteArrays(pomdp)
    except compiled.UnsupportedModelError as error:
        return None, str(error)
    return CompiledFiniteSearch(model, estimate), None


def unsupported_reason(pomdp: Any, estimate: Any) -> str | None:
    """Why the compiled finite core cannot run this POMDP and leaf estimate (None: it can)."""
    return compiled_search(pomdp, estimate)[1]


class CompiledFiniteSearch:
    """POMCPOW searches on a finite POMDP by the kernel of :mod:`ccsbench_core._compiled.finite`."""

    def __init__(self, model: compiled.FiniteArrays, rollout: RolloutEstimator | None) -> None:
        self.model = model
        self.rollout = rollout

    def pack(self, particles: Sequence[Any], weights: Any) -> tuple[Any, ...] | None:
        """The kernel's root, or None when a particle is not one of the tables' states (generic path)."""
        pomdp = self.model.pomdp
        try:
            return self.model.root(particles, weights, pomdp.belief_actions(particles))
        except KeyError:
            return None

    def run(
        self,
        root: tuple[Any, ...],
        config: Any,
        max_depth: int,
        rng: np.random.Generator,
        queries: int | None,
        seconds: float | None,
        start: float,
    ) -> tuple[compiled.FiniteTree, int, int, int]:
        """Grow a tree from ``root``; returns (tree, queries, terminal root samples, depth reached).

        A rollout leaf value continues the estimator's own block stream; its state is written back, so
        generic and compiled searches can alternate on one estimator."""
        rollout = self.rollout
        scalars = compiled.search_scalars(
            config.c, config.k_action, config.alpha_action, config.k_observation, config.alpha_observation,
            config.enable_action_pw, config.check_repeat_obs, max_depth, rollout.depth if rollout else 0,
        )  # fmt: skip
        stream = None
        if rollout is not None:
            spent = rollout.position == len(rollout.block)
            block = np.zeros(compiled.UNIFORM_BLOCK) if spent else np.array(rollout.block)
            position = compiled.UNIFORM_BLOCK if spent else rollout.position
            stream = compiled.RolloutStream(rollout.rng, block, position)
        result = compiled.grow_tree(self.model, root, scalars, rng, queries, seconds, start, stream)
        if stream is not None and rollout is not None and stream.position != compiled.UNIFORM_BLOCK:
            rollout.block, rollout.position = stream.block.tolist(), stream.position
        elif rollout is not None:  # the stream is spent: the next draw fetches a block either way
            rollout.block, rollout.position = [], 0
        return result
