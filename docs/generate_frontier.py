"""Draw the safety frontier of a results store into docs/img/ (the figure of the HTML report).

    python docs/generate_frontier.py --db STORE --scenarios dev-v1 [--solvers A,B,...] --out docs/img/F.png

The ranking is the leaderboard's (``ccsbench leaderboard --no-run`` on the same store and solvers gives the
same table), so the figure is reproducible from the store and the published secret.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ccsbench_core.ccs import SpillpointPOMDP
from ccsbench_core.ccs.policies import omniscient_returns
from ccsbench_core.scenarios import resolve
from leaderboard import ranking
from leaderboard.report import plots
from leaderboard.store import Store


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--db", required=True, type=Path)
    parser.add_argument("--scenarios", required=True)
    parser.add_argument("--solvers", default=None, help="comma-separated solver strings (default: all)")
    parser.add_argument("--out", required=True, type=Path)
    args = parser.parse_args(argv)
    with Store(args.db, readonly=True) as store:
        scenario_set = resolve(args.scenarios, secret=store.secret)
        rows = store.rows(scenario_set.id)
    if args.solvers:
        wanted = {s.strip() for s in args.solvers.split(",")}
        rows = [r for r in rows if r.key.solver in wanted]
    result = ranking.rank(
        rows,
        bounds=omniscient_returns(SpillpointPOMDP(scenario_set.config), scenario_set.realizations),
        scenario_set=scenario_set.id,
        scenario_set_hash=scenario_set.hash,
        public_set=scenario_set.public,
    )
    args.out.write_bytes(plots.safety_frontier(result).png)
    return args.out


if __name__ == "__main__":
    print(main())
