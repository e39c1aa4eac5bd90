"""ccsbench entry point: the ``cpomcpow``, ``cpft-dpw``, ``cpomcp-dpw`` and ``cobets`` solvers.

Defaults are the CCS experiment of Jamgochian et al. (ICAPS 2023), sisl/CPOMDPExperiments
``experiments/run_spillpoint.jl``: 1000 tree queries, MaxCUCB(c = 30, ν = 0), final MaxCUCB(0, 0.1),
k_obs 10, α_obs 0.3, k_act 10, α_act 0.5 with action widening and repeated actions allowed, no merging of
repeated observations, max depth 10, dual step 1e4, λ_0 = 1000, leaf value 0.1·λ_trapped·remaining
capacity, the budget update after each step; belief by the paper's SIR filter with N = 200 and at most
20 s per update. The COBeTS paper's CPOMCPOW baseline is
``cpomcpow[tree_queries=10000,k_observation=5,alpha_observation=0.25,enable_action_pw=false,max_depth=25,leaf_estimate=zero,budget_update=false,max_cpu_seconds=60,init_lambda=0]``.

``cpomcp-dpw`` defaults are the same script's POMCP block: 100 tree queries, depth 10, c 30, ν 0, k_obs 10,
α_obs 0.3, action widening k_a 10, α_a 0.5 (CPOMCPDPWSolver's defaults), repeats not merged, the same dual
ascent, leaf value, budget update and belief.

``cpft-dpw`` defaults are the same script's: 100 iterations, depth 10, c 30, ν 0, k_s 10, α_s 0.3, action
widening k_a 10, α_a 0.5, a 10-particle bootstrap filter inside the search, dual step 1e4, λ_0 = 1000,
the same leaf value (averaged over a node's particles), the budget update, the SIR belief.

``cobets`` defaults are the COBeTS experiment's (sisl/COBTSExperiments ``experiments/run_spillpoint.jl``
l. 23-37, 56-94, 161-179): 100 iterations, depth 25, c 30, ν 0, k_s 5, α_s 0.25, no action widening,
the 11 options of the script after drilling, dual step 1e4 from λ = 0 without a clip, the safe final
rule, the QMDP leaf on beliefs, a 100-particle SIR filter inside the search (50 samples per iteration,
at most 1 s per update), the budget update after every step with 100 draws, and the agent's SIR
filter with N = 200, 100 samples per iteration and at most 60 s per update.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ccsbench_constrained import __version__
from ccsbench_core.agent import Agent, Budget, Parameter, SolverSpec
from ccsbench_core.beliefs import belief_parameter
from ccsbench_core.planning import LEAF_KINDS, RECORD_TREE_PARAMETER
from ccsbench_core.plugins import hookimpl
from ccsbench_core.pomdp import POMDP

__all__ = [
    "BELIEF_PARAMETERS",
    "COBETS_PARAMETERS",
    "CPFT_PARAMETERS",
    "CPOMCP_PARAMETERS",
    "DUAL_PARAMETERS",
    "PARAMETERS",
    "SPECS",
    "build",
    "build_cobets",
    "build_cobets_planner",
    "build_cpft",
    "build_cpft_planner",
    "build_cpomcp",
    "build_cpomcp_planner",
    "build_planner",
    "ccsbench_solvers",
]

BELIEF_PARAMETERS: dict[str, Parameter] = {
    "n_particles": Parameter(int, 200, "SIR filter particles N", low=1),
    "samples_per_iteration": Parameter(int, 100, "SIR samples per iteration", low=1),
    "max_cpu_seconds": Parameter(float, 20.0, "SIR CPU cap per update", low=1e-3),
    "belief": belief_parameter("paper-sir", ("paper-sir", "smc")),
}

DUAL_PARAMETERS: dict[str, Parameter] = {
    "dual_step": Parameter(float, 1e4, "constant dual ascent step alpha on lambda", low=0.0),
    "init_lambda": Parameter(float, 1000.0, "initial Lagrange multiplier of every cost", low=0.0),
    "lambda_max": Parameter(float, 0.0, "clip of lambda; 0 = (r_max - r_min)/(1 - gamma)/budget", low=0.0),
    "budget_update": Parameter(bool, True, "update the remaining budget after each step"),
    "leaf_estimate": Parameter(
        str, "auto", "leaf value: auto (capacity on CCS, else zero)", choices=LEAF_KINDS
    ),
    "leaf_scale": Parameter(float, 0.1, "factor of the capacity leaf estimate", low=0.0),
    "record_tree": RECORD_TREE_PARAMETER,
}

CPFT_PARAMETERS: dict[str, Parameter] = {
    "tree_queries": Parameter(int, 100, "search iterations per decision", low=1),
    "depth": Parameter(int, 10, "search depth", low=1),
    "c": Parameter(float, 30.0, "UCB exploration constant c", low=0.0),
    "nu": Parameter(float, 0.0, "also draw among actions within nu of the best", low=0.0),
    "k_action": Parameter(float, 10.0, "action widening: add while |C(b)| <= k * N^alpha", low=0.0),
    "alpha_action": Parameter(float, 0.5, "action widening exponent alpha", low=0.0, high=1.0),
    "enable_action_pw": Parameter(bool, True, "widen actions (false: add all legal actions)"),
    "k_state": Parameter(float, 10.0, "belief widening factor k", low=0.0),
    "alpha_state": Parameter(float, 0.3, "belief widening exponent alpha", low=0.0, high=1.0),
    "search_particles": Parameter(int, 10, "particles of the bootstrap filter inside the search", low=1),
    **DUAL_PARAMETERS,
    **BELIEF_PARAMETERS,
}

CPOMCP_PARAMETERS: dict[str, Parameter] = {
    "tree_queries": Parameter(int, 100, "tree queries per decision", low=1),
    "max_depth": Parameter(int, 10, "search depth", low=1),
    "c": Parameter(float, 30.0, "UCB exploration constant c", low=0.0),
    "nu": Parameter(float, 0.0, "also draw among actions within nu of the best", low=0.0),
    "k_action": Parameter(float, 10.0, "action widening: add while |C(h)| <= k * N^alpha", low=0.0),
    "alpha_action": Parameter(float, 0.5, "action widening exponent alpha", low=0.0, high=1.0),
    "enable_action_pw": Parameter(bool, True, "widen actions (false: add all legal actions)"),
    "k_observation": Parameter(float, 10.0, "observation widening factor k", low=0.0),
    "alpha_observation": Parameter(float, 0.3, "observation widening exponent alpha", low=0.0, high=1.0),
    **DUAL_PARAMETERS,
    **BELIEF_PARAMETERS,
}

COBETS_PARAMETERS: dict[str, Parameter] = {
    "tree_queries": Parameter(int, 100, "search iterations per decision of an option", low=1),
    "depth": Parameter(int, 25, "search depth in primitive steps", low=1),
    "c": Parameter(float, 30.0, "UCB exploration constant c", low=0.0),
    "nu": Parameter(float, 0.0, "also draw among options within nu of the best", low=0.0),
    "k_action": Parameter(float, 10.0, "option widening: add while |C(b)| <= k * N^alpha", low=0.0),
    "alpha_action": Parameter(float, 0.5, "option widening exponent alpha", low=0.0, high=1.0),
    "enable_action_pw": Parameter(bool, False, "widen options (false: every option at the first visit)"),
    "k_state": Parameter(float, 5.0, "belief widening factor k", low=0.0),
    "alpha_state": Parameter(float, 0.25, "belief widening exponent alpha", low=0.0, high=1.0),
    "final": Parameter(str, "safe", "decision: safe (best q, qc <= budget) or ucb", choices=("safe", "ucb")),
    "leaf": Parameter(str, "qmdp", "leaf value: qmdp (0.9 of least room) or zero", choices=("qmdp", "zero")),
    "search_filter": Parameter(str, "sir", "belief filter inside the search", choices=("sir", "bootstrap")),
    "search_particles": Parameter(int, 100, "particles of the search filter", low=1),
    "search_samples": Parameter(int, 50, "SIR samples per iteration inside the search", low=1),
    "search_cpu_seconds": Parameter(float, 1.0, "SIR CPU cap per update inside the search", low=1e-3),
    "dual_step": Parameter(float, 1e4, "constant dual ascent step alpha on lambda", low=0.0),
    "init_lambda": Parameter(float, 0.0, "initial Lagrange multiplier of every cost", low=0.0),
    "lambda_max": Parameter(float, 0.0, "clip of lambda; 0 = no clip", low=0.0),
    "budget_update": Parameter(bool, True, "update the remaining budget after each step"),
    "cost_draws": Parameter(int, 100, "belief draws behind the expected cost of a step", low=1),
    "record_tree": RECORD_TREE_PARAMETER,
    **BELIEF_PARAMETERS,
    "max_cpu_seconds": Parameter(float, 60.0, "SIR CPU cap per update", low=1e-3),
}

PARAMETERS: dict[str, Parameter] = {
    "tree_queries": Parameter(int, 1000, "tree queries per decision", low=1),
    "c": Parameter(float, 30.0, "MaxCUCB exploration constant c", low=0.0),
    "nu": Parameter(float, 0.0, "MaxCUCB: also draw among actions within nu of the best", low=0.0),
    "final_nu": Parameter(float, 0.1, "final choice: draw among root actions within nu of the best", low=0.0),
    "k_action": Parameter(float, 10.0, "action widening: add while |C(h)| <= k * N^alpha", low=0.0),
    "alpha_action": Parameter(float, 0.5, "action widening exponent alpha", low=0.0, high=1.0),
    "enable_action_pw": Parameter(bool, True, "widen actions (false: add all legal actions)"),
    "k_observation": Parameter(float, 10.0, "observation widening factor k", low=0.0),
    "alpha_observation": Parameter(float, 0.3, "observation widening exponent alpha", low=0.0, high=1.0),
    "check_repeat_obs": Parameter(bool, False, "merge repeated observations into one node"),
    "eps": Parameter(float, 0.01, "depth cap ceil(log eps / log gamma)", low=1e-12, high=0.999999),
    "max_depth": Parameter(int, 10, "maximum tree depth (at most the eps cap); 0 = the eps cap", low=0),
    **DUAL_PARAMETERS,
    **BELIEF_PARAMETERS,
}


def _dual_ascent_fields(params: Mapping[str, Any]) -> dict[str, Any]:
    """The configuration fields every dual-ascent planner has (``DualAscentConfig``), from resolved
    solver parameters."""
    return {
        "nu": params["nu"],
        "k_action": params["k_action"],
        "alpha_action": params["alpha_action"],
        "enable_action_pw": params["enable_action_pw"],
        "dual_step": params["dual_step"],
        "init_lambda": params["init_lambda"],
        "lambda_max": params["lambda_max"] or None,
    }


def build_planner(pomdp: POMDP, params: Mapping[str, Any]) -> Any:
    """A CPOMCPOW planner configured from resolved solver parameters."""
    from ccsbench_constrained.cpomcpow import CPOMCPOW, CPOMCPOWConfig
    from ccsbench_core.planning import leaf_estimator

    config = CPOMCPOWConfig(
        **_dual_ascent_fields(params),
        tree_queries=params["tree_queries"],
        c=params["c"],
        final_nu=params["final_nu"],
        k_observation=params["k_observation"],
        alpha_observation=params["alpha_observation"],
        check_repeat_obs=params["check_repeat_obs"],
        eps=params["eps"],
        max_depth=params["max_depth"] or None,
    )
    return CPOMCPOW(pomdp, config, leaf_estimator(params["leaf_estimate"], pomdp, params["leaf_scale"]))


def build_cpft_planner(pomdp: POMDP, params: Mapping[str, Any]) -> Any:
    """A CPFT-DPW planner configured from resolved solver parameters."""
    from ccsbench_constrained.cpft import CPFTDPW, CPFTConfig
    from ccsbench_core.planning import leaf_estimator

    config = CPFTConfig(
        **_dual_ascent_fields(params),
        n_iterations=params["tree_queries"],
        depth=params["depth"],
        exploration_constant=params["c"],
        k_state=params["k_state"],
        alpha_state=params["alpha_state"],
        search_particles=params["search_particles"],
    )
    return CPFTDPW(pomdp, config, leaf_estimator(params["leaf_estimate"], pomdp, params["leaf_scale"]))


def build_cpomcp_planner(pomdp: POMDP, params: Mapping[str, Any]) -> Any:
    """A CPOMCP-DPW planner configured from resolved solver parameters."""
    from ccsbench_constrained.cpomcp import CPOMCPDPW, CPOMCPDPWConfig
    from ccsbench_core.planning import leaf_estimator

    config = CPOMCPDPWConfig(
        **_dual_ascent_fields(params),
        tree_queries=params["tree_queries"],
        max_depth=params["max_depth"],
        c=params["c"],
        k_observation=params["k_observation"],
        alpha_observation=params["alpha_observation"],
    )
    return CPOMCPDPW(pomdp, config, leaf_estimator(params["leaf_estimate"], pomdp, params["leaf_scale"]))


def build_cobets_planner(pomdp: POMDP, params: Mapping[str, Any]) -> Any:
    """A COBeTS planner configured from resolved solver parameters, with its search filter."""
    from ccsbench_constrained.cobets import COBeTS, COBeTSConfig
    from ccsbench_core.beliefs import BootstrapFilter, sir_or_bootstrap

    config = COBeTSConfig(
        **_dual_ascent_fields(params),
        n_iterations=params["tree_queries"],
        depth=params["depth"],
        exploration_constant=params["c"],
        k_state=params["k_state"],
        alpha_state=params["alpha_state"],
        final=params["final"],
        leaf=params["leaf"],
    )
    n = params["search_particles"]
    search_filter = (
        BootstrapFilter(pomdp, n, refill_target_ess=max(1.0, n / 10), recover_near_degenerate=True)
        if params["search_filter"] == "bootstrap"
        else sir_or_bootstrap(pomdp, n, params["search_samples"], params["search_cpu_seconds"])
    )
    return COBeTS(pomdp, config, search_filter)


def build_cobets(pomdp: POMDP, params: Mapping[str, Any], budget: Budget, rng: np.random.Generator) -> Agent:
    """COBeTS with the SIR filter."""
    from ccsbench_constrained.agent import COBeTSAgent
    from ccsbench_core.beliefs import posterior_updater

    updater = posterior_updater(
        params["belief"], pomdp, params["n_particles"], params["samples_per_iteration"],
        params["max_cpu_seconds"], budget.cpu_seconds,
    )  # fmt: skip
    planner = build_cobets_planner(pomdp, params)
    return COBeTSAgent(
        planner, updater, budget, rng, params["budget_update"], params["cost_draws"], params["record_tree"]
    )


def _agent(
    planner: Any, pomdp: POMDP, params: Mapping[str, Any], budget: Budget, rng: np.random.Generator
) -> Agent:
    """The planner with the SIR filter (a bootstrap filter on a POMDP that is not a ReplayModel)."""
    from ccsbench_constrained.agent import ConstrainedSearchAgent
    from ccsbench_core.beliefs import posterior_updater

    updater = posterior_updater(
        params["belief"], pomdp, params["n_particles"], params["samples_per_iteration"],
        params["max_cpu_seconds"], budget.cpu_seconds,
    )  # fmt: skip
    return ConstrainedSearchAgent(
        planner, updater, budget, rng, params["budget_update"], params["record_tree"]
    )


def build(pomdp: POMDP, params: Mapping[str, Any], budget: Budget, rng: np.random.Generator) -> Agent:
    """CPOMCPOW with the SIR filter."""
    return _agent(build_planner(pomdp, params), pomdp, params, budget, rng)


def build_cpft(pomdp: POMDP, params: Mapping[str, Any], budget: Budget, rng: np.random.Generator) -> Agent:
    """CPFT-DPW with the SIR filter."""
    return _agent(build_cpft_planner(pomdp, params), pomdp, params, budget, rng)


def build_cpomcp(pomdp: POMDP, params: Mapping[str, Any], budget: Budget, rng: np.random.Generator) -> Agent:
    """CPOMCP-DPW with the SIR filter."""
    return _agent(build_cpomcp_planner(pomdp, params), pomdp, params, budget, rng)


SPECS = [
    SolverSpec(
        name="cpomcpow",
        version=__version__,
        description="CPOMCPOW (ICAPS 2023 settings): POMCPOW with dual ascent on the cost multiplier",
        factory=build,
        parameters=PARAMETERS,
        problems="constrained",
    ),
    SolverSpec(
        name="cpft-dpw",
        version=__version__,
        description="CPFT-DPW (ICAPS 2023 settings): particle-filter-tree DPW with dual ascent",
        factory=build_cpft,
        parameters=CPFT_PARAMETERS,
        problems="constrained",
    ),
    SolverSpec(
        name="cpomcp-dpw",
        version=__version__,
        description="CPOMCP-DPW (ICAPS 2023 settings): POMCP, double progressive widening, dual ascent",
        factory=build_cpomcp,
        parameters=CPOMCP_PARAMETERS,
        problems="constrained",
    ),
    SolverSpec(
        name="cobets",
        version=__version__,
        description="COBeTS (ICRA 2024 settings): constrained options belief tree search, dual ascent",
        factory=build_cobets,
        parameters=COBETS_PARAMETERS,
        problems="constrained",
    ),
]


@hookimpl
def ccsbench_solvers() -> list[SolverSpec]:
    """The constrained solvers of this distribution."""
    return list(SPECS)
