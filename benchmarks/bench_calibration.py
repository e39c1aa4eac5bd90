"""Calibration of the CCS belief updaters, measured by the probability integral transform (PIT).

Run: ``.venv/bin/python benchmarks/bench_calibration.py --histories 60 --particles 200 --seed 0 --json OUT``.

For each history the true θ is drawn from the prior and a policy (cycled over ``POLICIES``) acts on the
true state. At each time point t of ``TIME_POINTS`` the belief b_t of every updater is compared with the
truth: for a scalar q (remaining capacity of the state, and each component of θ), with the belief's N
particles q_1..q_N, the randomised PIT is

    u = (#{q_i < q*} + V·(#{q_i = q*} + 1)) / (N + 1),   V ~ U(0, 1),

which is exactly Uniform(0, 1) when the truth and the particles are exchangeable, i.e. when the particles
are i.i.d. draws of the exact posterior (the truth is a draw of it, given the history). Reported: coverage
of the central 50/90/98% intervals (|u - 1/2| <= p/2), the fractions u < 0.01, u < 0.05, and u < 1/(N+1)
("below every particle", nominal 1/(N+1)). The reference is self-normalised importance sampling from
the prior (``--reference-draws`` θ ~ p0 weighted by exp(history_loglik)), whose PIT is the weighted CDF
at the truth (ties randomised); it is used where its ESS >= ``--min-reference-ess``.

Updaters: the new :class:`~ccsbench_core.beliefs.SMCPosterior` (N = ``--particles``), the paper's SIR
(:class:`~ccsbench_core.beliefs.SIRFilter` at its defaults, N = 200) and the bootstrap filter
(N = ``--bootstrap-particles``). SIR and bootstrap are sequential and run every step; the SMC rebuilds
the posterior from the prior over the whole history, so it is run at the time points only (its result
does not depend on the previous particles). Update CPU time (``time.process_time``) per call is
reported as median and p99.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Hashable
from typing import Any

import numpy as np

from ccsbench_core.beliefs import (
    BootstrapFilter,
    ParticleBelief,
    SIRFilter,
    SMCPosterior,
    effective_sample_size,
    normalised_log_weights,
)
from ccsbench_core.ccs import Drill, Inject, Observe, SpillpointPOMDP, Stop

QUANTITIES = ("capacity", "lobe", "center", "elev", "porosity")
TIME_POINTS = (1, 2, 4, 6, 9)  # after that many steps (those beyond a history's length are skipped)
LEVELS = (0.5, 0.9, 0.98)
History = list[tuple[Hashable, Hashable]]


# ---------------------------------------------------------------------------------------------------------
# policies: a function of (step index, last observation, rng) -> action, on the true state


def _policies(pomdp: SpillpointPOMDP) -> dict[str, Callable[[int, Any, np.random.Generator], Hashable]]:
    cfg = pomdp.config
    seven = next(c for c in cfg.observation_configurations if len(c) == 7)
    three = next(c for c in cfg.observation_configurations if len(c) == 3)
    hi, lo = Inject(max(cfg.injection_rates)), Inject(min(cfg.injection_rates))
    drills = cfg.drill_locations

    def early_stop(k: int, obs: Any, rng: np.random.Generator) -> Hashable:
        return [Drill(float(rng.choice(drills))), lo, Observe(three), Stop()][k]

    def aggressive(k: int, obs: Any, rng: np.random.Generator) -> Hashable:
        return Drill(float(rng.choice(drills))) if k == 0 else hi

    heavy = [lo, Observe(seven), Observe(three), hi, Observe(seven), Observe(seven), lo, Observe(seven)]

    def observation_heavy(k: int, obs: Any, rng: np.random.Generator) -> Hashable:
        return Drill(float(rng.choice(drills))) if k == 0 else heavy[k - 1]

    def drill_then_alternate(k: int, obs: Any, rng: np.random.Generator) -> Hashable:
        return Drill(0.5) if k == 0 else (hi if k % 2 == 1 else Observe(seven))

    return {
        "early-stop": early_stop,
        "aggressive": aggressive,
        "observation-heavy": observation_heavy,
        "drill-0.5-alternate": drill_then_alternate,
    }


def generate_history(
    pomdp: SpillpointPOMDP, policy: Callable, rng: np.random.Generator, max_steps: int = 9
) -> tuple[np.ndarray, History, list[Any]]:
    """True θ ~ p0, the history of ``policy`` on it (Stop after a leak), the true state after each step."""
    theta = pomdp.sample_prior_params(rng, 1)[0]
    state = pomdp.state_from_realization(*theta)
    history: History = []
    states = [state]
    for k in range(max_steps):
        action = Stop() if history and history[-1][1].leak else policy(k, None, rng)
        step = pomdp.gen(state, action, rng)
        history.append((action, step.observation))
        state = step.next_state
        states.append(state)
        if pomdp.is_terminal(state):
            break
    return theta, history, states


# ---------------------------------------------------------------------------------------------------------
# PIT


def pit(
    values: np.ndarray, truth: float, rng: np.random.Generator, weights: np.ndarray | None = None
) -> float:
    """Randomised PIT of ``truth`` under the (weighted) sample ``values`` (module docstring)."""
    values = np.asarray(values, dtype=float)
    if weights is None:
        less, equal = int(np.sum(values < truth)), int(np.sum(values == truth))
        return (less + rng.uniform() * (equal + 1)) / (values.size + 1)
    w = np.asarray(weights, dtype=float) / np.sum(weights)
    return float(w[values < truth].sum() + rng.uniform() * w[values == truth].sum())


def cluster_se(x: np.ndarray, groups: np.ndarray) -> float:
    """Standard error of mean(x) when the values of one group (history) may be correlated:
    √(Σ_g (Σ_{i∈g} (x_i - x̄))²) / n (the cluster-robust sandwich estimate)."""
    resid = np.asarray(x, dtype=float) - np.mean(x)
    _, inverse = np.unique(groups, return_inverse=True)
    return float(math.sqrt(np.sum(np.bincount(inverse, weights=resid) ** 2)) / resid.size)


def summarise(u: np.ndarray, n: int | None, groups: np.ndarray | None = None) -> dict[str, float]:
    """Coverage of the central intervals and tail fractions of PIT values ``u`` (n: particles, or None);
    with ``groups`` (the history of each value) also the cluster-robust standard errors of the coverages."""
    u = np.asarray(u, dtype=float)
    out: dict[str, float] = {"cases": int(u.size)}
    for level in LEVELS:
        inside = np.abs(u - 0.5) <= level / 2
        out[f"cov{round(100 * level)}"] = float(np.mean(inside))
        if groups is not None and u.size:
            out[f"se{round(100 * level)}"] = cluster_se(inside.astype(float), groups)
    out["below1"] = float(np.mean(u < 0.01))
    out["below5"] = float(np.mean(u < 0.05))
    out["below_all"] = float(np.mean(u < 1.0 / (n + 1))) if n else math.nan
    out["nominal_below_all"] = 1.0 / (n + 1) if n else math.nan
    ecdf = np.sort(u)
    k = np.arange(1, u.size + 1) / u.size
    out["ks"] = float(max(np.max(k - ecdf), np.max(ecdf - (k - 1.0 / u.size)))) if u.size else math.nan
    return out


# ---------------------------------------------------------------------------------------------------------
# updaters and the reference


def _quantities(pomdp: SpillpointPOMDP, states: list[Any]) -> dict[str, np.ndarray]:
    params = np.array([s.params for s in states], dtype=float)
    out = {"capacity": np.array([pomdp.remaining_capacity(s) for s in states])}
    for j, name in enumerate(QUANTITIES[1:]):
        out[name] = params[:, j]
    return out


def reference_pit(
    pomdp: SpillpointPOMDP, history: History, truth: dict[str, float], draws: int, rng: np.random.Generator
) -> tuple[dict[str, float], float]:
    """PIT of the truth under the prior-IS reference posterior with ``draws`` prior samples, and its ESS."""
    theta = pomdp.sample_prior_params(rng, draws)
    w = normalised_log_weights(pomdp.history_loglik(theta, history))
    ess = effective_sample_size(w)
    if ess == 0.0:
        return {}, 0.0
    # capacity needs a state per sample: the heaviest samples holding all but 1e-6 of the weight (<= 5000)
    order = np.argsort(w)[::-1]
    keep = order[: min(5000, int(np.searchsorted(np.cumsum(w[order]), 1.0 - 1e-6)) + 1)]
    states = pomdp.states_from_params(theta[keep], history)
    q = _quantities(pomdp, states)
    return {name: pit(q[name], truth[name], rng, w[keep]) for name in QUANTITIES}, ess


def _cpu(fn: Callable[[], ParticleBelief]) -> tuple[ParticleBelief, float]:
    start = time.process_time()
    out = fn()
    return out, time.process_time() - start


def evaluate_history(
    pomdp: SpillpointPOMDP,
    policy: Callable,
    seed: tuple[int, ...],
    updaters: dict[str, Any],
    reference_draws: int,
) -> dict[str, Any]:
    """PIT values of every updater and the reference at each time point of one generated history."""
    rng = np.random.default_rng([*seed, 0])
    theta, history, states = generate_history(pomdp, policy, rng)
    points = [t for t in TIME_POINTS if t <= len(history)]
    if len(history) not in points:
        points.append(len(history))
    record: dict[str, Any] = {"theta": theta.tolist(), "steps": len(history), "points": points}
    truths = {t: _quantities(pomdp, [states[t]]) for t in points}
    truths = {t: {k: float(v[0]) for k, v in q.items()} for t, q in truths.items()}
    pit_rng = np.random.default_rng([*seed, 1])
    for k, (name, updater) in enumerate(updaters.items()):
        urng = np.random.default_rng([*seed, 2, k])
        belief = updater.initial_belief(urng)
        times, pits = [], {}
        if isinstance(updater, SMCPosterior) and updater.mode == "prior":  # from the prior: time points only
            for t in points:
                prefix = ParticleBelief.uniform(belief.particles, tuple(history[: t - 1]))
                b, cpu = _cpu(lambda u=updater, p=prefix, t=t, g=urng: u.update(p, *history[t - 1], g))
                times.append(cpu)
                pits[t] = _quantities(pomdp, list(b.particles))
        else:
            for t, (a, o) in enumerate(history, start=1):
                belief, cpu = _cpu(lambda u=updater, b=belief, a=a, o=o, g=urng: u.update(b, a, o, g))
                times.append(cpu)
                if t in points:
                    pits[t] = _quantities(pomdp, list(belief.particles))
        record[name] = {
            "cpu": times,
            "pit": {t: {q: pit(pits[t][q], truths[t][q], pit_rng) for q in QUANTITIES} for t in points},
            "n": updater.n_particles,
        }
    if reference_draws == 0:  # no reference for this history (``--reference-every``)
        record["reference"] = None
        return record
    ref_rng = np.random.default_rng([*seed, 3])
    ref: dict[str, Any] = {"pit": {}, "ess": {}}
    for t in points:
        ref["pit"][t], ref["ess"][t] = reference_pit(pomdp, history[:t], truths[t], reference_draws, ref_rng)
    record["reference"] = ref
    return record


# ---------------------------------------------------------------------------------------------------------
# report


def aggregate(records: list[dict[str, Any]], names: list[str], min_ess: float) -> dict[str, Any]:
    """Calibration summary per updater and quantity, the reference on its usable cases, CPU per updater."""
    out: dict[str, Any] = {"calibration": {}, "cpu": {}}
    for name in names:
        n = records[0][name]["n"]
        groups = np.array([h for h, r in enumerate(records) for _ in r["points"]])
        for q in QUANTITIES:
            u = [r[name]["pit"][t][q] for r in records for t in r["points"]]
            out["calibration"][f"{name}|{q}"] = summarise(np.array(u), n, groups)
        cpu = np.array([c for r in records for c in r[name]["cpu"]])
        out["cpu"][name] = {
            "updates": int(cpu.size),
            "median": float(np.median(cpu)),
            "p99": float(np.percentile(cpu, 99)),
            "max": float(cpu.max()),
        }
    referenced = [r for r in records if r["reference"] is not None]
    usable = [(r, t) for r in referenced for t in r["points"] if r["reference"]["ess"][t] >= min_ess]
    ess_all = np.array([r["reference"]["ess"][t] for r in referenced for t in r["points"]])
    out["reference"] = {
        "histories": len(referenced),
        "cases": int(ess_all.size),
        "usable_cases": len(usable),
        "ess_median": float(np.median(ess_all)),
        "ess_min": float(ess_all.min()),
        "min_ess": min_ess,
    }
    index = {id(r): h for h, r in enumerate(records)}
    groups = np.array([index[id(r)] for r, _ in usable])
    out["paired"] = {}
    for q in QUANTITIES:
        ref_u = np.array([r["reference"]["pit"][t][q] for r, t in usable])
        out["calibration"][f"reference|{q}"] = summarise(ref_u, None, groups)
        for name in names[:1]:
            u = np.array([r[name]["pit"][t][q] for r, t in usable])
            out["calibration"][f"{name} (reference cases)|{q}"] = summarise(u, records[0][name]["n"], groups)
        for name in names:
            u = np.array([r[name]["pit"][t][q] for r, t in usable])
            row: dict[str, float] = {
                "cases": int(u.size),
                "mean_abs_pit_diff": float(np.mean(np.abs(u - ref_u))),
            }
            for level in LEVELS:
                diff = (np.abs(u - 0.5) <= level / 2).astype(float) - (np.abs(ref_u - 0.5) <= level / 2)
                row[f"dcov{round(100 * level)}"] = float(np.mean(diff))
                row[f"se{round(100 * level)}"] = cluster_se(diff, groups) if u.size else math.nan
            out["paired"][f"{name}|{q}"] = row
    out["by_policy"] = by_policy(records, names)
    return out


def by_policy(records: list[dict[str, Any]], names: list[str]) -> dict[str, Any]:
    """Per policy and updater: coverages of all PIT values pooled over the quantities, and CPU per update."""
    out: dict[str, Any] = {}
    for policy in dict.fromkeys(r.get("policy", "?") for r in records):
        rs = [r for r in records if r.get("policy", "?") == policy]
        for name in names:
            u = np.array([r[name]["pit"][t][q] for r in rs for t in r["points"] for q in QUANTITIES])
            cpu = np.array([c for r in rs for c in r[name]["cpu"]])
            out[f"{policy}|{name}"] = summarise(u, rs[0][name]["n"]) | {
                "histories": len(rs),
                "cpu_median": float(np.median(cpu)),
                "cpu_p99": float(np.percentile(cpu, 99)),
            }
    return out


def markdown(summary: dict[str, Any]) -> str:
    """The calibration and timing tables in Markdown."""
    lines = [
        "| updater | quantity | cases | 50% | 90% | 98% | u<1% | u<5% | below all (nominal) | KS |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for key, s in summary["calibration"].items():
        name, q = key.split("|")
        below = "—" if math.isnan(s["below_all"]) else f"{s['below_all']:.3f} ({s['nominal_below_all']:.3f})"
        cov = " | ".join(
            f"{s[f'cov{k}']:.3f}" + (f" ± {s[f'se{k}']:.3f}" if f"se{k}" in s else "") for k in (50, 90, 98)
        )
        lines.append(
            f"| {name} | {q} | {s['cases']} | {cov} | {s['below1']:.3f} | {s['below5']:.3f} | {below} | "
            f"{s['ks']:.3f} |"
        )
    if summary.get("paired"):
        lines += [
            "",
            "Paired with the reference on its cases: coverage(updater) - coverage(reference), "
            "± cluster-robust "
            "standard error by history, and the mean |u(updater) - u(reference)| of the PIT values.",
            "",
            "| updater | quantity | cases | Δ50% | Δ90% | Δ98% | mean abs PIT diff |",
            "|---|---|---:|---:|---:|---:|---:|",
        ]
        for key, s in summary["paired"].items():
            name, q = key.split("|")
            d = " | ".join(f"{s[f'dcov{k}']:+.3f} ± {s[f'se{k}']:.3f}" for k in (50, 90, 98))
            lines.append(f"| {name} | {q} | {s['cases']} | {d} | {s['mean_abs_pit_diff']:.3f} |")
    if "by_policy" in summary:
        lines += [
            "",
            "| policy | updater | histories | PIT values | 50% | 90% | 98% | CPU median (s) | CPU p99 (s) |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for key, s in summary["by_policy"].items():
            policy, name = key.split("|")
            lines.append(
                f"| {policy} | {name} | {s['histories']} | {s['cases']} | {s['cov50']:.3f} | "
                f"{s['cov90']:.3f} | {s['cov98']:.3f} | {s['cpu_median']:.3f} | {s['cpu_p99']:.3f} |"
            )
    lines += [
        "",
        "| updater | updates | CPU median (s) | CPU p99 (s) | CPU max (s) |",
        "|---|---:|---:|---:|---:|",
    ]
    for name, c in summary["cpu"].items():
        lines.append(f"| {name} | {c['updates']} | {c['median']:.3f} | {c['p99']:.3f} | {c['max']:.3f} |")
    ref = summary["reference"]
    n = next(iter(summary["calibration"].values()))["cases"]
    se = ", ".join(f"{round(100 * p)}%: {math.sqrt(p * (1 - p) / n):.3f}" for p in LEVELS)
    lines += [
        "",
        f"Binomial standard error of a coverage over {n} independent cases: {se} (the time points of "
        "one history are correlated; the ± in the table are cluster-robust standard errors by history).",
        f"Reference (on {ref.get('histories', '?')} histories): {ref['usable_cases']} of {ref['cases']} "
        f"cases with ESS >= {ref['min_ess']:g} "
        f"(ESS median {ref['ess_median']:.0f}, min {ref['ess_min']:.1f}).",
    ]
    return "\n".join(lines)


def _int_keys(record: dict[str, Any]) -> dict[str, Any]:
    """A record read back from JSON: time-point keys as ints again."""
    for value in record.values():
        if isinstance(value, dict):
            for key in ("pit", "ess"):
                if key in value:
                    value[key] = {int(t): v for t, v in value[key].items()}
    return record


def machine_info() -> dict[str, Any]:
    return {
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "cpu_count": os.cpu_count(),
        "load_average": list(os.getloadavg()),
        "processor": platform.processor() or platform.machine(),
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--histories", type=int, default=40)
    parser.add_argument("--particles", type=int, default=200, help="N of the SMC updater")
    parser.add_argument("--bootstrap-particles", type=int, default=2000)
    parser.add_argument("--reference-draws", type=int, default=100_000)
    parser.add_argument("--min-reference-ess", type=float, default=200.0)
    parser.add_argument(
        "--reference-every", type=int, default=1, help="the reference on every K-th history only (K >= 1)"
    )
    parser.add_argument("--updaters", default="smc,sir,bootstrap", help="comma-separated subset")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="write the summary and every record here")
    parser.add_argument("--report", default=None, help="print the tables of a saved --json run and exit")
    args = parser.parse_args(argv)
    if args.report:
        with open(args.report) as f:
            saved = json.load(f)
        records = [_int_keys(r) for r in saved["records"]]
        names = list(saved["summary"]["cpu"])
        summary = aggregate(records, names, saved["summary"]["reference"]["min_ess"])
        summary["run"] = saved["summary"]["run"]
        print(markdown(summary))
        return summary
    if args.reference_every < 1:
        parser.error(f"--reference-every: expected an integer >= 1, got {args.reference_every}")
    pomdp = SpillpointPOMDP()
    factories = {
        "smc": lambda: SMCPosterior(pomdp, n_particles=args.particles),
        "smc-incremental": lambda: SMCPosterior(pomdp, n_particles=args.particles, mode="incremental"),
        "sir": lambda: SIRFilter(pomdp, n_particles=200),
        "bootstrap": lambda: BootstrapFilter(pomdp, n_particles=args.bootstrap_particles),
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
        draws = args.reference_draws if h % args.reference_every == 0 else 0
        record = evaluate_history(pomdp, policies[pname], (args.seed, h), updaters, draws)
        record["policy"] = pname
        records.append(record)
        print(
            f"history {h + 1}/{args.histories} ({pname}, {record['steps']} steps): "
            f"{time.process_time() - start_cpu:.0f} s CPU",
            file=sys.stderr,
            flush=True,
        )
    summary = aggregate(records, names, args.min_reference_ess)
    summary["run"] = {
        "command": " ".join(
            ["benchmarks/bench_calibration.py", *(argv if argv is not None else sys.argv[1:])]
        ),
        "histories": args.histories,
        "cpu_seconds": time.process_time() - start_cpu,
        "wall_seconds": time.perf_counter() - start_wall,
        "machine": machine_info() | {"load_average_start": load_start},
        "particles": {n: u.n_particles for n, u in updaters.items()},
        "reference_draws": args.reference_draws,
        "reference_every": args.reference_every,
        "policies": policy_names,
        "time_points": list(TIME_POINTS),
    }
    print(markdown(summary))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"summary": summary, "records": records}, f, indent=1, default=str)
    return summary


if __name__ == "__main__":
    main()
