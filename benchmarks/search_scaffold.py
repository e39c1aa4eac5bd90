"""What the search benchmarks share (``bench_search.py``, ``bench_uct.py``): the reference CCS posterior
after drilling, and the interleaved comparison of a search's two cores.

:func:`compare_cores` times the ``generic`` (pure-Python oracle) and ``compiled`` cores of a search on
each case, interleaved, in 5 measured rounds (one warm-up) of the same seed for both cores, and checks
that both report the same root: the same seed must build the same tree in both. A rate is queries per CPU
second (``time.process_time``, so that other load on the machine counts less); the median of the measured
rounds is reported with the ratio compiled / generic per case.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Hashable, Mapping
from typing import Any

import numpy as np

from ccsbench_core.beliefs import SIRFilter
from ccsbench_core.ccs import Drill, SpillpointPOMDP

__all__ = ["CORES", "TRUTH", "compare_cores", "drilled_posterior"]

#: The reference realization (lobe, center, elevation, porosity) of the search benchmarks.
TRUTH = (0.15, 0.3, 0.25, 1.0)
#: The two search cores every compiled search offers.
CORES = ("generic", "compiled")


def drilled_posterior(pomdp: SpillpointPOMDP, rng: np.random.Generator) -> Any:
    """The 200-particle SIR posterior after Drill(0.5) on :data:`TRUTH` (the first decision after the
    drill of an episode), drawn from ``rng``."""
    truth = pomdp.state_from_realization(*TRUTH)
    step = pomdp.gen(truth, Drill(0.5), rng)
    sir = SIRFilter(pomdp, n_particles=200)
    return sir.update(sir.initial_belief(rng), Drill(0.5), step.observation, rng)


#: ``search(planner, case, rng)`` -> (what both cores must agree on, the search's stats).
Search = Callable[[Any, Any, np.random.Generator], tuple[Hashable, dict[str, Any]]]


def compare_cores(
    benchmark: Any,
    planners: Mapping[str, Any],
    cases: Mapping[str, Any],
    search: Search,
    queries: int,
    title: str,
) -> tuple[dict[str, float], dict[str, float], dict[str, dict[str, Any]]]:
    """Time ``planners`` (core -> planner) on ``cases`` as the module docstring says; prints ``title`` and
    the figures. Returns (median queries/s per ``core/case``, ratio per ``compiled_over_generic/case``,
    the last stats per case)."""
    rates: dict[str, list[float]] = {f"{core}/{case}": [] for core in planners for case in cases}
    stats: dict[str, dict[str, Any]] = {}
    seeds = iter(range(1000))

    def interleaved() -> None:
        seed = next(seeds)
        for case, subject in cases.items():
            roots = {}
            for core, planner in planners.items():
                start = time.process_time()
                roots[core], stats[case] = search(planner, subject, np.random.default_rng(seed))
                rates[f"{core}/{case}"].append(queries / (time.process_time() - start))
            assert roots["generic"] == roots["compiled"]  # the same tree, so the same root

    benchmark.pedantic(interleaved, rounds=5, iterations=1, warmup_rounds=1)
    median = {name: statistics.median(values[1:] or values) for name, values in rates.items()}
    ratios = {f"compiled_over_generic/{k}": median[f"compiled/{k}"] / median[f"generic/{k}"] for k in cases}
    print(f"\n{title}:")
    for name, value in median.items():
        print(f"  {name:20s} {value:9.0f}")
    for name, value in ratios.items():
        print(f"  {name:30s} {value:5.2f}x")
    return median, ratios, stats
