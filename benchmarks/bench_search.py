"""Speed of the tree searches (pytest-benchmark; numbers, never pass/fail gates).

Run: ``.venv/bin/pytest benchmarks/bench_search.py --benchmark-only --benchmark-timer time.process_time -s``
(CPU time, so that other load on the machine counts less; ``-s`` shows the summary lines).

* **CCS**: POMCPOW with the paper's settings (5000 tree queries, c = 20, k_obs 10, α_obs 0.3, k_act 10,
  α_act 0.5, capacity leaf estimate) from the 200-particle SIR posterior after Drill(0.5) on
  θ = (0.15, 0.3, 0.25, 1.0), once per search core (``generic``: the pure-Python oracle; ``compiled``:
  ``ccsbench_core._compiled.ccs``). ``test_ccs_search_core_ratio`` times both interleaved in one run
  (same seeds, so both build the same trees, which it checks) and reports the ratio; it also times the
  first decision of an episode (the undrilled prior, where 200 × 9 fill curves are packed).
  Target: >= 50,000 tree queries per second with the compiled core on one core.
* **Tiger** at depth 10 with 5000 simulations from the uniform belief, c = 50, γ = 0.95:
  our POMCPOW (action widening, zero leaf value) and a POMCP-equivalent configuration of it (all actions,
  observation widening unbounded, random-rollout leaf value of 10 steps), each once per search core
  (``generic``; ``compiled``: ``ccsbench_core._compiled.finite``, Tiger being a FiniteModel), and
  pomdp-py's POMCP (random rollouts, 100 particles, its own Tiger model). Target: the compiled core
  >= 5x pomdp-py's simulations per second. ``test_tiger_speed_ratio`` times the five interleaved in one
  run (the same seed for both cores of a configuration, so both build the same tree, which it checks)
  and reports the ratios. What differs from pomdp-py's POMCP, as far as the algorithms allow: our
  rollouts run 10 steps from the new node (pomdp-py's stop at depth 10 of the whole simulation, so ours
  simulate more steps), our belief nodes keep weighted particles at every depth and resample from them
  (POMCP adds unweighted particles at depth 1 only), UCB uses log N (pomdp-py log(N + 1)).

pomdp-py is a benchmark-only dependency; its cases are skipped when it is not installed.
"""

from __future__ import annotations

import math
import random
import statistics
import time

import numpy as np
import pytest
from ccsbench_pomcpow import POMCPOW, POMCPOWConfig
from ccsbench_pomcpow.estimators import rollout_estimator
from search_scaffold import CORES, compare_cores, drilled_posterior

from ccsbench_core.beliefs import SIRFilter
from ccsbench_core.ccs import SpillpointPOMDP
from ccsbench_core.models import Tiger
from ccsbench_core.models.tiger import STATES
from ccsbench_core.planning import capacity_estimator

TIGER_SIMS = 5000
TIGER_DEPTH = 10
TIGER_C = 50.0


@pytest.fixture(scope="module")
def ccs_belief():
    """The paper's POMDP and the 200-particle SIR posterior after drilling at 0.5."""
    pomdp = SpillpointPOMDP()
    return pomdp, drilled_posterior(pomdp, np.random.default_rng(0))


def _ccs_planner(pomdp, core: str) -> POMCPOW:
    config = POMCPOWConfig(
        tree_queries=5000, c=20.0, k_observation=10.0, alpha_observation=0.3, k_action=10.0, search_core=core
    )
    return POMCPOW(pomdp, config, capacity_estimator(pomdp))


@pytest.mark.parametrize("core", ["generic", "compiled"])
def test_pomcpow_ccs_tree_queries_per_second(benchmark, ccs_belief, core):
    pomdp, belief = ccs_belief
    planner = _ccs_planner(pomdp, core)
    seeds = iter(range(1000))

    def run():
        return planner.search(belief.particles, belief.weights, np.random.default_rng(next(seeds))).stats

    stats = benchmark.pedantic(run, rounds=5, iterations=1, warmup_rounds=1)
    assert stats["search_core"] == core
    benchmark.extra_info.update(_summary(stats, "tree_queries"))
    print(f"\nCCS POMCPOW ({core}): {stats['queries_per_second']:.0f} tree queries/s (CPU)")


def test_ccs_search_core_ratio(benchmark, ccs_belief):
    """Generic and compiled interleaved, 5 rounds of the same seeds: median tree queries/s (CPU) of the
    search after drilling, of the first decision (undrilled prior, packing included), and the ratios."""
    pomdp, belief = ccs_belief
    prior = SIRFilter(pomdp, n_particles=200).initial_belief(np.random.default_rng(3))
    cases = {"drilled": belief, "prior": prior}
    planners = {core: _ccs_planner(pomdp, core) for core in CORES}

    def search(planner, b, rng):
        stats = planner.search(b.particles, b.weights, rng).stats
        return repr(stats["root"]), stats

    title = "CCS POMCPOW, paper settings, 200 particles, 5000 queries, median tree queries/s (CPU)"
    median, ratios, _ = compare_cores(benchmark, planners, cases, search, 5000, title)
    benchmark.extra_info.update({"median_tree_queries_per_second": median, **ratios})


