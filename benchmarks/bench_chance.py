"""Speed of the chance-constrained planner (pytest-benchmark; numbers, never pass/fail gates).

Run: ``.venv/bin/pytest benchmarks/bench_chance.py --benchmark-only --benchmark-timer time.process_time``
(process CPU time: the machine is shared, so wall time would measure the neighbours too).

Scenario: the CCS paper configuration and the planner's defaults (SIR belief N = 200, horizon T = 20, K = 6
VOI outcomes per configuration, CVaR form, ε = 0.05), true θ = (0.15, 0.3, 0.25, 1.0), history
Drill(0.5), Inject(0.07) x3, Observe(7 sensors), Inject(0.07) x2: CO2 is in place, so the VOI re-solves the
program for every outcome. The belief is built once (its updates are not timed). Timed:

* ``decision``: one full post-drill decision without the belief update (remaining capacities, the program,
  with ``observation_rule=voi`` the VOI of both configurations, the step check and the rate mapping).
  Target <= 0.5 s on one core.
* ``drill``: the drill decision (batched capacities of 200 particles at 9 locations, 9 solves).
* ``solve[compressed|full]``: one re-solve of the compiled LP (DPP: parameter refill + HiGHS).
* ``voi``: the VOI alone (2 configurations x K outcomes, one re-solve each).
"""

from __future__ import annotations

import numpy as np
import pytest
from ccsbench_chance.plugin import CHANCE_CONSTRAINED
from ccsbench_chance.program import InjectionProgram
from ccsbench_chance.voi import value_of_information

from ccsbench_core.agent import Budget
from ccsbench_core.ccs import Drill, Inject, Observe, SpillpointPOMDP

TRUTH = (0.15, 0.3, 0.25, 1.0)


def _agent(seed: int = 0, **overrides):
    pomdp = SpillpointPOMDP()
    return CHANCE_CONSTRAINED.build(pomdp, overrides, Budget(), np.random.default_rng(seed))


@pytest.fixture(scope="module", params=[("reward", "at-stop"), ("reward", "voi"), ("eps", "voi")], ids=str)
def mid_episode(request):
    """An agent (the reward's risk limit with observations at stops only; with the one-step VOI rule, the
    default; or ε = 0.05 with it) after Drill(0.5), Inject x3, Observe(7), Inject x2 on the truth (belief
    updated after each step, untimed)."""
    risk_source, rule = request.param
    agent = _agent(risk_source=risk_source, observation_rule=rule)
    env = SpillpointPOMDP()
    seven = next(c for c in env.config.observation_configurations if len(c) == 7)
    hi = Inject(0.07)
    state = env.state_from_realization(*TRUTH)
    rng = np.random.default_rng(1)
    for action in [Drill(0.5), hi, hi, hi, Observe(seven), hi, hi]:
        agent.decisions += 1
        step = env.gen(state, action, rng)
        agent.observe(action, step.observation)
        agent.update_belief()  # what act() would start with
        state = step.next_state
    assert state.exited == 0.0
    return agent


def test_decision(benchmark, mid_episode):
    agent = mid_episode
    action = benchmark.pedantic(agent._inject_or_observe, args=(None,), rounds=8, iterations=1)
    info = agent.info
    benchmark.extra_info["action"] = repr(action)
    benchmark.extra_info["voi_solves"] = info.get("voi", {}).get("solves")
    benchmark.extra_info["voi"] = info.get("voi", {}).get("voi")
    benchmark.extra_info["belief_unique"] = agent.belief.n_unique


def test_drill(benchmark):
    agent = _agent(2)
    action = benchmark.pedantic(agent._drill, args=(None,), rounds=5, iterations=1)
    benchmark.extra_info["action"] = repr(action)


@pytest.mark.parametrize("segments", ["compressed", "full"])
def test_solve(benchmark, mid_episode, segments):
    agent = mid_episode
    base = agent.program
    n = base.n
    program = InjectionProgram(
        n, base.horizon, base.eps, base.lambda_trapped, base.lambda_exited, base.discount,
        segments=base.segments if segments == "compressed" else n + 1,
    )  # fmt: skip
    program.warm_up()
    r = agent.remaining_capacities()
    w = np.asarray(agent.belief.weights)
    bounds = agent._step_bounds(agent.decisions)
    result = benchmark.pedantic(program.solve, args=(r, w, bounds), rounds=20, iterations=1, warmup_rounds=2)
    benchmark.extra_info["u0"] = result.first
    benchmark.extra_info["exact_segments"] = result.exact_segments


def test_voi(benchmark, mid_episode):
    agent = mid_episode
    r = agent.remaining_capacities()
    w = np.asarray(agent.belief.weights)
    t = agent.decisions
    now = agent.program.solve(r, w, agent._step_bounds(t))
    rng = np.random.default_rng(5)

    def voi():
        return value_of_information(
            agent.pomdp, agent.program, agent.belief.particles, r, w, agent.configurations,
            agent.voi_samples, now.value, agent._step_bounds(t + 1), rng,
        )  # fmt: skip

    result = benchmark.pedantic(voi, rounds=8, iterations=1)
    benchmark.extra_info["solves"] = result.solves
    benchmark.extra_info["voi"] = {str(k): v for k, v in result.voi.items()}
