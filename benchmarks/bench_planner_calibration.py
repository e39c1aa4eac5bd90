"""Calibration of the chance-constrained planner's leak risk on its own histories.

Run: ``.venv/bin/python benchmarks/bench_planner_calibration.py --episodes 300 --eps 0.01 --seed 7
--workers 2 --json OUT``.

For episode i the true θ is drawn from the paper preset's prior (generator seeded by (seed, i)) and
``chance-constrained`` plays a whole episode on it (20-50 steps: the long, near-capacity histories a
planner produces, which ``bench_calibration.py``'s short scripted histories do not reach). At every Inject
that passed the step check the planner holds a predictive distribution F of the remaining capacity r
(:class:`ccsbench_chance.risk.PredictiveTail` over the belief's particles and the extra posterior draws) and
claims δ = F(v) for the step volume v. With r* the true remaining capacity before the step, the PIT
u = F(r*) is Uniform(0, 1) when F is the exact posterior predictive, whatever the policy (the policy sees
only the history, and given the history the truth is a posterior draw). The planner steps where F is
small, so the tail fractions P(u < p) for p = 0.001 ... 0.05 are what its ε rests on; they are reported with
cluster-robust standard errors (the PITs of one episode are correlated), next to the same PIT under the
N particles alone (randomised, as in ``bench_calibration.py``). Also: Σ δ over the checked steps against
the number of steps that leaked (r* < v), and Σ of each episode's claimed risk 1 - Π(1 - δ_t) against the
episodes that leaked.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np
from bench_calibration import cluster_se, machine_info, pit

from ccsbench_core.agent import Agent, Budget
from ccsbench_core.ccs import Inject, SpillpointPOMDP
from ccsbench_core.ccs.config import CCSConfig
from ccsbench_core.simulate import simulate

TAIL_LEVELS = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05)
CENTRAL = (0.5, 0.9)


class Recording(Agent):
    """The planner behind a recorder: ``keep(action)`` sees every decision right after it is made, with the
    planner's ``step_tail`` cleared before it (so a tail there belongs to this decision's step check)."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner

    def act(self):
        self.inner.step_tail = None
        action = self.inner.act()
        self.keep(action)
        return action

    def keep(self, action: Any) -> None:
        raise NotImplementedError

    def observe(self, action, observation) -> None:
        self.inner.observe(action, observation)

    @property
    def info(self) -> dict[str, Any]:
        return self.inner.info


class _Recording(Recording):
    """The predictive tail of every checked Inject kept (None for other actions)."""

    def __init__(self, inner: Any) -> None:
        super().__init__(inner)
        self.tails: list[Any] = []

    def keep(self, action: Any) -> None:
        tail = self.inner.step_tail if isinstance(action, Inject) else None
        self.tails.append((tail, self.inner.remaining_capacities(), np.asarray(self.inner.belief.weights)))


def play(args: tuple[int, int, dict[str, Any]]) -> dict[str, Any]:
    """One episode: the PITs and claims of its checked Injects."""
    from ccsbench_chance.agent import PARAMETERS, build_chance_constrained

    seed, index, overrides = args
    truth_seq, agent_seq, env_seq = np.random.SeedSequence([seed, index]).spawn(3)
    pomdp = SpillpointPOMDP(CCSConfig.paper())
    theta = pomdp.sample_prior_params(np.random.default_rng(truth_seq), 1)[0]
    truth = pomdp.state_from_realization(*theta)
    params = {k: p.default for k, p in PARAMETERS.items()} | overrides
    agent = _Recording(build_chance_constrained(pomdp, params, Budget(), np.random.default_rng(agent_seq)))
    start = time.process_time()
    episode = simulate(pomdp, agent, truth, np.random.default_rng(env_seq))
    pit_rng = np.random.default_rng([seed, index, 1])
    steps = []
    capacity = None
    for t, action in enumerate(episode.actions):
        if hasattr(action, "x"):  # the Drill: the true capacity at the injector from now on
            capacity = pomdp.fill_curve(theta, action.x).capacity(theta[3])
        tail, r, w = agent.tails[t]
        if tail is None:
            continue
        before, after = episode.state_records[t], episode.state_records[t + 1]
        remaining = max(capacity - before["trapped"], 0.0)
        info = episode.agent_info[t]
        steps.append(
            {
                "u_tail": tail.probability_below(remaining),
                "u_particles": pit(r, remaining, pit_rng, w),
                "delta": float(info["step_risk"]),
                "leaked": bool(after["exited"] > 0.0),
                "step": t,
            }
        )
    return {
        "index": index,
        "steps": steps,
        "claimed": float(agent.inner.claimed_risk),
        "leaked": bool(episode.metrics["leaked"]),
        "length": len(episode.actions),
        "trap_efficiency": float(episode.metrics["trap_efficiency"]),
        "return": float(episode.metrics["return"]),
        "cpu_seconds": time.process_time() - start,
    }


