"""A random agent in the Gymnasium environment ccsbench/Spillpoint-v1, scored with the leaderboard's metrics.

Trains nothing: each episode samples uniformly among the legal actions (``info["action_mask"]``) of a
scenario of a leaderboard scenario set, with the leaderboard's observation-noise seeds, and prints the
metrics of the paper's Table 1 per episode and over the set (mean ± sample std; leak fraction).

    pip install 'ccsbench[gym]'
    python examples/random_agent.py                      # the 10 scenarios of paper-v1
    python examples/random_agent.py --scenarios 3 --seed 7
"""

from __future__ import annotations

import argparse

import gymnasium

import leaderboard.gym  # noqa: F401  (registers ccsbench/Spillpoint-v1)
from ccsbench_core.ccs.metrics import TABLE1_METRICS
from ccsbench_core.metrics import aggregate


def run_episode(env: gymnasium.Env, scenario_set: str, scenario: int) -> dict:
    """One episode of uniformly random legal actions; returns the leaderboard metrics of it."""
    _, info = env.reset(options={"scenario_set": scenario_set, "scenario": scenario})
    while True:
        action = env.action_space.sample(mask=info["action_mask"])  # only legal actions
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return info["episode_metrics"]


def main(argv: list[str] | None = None) -> dict[str, tuple[float, float]]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenario-set", default="paper-v1", help="leaderboard scenario set (default paper-v1)"
    )
    parser.add_argument("--scenarios", type=int, default=None, help="only the first N scenarios")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random policy")
    args = parser.parse_args(argv)

    from ccsbench_core.scenarios import resolve

    size = len(resolve(args.scenario_set))
    count = size if args.scenarios is None else min(args.scenarios, size)
    env = gymnasium.make("ccsbench/Spillpoint-v1")
    env.action_space.seed(args.seed)  # the policy's randomness: Gymnasium's sampler, seeded
    per_episode = []
    print(f"{'scenario':>8}  {'return':>9}  {'observations':>12}  {'leaked':>6}  {'trap eff.':>9}  steps")
    for k in range(count):
        m = run_episode(env, args.scenario_set, k)
        per_episode.append(m)
        print(
            f"{k:>8}  {m['return']:>9.3f}  {m['observations']:>12.0f}  {m['leaked']:>6.0f}  "
            f"{m['trap_efficiency']:>9.3f}  {m['steps']:.0f}"
        )
    summary = aggregate(per_episode)
    print(f"\nrandom agent on {args.scenario_set} ({count} episodes), mean ± std:")
    for name in TABLE1_METRICS:
        mean, std = summary[name]
        label = "leak fraction" if name == "leaked" else name
        print(f"  {label:<16} {mean:9.3f}" + ("" if name == "leaked" else f" ± {std:.3f}"))
    return summary


if __name__ == "__main__":
    main()
