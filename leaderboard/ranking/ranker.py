"""The ranking itself: :func:`rank` orders the solvers of one compatible group of rows by their
per-scenario mean return, with the statistics, ties and constraint groups that
:mod:`leaderboard.ranking` defines."""

from __future__ import annotations

import dataclasses
import math
from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from ccsbench_core.ccs import CCSConfig
from ccsbench_core.ccs.model import constraint_spec
from ccsbench_core.metrics import constraint_summary
from ccsbench_core.pomdp import ConstraintSpec
from leaderboard.ranking.model import (
    Comparison,
    ConstraintStats,
    Improvement,
    Ranking,
    SolverStats,
)
from leaderboard.ranking.selection import latest, select_group
from leaderboard.ranking.statistics import (
    bootstrap_ci,
    bootstrap_weights,
    check_confidence,
    mean_std,
    wilson_interval,
)
from leaderboard.records import EpisodeRow

__all__ = ["BOOTSTRAP_SEED", "DEFAULT_BOOTSTRAP", "isolation_levels", "pomdp_constraint", "rank"]

#: Seed of the bootstrap Generator: fixed so that a report is reproducible from its rows.
BOOTSTRAP_SEED = 20220401
#: Number of bootstrap replicates by default.
DEFAULT_BOOTSTRAP = 10_000


# ---------------------------------------------------------------------------------------------------------
# per-solver figures


def _metric(row: EpisodeRow, name: str, fault_penalty: float = 0.0) -> float:
    """A metric of a scored row as float (NaN when absent or not a number), the fault penalty applied."""
    try:
        value = float(row.metrics.get(name, math.nan))
    except (TypeError, ValueError):
        return math.nan
    if row.fault is not None and name in _PENALIZED:
        value -= fault_penalty
    return value


_PENALIZED = ("return", "discounted_return")


def _per_scenario_means(
    rows: Sequence[EpisodeRow], scenarios: Sequence[int], fault_penalty: float
) -> np.ndarray:
    """m_s: the mean return of the scored episodes of each scenario (NaN where there is none)."""
    sums, counts = Counter(), Counter()
    for row in rows:
        value = _metric(row, "return", fault_penalty)
        if row.scored and math.isfinite(value):
            sums[row.key.scenario_index] += value
            counts[row.key.scenario_index] += 1
    return np.array([sums[s] / counts[s] if counts[s] else math.nan for s in scenarios])


@dataclass
class _Figures:
    """Unranked figures of one solver (before rank, ties and comparisons are known)."""

    solver: str
    rows: list[EpisodeRow]
    per_scenario: np.ndarray
    return_ci: tuple[float, float] = (math.nan, math.nan)
    constraint: ConstraintStats | None = None

    @property
    def scored(self) -> list[EpisodeRow]:
        return [r for r in self.rows if r.scored]

    @property
    def has_data(self) -> bool:
        return bool(np.isfinite(self.per_scenario).any())

    @property
    def return_mean(self) -> float:
        return float(np.nanmean(self.per_scenario)) if self.has_data else math.nan


def pomdp_constraint(pomdp_config: dict) -> ConstraintSpec | None:
    """The constraint of a stored row's POMDP config (None without a cost model)."""
    cost_model = pomdp_config.get("cost_model", "none")
    if cost_model == "none":
        return None
    config = CCSConfig(
        cost_model=cost_model,
        constraint_budget=float(pomdp_config["constraint_budget"]),
        discount=float(pomdp_config["discount"]),
    )
    return constraint_spec(config)


def _constraint_stats(
    spec: ConstraintSpec, rows: Sequence[EpisodeRow], confidence: float
) -> ConstraintStats | None:
    """:class:`ConstraintStats` of the scored rows that carry the constraint metrics (None if none do)."""
    names = ("discounted_cost", "constraint_exceeded")
    metrics = [
        {name: _metric(row, name) for name in names}
        for row in rows
        if row.scored and all(math.isfinite(_metric(row, name)) for name in names)
    ]
    if not metrics:
        return None
    summary = constraint_summary(spec, metrics, confidence)
    return ConstraintStats(
        kind=spec.kind,
        budget=spec.budgets[0],
        cost_mean=summary["mean_cost"][0],
        cost_se=summary["cost_se"][0],
        exceeded=summary["exceeded"],
        episodes=summary["episodes"],
        exceeded_fraction=summary["exceeded_fraction"],
        exceeded_ci=summary["exceeded_ci"],
        over_budget=summary["significantly_above"],
    )


