"""What recording a decision's search tree for ``ccsbench inspect`` costs (pytest-benchmark; numbers, never
gates).

Run: ``.venv/bin/pytest benchmarks/bench_record_tree.py --benchmark-only --benchmark-timer
time.process_time -s`` (CPU time, so that other load on the machine counts less; ``-s`` shows the summary
lines).

One decision of each solver with a ``record_tree`` parameter, at its default settings, with
``record_tree=0`` (the default: nothing recorded) and ``record_tree=200``, interleaved in one run:

* ``pomcpow-sir`` (5000 tree queries, compiled core) from the 200-particle SIR posterior after Drill(0.5)
  on the paper's POMDP (:func:`search_scaffold.drilled_posterior`);
* ``best-guess-mdp`` (5000 UCT simulations, compiled core) from one draw of that posterior, its guess;
* ``cpomcpow`` (1000 tree queries) from the same posterior on the ``cpomdp-icaps23`` variant.

Each round times the agent's ``decide()`` (the search and, when recording, the bounded tree) in CPU seconds
for both settings with the same seed, so both search the same tree: the benchmark checks that they choose
the same action with the same root statistics. Reported: the median decision per setting over the measured
rounds (5, after one warm-up), the difference, and the median of the recording alone (the agent's
``tree_record`` of the search it just made: the tree's ``structure()`` and ``bounded_tree``, timed again
after the decision).
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np
import pytest
from search_scaffold import drilled_posterior

from ccsbench_core.agent import Budget
from ccsbench_core.ccs import CCSConfig, SpillpointPOMDP
from ccsbench_core.plugins import discover

SETTINGS = (0, 200)
#: solver -> the CCS preset it plays
SOLVERS = {"pomcpow-sir": "paper", "best-guess-mdp": "paper", "cpomcpow": "cpomdp-icaps23"}


def _agents(name: str) -> dict[int, Any]:
    """The solver's agent per ``record_tree`` setting, each at the first decision after the drill."""
    pomdp = SpillpointPOMDP(CCSConfig.preset(SOLVERS[name]))
    rng = np.random.default_rng(0)
    belief = drilled_posterior(pomdp, rng)
    guess = belief.sample(rng)
    agents = {}
    for record in SETTINGS:
        agent = (
            discover().spec(name).build(pomdp, {"record_tree": record}, Budget(), np.random.default_rng(1))
        )
        agent.belief, agent.decisions = belief, 2  # decisions: the drill is behind it
        if name == "best-guess-mdp":
            agent.guess = guess
        agents[record] = agent
    return agents


@pytest.mark.parametrize("name", list(SOLVERS))
def test_record_tree_cost_per_decision(benchmark, name):
    agents = _agents(name)
    recording_agent = agents[SETTINGS[-1]]
    results = _capture_results(recording_agent)
    seconds: dict[int, list[float]] = {record: [] for record in SETTINGS}
    recording: list[float] = []
    seeds = iter(range(1000))

    def interleaved() -> None:
        seed = next(seeds)
        decided = {}
        for record, agent in agents.items():
            agent.rng = np.random.default_rng(seed)
            start = time.process_time()
            action, info = agent.decide()
            seconds[record].append(time.process_time() - start)
            decided[record] = (action, info["search"]["root"])
        assert decided[0] == decided[SETTINGS[-1]]  # the same search, so the same decision
        start = time.process_time()
        tree = recording_agent.tree_record(results[-1])  # the recording of the decision just timed
        recording.append(time.process_time() - start)
        assert 1 < tree["nodes"] <= SETTINGS[-1]

    benchmark.pedantic(interleaved, rounds=5, iterations=1, warmup_rounds=1)
    median = {record: statistics.median(values[1:] or values) for record, values in seconds.items()}
    alone = statistics.median(recording[1:] or recording)
    off, on = median[0], median[SETTINGS[-1]]
    figures = {"record_tree=0 seconds": off, "record_tree=200 seconds": on, "recording alone seconds": alone}
    benchmark.extra_info.update(figures)
    print(f"\n{name}, one decision at the defaults, median CPU seconds:")
    print(f"  record_tree=0   {off * 1e3:8.2f} ms")
    print(f"  record_tree=200 {on * 1e3:8.2f} ms  ({(on - off) * 1e3:+.2f} ms, {on / off - 1:+.1%})")
    print(f"  the recording alone (tree_record of the same search) {alone * 1e3:.2f} ms")


def _capture_results(agent: Any) -> list[Any]:
    """The results of the agent planner's searches, appended as they return."""
    results: list[Any] = []
    search = agent.planner.search

    def capturing(*args: Any, **kwargs: Any) -> Any:
        results.append(search(*args, **kwargs))
        return results[-1]

    agent.planner.search = capturing  # the instance attribute comes before the method
    return results
