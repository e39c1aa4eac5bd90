"""Load: a ``dev-v1`` run of 8 cheap solvers with 2 workers (slow: off by default, run with ``-m slow``).

Every episode is stored exactly once, nothing faults, and the main process's memory stays flat over the
run. The figures (throughput, memory peak) come from ``benchmarks/bench_load.py`` and are recorded in
``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_load.py"
#: Growth of the main process's resident memory allowed between 25 % and 100 % of the episodes.
FLAT_MB = 30.0


@pytest.mark.slow
def test_dev_v1_load_run():
    spec = importlib.util.spec_from_file_location("bench_load", BENCH)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    figures = bench.run(workers=2, scenarios="dev-v1", interval=0.25)
    expected = len(bench.SOLVERS) * 100
    assert figures["episodes"] == figures["distinct_episodes"] == expected
    assert figures["faults"] == 0
    at = figures["rss_mb_at"]
    assert at["100%"] - at["25%"] < FLAT_MB, at
