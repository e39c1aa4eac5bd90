"""What recording a decision's search tree for ``ccsbench inspect`` costs (pytest-benchmark; numbers, never
gates).

Run: ``.venv/bin/pytest benchmarks/bench_record_tree.py --benchmark-only --benchmark-timer
time.process_time -s`` (CPU time, so that other load on the machine counts less; ``-s`` shows the summary
lines).

One decision of each solver with a ``record_tree`` parameter, at its default settings, with
``record_tree=0`` (the default: nothing recorded), ``record_tree=200`` and ``record_tree=2000`` (the
most; the tree then is cut to the bytes the decision's info leaves within the leaderboard's 64 KB,
``planning.tree_bytes``), interleaved in one run:

* ``pomcpow-sir`` (5000 tree queries, compiled core) from the 200-particle SIR posterior after Drill(0.5)
  on the paper's POMDP (:func:`search_scaffold.drilled_posterior`);
* ``best-guess-mdp`` (5000 UCT simulations, compiled core) from one draw of that posterior, its guess;
* ``cpomcpow`` (1000 tree queries) from the same posterior on the ``cpomdp-icaps23`` variant.

Each round times the agent's ``decide()`` (the search and, when recording, the bounded tree) in CPU seconds
for every setting with the same seed, so all search the same tree: the benchmark checks that they choose
the same action with the same root statistics. Reported: the median decision per setting over the measured
rounds (5, after one warm-up), the difference, the median of the recording alone (the agent's
``tree_record`` of the search it just made with the byte budget of its info: the tree's ``structure()``
and ``bounded_tree``, timed again after the decision), and the nodes kept and the bytes of the whole info.
"""

from __future__ import annotations

import json
import statistics
import time
from typing import Any

import numpy as np
import pytest
from search_scaffold import drilled_posterior

from ccsbench_core.agent import MAX_INFO_BYTES, Budget
from ccsbench_core.ccs import CCSConfig, SpillpointPOMDP
from ccsbench_core.codec import to_jsonable
from ccsbench_core.planning import TREE_INFO, tree_bytes
from ccsbench_core.plugins import discover

SETTINGS = (0, 200, 2000)
#: The settings that record a tree.
RECORDING = SETTINGS[1:]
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
    results = {record: _capture_results(agents[record]) for record in RECORDING}
    seconds: dict[int, list[float]] = {record: [] for record in SETTINGS}
    recording: dict[int, list[float]] = {record: [] for record in RECORDING}
    kept: dict[int, tuple[int, int, bool]] = {}
    seeds = iter(range(1000))

    def interleaved() -> None:
        seed = next(seeds)
        decided, infos = {}, {}
        for record, agent in agents.items():
            agent.rng = np.random.default_rng(seed)
            start = time.process_time()
            action, infos[record] = agent.decide()
            seconds[record].append(time.process_time() - start)
            decided[record] = (action, infos[record]["search"]["root"])
        assert all(d == decided[0] for d in decided.values())  # the same search, so the same decision
        for record in RECORDING:  # the recording of the decision just timed, with its info's byte budget
            rest = {key: value for key, value in infos[record].items() if key != TREE_INFO}
            start = time.process_time()
            tree = agents[record].tree_record(results[record][-1], tree_bytes(rest))
            recording[record].append(time.process_time() - start)
            size = len(json.dumps(to_jsonable(rest | {TREE_INFO: tree})))
            assert 1 < tree["nodes"] <= record and size <= MAX_INFO_BYTES
            kept[record] = (tree["nodes"], size, "size_capped" in tree)

    benchmark.pedantic(interleaved, rounds=5, iterations=1, warmup_rounds=1)
    median = {record: statistics.median(values[1:] or values) for record, values in seconds.items()}
    alone = {record: statistics.median(values[1:] or values) for record, values in recording.items()}
    off = median[0]
    figures = {f"record_tree={record} seconds": median[record] for record in SETTINGS}
    figures |= {f"recording alone record_tree={record} seconds": alone[record] for record in RECORDING}
    benchmark.extra_info.update(figures)
    print(f"\n{name}, one decision at the defaults, median CPU seconds:")
    print(f"  record_tree=0    {off * 1e3:8.2f} ms")
    for record in RECORDING:
        on = median[record]
        nodes, size, capped = kept[record]
        print(
            f"  record_tree={record:<4} {on * 1e3:8.2f} ms ({(on - off) * 1e3:+.2f} ms, {on / off - 1:+.1%});"
            f" the recording alone {alone[record] * 1e3:.2f} ms; {nodes} nodes kept, the info {size} bytes"
            + (" (cut to the byte budget)" if capped else "")
        )


def _capture_results(agent: Any) -> list[Any]:
    """The results of the agent planner's searches, appended as they return."""
    results: list[Any] = []
    search = agent.planner.search

    def capturing(*args: Any, **kwargs: Any) -> Any:
        results.append(search(*args, **kwargs))
        return results[-1]

    agent.planner.search = capturing  # the instance attribute comes before the method
    return results
