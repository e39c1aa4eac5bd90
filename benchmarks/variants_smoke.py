"""A few episodes of one solver on a constrained variant, with the statistics the published papers report.

Run: ``.venv/bin/python benchmarks/variants_smoke.py cpomdp-icaps23 'cpomcpow' --episodes 10``

Plays the first ``--episodes`` realizations of ``<variant>-dev-v1`` in process (no sandbox, so it is a
measurement, not a leaderboard entry), each with the public seeds of that episode
(``ScenarioSet.public_seeds``, as ``ccsbench render`` plays it), and prints per episode the discounted
return R = Σ γ^t r_t (what the constrained-POMDP papers report), the undiscounted return, the discounted
cost and whether it exceeds the budget; then the mean of R with the standard error both ways (population
std / √n, as the authors' printing code, and sample std / √n) and the count over budget. The leaderboard
(`ccsbench leaderboard --scenarios <variant>-dev-v1`) is the place for ranked numbers.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from ccsbench_core.agent import Budget
from ccsbench_core.episode import true_state
from ccsbench_core.plugins import discover, parse_solver
from ccsbench_core.scenarios import registered
from ccsbench_core.simulate import simulate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "variant", help="a constrained preset: cpomdp-icaps23, cobets-icra24, ccpomdp-ijcai24"
    )
    parser.add_argument("solver", help="a solver string, e.g. 'cpomcpow[tree_queries=1000]'")
    parser.add_argument("--episodes", type=int, default=10, help="realizations to play (from the first)")
    args = parser.parse_args()
    scenario_set = registered()[f"{args.variant}-dev-v1"]
    name, overrides = parse_solver(args.solver)
    spec = next(entry.spec for entry in discover().entries if entry.spec.name == name)
    from ccsbench_core.ccs import SpillpointPOMDP

    pomdp = SpillpointPOMDP(scenario_set.config)
    returns, exceeded = [], 0
    for index, realization in enumerate(scenario_set.realizations[: args.episodes]):
        seeds = scenario_set.public_seeds(index, 0)
        start = time.process_time()
        agent = spec.build(pomdp, overrides, Budget(), seeds.agent_rng())
        episode = simulate(
            pomdp, agent, true_state(pomdp, realization), seeds.environment_rng(), pomdp.config.max_steps
        )
        m = episode.metrics
        returns.append(m["discounted_return"])
        exceeded += int(m["constraint_exceeded"])
        print(
            f"{index:3d} R={m['discounted_return']:.4f} return={m['return']:.4f} "
            f"cost={m['discounted_cost']:.3e} exceeded={int(m['constraint_exceeded'])} steps={episode.steps} "
            f"cpu={time.process_time() - start:.1f}s",
            flush=True,
        )
    r = np.asarray(returns)
    n = len(r)
    sample_se = r.std(ddof=1) / math.sqrt(n) if n > 1 else math.nan
    print(
        f"{args.variant} {args.solver}: n={n} R={r.mean():.2f} ± {r.std() / math.sqrt(n):.2f} (population "
        f"std/sqrt(n)) ± {sample_se:.2f} (sample std/sqrt(n)); over budget in {exceeded}/{n}"
    )


if __name__ == "__main__":
    main()
