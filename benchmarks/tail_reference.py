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

A third reference shares nothing with the planner but the likelihood: ``prior`` is plain Monte Carlo from
the prior, ``--prior-draws`` rows θ_i ~ p0 (uniform on the prior box) weighted by L(θ_i; h) =
exp(history_loglik), δ* = Σ w_i 1{r_i < v} / Σ w_i (:func:`prior_draws`, :func:`prior_tail`). No kernel,
particle or proposal enters it, so it is unbiased whatever the posterior's shape (near a bound of the
prior box too); its cost is its variance: the drill reading leaves about 1 draw in 200 effective, and
every sensor reading fewer (its ESS and standard error are given with it).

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
from dataclasses import dataclass
from typing import Any

import numpy as np
from bench_calibration import machine_info

from ccsbench_core import spillpoint
from ccsbench_core.beliefs.importance import ImportanceDraws
from ccsbench_core.ccs import Inject
from ccsbench_core.ccs.config import CCSConfig
from ccsbench_core.ccs.replay import replay_history
from ccsbench_core.simulate import simulate

#: Draws per reference batch.
BATCH = 4000
#: Prior rows drawn per chunk of the prior reference.
PRIOR_CHUNK = 200_000
#: The prior reference drops rows whose drill term is more than this many nats below its maximum.
DRILL_CUT = 25.0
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
    """Capacity at the episode's injector of rows θ."""
    return race.pomdp.capacities(theta, race.agent.belief.particles[0].x_inj)


@dataclass(frozen=True)
class PriorDraws:
    """Rows θ_i ~ p0 of one episode that its drill reading has not excluded, and their capacities."""

    theta: np.ndarray
    capacity: np.ndarray
    drawn: int


@dataclass(frozen=True)
class TailEstimate:
    """A self-normalised estimate of P(r < v | h): the value, its standard error (delta method), the ESS
    of all weights and of the weights with r < v."""

    probability: float
    se: float
    ess: float
    tail_ess: float


def prior_draws(pomdp: Any, history: tuple, n: int, rng: np.random.Generator) -> PriorDraws:
    """``n`` draws from the prior, those whose drill term log N(y; h(θ) at the drill node, σ²) is within
    DRILL_CUT nats of its maximum kept (a dropped row's relative weight is below e^-DRILL_CUT, 1e-11, before
    any sensor reading), with their capacities at the injector of ``history`` (which must have drilled)."""
    replay = replay_history(pomdp.config.dt, history)
    if replay.x_inj is None:
        raise ValueError("history: expected a history that starts with a Drill")
    node, sigma = pomdp.drill_node(replay.x_inj), pomdp.config.sigma_drill
    kept, capacities = [], []
    for start in range(0, n, PRIOR_CHUNK):  # chunks bound the memory
        theta = pomdp.sample_prior_params(rng, min(PRIOR_CHUNK, n - start))
        heights = spillpoint.paper_heights(theta, node, pomdp.x)
        kept.append(theta[np.abs(replay.drill_height - heights) <= sigma * np.sqrt(2.0 * DRILL_CUT)])
        capacities.append(pomdp.capacities(kept[-1], replay.x_inj))
    return PriorDraws(np.vstack(kept), np.concatenate(capacities), n)


def prior_tail(pomdp: Any, draws: PriorDraws, history: tuple, volume: float, injected: float) -> TailEstimate:
    """P(r < ``volume`` | history) from the prior draws weighted by the full likelihood of ``history``."""
    loglik = pomdp.history_loglik(draws.theta, history)
    if not np.any(np.isfinite(loglik)):
        return TailEstimate(float("nan"), float("nan"), 0.0, 0.0)
    weights = np.exp(loglik - loglik.max())
    tail = (draws.capacity - injected) < volume
    total = weights.sum()
    probability = float(weights[tail].sum() / total)
    se = float(np.sqrt(np.sum((weights * (tail - probability)) ** 2)) / total)
    tail_weights = weights[tail] / max(weights[tail].max(initial=0.0), 1e-300)  # no underflow in w²
    tail_ess = float(tail_weights.sum() ** 2 / np.sum(tail_weights**2)) if tail_weights.sum() > 0 else 0.0
    return TailEstimate(probability, se, float(total**2 / np.sum(weights**2)), tail_ess)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    from ccsbench_chance.drill_book import race_episode

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--truth", type=int, required=True, help="truth index of the race (>= 0)")
    parser.add_argument("--drill", type=float, required=True, help="drill location (one of the preset's)")
    parser.add_argument("--seed", type=int, default=2026122501, help="the race's seed (the drill book's)")
    parser.add_argument("--params", default="{}", help="planner parameters (JSON), over the defaults")
    parser.add_argument("--batches", type=int, default=50, help="reference batches of 4,000 draws (>= 1)")
    parser.add_argument(
        "--prior-draws", type=float, default=2e7, help="prior draws of the prior reference (>= 1e4; 0: none)"
    )
    parser.add_argument("--json", help="write the rows here")
    args = parser.parse_args(argv)
    if args.truth < 0:
        parser.error(f"--truth: expected an index >= 0, got {args.truth}")
    if args.batches < 1:
        parser.error(f"--batches: expected an integer >= 1, got {args.batches}")
    if args.prior_draws != 0 and args.prior_draws < 1e4:
        parser.error(f"--prior-draws: expected 0 or a number >= 1e4, got {args.prior_draws:g}")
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
    draws = None
    if steps and args.prior_draws:
        draws = prior_draws(pomdp, steps[0][1], int(args.prior_draws), rng)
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
        if draws is not None:
            prior = prior_tail(pomdp, draws, history, volume, injected)
            row |= {"prior": prior.probability, "prior_se": prior.se, "prior_ess": prior.ess,
                    "prior_tail_ess": prior.tail_ess}  # fmt: skip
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
