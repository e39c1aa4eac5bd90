"""The planner's step claims against exact conditional leak probabilities, summed over race episodes.

Run: ``.venv/bin/python benchmarks/step_calibration.py --truths 0-39 --drills 0.3 --params
'{"observation_rule": "at-stop"}' --workers 2 --episodes OUT.jsonl --json OUT.json`` (an interrupted
run resumes from ``--episodes``).

Every Inject of an episode leaks with probability δ*_t = P(r_t < v_t | h_t), r_t the truth's remaining
capacity and v_t the step volume, given the history h_t the planner acted on. The planner claims δ_t for
the same event (its step check). Over many episodes the number of leaks L has mean Σ_t δ*_t (the
compensator of the leak count: L − Σ δ*_t is a martingale), so Σ δ_t against Σ δ*_t tests the claims'
calibration without the noise of counting rare leaks, and L against Σ δ*_t tests the reference itself.

δ*_t is the prior reference of ``tail_reference.py`` (plain Monte Carlo from the prior weighted by the
episode's likelihood, nothing of the planner's in it), its standard error from the same draws. Episodes
are the drill book's race episodes (``ccsbench_chance.drill_book.race_episode``, seed ``--seed``) of the
truths ``--truths`` at the drill locations ``--drills``, with the planner's parameters ``--params``.

The summary gives, over all steps and by whether the step had seen a sensor reading: Σ δ, Σ δ* ± its
standard error, the ratio with a 95% interval (the reference's Monte Carlo error and the spread over
episodes: a bootstrap over episodes of Σδ / Σδ*), the leaks seen and the Poisson probability of at least
that many at mean Σ δ*; and the ratio δ / δ* at the decisive steps (δ* > 1e-5) by quantile.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from bench_calibration import machine_info
from scipy import stats
from tail_reference import prior_draws, prior_tail

from ccsbench_core.ccs import Inject, Observe
from ccsbench_core.ccs.config import CCSConfig
from ccsbench_core.simulate import simulate

#: Steps whose exact leak probability exceeds this are decisive (the per-step ratio is read there).
DECISIVE = 1e-5
#: Bootstrap resamples of the episodes.
BOOTSTRAP = 4000


def play_episode(job: tuple[int, int, float, dict[str, Any], int]) -> dict[str, Any]:
    """One race episode: each Inject's claimed δ beside the prior reference's δ* and its error."""
    from ccsbench_chance.drill_book import race_episode

    seed, index, x, params, n_prior = job
    config = CCSConfig.paper()
    race = race_episode(config, seed, index, x, params)
    pomdp, agent = race.pomdp, race.agent
    steps: list[tuple[Inject, tuple, float | None]] = []
    act = agent.act

    def recorded_act():
        action = act()
        if isinstance(action, Inject):
            steps.append((action, tuple(agent.belief.history), agent.info.get("step_risk")))
        return action

    agent.act = recorded_act
    episode = simulate(pomdp, agent, race.truth, race.env_rng, config.max_steps)
    rows = []
    if steps:
        draws = prior_draws(pomdp, steps[0][1], n_prior, np.random.default_rng([seed, index, 3]))
        for action, history, claimed in steps:
            volume = action.rate * config.dt
            injected = sum(a.rate * config.dt for a, _ in history if isinstance(a, Inject))
            exact = prior_tail(pomdp, draws, history, volume, injected)
            rows.append(
                {
                    "claimed": 0.0 if claimed is None else float(claimed),
                    "exact": exact.probability,
                    "exact_se": exact.se,
                    "exact_ess": exact.ess,
                    "readings": sum(len(a.locations) for a, _ in history if isinstance(a, Observe)),
                }
            )
    return {
        "truth": index,
        "drill": x,
        "return": float(episode.undiscounted_return),
        "leaked": bool(episode.metrics["leaked"]),
        "steps": rows,
    }


def episode_sums(steps: list[dict[str, Any]]) -> list[float]:
    """Σ δ, Σ δ* and Σ se(δ*)² over one episode's steps."""
    claimed, exact = (sum(s[key] for s in steps) for key in ("claimed", "exact"))
    return [claimed, exact, sum(s["exact_se"] ** 2 for s in steps)]


def interval(ratios: np.ndarray) -> list[float | None]:
    """The 2.5% and 97.5% points of bootstrap ratios (no interpolation: a ratio may be inf; None then)."""
    points = np.quantile(ratios, [0.025, 0.975], method="inverted_cdf")
    return [float(q) if np.isfinite(q) else None for q in points]


SUBSETS = {
    "all": lambda step: True,
    "no reading": lambda step: step["readings"] == 0,
    "after readings": lambda step: step["readings"] > 0,
}