def _per_decision(rows: Sequence[EpisodeRow], name: str) -> float:
    """Σ (episode mean of ``name`` × steps) / Σ steps over ``rows``: the mean per decision."""
    total = steps = 0.0
    for row in rows:
        mean, n = _metric(row, name), _metric(row, "steps")
        if math.isfinite(mean) and math.isfinite(n) and n > 0:
            total += mean * n
            steps += n
    return total / steps if steps else math.nan


def _largest_decision(rows: Sequence[EpisodeRow]) -> float:
    peaks = [p for r in rows if math.isfinite(p := _metric(r, "max_decision_seconds"))]
    return max(peaks) if peaks else math.nan


def _stats(
    figures: _Figures,
    rank: int,
    label: str,
    tied: bool,
    diff: Comparison | None,
    confidence: float,
    fault_penalty: float,
) -> SolverStats:
    scored = figures.scored
    metric = {name: [_metric(r, name, fault_penalty) for r in scored] for name in _EPISODE_METRICS}
    leaks = [v for v in metric["leaked"] if math.isfinite(v)]
    leaked = sum(1 for v in leaks if v >= 0.5)
    planner_errors = [r.planner_errors for r in figures.rows]  # each row's trajectory read once
    faults = Counter(r.fault for r in figures.rows if not r.ok)
    return SolverStats(
        solver=figures.solver,
        rank=rank,
        rank_label=label,
        tied=tied,
        episodes=len(figures.rows),
        completed=sum(1 for r in figures.rows if r.ok),
        scored=len(scored),
        scenarios=int(np.isfinite(figures.per_scenario).sum()),
        faults=dict(sorted(faults.items())),
        return_mean=figures.return_mean,
        return_ci=figures.return_ci,
        return_std=mean_std(metric["return"])[1],
        discounted_return_mean=mean_std(metric["discounted_return"])[0],
        discounted_return_std=mean_std(metric["discounted_return"])[1],
        leaked_episodes=leaked,
        leak_fraction=leaked / len(leaks) if leaks else math.nan,
        leak_ci=wilson_interval(leaked, len(leaks), confidence),
        trap_efficiency_mean=mean_std(metric["trap_efficiency"])[0],
        trap_efficiency_std=mean_std(metric["trap_efficiency"])[1],
        observations_mean=mean_std(metric["observations"])[0],
        observations_std=mean_std(metric["observations"])[1],
        observe_actions_mean=mean_std(metric["observe_actions"])[0],
        steps_mean=mean_std(metric["steps"])[0],
        mean_decision_seconds=_per_decision(scored, "mean_decision_seconds"),
        max_decision_seconds=_largest_decision(scored),
        mean_decision_cpu_seconds=_per_decision(scored, "mean_decision_cpu_seconds"),
        diff_to_above=diff,
        solver_names=tuple(sorted({r.solver_name for r in figures.rows})),
        versions=tuple(sorted({r.solver_version for r in figures.rows})),
        distributions=tuple(sorted({r.distribution for r in figures.rows})),
        constraint=figures.constraint,
        planner_error_episodes=sum(1 for n in planner_errors if n),
        planner_error_decisions=sum(planner_errors),
    )


_EPISODE_METRICS = (
    "return",
    "discounted_return",
    "leaked",
    "trap_efficiency",
    "observations",
    "observe_actions",
    "steps",
)


# ---------------------------------------------------------------------------------------------------------
# paired comparisons


