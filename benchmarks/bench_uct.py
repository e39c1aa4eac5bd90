"""Speed of UCT, the search of best-guess-mdp, on the CCS POMDP (pytest-benchmark; numbers, never gates).

Run: ``.venv/bin/pytest benchmarks/bench_uct.py --benchmark-only --benchmark-timer time.process_time -s``
(CPU time, so that other load on the machine counts less; ``-s`` shows the summary lines).

The solver's default settings (5000 simulations, depth 20, c = 20, nodes keyed by the state alone, leaf
value 0.1·λ_trapped·(capacity − trapped)) from the guess of best-guess-mdp: one draw from the 200-particle
SIR posterior after Drill(0.5) on θ = (0.15, 0.3, 0.25, 1.0) (``drilled``, the first UCT decision of an
episode), and the same guess after six Inject(0.07) (``injected``, later in the episode), once per search
core (``generic``: the pure-Python oracle; ``compiled``: ``ccsbench_core._compiled.ccs_uct``).
``test_uct_search_core_ratio`` times both interleaved in one run (same seeds, so both build the same trees,
which it checks) and reports the ratios. A UCT simulation is the tree query of this search.
"""

from __future__ import annotations

import numpy as np
import pytest
from ccsbench_mcts import UCT, UCTConfig
from search_scaffold import CORES, compare_cores, drilled_posterior

from ccsbench_core.ccs import Inject, SpillpointPOMDP
from ccsbench_core.planning import capacity_estimator

ITERATIONS = 5000


@pytest.fixture(scope="module")
def ccs_guesses():
    """The paper's POMDP and the guesses: a posterior draw after Drill(0.5), then six Inject(0.07) later."""
    pomdp = SpillpointPOMDP()
    rng = np.random.default_rng(0)
    belief = drilled_posterior(pomdp, rng)
    guess = belief.sample(rng)
    injected = guess
    for _ in range(6):
        injected = pomdp.gen(injected, Inject(0.07), rng).next_state
    return pomdp, {"drilled": guess, "injected": injected}


def _planner(pomdp, core: str) -> UCT:
    config = UCTConfig(iterations=ITERATIONS, depth=20, c=20.0, share_across_depths=True, search_core=core)
    return UCT(pomdp, config, capacity_estimator(pomdp, 0.1))


@pytest.mark.parametrize("core", ["generic", "compiled"])
def test_uct_ccs_simulations_per_second(benchmark, ccs_guesses, core):
    pomdp, guesses = ccs_guesses
    planner = _planner(pomdp, core)
    seeds = iter(range(1000))

    def run():
        return planner.search(guesses["drilled"], np.random.default_rng(next(seeds))).stats

    stats = benchmark.pedantic(run, rounds=5, iterations=1, warmup_rounds=1)
    assert stats["search_core"] == core
    benchmark.extra_info.update({k: v for k, v in stats.items() if k != "root"})
    print(f"\nCCS UCT ({core}): {stats['iterations_per_second']:.0f} simulations/s (CPU)")


def test_uct_search_core_ratio(benchmark, ccs_guesses):
    """Generic and compiled interleaved, 5 rounds of the same seeds: median simulations/s (CPU) per guess,
    and the ratios."""
    pomdp, guesses = ccs_guesses
    planners = {core: _planner(pomdp, core) for core in CORES}

    def search(planner, guess, rng):
        result = planner.search(guess, rng)
        return repr((result.stats["root"], result.action)), result.stats

    title = f"CCS UCT, best-guess-mdp defaults, {ITERATIONS} simulations, median simulations/s (CPU)"
    median, ratios, stats = compare_cores(benchmark, planners, guesses, search, ITERATIONS, title)
    nodes = {case: s["state_nodes"] for case, s in stats.items()}
    benchmark.extra_info.update({"median_simulations_per_second": median, "state_nodes": nodes, **ratios})
    print(f"  state nodes per search: {nodes}")