def summary(episodes: list[dict[str, Any]], rng: np.random.Generator) -> dict[str, Any]:
    """The sums, their ratio and its interval, the leak count against the reference, by step subset."""
    out: dict[str, Any] = {}
    for name, keep in SUBSETS.items():
        steps = [[s for s in e["steps"] if keep(s)] for e in episodes]
        per = np.array([episode_sums(e) for e in steps]).reshape(-1, 3)
        claimed, exact, var = per.sum(0)
        boot = per[rng.integers(0, len(per), (BOOTSTRAP, len(per)))].sum(1)
        boot_exact = boot[:, 1] + np.sqrt(boot[:, 2]) * rng.standard_normal(BOOTSTRAP)
        # a resample without exact risk has no ratio: the interval is then open above (None)
        ratios = np.where(boot_exact > 0, boot[:, 0] / np.maximum(boot_exact, 1e-300), np.inf)
        decisive = [s["claimed"] / s["exact"] for e in steps for s in e if s["exact"] > DECISIVE]
        out[name] = {
            "steps": sum(len(e) for e in steps),
            "claimed": float(claimed),
            "exact": float(exact),
            "exact_se": math.sqrt(var),
            "ratio": float(claimed / exact) if exact > 0 else None,
            "ratio_ci": interval(ratios) if exact > 0 else None,
            "decisive_steps": len(decisive),
            "decisive_ratio_quantiles": {
                q: float(np.quantile(decisive, q)) for q in (0.1, 0.25, 0.5, 0.75, 0.9)
            } if decisive else {},
        }  # fmt: skip
    leaks, total = sum(e["leaked"] for e in episodes), out["all"]["exact"]
    out["leaks"], out["episodes"] = leaks, len(episodes)
    out["poisson_p_at_least_leaks"] = float(stats.poisson.sf(leaks - 1, total)) if total > 0 else None
    return out


def parse_truths(text: str) -> list[int]:
    """``A-B`` (inclusive) or ``A,B,C``: truth indices >= 0."""
    if "-" in text:
        low, high = (int(v) for v in text.split("-", 1))
        truths = list(range(low, high + 1))
    else:
        truths = [int(v) for v in text.split(",")]
    if not truths or min(truths) < 0:
        raise ValueError(f"--truths: expected indices >= 0 as A-B or A,B,C, got {text!r}")
    return truths


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--truths", default="0-39", help="truth indices: A-B (inclusive) or A,B,C")
    parser.add_argument("--drills", default="0.3", help="drill locations, comma-separated (the preset's)")
    parser.add_argument("--seed", type=int, default=2026122501, help="the race's seed (the drill book's)")
    parser.add_argument("--params", default="{}", help="planner parameters (JSON), over the defaults")
    parser.add_argument("--prior-draws", type=float, default=2e7, help="prior draws per episode (>= 1e4)")
    parser.add_argument("--workers", type=int, default=1, help="episodes played at once (>= 1)")
    parser.add_argument(
        "--episodes", help="JSON lines: each episode appended when played; episodes already there are kept"
    )
    parser.add_argument("--json", help="write the episodes and the summary here")
    args = parser.parse_args(argv)
    config = CCSConfig.paper()
    try:
        truths = parse_truths(args.truths)
    except ValueError as error:
        parser.error(str(error))
    drills = [float(v) for v in args.drills.split(",")]
    if any(x not in tuple(config.drill_locations) for x in drills):
        parser.error(
            f"--drills: expected drill locations among {tuple(config.drill_locations)}, got {args.drills}"
        )
    if args.prior_draws < 1e4:
        parser.error(f"--prior-draws: expected a number >= 1e4, got {args.prior_draws:g}")
    if args.workers < 1:
        parser.error(f"--workers: expected an integer >= 1, got {args.workers}")
    params = json.loads(args.params)
    jobs = [(args.seed, i, x, params, int(args.prior_draws)) for x in drills for i in truths]
    episodes = []
    if args.episodes and Path(args.episodes).exists():
        wanted = {(i, x) for x in drills for i in truths}
        with open(args.episodes) as f:
            episodes = [e for e in map(json.loads, f) if (e["truth"], e["drill"]) in wanted]
        played = {(e["truth"], e["drill"]) for e in episodes}
        jobs = [job for job in jobs if (job[1], job[2]) not in played]
    with ProcessPoolExecutor(args.workers) as pool:
        for episode in pool.map(play_episode, jobs):
            episodes.append(episode)
            if args.episodes:
                with open(args.episodes, "a") as f:
                    f.write(json.dumps(episode) + "\n")
            top = max((s["exact"] for s in episode["steps"]), default=0.0)
            head = f"truth {episode['truth']} at {episode['drill']}: return {episode['return']:.2f}"
            print(
                f"{head}, leaked {episode['leaked']}, {len(episode['steps'])} injects, largest δ* {top:.1e}"
            )
    report = {
        "args": vars(args),
        "summary": summary(episodes, np.random.default_rng(0)),
        "episodes": episodes,
    }
    report["machine"] = machine_info()
    print(json.dumps(report["summary"], indent=1))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=1)
    return report


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
