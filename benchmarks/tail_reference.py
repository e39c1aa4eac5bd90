"""The step check's leak probability at every Inject of one race episode, against reference tails.

Run: ``.venv/bin/python benchmarks/tail_reference.py --truth 10 --drill 0.2 --params
'{"observation_rule": "voi-then-at-stop"}' --batches 50 --json OUT``.

The episode is the drill book's race episode of truth ``--truth`` (``ccsbench_chance.drill_book.
race_episode``: the truth, the planner's seed and the environment's from ``--seed``, the drill fixed at
``--drill``), played to its end. At every Inject the planner claims δ = P(r < v | h), r the remaining
capacity and v the step volume, from its step check's importance draws. Two references estimate the same
probability on the same history h from ``--batches`` × 4,000 fresh defensive importance draws
(the planner's own ``SMCPosterior.posterior_importance``) with another proposal:

* ``wide``: kernels around all of the belief's particles (not a subset of 32), bandwidths 0.5, 1, 2, 4
  and a prior share of 0.2;
* ``oracle``: the same particles plus the truth itself as a centre (20 copies) and a bandwidth of 0.1
  besides: a proposal no planner could use, which puts draws where the posterior would have mass the
  particles missed if the truth sat in such a region.

The row also gives the effective number of the step check's own draws below v, (Σ w)² / Σ w² over
them: how many draws δ rests on. All three estimate one posterior, so a δ far below both references
means the step check's draws missed part of it; δ close to them at a step that leaked means the truth
lay in the posterior's own tail, or in a part of it that every proposal reaches with few draws. The
truth's unnormalised log posterior log p0 + ℓ(θ*; h) is given beside the particles' range (a truth far
below every particle is one the belief had all but excluded).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np
from bench_calibration import machine_info

from ccsbench_core import spillpoint
from ccsbench_core.beliefs.importance import ImportanceDraws
from ccsbench_core.ccs import Inject
from ccsbench_core.ccs.config import CCSConfig
from ccsbench_core.simulate import simulate

#: Draws per reference batch.
BATCH = 4000
#: A volume beyond every capacity of the prior.
OVERFLOW_VOLUME = 1e6
#: Copies of the truth among the oracle proposal's centres.
TRUTH_COPIES = 20
PROPOSALS = {
    "wide": {"bandwidths": (0.5, 1.0, 2.0, 4.0), "prior_share": 0.2},
    "oracle": {"bandwidths": (0.1, 0.5, 1.0, 2.0, 4.0), "prior_share": 0.1},
}


def reference_probability(race: Any, history: tuple, theta: np.ndarray, truth: np.ndarray,
                          volume: float, injected: float, proposal: str, batches: int,
                          rng: np.random.Generator) -> tuple[float, float]:  # fmt: skip
    """P(r < volume | history) and the ESS from ``batches`` × BATCH draws of the ``proposal``."""
    centres = theta if proposal == "wide" else np.vstack([theta, np.repeat(truth[None, :], TRUTH_COPIES, 0)])
    updater, options = race.agent.updater, PROPOSALS[proposal]
    parts = [
        updater.posterior_importance(centres, history, rng, BATCH, centres=None, **options)
        for _ in range(batches)
    ]
    draws = ImportanceDraws.concatenate(parts)
    alive = draws.weights > 0
    remaining = (1.0 - race.agent.margin) * capacities(race, draws.theta[alive]) - injected
    return float(draws.weights[alive][remaining < volume].sum()), draws.ess


def claimed_tail_ess(agent: Any, volume: float) -> float | None:
    """(Σ w)² / Σ w² of the step check's own draws with r < ``volume``: how many effective draws its δ
    rests on (None without importance draws)."""
    sample = getattr(agent, "_tail_sample", None)
    if sample is None:
        return None
    _, weights, remaining = sample
    tail = weights[remaining < volume]
    return float(tail.sum() ** 2 / np.sum(tail**2)) if tail.size else 0.0


def capacities(race: Any, theta: np.ndarray) -> np.ndarray:
    """Capacity at the episode's injector of rows θ (exact physics, batched: what an injection far
    beyond any capacity traps)."""
    x = race.pomdp.x
    surfaces = spillpoint.paper_surfaces(theta[:, :3], x)
    x_inj = race.agent.belief.particles[0].x_inj
    return spillpoint.inject_batch(x, surfaces, x_inj, OVERFLOW_VOLUME, theta[:, 3])[0]


def main(argv: list[str] | None = None) -> dict[str, Any]:
    from ccsbench_chance.drill_book import race_episode

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--truth", type=int, required=True, help="truth index of the race (>= 0)")
    parser.add_argument("--drill", type=float, required=True, help="drill location (one of the preset's)")
    parser.add_argument("--seed", type=int, default=2026122501, help="the race's seed (the drill book's)")
    parser.add_argument("--params", default="{}", help="planner parameters (JSON), over the defaults")
    parser.add_argument("--batches", type=int, default=50, help="reference batches of 4,000 draws (>= 1)")
    parser.add_argument("--json", help="write the rows here")
    args = parser.parse_args(argv)
    if args.truth < 0:
        parser.error(f"--truth: expected an index >= 0, got {args.truth}")
    if args.batches < 1:
        parser.error(f"--batches: expected an integer >= 1, got {args.batches}")
    config = CCSConfig.paper()
    if args.drill not in tuple(config.drill_locations):
        parser.error(f"--drill: expected one of {tuple(config.drill_locations)}, got {args.drill}")
    race = race_episode(config, args.seed, args.truth, args.drill, json.loads(args.params))
    pomdp, agent = race.pomdp, race.agent
    steps: list[tuple[Any, tuple, np.ndarray, dict[str, Any]]] = []
    act = agent.act

    def recorded_act():
        action = act()
        if isinstance(action, Inject):
            theta = np.stack([pomdp.state_params(s) for s in agent.belief.particles]).astype(float)
            info = dict(agent.info) | {"tail_ess": claimed_tail_ess(agent, action.rate * config.dt)}
            steps.append((action, tuple(agent.belief.history), theta, info))
        return action

    agent.act = recorded_act
    episode = simulate(pomdp, agent, race.truth, race.env_rng, config.max_steps)
    truth = np.asarray(pomdp.state_params(race.truth), dtype=float)
    true_capacity = capacities(race, truth[None, :])[0]
    rng = np.random.default_rng([args.seed, args.truth, 2])
    rows = []
    for action, history, theta, info in steps:
        volume = action.rate * config.dt
        injected = sum(a.rate * config.dt for a, _ in history if isinstance(a, Inject))
        row = {
            "volume": volume,
            "readings": sum(len(getattr(a, "locations", ())) for a, _ in history),
            "claimed": info.get("step_risk"),
            "draws": (info.get("tail") or {}).get("draws"),
            "claimed_tail_ess": info["tail_ess"],
            "truth_remaining": true_capacity - injected,
        }
        for name in PROPOSALS:
            row[name], row[f"{name}_ess"] = reference_probability(
                race, history, theta, truth, volume, injected, name, args.batches, rng
            )
        rows_theta = np.vstack([truth, theta])
        log_post = pomdp.prior_logpdf(rows_theta) + pomdp.history_loglik(rows_theta, history)
        row["truth_log_posterior"] = float(log_post[0])
        row["particles_log_posterior"] = [float(log_post[1:].min()), float(log_post[1:].max())]
        rows.append(row)
        print(json.dumps(row), flush=True)
    report = {
        "args": vars(args),
        "return": episode.undiscounted_return,
        "leaked": bool(episode.metrics["leaked"]),
        "steps": rows,
        "machine": machine_info(),
    }
    print(f"return {episode.undiscounted_return:.2f}, leaked {report['leaked']}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=1)
    return report


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
