"""The statistics the constrained-POMDP papers report, from a leaderboard store of a constrained variant.

Run: ``.venv/bin/python benchmarks/variants_table.py /work/runs/variants-cpomdp-icaps23.sqlite``

For every solver string stored for the store's scenario set (or ``--scenarios``), over its episodes: the
mean discounted return R = Σ γ^t r_t with the standard error both ways (population std / √n, as the
authors' printing code, and sample std / √n), the episodes over budget (discounted cost above the budget;
for the chance constraint: failed), the mean undiscounted return and the faults. The store is opened read
only; ``ccsbench leaderboard --no-run`` is the ranked view of the same rows.
"""

from __future__ import annotations

import argparse
import json
import math
import sqlite3
from collections import defaultdict
from typing import Any


def rows(path: str, scenario_set: str | None) -> dict[str, list[dict[str, Any]]]:
    """Per solver string, the metrics of its episodes (with ``fault`` added), read only."""
    db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    query = "SELECT solver, scenario_set, metrics, fault FROM episodes"
    out: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for solver, stored_set, metrics, fault in db.execute(query):
        if scenario_set is None or stored_set == scenario_set:
            out[solver].append(json.loads(metrics) | {"fault": fault})
    return dict(out)


def summary(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """n, mean R, its population and sample standard errors, over budget, mean return, faults."""
    r = [e["discounted_return"] for e in episodes]
    n = len(r)
    mean = sum(r) / n
    ss = sum((x - mean) ** 2 for x in r)
    return {
        "n": n,
        "R": mean,
        "se_population": math.sqrt(ss / n) / math.sqrt(n),
        "se_sample": math.sqrt(ss / (n - 1)) / math.sqrt(n) if n > 1 else math.nan,
        "over_budget": sum(bool(e["constraint_exceeded"]) for e in episodes),
        "return": sum(e["return"] for e in episodes) / n,
        "faults": sum(e["fault"] is not None for e in episodes),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("db", help="a leaderboard store (sqlite file)")
    parser.add_argument("--scenarios", help="scenario set id (default: every set in the store)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = parser.parse_args()
    table = {solver: summary(episodes) for solver, episodes in sorted(rows(args.db, args.scenarios).items())}
    if args.json:
        print(json.dumps(table, indent=2))
        return
    print("| solver | n | R ± population SE | sample SE | over budget | return | faults |")
    print("|---|---|---|---|---|---|---|")
    for solver, s in table.items():
        print(
            f"| `{solver}` | {s['n']} | {s['R']:.2f} ± {s['se_population']:.2f} | {s['se_sample']:.2f} | "
            f"{s['over_budget']}/{s['n']} | {s['return']:.2f} | {s['faults']} |"
        )


if __name__ == "__main__":
    main()
