"""Imported by the agent server before it enters the sandbox: load ccsbench's core and run every numba
kernel once, so each forked agent process starts with all of it ready. No solver plugin is imported here:
plugin code runs only inside the sandbox (``leaderboard.agentserver``)."""

import numpy as np

import ccsbench_core.beliefs  # noqa: F401
from ccsbench_core.ccs import (
    CCSConfig,
    CCSObservation,
    Drill,
    Inject,
    Observe,
    SpillpointPOMDP,
    compiled,
    compiled_uct,
)
from ccsbench_core.finite import compiled as finite_compiled


def _warm() -> None:
    pomdp = SpillpointPOMDP(CCSConfig.paper())
    rng = np.random.default_rng(0)
    params = np.array([[0.1, 0.2, 0.2, 1.0]])
    state = pomdp.gen(pomdp.state_from_realization(*params[0]), Drill(0.5), rng).next_state
    state = pomdp.gen(state, Inject(0.07), rng).next_state
    pomdp.gen(state, Observe(pomdp.config.observation_configurations[0]), rng)
    history = [(Drill(0.5), CCSObservation(False, False, float(state.curve.h[25])))]
    pomdp.history_loglik(params, history)
    pomdp.max_capacity(state)
    compiled.warm_up()  # the compiled tree search of CCS planners (ccsbench-pomcpow's search core)
    compiled_uct.warm_up()  # the compiled UCT on a CCS state (ccsbench-mcts's search core)
    finite_compiled.warm_up()  # the compiled tree search of finite POMDPs such as Tiger (ccsbench-pomcpow)


_warm()
