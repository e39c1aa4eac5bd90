"""Per-episode CPU of the constrained planners before and after a change, with their actions compared.

Run: ``.venv/bin/python benchmarks/constrained_speed.py --baseline REV --episodes 3``, or
``... --replay STORE --case VARIANT:SOLVER --episodes 5`` to replay stored leaderboard episodes.

``REV`` is a git revision whose ``plugins/ccsbench-constrained/ccsbench_constrained`` is the "before"
code; it is extracted into a temporary directory and put first on ``PYTHONPATH`` of a child process, the
working tree's installed package serves "after". For every (solver, realization) the two play the same
episode (the first realizations of ``<variant>-dev-v1`` with their public seeds, in process, no sandbox)
one after the other in fresh processes, so both see the same machine load. A case is ``SET:SOLVER``,
SET a registered scenario set (``dev-v1``) or a variant (its ``<variant>-dev-v1``). It prints CPU seconds
of the episode (``time.process_time`` around ``simulate``; imports and compilation excluded), the ratio,
and whether the two action sequences, rewards and costs are identical; it exits 1 if any differs.

With ``--replay STORE`` it instead plays the first episodes of a leaderboard store with the store's own
seeds (``ccsbench_core.episode.episode_seeds``, as ``ccsbench render --db`` does) on the installed code,
and compares actions, observations, rewards and costs with the stored trajectories: stored episodes
made by an earlier version are the "before".
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

PACKAGE = "plugins/ccsbench-constrained/ccsbench_constrained"
ROOT = Path(__file__).resolve().parents[1]

#: (variant, solver string): the configurations of benchmarks/variants_smoke.py
DEFAULT_CASES = (
    ("cpomdp-icaps23", "cpomcpow"),
    ("cpomdp-icaps23", "cpft-dpw"),
)


#: what must be identical between the two runs of an episode
COMPARED = ("actions", "observations", "rewards", "costs", "return", "discounted_cost")


def scenario_set_id(name: str) -> str:
    """``name`` if it is a registered scenario set (``dev-v1``), else the variant's ``<name>-dev-v1``."""
    from ccsbench_core.scenarios import registered

    return name if name in registered() else f"{name}-dev-v1"


def play(variant: str, solver: str, index: int) -> dict[str, object]:
    """One episode in this process: its CPU seconds and its actions, rewards and costs."""
    import time

    from ccsbench_core.agent import Budget
    from ccsbench_core.ccs import SpillpointPOMDP
    from ccsbench_core.episode import true_state
    from ccsbench_core.plugins import discover, parse_solver
    from ccsbench_core.scenarios import registered
    from ccsbench_core.simulate import simulate

    scenario_set = registered()[scenario_set_id(variant)]
    name, overrides = parse_solver(solver)
    spec = next(entry.spec for entry in discover().entries if entry.spec.name == name)
    pomdp = SpillpointPOMDP(scenario_set.config)
    seeds = scenario_set.public_seeds(index, 0)
    agent = spec.build(pomdp, overrides, Budget(), seeds.agent_rng())
    state = true_state(pomdp, scenario_set.realizations[index])
    start = time.process_time()
    episode = simulate(pomdp, agent, state, seeds.environment_rng(), pomdp.config.max_steps)
    cpu = time.process_time() - start
    return {
        "cpu": cpu,
        "module": sys.modules[type(agent.planner).__module__].__file__,
        "actions": [repr(action) for action in episode.actions],
        "observations": [repr(observation) for observation in episode.observations],
        "rewards": list(episode.rewards),
        "costs": [list(cost) for cost in episode.costs],
        "return": episode.metrics["return"],
        "discounted_cost": episode.metrics.get("discounted_cost"),
    }