def _pomcpow_tiger(pomcp_like: bool, core: str):
    """A run(seed) -> (simulations per second, root statistics) of our POMCPOW on Tiger."""
    tiger = Tiger()
    extra = {"enable_action_pw": False, "k_observation": math.inf} if pomcp_like else {}
    config = POMCPOWConfig(
        tree_queries=TIGER_SIMS, c=TIGER_C, max_depth=TIGER_DEPTH, search_core=core, **extra
    )

    def run(seed: int) -> tuple[float, list]:
        rng = np.random.default_rng(seed)
        planner = POMCPOW(tiger, config, rollout_estimator(tiger, rng, TIGER_DEPTH) if pomcp_like else None)
        start = time.process_time()
        result = planner.search(list(STATES), None, rng)
        elapsed = time.process_time() - start
        assert result.stats["search_core"] == core
        return TIGER_SIMS / elapsed, result.stats["root"]

    return run


def _pomdp_py_tiger():
    pomdp_py = pytest.importorskip("pomdp_py")
    from pomdp_py.problems.tiger.tiger_problem import make_tiger

    random.seed(0)  # pomdp-py draws from the random module's global generator

    def run() -> float:
        tiger = make_tiger(init_state="tiger-left")
        belief = pomdp_py.Particles.from_histogram(tiger.agent.belief, num_particles=100)
        tiger.agent.set_belief(belief, prior=True)
        planner = pomdp_py.POMCP(
            max_depth=TIGER_DEPTH,
            discount_factor=0.95,
            num_sims=TIGER_SIMS,
            exploration_const=TIGER_C,
            rollout_policy=tiger.agent.policy_model,
        )
        start = time.process_time()
        planner.plan(tiger.agent)
        return planner.last_num_sims / (time.process_time() - start)

    return run


TIGER_CONFIGS = {"pomcpow": False, "pomcp_equivalent": True}


@pytest.mark.parametrize("core", ["generic", "compiled"])
@pytest.mark.parametrize("name", list(TIGER_CONFIGS))
def test_tiger_pomcpow(benchmark, name, core):
    run = _pomcpow_tiger(TIGER_CONFIGS[name], core)
    seeds = iter(range(1000))
    rate, _ = benchmark.pedantic(lambda: run(next(seeds)), rounds=5, iterations=1, warmup_rounds=1)
    benchmark.extra_info["simulations_per_second"] = rate


def test_tiger_pomdp_py_pomcp(benchmark):
    rates = benchmark.pedantic(_pomdp_py_tiger(), rounds=5, iterations=1, warmup_rounds=1)
    benchmark.extra_info["simulations_per_second"] = rates


def test_tiger_speed_ratio(benchmark):
    """All five interleaved, 5 rounds each (the same seed for both cores of a configuration, whose root
    statistics must then be equal); median simulations/s (CPU) and the ratios."""
    ours = {
        f"{name}/{core}": _pomcpow_tiger(pomcp_like, core)
        for name, pomcp_like in TIGER_CONFIGS.items()
        for core in ("generic", "compiled")
    }
    pomdp_py = _pomdp_py_tiger()
    rates: dict[str, list[float]] = {name: [] for name in [*ours, "pomdp_py_pomcp"]}
    seeds = iter(range(1000))

    def interleaved() -> None:
        seed = next(seeds)
        roots = {}
        for name, run in ours.items():
            rate, roots[name] = run(seed)
            rates[name].append(rate)
        rates["pomdp_py_pomcp"].append(pomdp_py())
        for name in TIGER_CONFIGS:  # the same tree, so the same root statistics
            assert roots[f"{name}/generic"] == roots[f"{name}/compiled"]

    benchmark.pedantic(interleaved, rounds=5, iterations=1, warmup_rounds=1)
    median = {name: statistics.median(values[1:] or values) for name, values in rates.items()}
    ratios = {}
    for name in TIGER_CONFIGS:
        ratios[f"{name}/compiled_over_pomdp_py"] = median[f"{name}/compiled"] / median["pomdp_py_pomcp"]
        ratios[f"{name}/generic_over_pomdp_py"] = median[f"{name}/generic"] / median["pomdp_py_pomcp"]
        ratios[f"{name}/compiled_over_generic"] = median[f"{name}/compiled"] / median[f"{name}/generic"]
    benchmark.extra_info.update({"median_simulations_per_second": median, **ratios})
    print(f"\nTiger depth {TIGER_DEPTH}, {TIGER_SIMS} simulations, median simulations/s (CPU):")
    for name, value in median.items():
        print(f"  {name:28s} {value:9.0f}")
    for name, value in ratios.items():
        print(f"  {name:40s} {value:6.2f}x")


def _summary(stats: dict, count_key: str) -> dict:
    """The scalar tree statistics of a search, for extra_info."""
    return {k: v for k, v in stats.items() if k != "root"} | {"count": stats[count_key]}
