"""Agent start-up: the wall time from asking the agent server for an agent to the agent's ``ready``.

Starts one agent server (sandboxed unless ``--no-sandbox``), then builds ``--agents`` agents of the cheap
random solver of the reliability tests' hostile plugin (``tests/reliability/fakes``) one after the other
and prints the median and quartiles of the start-up time, the server's own start-up time and the CPU
measured for each factory. Run from the repository root: ``python benchmarks/bench_agent_start.py``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

FAKES = Path(__file__).resolve().parents[1] / "tests" / "reliability" / "fakes"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--agents", type=int, default=40)
    parser.add_argument("--no-sandbox", action="store_true")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(FAKES))
    from ccsbench_core.ccs import ACTION_TYPES
    from leaderboard.isolation import AgentServer, AgentSetup, RemoteAgent, ServerOptions

    started = time.perf_counter()
    server = AgentServer(ServerOptions(sandbox=not args.no_sandbox))
    server_seconds = time.perf_counter() - started
    setup = AgentSetup(
        "cheap-random", {"module": "ccsbench_hostile.plugin"}, {}, {}, "paper", 1, memory_mb=4096
    )
    times, setup_cpu = [], []
    try:
        for _ in range(args.agents):
            t0 = time.perf_counter()
            agent = RemoteAgent(server, setup, 60.0, ACTION_TYPES)
            times.append(time.perf_counter() - t0)
            setup_cpu.append(agent.setup_cpu_seconds)
            agent.close()
    finally:
        server.close()
    q1, median, q3 = statistics.quantiles(times, n=4)
    print(f"sandbox: {server.description}")
    print(f"server start-up: {server_seconds:.2f} s")
    print(
        f"agent start-up over {len(times)} agents: median {median * 1000:.1f} ms "
        f"(IQR {q1 * 1000:.1f}-{q3 * 1000:.1f})"
    )
    print(f"setup CPU measured: median {statistics.median(setup_cpu) * 1000:.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
