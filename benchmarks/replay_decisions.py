"""Record or compare the decisions of solvers on fixed seeds: the evidence that a change of a solver's code
keeps its decisions bit-identical.

    python benchmarks/replay_decisions.py record decisions.json --solver 'cpomcp-dpw' --scenarios \\
        cpomdp-icaps23-dev-v1 --episodes 4
    python benchmarks/replay_decisions.py compare decisions.json

``record`` plays each solver string on the first ``--episodes`` scenarios of the set, repetition 0, with
the set's public seeds (``ScenarioSet.public_seeds``: the same truth, environment stream and agent stream
every time), and writes every episode's actions and rewards (their ``repr``, so that a float differing in
its last bit differs). ``compare`` plays the recorded solvers and episodes again and reports the first
step where a decision differs; it exits 1 when one does.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ccsbench_core.agent import Budget
from ccsbench_core.ccs import SpillpointPOMDP
from ccsbench_core.episode import true_state
from ccsbench_core.plugins import discover, parse_solver
from ccsbench_core.scenarios import resolve
from ccsbench_core.simulate import simulate


def play(solver: str, scenarios: str, index: int, tree_queries: int | None) -> dict[str, list[str]]:
    """The actions and rewards (reprs) of ``solver`` on scenario ``index`` of ``scenarios``, repetition 0."""
    scenario_set = resolve(scenarios)
    pomdp = SpillpointPOMDP(scenario_set.config)
    name, overrides = parse_solver(solver)
    seeds = scenario_set.public_seeds(index, 0)
    budget = Budget(tree_queries=tree_queries)
    agent = discover().spec(name).build(pomdp, overrides, budget, seeds.agent_rng())
    truth = true_state(pomdp, scenario_set.realizations[index])
    episode = simulate(pomdp, agent, truth, seeds.environment_rng(), scenario_set.config.max_steps)
    return {"actions": [repr(a) for a in episode.actions], "rewards": [repr(r) for r in episode.rewards]}


def record(args: argparse.Namespace) -> int:
    runs = [
        {"solver": solver, "scenarios": args.scenarios, "index": index, "tree_queries": args.tree_queries}
        for solver in args.solver
        for index in range(args.episodes)
    ]
    for run in runs:
        run.update(play(run["solver"], run["scenarios"], run["index"], run["tree_queries"]))
        print(f"{run['solver']} #{run['index']}: {len(run['actions'])} decisions", flush=True)
    Path(args.file).write_text(json.dumps(runs, indent=1))
    return 0


def compare(args: argparse.Namespace) -> int:
    runs = json.loads(Path(args.file).read_text())
    differing = decisions = 0
    for run in runs:
        now = play(run["solver"], run["scenarios"], run["index"], run["tree_queries"])
        decisions += len(run["actions"])
        if now != {"actions": run["actions"], "rewards": run["rewards"]}:
            differing += 1
            pairs = zip(now["actions"], run["actions"], strict=False)
            step = next(
                (t for t, (a, b) in enumerate(pairs) if a != b), min(len(now["actions"]), len(run["actions"]))
            )
            print(f"DIFFERENT {run['solver']} #{run['index']} from step {step}", flush=True)
        else:
            print(f"identical {run['solver']} #{run['index']}: {len(run['actions'])} decisions", flush=True)
    print(f"{len(runs) - differing} of {len(runs)} episodes identical ({decisions} recorded decisions)")
    return 1 if differing else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    recording = commands.add_parser("record", help="play and write the decisions")
    recording.add_argument("file")
    recording.add_argument("--solver", action="append", required=True, help="a solver string (repeatable)")
    recording.add_argument("--scenarios", default="dev-v1", help="a registered scenario set")
    recording.add_argument("--episodes", type=int, default=3, help="scenarios 0..N-1, repetition 0")
    recording.add_argument("--tree-queries", type=int, default=None, help="the budget's tree queries")
    comparing = commands.add_parser("compare", help="play again and compare with the recorded decisions")
    comparing.add_argument("file")
    args = parser.parse_args(argv)
    return record(args) if args.command == "record" else compare(args)


if __name__ == "__main__":
    sys.exit(main())
