"""The leak probability of a step, estimated two ways, against a large reference on the planner's own states.

Run: ``.venv/bin/python benchmarks/bench_tail_estimators.py --episodes 120 --seed 101 --workers 2
--json OUT``.

``chance-constrained`` (ε = 0.01, its defaults otherwise) plays whole episodes on prior draws (generator
seeded by (seed, i)); every Inject it took with a claimed δ >= ``--min-delta`` is kept as a state (θ of the
belief's particles, history, injector, injected volume, step volume v). On each state δ(v) = P(r < v | h),
r the remaining capacity, is estimated

* by ``moves``: the particles plus 16 populations of MH moves at β = 1 started at them (3,400 correlated
  draws, the predictive tail of ``ccsbench_chance.risk``), as version 0.5 does;
* by ``importance``: one batch of 4,000 independent defensive importance draws around the particles
  (``SMCPosterior.posterior_importance`` at its defaults, the first batch of version 0.6's step check),
  predictive tail with their ESS as sample size;
* and by the reference: ``--reference-draws`` importance draws with kernels around every particle, the
  plain self-normalised estimate.

Reported per estimator: the median and interquartile range of log10(estimate / reference), the share
within a factor 2 of the reference, and Σ δ against the reference's Σ δ (a sum below the reference's means
under-claimed risk). States whose reference is below 1e-6 are left out of the ratios. The numbers in
benchmarks/RESULTS.md were measured on the states of version 0.5's planner (ccsbench-chance 0.5 to 0.7
with ``tail_draws=moves``, a mode version 0.8 no longer has): install one of those to redo them exactly.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np
from bench_calibration import machine_info
from bench_planner_calibration import Recording

from ccsbench_core.agent import Budget
from ccsbench_core.beliefs import SMCPosterior
from ccsbench_core.ccs import Inject, SpillpointPOMDP
from ccsbench_core.ccs.config import CCSConfig
from ccsbench_core.simulate import simulate


class _Recording(Recording):
    """The belief of every Inject the planner took after a step check kept."""

    def __init__(self, inner: Any) -> None:
        super().__init__(inner)
        self.states: list[dict[str, Any]] = []

    def keep(self, action: Any) -> None:
        if not (isinstance(action, Inject) and self.inner.step_tail is not None):
            return
        belief = self.inner.belief
        first = belief.particles[0]
        self.states.append(
            {
                "theta": np.stack([self.inner.pomdp.state_params(s) for s in belief.particles]),
                "history": belief.history,
                "scales": belief.info.get("scales"),
                "x_inj": first.x_inj,
                "injected": first.injected,
                "volume": action.rate * self.inner.pomdp.config.dt,
                "delta": float(self.inner.info["step_risk"]),
            }
        )


def record(args: tuple[int, int, float]) -> list[dict[str, Any]]:
    """One episode's states with claimed δ >= min_delta."""
    from ccsbench_chance.agent import PARAMETERS, build_chance_constrained

    seed, index, min_delta = args
    truth_seq, agent_seq, env_seq = np.random.SeedSequence([seed, index]).spawn(3)
    pomdp = SpillpointPOMDP(CCSConfig.paper())
    theta = pomdp.sample_prior_params(np.random.default_rng(truth_seq), 1)[0]
    params = {k: p.default for k, p in PARAMETERS.items()} | {"eps": 0.01, "risk_source": "eps"}
    agent = _Recording(build_chance_constrained(pomdp, params, Budget(), np.random.default_rng(agent_seq)))
    simulate(pomdp, agent, pomdp.state_from_realization(*theta), np.random.default_rng(env_seq))
    return [s | {"episode": index} for s in agent.states if s["delta"] >= min_delta]


def _remaining(pomdp: SpillpointPOMDP, theta: np.ndarray, state: dict[str, Any]) -> np.ndarray:
    capacity = pomdp.capacities(theta, state["x_inj"])
    return np.maximum(capacity - state["injected"], 0.0)


