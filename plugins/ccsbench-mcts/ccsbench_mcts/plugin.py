"""ccsbench entry point: the ``best-guess-mdp`` solver (the paper's "Best Guess MDP").

Defaults are the paper's experiment: drill at 0.5, SIR update (N = 200) with the drill observation,
one posterior sample treated as the truth, UCT with 5000 iterations, depth 20, exploration 20 and the
leaf value 0.1·λ_trapped·(capacity − trapped); Stop as soon as a leak sensor fires. ``belief`` names
the posterior updater the guess is drawn from (``ccsbench_core.beliefs.POSTERIORS``; default
``paper-sir``, the published one).
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping
from typing import Any

import numpy as np

from ccsbench_core.agent import Agent, Budget, Parameter, SolverSpec
from ccsbench_core.beliefs import belief_parameter
from ccsbench_core.planning import LEAF_KINDS, RECORD_TREE_PARAMETER, leaf_estimator
from ccsbench_core.plugins import hookimpl
from ccsbench_core.pomdp import POMDP
from ccsbench_mcts import __version__

__all__ = ["PARAMETERS", "SPEC", "build_best_guess", "ccsbench_solvers"]

PARAMETERS: dict[str, Parameter] = {
    "iterations": Parameter(int, 5000, "UCT simulations per decision", low=1),
    "depth": Parameter(int, 20, "UCT depth (steps per simulation)", low=1),
    "exploration": Parameter(float, 20.0, "UCB exploration constant c", low=0.0),
    "share_across_depths": Parameter(
        bool, True, "key tree nodes by state alone (false: by state and steps to go)"
    ),
    "drill_location": Parameter(float, 0.5, "where to drill first (CCS)", low=0.0, high=1.0),
    "leaf_estimate": Parameter(
        str, "auto", "leaf value: auto (capacity on CCS, else zero)", choices=LEAF_KINDS
    ),
    "leaf_scale": Parameter(float, 0.1, "factor of the capacity leaf estimate", low=0.0),
    "n_particles": Parameter(int, 200, "particles of the belief the guess is drawn from", low=1),
    "samples_per_iteration": Parameter(int, 100, "SIR samples per iteration", low=1),
    "max_cpu_seconds": Parameter(float, 60.0, "SIR CPU cap per update", low=1e-3),
    "belief": belief_parameter("paper-sir"),
    "record_tree": RECORD_TREE_PARAMETER,
}


def _ccs_actions(pomdp: POMDP, drill_location: float) -> tuple[Hashable | None, Hashable | None]:
    """(first action, stop action): Drill(x) and Stop() on the CCS POMDP, else (None, None)."""
    try:
        from ccsbench_core.ccs import Drill, SpillpointPOMDP, Stop
    except ImportError:  # pragma: no cover - the core always ships the CCS POMDP
        return None, None
    if not isinstance(pomdp, SpillpointPOMDP):
        return None, None
    if drill_location not in pomdp.config.drill_locations:
        raise ValueError(
            f"drill_location: expected one of {list(pomdp.config.drill_locations)}, got {drill_location!r}"
        )
    return Drill(drill_location), Stop()


def build_best_guess(
    pomdp: POMDP, params: Mapping[str, Any], budget: Budget, rng: np.random.Generator
) -> Agent:
    """The best-guess MDP agent: its guess is one draw from the ``belief`` updater's posterior after the
    drill (the paper's SIR by default; on a POMDP that is not a ReplayModel SIR and SMC fall back to
    the bootstrap filter)."""
    from ccsbench_core.beliefs import posterior_updater
    from ccsbench_mcts.agent import BestGuessMDPAgent
    from ccsbench_mcts.uct import UCT, UCTConfig

    first, stop = _ccs_actions(pomdp, params["drill_location"])
    updater = posterior_updater(
        params["belief"], pomdp, params["n_particles"], params["samples_per_iteration"],
        params["max_cpu_seconds"], budget.cpu_seconds,
    )  # fmt: skip
    config = UCTConfig(
        iterations=params["iterations"],
        depth=params["depth"],
        c=params["exploration"],
        share_across_depths=params["share_across_depths"],
    )
    planner = UCT(pomdp, config, leaf_estimator(params["leaf_estimate"], pomdp, params["leaf_scale"]))
    return BestGuessMDPAgent(pomdp, planner, updater, budget, rng, first, stop, params["record_tree"])


SPEC = SolverSpec(
    name="best-guess-mdp",
    version=__version__,
    description="Drill, SIR update, one posterior sample as the truth, UCT on that MDP (paper)",
    factory=build_best_guess,
    parameters=PARAMETERS,
)


@hookimpl
def ccsbench_solvers() -> list[SolverSpec]:
    """The MCTS solvers of this distribution."""
    return [SPEC]