def _paired(upper: np.ndarray, lower: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-scenario difference upper − lower and win indicator (1, ½, 0); NaN off the common scenarios."""
    diff = upper - lower
    wins = np.where(diff > 0, 1.0, np.where(diff < 0, 0.0, 0.5))
    wins[~np.isfinite(diff)] = math.nan
    return diff, wins


def _comparison_vectors(order: Sequence[_Figures]) -> tuple[np.ndarray, list[tuple[str, int, int]]]:
    """Columns to bootstrap: each solver's m_s, the difference of each neighbour pair, each pair's wins."""
    columns, labels = [], []
    for i, figures in enumerate(order):
        columns.append(figures.per_scenario)
        labels.append(("mean", i, i))
    for i in range(1, len(order)):
        columns.append(_paired(order[i - 1].per_scenario, order[i].per_scenario)[0])
        labels.append(("diff", i - 1, i))
    for i, j in ((i, j) for i in range(len(order)) for j in range(len(order)) if i != j):
        columns.append(_paired(order[i].per_scenario, order[j].per_scenario)[1])
        labels.append(("wins", i, j))
    return np.column_stack(columns), labels


def _improvement(order: Sequence[_Figures], vectors: np.ndarray, ci: np.ndarray, labels) -> Improvement:
    n = len(order)
    p = np.full((n, n), math.nan)
    low, high = p.copy(), p.copy()
    common = np.zeros((n, n), dtype=int)
    for k, (kind, i, j) in enumerate(labels):
        if kind != "wins":
            continue
        defined = np.isfinite(vectors[:, k])
        common[i, j] = int(defined.sum())
        if common[i, j]:
            p[i, j] = float(vectors[defined, k].mean())
        low[i, j], high[i, j] = ci[0, k], ci[1, k]
    return Improvement(
        solvers=tuple(f.solver for f in order),
        probability=_matrix(p),
        ci_low=_matrix(low),
        ci_high=_matrix(high),
        scenarios=tuple(tuple(int(v) for v in row) for row in common),
    )


def _matrix(a: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in a)


def _neighbour_comparisons(order, vectors, ci, labels) -> dict[int, Comparison]:
    out = {}
    for k, (kind, i, j) in enumerate(labels):
        if kind != "diff":
            continue
        defined = np.isfinite(vectors[:, k])
        out[j] = Comparison(
            upper=order[i].solver,
            lower=order[j].solver,
            mean=float(vectors[defined, k].mean()) if defined.any() else math.nan,
            ci_low=float(ci[0, k]),
            ci_high=float(ci[1, k]),
            scenarios=int(defined.sum()),
        )
    return out


def _ranks(order: Sequence[_Figures], diffs: dict[int, Comparison]) -> list[tuple[int, str, bool]]:
    """(rank, label, tied with the one above) per position; see "Rank and ties" in the module docstring."""
    tied = [False] * len(order)
    for i in range(1, len(order)):
        if _over_budget(order[i]) != _over_budget(order[i - 1]):
            tied[i] = False  # within budget and over budget are never tied
        elif order[i].has_data:
            tied[i] = not diffs[i].significant
        else:  # no data: tied only with other solvers without data
            tied[i] = not order[i - 1].has_data
    ranks: list[int] = []
    for i in range(len(order)):
        ranks.append(ranks[-1] if tied[i] else i + 1)
    sizes = Counter(ranks)
    return [(r, f"{r}=" if sizes[r] > 1 else str(r), t) for r, t in zip(ranks, tied, strict=True)]


def _over_budget(figures: _Figures) -> bool:
    return figures.constraint is not None and figures.constraint.over_budget


# ---------------------------------------------------------------------------------------------------------
# entry point


def rank(
    rows: Iterable[EpisodeRow],
    scenario_set: str | None = None,
    *,
    scenario_set_hash: str | None = None,
    n_bootstrap: int = DEFAULT_BOOTSTRAP,
    confidence: float = 0.95,
    seed: int = BOOTSTRAP_SEED,
    fault_penalty: float = 0.0,
    public_set: bool | None = None,
    secret_status: str = "",
    bounds: Sequence[float] | None = None,
    notes: Sequence[str] = (),
) -> Ranking:
    """Rank the solvers of one compatible group of ``rows`` (see the module docstring).

    ``scenario_set``: the set id to rank (default: the set of the most recently finished row);
    ``scenario_set_hash``: rank only rows of this content hash of the set (default: the hash of the most
    recent group of the set);
    ``n_bootstrap``: replicates B >= 2; ``confidence``: level of every interval, in (0, 1);
    ``seed``: seed of the bootstrap Generator; ``fault_penalty``: subtracted from the return of every
    episode a solver fault ended (finite, >= 0); ``public_set`` and ``secret_status`` are carried into
    the report (what kind of set was ranked, and whether the store's seed secret is still private);
    ``bounds``: the omniscient reference return of each scenario index of the set (optional), the ceiling
    that every solver's return is also reported against (over the scenarios where it has data);
    ``notes``: sentences the report adds to its provenance (which numbers are in-sample).
    """
    if not (isinstance(fault_penalty, int | float) and math.isfinite(fault_penalty) and fault_penalty >= 0):
        raise ValueError(f"fault_penalty: expected a finite number >= 0, got {fault_penalty!r}")
    if not isinstance(n_bootstrap, int) or n_bootstrap < 2:
        raise ValueError(f"n_bootstrap: expected an integer >= 2, got {n_bootstrap!r}")
    check_confidence(confidence)
    (name, set_hash, config_hash), group, excluded = select_group(list(rows), scenario_set, scenario_set_hash)
    # a canonical order of the rows makes every float sum, hence the report, independent of input order
    group = sorted(group, key=lambda r: (r.key.solver, r.key.scenario_index, r.key.repetition, r.finished_at))
    scenarios = sorted({r.key.scenario_index for r in group})
    by_solver: dict[str, list[EpisodeRow]] = defaultdict(list)
    for row in group:
        by_solver[row.key.solver].append(row)
    figures = [
        _Figures(s, rs, _per_scenario_means(rs, scenarios, fault_penalty)) for s, rs in by_solver.items()
    ]
    newest = latest(group)
    spec = pomdp_constraint(dict(newest.pomdp_config))
    if spec is not None:
        for f in figures:
            f.constraint = _constraint_stats(spec, f.rows, confidence)
    # within budget first (always, without a constraint), then by return
    with_data = sorted(
        (f for f in figures if f.has_data), key=lambda f: (_over_budget(f), -f.return_mean, f.solver)
    )
    order = with_data + sorted((f for f in figures if not f.has_data), key=lambda f: f.solver)

    weights = bootstrap_weights(len(scenarios), n_bootstrap, np.random.default_rng(seed))
    vectors, labels = _comparison_vectors(order)
    ci = bootstrap_ci(weights, vectors, confidence)
    for k, (kind, i, _) in enumerate(labels):
        if kind == "mean":
            order[i].return_ci = (float(ci[0, k]), float(ci[1, k]))
    diffs = _neighbour_comparisons(order, vectors, ci, labels)
    bound = np.array([bounds[s] for s in scenarios], dtype=float) if bounds is not None else None
    entries = tuple(
        _with_bound(_stats(f, r, label, tied, diffs.get(i), confidence, fault_penalty), f, bound)
        for i, (f, (r, label, tied)) in enumerate(zip(order, _ranks(order, diffs), strict=True))
    )
    return Ranking(
        scenario_set=name,
        scenario_set_hash=set_hash,
        config_hash=config_hash,
        n_scenarios=len(scenarios),
        n_rows=len(group),
        entries=entries,
        improvement=_improvement(order, vectors, ci, labels),
        excluded=tuple(excluded),
        confidence=float(confidence),
        n_bootstrap=n_bootstrap,
        bootstrap_seed=seed,
        latest_finished_at=newest.finished_at,
        pomdp_config=dict(newest.pomdp_config),
        fault_penalty=float(fault_penalty),
        public_set=public_set,
        secret_status=secret_status,
        omniscient_bound=float(np.mean(bound)) if bound is not None else math.nan,
        constraint_description=spec.description if spec is not None else "",
        isolation=isolation_levels(group),
        notes=tuple(notes),
    )


def isolation_levels(rows: Iterable[EpisodeRow]) -> tuple[tuple[str, int], ...]:
    """(what held the agents, number of episodes) over ``rows``, most frequent first: the row's
    ``machine["agent_isolation"]`` (sandbox and control groups), or for rows of stores written before it
    was recorded their ``agent_sandbox`` and "control groups not recorded"."""
    counts: dict[str, int] = defaultdict(int)
    for row in rows:
        level = row.machine.get("agent_isolation")
        if not level and row.machine.get("agent_sandbox"):
            level = f"{row.machine['agent_sandbox']}; control groups not recorded"
        counts[str(level or "not recorded (the agent never started)")] += 1
    return tuple(sorted(counts.items(), key=lambda item: (-item[1], item[0])))


def _with_bound(entry: SolverStats, figures: _Figures, bound: np.ndarray | None) -> SolverStats:
    """The entry with its return as a fraction of the omniscient bound over the scenarios it has data on."""
    if bound is None or not figures.has_data:
        return entry
    defined = np.isfinite(figures.per_scenario)
    ceiling = float(np.mean(bound[defined]))
    fraction = entry.return_mean / ceiling if ceiling > 0 else math.nan
    return dataclasses.replace(entry, return_fraction_of_bound=fraction)