def estimate(args: tuple[dict[str, Any], int, int]) -> dict[str, Any]:
    """The three estimates of δ on one state."""
    from ccsbench_chance.risk import PredictiveTail

    state, seed, reference_draws = args
    rng = np.random.default_rng(seed)
    pomdp = SpillpointPOMDP(CCSConfig.paper())
    smc = SMCPosterior(pomdp, state["theta"].shape[0], mode="incremental")
    theta, history, v = state["theta"], state["history"], state["volume"]
    out: dict[str, Any] = {"claimed": state["delta"], "episode": state["episode"]}
    start = time.process_time()
    moved = np.concatenate(smc.posterior_moves(theta, history, rng, 16, state["scales"]))
    draws = np.concatenate([_remaining(pomdp, theta, state), _remaining(pomdp, moved, state)])
    out["moves"] = PredictiveTail(draws).probability_below(v)
    out["moves_cpu"] = time.process_time() - start
    start = time.process_time()
    imp = smc.posterior_importance(theta, history, rng, 4000)
    alive = imp.weights > 0
    r = _remaining(pomdp, imp.theta[alive], state)
    out["importance"] = PredictiveTail(r, imp.weights[alive], size=imp.ess).probability_below(v)
    out["importance_ess"] = imp.ess
    out["importance_cpu"] = time.process_time() - start
    ref = smc.posterior_importance(theta, history, rng, reference_draws, centres=None)
    alive = ref.weights > 0
    r = _remaining(pomdp, ref.theta[alive], state)
    out["reference"] = float(ref.weights[alive][r < v].sum())
    out["reference_ess"] = ref.ess
    return out


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    ref = np.array([r["reference"] for r in rows])
    usable = ref >= 1e-6
    summary: dict[str, Any] = {
        "states": len(rows),
        "states_in_ratios": int(usable.sum()),
        "sum_reference": float(ref.sum()),
        "reference_ess_median": float(np.median([r["reference_ess"] for r in rows])),
    }
    for key in ("claimed", "moves", "importance"):
        est = np.array([r[key] for r in rows])
        summary[key] = {"sum": float(est.sum())}
        if usable.any():  # else every reference is below 1e-6: no ratio to report
            ratio = np.log10(np.maximum(est[usable], 1e-12) / ref[usable])
            q25, q50, q75 = np.percentile(ratio, [25, 50, 75])
            summary[key] |= {
                "log10_ratio_median": float(q50),
                "log10_ratio_iqr": float(q75 - q25),
                "within_factor_2": float(np.mean(np.abs(ratio) <= np.log10(2.0))),
            }
    summary["importance_ess_median"] = float(np.median([r["importance_ess"] for r in rows]))
    for key in ("moves_cpu", "importance_cpu"):
        summary[f"{key}_median"] = float(np.median([r[key] for r in rows]))
    return summary


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=101)
    parser.add_argument("--min-delta", type=float, default=1e-4)
    parser.add_argument("--max-states", type=int, default=100)
    parser.add_argument("--reference-draws", type=int, default=100_000)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--json", help="write the per-state records and the summary here")
    args = parser.parse_args(argv)
    for name in ("episodes", "max_states", "reference_draws", "workers"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')}: expected an integer >= 1, got {getattr(args, name)}")
    start = time.time()
    with ProcessPoolExecutor(args.workers) as pool:
        jobs = [(args.seed, i, args.min_delta) for i in range(args.episodes)]
        states = [s for episode in pool.map(record, jobs) for s in episode][: args.max_states]
        if not states:
            parser.error(f"no Inject with claimed δ >= {args.min_delta:g} in {args.episodes} episodes")
        jobs = [(s, args.seed * 1_000_003 + k, args.reference_draws) for k, s in enumerate(states)]
        rows = list(pool.map(estimate, jobs))
    summary = summarise(rows) | {
        "seed": args.seed,
        "episodes": args.episodes,
        "wall_seconds": time.time() - start,
        "machine": machine_info(),
    }
    print(json.dumps(summary, indent=1))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"summary": summary, "states": rows}, fh, indent=1)
    return summary


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