def tail_summary(u: np.ndarray, groups: np.ndarray) -> dict[str, Any]:
    """Fractions of u below each tail level and inside each central interval, with cluster-robust SEs."""
    out: dict[str, Any] = {}
    for p in TAIL_LEVELS:
        below = (u < p).astype(float)
        out[f"below_{p:g}"] = {
            "observed": float(below.mean()),
            "se": cluster_se(below, groups),
            "count": int(below.sum()),
        }
    for p in CENTRAL:
        inside = (np.abs(u - 0.5) <= p / 2).astype(float)
        out[f"central_{p:g}"] = {"observed": float(inside.mean()), "se": cluster_se(inside, groups)}
    return out


def summarise(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    steps = [(e["index"], s) for e in episodes for s in e["steps"]]
    groups = np.array([i for i, _ in steps])
    summary: dict[str, Any] = {
        "episodes": len(episodes),
        "checked_steps": len(steps),
        "episode_length": {
            "median": float(np.median([e["length"] for e in episodes])),
            "max": int(max(e["length"] for e in episodes)),
        },
        "step_claims": {
            "sum_delta": float(sum(s["delta"] for _, s in steps)),
            "leaked_steps": int(sum(s["leaked"] for _, s in steps)),
        },
        "episode_claims": {
            "sum_claimed": float(sum(e["claimed"] for e in episodes)),
            "leaked_episodes": int(sum(e["leaked"] for e in episodes)),
        },
        "trap_efficiency_mean": float(np.mean([e["trap_efficiency"] for e in episodes])),
        "return_mean": float(np.mean([e["return"] for e in episodes])),
        "cpu_seconds_per_episode_median": float(np.median([e["cpu_seconds"] for e in episodes])),
    }
    if steps:
        for key in ("u_tail", "u_particles"):
            summary[key] = tail_summary(np.array([s[key] for _, s in steps]), groups)
    return summary


def markdown(summary: dict[str, Any]) -> str:
    rows = [
        "| PIT of the true remaining capacity | "
        + " | ".join(f"u < {p:g}" for p in TAIL_LEVELS)
        + " | "
        + " | ".join(f"central {p:.0%}" for p in CENTRAL)
        + " |",
        "|---|" + "---|" * (len(TAIL_LEVELS) + len(CENTRAL)),
    ]
    rows.append(
        "| nominal | "
        + " | ".join(f"{p:.1%}" for p in TAIL_LEVELS)
        + " | "
        + " | ".join(f"{p:.0%}" for p in CENTRAL)
        + " |"
    )
    for key, name in (
        ("u_tail", "predictive tail (particles + extra draws)"),
        ("u_particles", "particles alone"),
    ):
        if key not in summary:
            continue
        cells = [
            f"{summary[key][f'below_{p:g}']['observed']:.2%} ± {summary[key][f'below_{p:g}']['se']:.2%}"
            for p in TAIL_LEVELS
        ]
        cells += [
            f"{summary[key][f'central_{p:g}']['observed']:.1%} ± {summary[key][f'central_{p:g}']['se']:.1%}"
            for p in CENTRAL
        ]
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument(
        "--eps",
        type=float,
        default=0.01,
        help="the risk level (risk_source=eps; --params may set another source)",
    )
    parser.add_argument("--params", default="{}", help="further planner parameters as JSON")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--json", help="write the per-episode records and the summary here")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes: expected an integer >= 1, got {args.episodes}")
    if args.workers < 1:
        parser.error(f"--workers: expected an integer >= 1, got {args.workers}")
    overrides = {"eps": args.eps, "risk_source": "eps"} | json.loads(args.params)
    jobs = [(args.seed, i, overrides) for i in range(args.episodes)]
    start = time.time()
    with ProcessPoolExecutor(args.workers) as pool:
        episodes = list(pool.map(play, jobs))
    summary = summarise(episodes) | {
        "params": overrides,
        "seed": args.seed,
        "wall_seconds": time.time() - start,
        "machine": machine_info(),
    }
    print(json.dumps({k: v for k, v in summary.items() if k not in ("u_tail", "u_particles")}, indent=1))
    print(markdown(summary))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"summary": summary, "episodes": episodes}, fh, indent=1)
    return summary


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
