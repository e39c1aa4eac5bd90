"""ccsbench entry point: the ``pomcpow-basic`` and ``pomcpow-sir`` solvers.

Defaults are the paper's experiment (Corso et al. 2022): 5000 tree queries, MaxUCB(20), k_obs 10,
α_obs 0.3, k_act 10, α_act 0.5, leaf value 0.1·λ_trapped·(capacity − trapped) on the CCS POMDP (zero on
problems without that bound); belief by the bootstrap filter with 2000 particles or the SIR filter with
N = 200. Both solvers take any posterior updater of ``ccsbench_core.beliefs.POSTERIORS`` with their
``belief`` parameter; the defaults (``paper-bootstrap``, ``paper-sir``) are the published ones.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ccsbench_core.agent import Agent, Budget, Parameter, SolverSpec
from ccsbench_core.beliefs import belief_parameter
from ccsbench_core.planning import RECORD_TREE_PARAMETER
from ccsbench_core.plugins import hookimpl
from ccsbench_core.pomdp import POMDP
from ccsbench_pomcpow import __version__
from ccsbench_pomcpow.estimators import ESTIMATOR_KINDS

__all__ = [
    "BASIC_PARAMETERS",
    "SEARCH_PARAMETERS",
    "SIR_PARAMETERS",
    "SIR_SETTINGS",
    "SPECS",
    "build_agent",
    "build_planner",
    "ccsbench_solvers",
]

SEARCH_PARAMETERS: dict[str, Parameter] = {
    "tree_queries": Parameter(int, 5000, "tree queries per decision", low=1),
    "c": Parameter(float, 20.0, "UCB exploration constant c", low=0.0),
    "k_action": Parameter(float, 10.0, "action widening: add while |C(h)| <= k * N^alpha", low=0.0),
    "alpha_action": Parameter(float, 0.5, "action widening exponent alpha", low=0.0, high=1.0),
    "k_observation": Parameter(float, 10.0, "observation widening factor k", low=0.0),
    "alpha_observation": Parameter(float, 0.3, "observation widening exponent alpha", low=0.0, high=1.0),
    "enable_action_pw": Parameter(bool, True, "widen actions (false: add all legal actions)"),
    "check_repeat_obs": Parameter(bool, True, "merge repeated observations into one node"),
    "eps": Parameter(float, 0.01, "max depth = ceil(log eps / log gamma)", low=1e-12, high=0.999999),
    "max_depth": Parameter(int, 0, "maximum tree depth; 0 = from eps", low=0),
    "leaf_estimate": Parameter(
        str, "auto", "leaf value: auto (capacity on CCS, else zero)", choices=ESTIMATOR_KINDS
    ),
    "leaf_scale": Parameter(float, 0.1, "factor of the capacity leaf estimate", low=0.0),
    "rollout_depth": Parameter(int, 10, "steps of a random rollout leaf estimate", low=1),
    "record_tree": RECORD_TREE_PARAMETER,
}

SIR_SETTINGS: dict[str, Parameter] = {
    "samples_per_iteration": Parameter(int, 100, "SIR samples per iteration", low=1),
    "max_cpu_seconds": Parameter(float, 60.0, "SIR CPU cap per update", low=1e-3),
}

BASIC_PARAMETERS: dict[str, Parameter] = {
    **SEARCH_PARAMETERS,
    "n_particles": Parameter(int, 2000, "particles of the belief", low=1),
    **SIR_SETTINGS,
    "belief": belief_parameter("paper-bootstrap"),
}

SIR_PARAMETERS: dict[str, Parameter] = {
    **SEARCH_PARAMETERS,
    "n_particles": Parameter(int, 200, "particles N of the belief", low=1),
    **SIR_SETTINGS,
    "belief": belief_parameter("paper-sir"),
}


def build_planner(pomdp: POMDP, params: Mapping[str, Any], rng: np.random.Generator) -> Any:
    """A POMCPOW planner configured from resolved solver parameters."""
    from ccsbench_pomcpow.estimators import make_estimator
    from ccsbench_pomcpow.search import POMCPOW, POMCPOWConfig

    config = POMCPOWConfig(
        tree_queries=params["tree_queries"],
        c=params["c"],
        k_action=params["k_action"],
        alpha_action=params["alpha_action"],
        k_observation=params["k_observation"],
        alpha_observation=params["alpha_observation"],
        enable_action_pw=params["enable_action_pw"],
        check_repeat_obs=params["check_repeat_obs"],
        eps=params["eps"],
        max_depth=params["max_depth"] or None,
    )
    estimate = make_estimator(
        params["leaf_estimate"], pomdp, rng, params["leaf_scale"], params["rollout_depth"]
    )
    return POMCPOW(pomdp, config, estimate)


def build_agent(pomdp: POMDP, params: Mapping[str, Any], budget: Budget, rng: np.random.Generator) -> Agent:
    """POMCPOW with the posterior updater ``belief`` of ``n_particles`` (both solvers' factory).

    ``paper-bootstrap`` (the default of ``pomcpow-basic``) is the bootstrap filter the paper used;
    ``paper-sir`` (the default of ``pomcpow-sir``) the paper's SIR filter, on a POMDP that is not a
    ReplayModel a bootstrap filter. With a CPU budget per decision, an SIR update may use at most
    half of it.
    """
    from ccsbench_core.beliefs import posterior_updater
    from ccsbench_pomcpow.agent import POMCPOWAgent

    updater = posterior_updater(
        params["belief"], pomdp, params["n_particles"], params["samples_per_iteration"],
        params["max_cpu_seconds"], budget.cpu_seconds,
    )  # fmt: skip
    return POMCPOWAgent(
        build_planner(pomdp, params, rng), updater, budget, rng, record_tree=params["record_tree"]
    )


SPECS = [
    SolverSpec(
        name="pomcpow-basic",
        version=__version__,
        description="POMCPOW (paper settings) with a 2000-particle bootstrap filter",
        factory=build_agent,
        parameters=BASIC_PARAMETERS,
    ),
    SolverSpec(
        name="pomcpow-sir",
        version=__version__,
        description="POMCPOW (paper settings) with the paper's SIR particle filter (N = 200)",
        factory=build_agent,
        parameters=SIR_PARAMETERS,
    ),
]


@hookimpl
def ccsbench_solvers() -> list[SolverSpec]:
    """The POMCPOW solvers of this distribution."""
    return list(SPECS)