def replay(store_path: str, variant: str, solver: str, episodes: int) -> int:
    """Play the first ``episodes`` stored episodes of ``solver`` again; the number that differ."""
    import json
    import sqlite3

    from ccsbench_core.agent import Budget
    from ccsbench_core.ccs import SpillpointPOMDP, config_hash
    from ccsbench_core.codec import to_jsonable
    from ccsbench_core.episode import episode_seeds, true_state
    from ccsbench_core.plugins import discover, parse_solver
    from ccsbench_core.scenarios import registered
    from ccsbench_core.simulate import simulate
    from leaderboard.store import Store

    scenario_set = registered()[scenario_set_id(variant)]
    with Store(store_path, readonly=True) as store:
        secret = store.secret
    db = sqlite3.connect(f"file:{store_path}?mode=ro", uri=True)
    name, overrides = parse_solver(solver)
    spec = next(entry.spec for entry in discover().entries if entry.spec.name == name)
    differing = 0
    for index in range(episodes):
        row = db.execute(
            "SELECT trajectory FROM episodes WHERE solver = ? AND scenario_set = ? AND scenario_index = ? "
            "AND repetition = 0",
            (solver, scenario_set.id, index),
        ).fetchone()
        stored = json.loads(row[0])
        seeds = episode_seeds(secret, scenario_set.hash, config_hash(scenario_set.config), index, 0)
        agent = spec.build(SpillpointPOMDP(scenario_set.config), overrides, Budget(), seeds.agent_rng())
        pomdp = SpillpointPOMDP(scenario_set.config)
        state = true_state(pomdp, scenario_set.realizations[index])
        episode = simulate(pomdp, agent, state, seeds.environment_rng(), pomdp.config.max_steps)
        replayed = {
            "actions": to_jsonable(list(episode.actions)),
            "observations": to_jsonable(list(episode.observations)),
            "rewards": list(episode.rewards),
            "costs": [list(cost) for cost in episode.costs],
        }
        same = all(replayed[k] == to_jsonable(stored[k]) for k in replayed)
        differing += not same
        steps = len(episode.actions)
        print(f"{variant} {solver} stored #{index}: {steps} steps, identical {same}", flush=True)
    return differing


def run_child(variant: str, solver: str, index: int, baseline_dir: str | None) -> dict[str, object]:
    """:func:`play` in a fresh interpreter, with the baseline package first on the path if given."""
    env = dict(os.environ)
    if baseline_dir is not None:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [baseline_dir, env.get("PYTHONPATH")]))
    out = subprocess.run(
        [sys.executable, __file__, "--child", variant, solver, str(index)],
        capture_output=True, text=True, check=True, env=env, cwd=ROOT,
    )  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def extract(revision: str, target: Path) -> None:
    """The constrained package as of ``revision`` into ``target/ccsbench_constrained``."""
    listing = subprocess.run(
        ["git", "ls-tree", "--name-only", revision, f"{PACKAGE}/"],
        capture_output=True, text=True, check=True, cwd=ROOT,
    ).stdout.split()  # fmt: skip
    package = target / "ccsbench_constrained"
    package.mkdir()
    for path in listing:
        if path.endswith(".py"):
            text = subprocess.run(
                ["git", "show", f"{revision}:{path}"], capture_output=True, text=True, check=True, cwd=ROOT
            ).stdout
            (package / Path(path).name).write_text(text)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", help="git revision of the 'before' package")
    parser.add_argument("--episodes", type=int, default=3, help="realizations per case (from the first)")
    parser.add_argument(
        "--case", action="append", help="SET:SOLVER, SET a scenario set or a variant (default: ICAPS pair)"
    )
    parser.add_argument(
        "--candidate",
        help="directory of the 'after' ccsbench_constrained (default: installed)",
    )
    parser.add_argument("--replay", help="a leaderboard store to replay (instead of --baseline)")
    parser.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        variant, solver, index = args.child
        print(json.dumps(play(variant, solver, int(index))))
        return
    if args.replay:
        if not args.case:
            parser.error("--replay: give the stored solver with --case VARIANT:SOLVER")
        variant, solver = args.case[0].split(":", 1)
        sys.exit(1 if replay(args.replay, variant, solver, args.episodes) else 0)
    if not args.baseline:
        parser.error("--baseline: a git revision is required")
    cases = [tuple(c.split(":", 1)) for c in args.case] if args.case else list(DEFAULT_CASES)
    differing = 0
    with tempfile.TemporaryDirectory() as tmp:
        extract(args.baseline, Path(tmp))
        for variant, solver in cases:
            before_total = after_total = 0.0
            for index in range(args.episodes):
                before = run_child(variant, solver, index, tmp)
                after = run_child(variant, solver, index, args.candidate)
                assert str(before["module"]).startswith(tmp) and not str(after["module"]).startswith(tmp)
                same = all(before[k] == after[k] for k in COMPARED)
                differing += not same
                before_total += float(before["cpu"])  # type: ignore[arg-type]
                after_total += float(after["cpu"])  # type: ignore[arg-type]
                print(
                    f"{variant} {solver} #{index}: before {before['cpu']:.2f} s, after {after['cpu']:.2f} s, "
                    f"ratio {float(before['cpu']) / float(after['cpu']):.2f}, steps {len(after['actions'])}, "  # type: ignore[arg-type]
                    f"identical {same}",
                    flush=True,
                )
            print(
                f"{variant} {solver}: {args.episodes} episodes, mean CPU before "
                f"{before_total / args.episodes:.2f} s, after {after_total / args.episodes:.2f} s, "
                f"ratio {before_total / after_total:.2f}",
                flush=True,
            )
    sys.exit(1 if differing else 0)


if __name__ == "__main__":
    main()
