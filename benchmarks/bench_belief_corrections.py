"""The paper's SIR and bootstrap filters against their corrected variants, by the calibration PIT.

Run: ``.venv/bin/python benchmarks/bench_belief_corrections.py --histories 40 --seed 0 --json OUT``.

The histories, time points, PIT statistics and the prior-IS reference are those of
``benchmarks/bench_calibration.py`` (imported, not changed; same seeds give the same histories), with
four updaters:

* ``sir``: :class:`~ccsbench_core.beliefs.SIRFilter` at its defaults (``mode="paper"``, N = 200), the
  published filter;
* ``sir-corrected``: the same with ``mode="corrected"`` (refit on the current iteration only);
* ``paper-bootstrap``: :class:`~ccsbench_core.beliefs.BootstrapFilter` (N = ``--bootstrap-particles``),
  the paper's basic filter (log-space weights, recovery from total collapse only);
* ``bootstrap``: the same with ``recover_near_degenerate=True`` (a prior refill when the ESS over
  distinct particles falls below max(2, 0.01·N)).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_calibration import _policies, aggregate, evaluate_history, machine_info, markdown

from ccsbench_core.beliefs import BootstrapFilter, SIRFilter
from ccsbench_core.ccs import SpillpointPOMDP


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--histories", type=int, default=40)
    parser.add_argument("--bootstrap-particles", type=int, default=2000)
    parser.add_argument("--reference-draws", type=int, default=100_000)
    parser.add_argument("--min-reference-ess", type=float, default=200.0)
    parser.add_argument("--updaters", default="sir,sir-corrected,paper-bootstrap,bootstrap")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="write the summary and every record here")
    args = parser.parse_args(argv)
    pomdp = SpillpointPOMDP()
    n_boot = args.bootstrap_particles
    factories = {
        "sir": lambda: SIRFilter(pomdp, n_particles=200),
        "sir-corrected": lambda: SIRFilter(pomdp, n_particles=200, mode="corrected"),
        "paper-bootstrap": lambda: BootstrapFilter(pomdp, n_particles=n_boot),
        "bootstrap": lambda: BootstrapFilter(pomdp, n_particles=n_boot, recover_near_degenerate=True),
    }
    names = [n for n in args.updaters.split(",") if n]
    updaters = {n: factories[n]() for n in names}
    policies = _policies(pomdp)
    policy_names = list(policies)
    start_cpu, start_wall = time.process_time(), time.perf_counter()
    load_start = list(os.getloadavg())
    records = []
    for h in range(args.histories):
        pname = policy_names[h % len(policy_names)]
        record = evaluate_history(pomdp, policies[pname], (args.seed, h), updaters, args.reference_draws)
        record["policy"] = pname
        records.append(record)
        print(f"history {h + 1}/{args.histories} ({pname}): {time.process_time() - start_cpu:.0f} s CPU",
              file=sys.stderr, flush=True)  # fmt: skip
    summary = aggregate(records, names, args.min_reference_ess)
    summary["run"] = {
        "command": " ".join(["benchmarks/bench_belief_corrections.py", *(argv or sys.argv[1:])]),
        "histories": args.histories,
        "cpu_seconds": time.process_time() - start_cpu,
        "wall_seconds": time.perf_counter() - start_wall,
        "machine": machine_info() | {"load_average_start": load_start},
        "particles": {n: u.n_particles for n, u in updaters.items()},
        "reference_draws": args.reference_draws,
    }
    print(markdown(summary))
    print(f"CPU {summary['run']['cpu_seconds']:.0f} s, wall {summary['run']['wall_seconds']:.0f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"summary": summary, "records": records}, f, indent=1, default=str)
    return summary


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
