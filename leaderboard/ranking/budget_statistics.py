"""Budget profiles: one solver's return, leak fraction and trap efficiency as a function of its planning
budget, with paired comparisons between consecutive budgets (``ccsbench profile``).

Input: the stored ``EpisodeRow`` records of one solver string played at budgets b_1 < ... < b_K, each
budget a leaderboard entry of its own, named by a budget label (``pomcpow-sir@tree_queries=300``, see
``leaderboard.runner.split_budget_label``). Only rows of one scenario set content hash and one POMDP
config hash are used, and the statistics follow the ranking's (:mod:`leaderboard.ranking`):

* every episode counts: a scored row (completed, or ended by a fault of the solver, scoring what was
  played up to the fault) takes part; an infrastructure fault takes part in nothing;
* per budget b and metric x (``return``, ``leaked`` as 0/1, ``trap_efficiency``): the per-scenario mean
  m_s(b) over the scored repetitions of scenario s (NaN where there is none); the reported mean is the
  mean of m_s(b) over the scenarios, with a percentile bootstrap CI over scenarios (for ``return`` this
  is the ranking's ``return_mean`` and ``return_ci``);
* the leak fraction k / n over the scored episodes, with the Wilson score interval;
* the change from the previous budget: d_s = m_s(b_k) − m_s(b_{k−1}) (0 when within rounding,
  :data:`TIE_TOLERANCE`) over the scenarios where both budgets have a scored episode (the episodes of
  one store share seeds, so scenario s is the same truth and the same observation noise at every
  budget: common random numbers), its mean and paired percentile bootstrap CI; it is *significant*
  when the CI excludes 0;
* one bootstrap weight matrix (B multinomial resamples of the S scenarios, ``bootstrap_weights``) serves
  every budget, metric and change, so they are resampled jointly, with the ranking's fixed seed by
  default: the same rows always give the same profile;
* ``mean_decision_cpu_seconds``: Σ (episode mean CPU per decision × steps) / Σ steps, the CPU measured
  by the environment over the agent's process tree (what a budget actually cost).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from leaderboard.ranking import BOOTSTRAP_SEED, DEFAULT_BOOTSTRAP
from leaderboard.ranking.statistics import bootstrap_ci, bootstrap_weights, check_confidence, wilson_interval
from leaderboard.records import EpisodeRow

__all__ = ["BUDGET_KINDS", "PROFILE_METRICS", "BudgetPoint", "BudgetProfile", "Change", "budget_profile"]

#: The budget limits a profile can vary (``ccsbench_core.agent.Budget``).
BUDGET_KINDS = ("tree_queries", "cpu_seconds")
#: Per-episode metrics of a profile, with the per-scenario means compared between budgets.
PROFILE_METRICS = ("return", "leaked", "trap_efficiency")


@dataclass(frozen=True)
class Change:
    """Paired change of a metric's per-scenario mean from the previous budget to this one (this − previous)
    over their common scenarios, with its paired percentile bootstrap CI."""

    mean: float
    ci_low: float
    ci_high: float
    scenarios: int

    @property
    def significant(self) -> bool:
        """True when the CI excludes 0 (a NaN CI is not significant)."""
        return bool(self.ci_low > 0 or self.ci_high < 0)


@dataclass(frozen=True)
class BudgetPoint:
    """The figures of one budget of a profile (definitions: the module docstring)."""

    budget: float
    solver: str  # the entry's solver string with its budget label
    episodes: int
    completed: int
    scored: int
    scenarios: int
    faults: dict[str, int]
    return_mean: float
    return_ci: tuple[float, float]
    leaked_episodes: int
    leak_episodes: int
    leak_fraction: float
    leak_ci: tuple[float, float]
    leak_mean_ci: tuple[float, float]  # bootstrap CI of the mean of the per-scenario leak fractions
    trap_efficiency_mean: float
    trap_efficiency_ci: tuple[float, float]
    mean_decision_cpu_seconds: float
    changes: dict[str, Change] = field(default_factory=dict)  # metric -> change from the previous budget


@dataclass(frozen=True)
class BudgetProfile:
    """A solver's figures at each budget, in increasing budget order."""

    solver: str
    kind: str
    scenario_set: str
    scenario_set_hash: str
    config_hash: str
    n_scenarios: int
    n_rows: int
    confidence: float
    n_bootstrap: int
    bootstrap_seed: int
    points: tuple[BudgetPoint, ...]

    def to_rows(self) -> list[dict[str, Any]]:
        """One flat record per budget (CSV and JSON): every figure, the changes as ``delta_<metric>_*``."""
        out = []
        for point in self.points:
            record = {
                "solver": self.solver,
                "budget_kind": self.kind,
                "budget": point.budget,
                "entry": point.solver,
                "episodes": point.episodes,
                "completed": point.completed,
                "scored": point.scored,
                "scenarios": point.scenarios,
                "faults": sum(point.faults.values()),
                "return_mean": point.return_mean,
                "return_ci_low": point.return_ci[0],
                "return_ci_high": point.return_ci[1],
                "leaked_episodes": point.leaked_episodes,
                "leak_fraction": point.leak_fraction,
                "leak_ci_low": point.leak_ci[0],
                "leak_ci_high": point.leak_ci[1],
                "trap_efficiency_mean": point.trap_efficiency_mean,
                "trap_efficiency_ci_low": point.trap_efficiency_ci[0],
                "trap_efficiency_ci_high": point.trap_efficiency_ci[1],
                "mean_decision_cpu_seconds": point.mean_decision_cpu_seconds,
            }
            for metric in PROFILE_METRICS:
                change = point.changes.get(metric)
                values = asdict(change) if change is not None else dict.fromkeys(asdict(_NO_CHANGE))
                record |= {f"delta_{metric}_{name}": value for name, value in values.items()}
            out.append(record)
        return out


_NO_CHANGE = Change(math.nan, math.nan, math.nan, 0)


def _value(row: EpisodeRow, metric: str) -> float:
    """A metric of a row as float, NaN when absent or not a number; ``leaked`` as the 0/1 indicator."""
    try:
        value = float(row.metrics.get(metric, math.nan))
    except (TypeError, ValueError):
        return math.nan
    if metric == "leaked" and math.isfinite(value):
        return 1.0 if value >= 0.5 else 0.0
    return value


def _per_scenario(rows: Sequence[EpisodeRow], metric: str, scenarios: Sequence[int]) -> np.ndarray:
    """m_s: the mean of ``metric`` over the scored rows of each scenario (NaN where there is none)."""
    values: dict[int, list[float]] = {}
    for row in rows:
        value = _value(row, metric)
        if row.scored and math.isfinite(value):
            values.setdefault(row.key.scenario_index, []).append(value)
    return np.array([sum(values[s]) / len(values[s]) if s in values else math.nan for s in scenarios])


def _nanmean(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(finite.mean()) if finite.size else math.nan


#: Relative size below which a per-scenario difference is rounding noise, a tie.
TIE_TOLERANCE = 1e-9


def _difference(upper: np.ndarray, lower: np.ndarray) -> np.ndarray:
    """d_s = upper_s − lower_s, with differences within rounding (|d_s| <= TIE_TOLERANCE · max(1, |upper_s|,
    |lower_s|)) set to 0: two episodes that played the same rewards in another order are a tie, and a
    CI made of rounding noise must not exclude 0."""
    diff = upper - lower
    scale = np.maximum(1.0, np.maximum(np.abs(upper), np.abs(lower)))
    with np.errstate(invalid="ignore"):
        return np.where(np.abs(diff) <= TIE_TOLERANCE * scale, 0.0, diff)


def _per_decision_cpu(rows: Sequence[EpisodeRow]) -> float:
    total = steps = 0.0
    for row in rows:
        mean, n = _value(row, "mean_decision_cpu_seconds"), _value(row, "steps")
        if row.scored and math.isfinite(mean) and math.isfinite(n) and n > 0:
            total += mean * n
            steps += n
    return total / steps if steps else math.nan


def _check_budgets(kind: str, budgets: Sequence[float]) -> None:
    if kind not in BUDGET_KINDS:
        raise ValueError(f"kind: expected one of {', '.join(BUDGET_KINDS)}, got {kind!r}")
    if not budgets:
        raise ValueError("budgets: expected at least one budget")
    if list(budgets) != sorted(set(budgets)):
        raise ValueError(f"budgets: expected distinct budgets in increasing order, got {list(budgets)}")


def budget_profile(
    rows: Iterable[EpisodeRow],
    solver: str,
    kind: str,
    budgets: Mapping[float, str],
    *,
    scenario_set_hash: str,
    config_hash: str,
    n_bootstrap: int = DEFAULT_BOOTSTRAP,
    confidence: float = 0.95,
    seed: int = BOOTSTRAP_SEED,
) -> BudgetProfile:
    """The profile of ``solver`` from the stored ``rows`` (see the module docstring).

    ``budgets``: budget value -> the entry's solver string (its key in the store), in increasing order;
    ``kind``: the limit varied (:data:`BUDGET_KINDS`); only rows of those entries with the given scenario
    set content hash and POMDP config hash are used (a ValueError when there are none);
    ``n_bootstrap`` >= 2 replicates with ``seed``; ``confidence`` in (0, 1) for every interval.
    """
    _check_budgets(kind, list(budgets))
    check_confidence(confidence)
    if not isinstance(n_bootstrap, int) or n_bootstrap < 2:
        raise ValueError(f"n_bootstrap: expected an integer >= 2, got {n_bootstrap!r}")
    entries = set(budgets.values())
    selected = [
        r
        for r in rows
        if r.key.solver in entries
        and r.key.scenario_set_hash == scenario_set_hash
        and r.config_hash == config_hash
    ]
    if not selected:
        raise ValueError(
            f"rows: no stored episodes of {', '.join(sorted(entries))} with scenario set hash "
            f"{scenario_set_hash[:12]} and config hash {config_hash[:12]}"
        )
    # a canonical order makes every float sum, hence the profile, independent of the input order
    selected.sort(key=lambda r: (r.key.solver, r.key.scenario_index, r.key.repetition, r.finished_at))
    scenarios = sorted({r.key.scenario_index for r in selected})
    by_entry = {text: [r for r in selected if r.key.solver == text] for text in budgets.values()}
    vectors = {
        (budget, metric): _per_scenario(by_entry[text], metric, scenarios)
        for budget, text in budgets.items()
        for metric in PROFILE_METRICS
    }
    order = list(budgets)
    columns = list(vectors.values())
    pairs = [(order[i - 1], order[i], metric) for i in range(1, len(order)) for metric in PROFILE_METRICS]
    columns += [_difference(vectors[upper, metric], vectors[lower, metric]) for lower, upper, metric in pairs]
    weights = bootstrap_weights(len(scenarios), n_bootstrap, np.random.default_rng(seed))
    ci = bootstrap_ci(weights, np.column_stack(columns), confidence)
    interval = {key: (float(ci[0, k]), float(ci[1, k])) for k, key in enumerate(vectors)}
    changes: dict[float, dict[str, Change]] = {budget: {} for budget in order}
    for k, (_, upper, metric) in enumerate(pairs, start=len(vectors)):
        diff = columns[k]
        defined = np.isfinite(diff)
        changes[upper][metric] = Change(_nanmean(diff), float(ci[0, k]), float(ci[1, k]), int(defined.sum()))
    points = tuple(
        _point(budget, text, by_entry[text], vectors, interval, changes[budget], confidence)
        for budget, text in budgets.items()
    )
    return BudgetProfile(
        solver=solver,
        kind=kind,
        scenario_set=selected[0].key.scenario_set,
        scenario_set_hash=scenario_set_hash,
        config_hash=config_hash,
        n_scenarios=len(scenarios),
        n_rows=len(selected),
        confidence=float(confidence),
        n_bootstrap=n_bootstrap,
        bootstrap_seed=seed,
        points=points,
    )


def _point(
    budget: float,
    text: str,
    rows: Sequence[EpisodeRow],
    vectors: Mapping[tuple[float, str], np.ndarray],
    interval: Mapping[tuple[float, str], tuple[float, float]],
    changes: dict[str, Change],
    confidence: float,
) -> BudgetPoint:
    scored = [r for r in rows if r.scored]
    leaks = [v for r in scored if math.isfinite(v := _value(r, "leaked"))]
    leaked = int(sum(leaks))
    return BudgetPoint(
        budget=budget,
        solver=text,
        episodes=len(rows),
        completed=sum(1 for r in rows if r.ok),
        scored=len(scored),
        scenarios=int(np.isfinite(vectors[budget, "return"]).sum()),
        faults=dict(sorted(Counter(r.fault for r in rows if r.fault is not None).items())),
        return_mean=_nanmean(vectors[budget, "return"]),
        return_ci=interval[budget, "return"],
        leaked_episodes=leaked,
        leak_episodes=len(leaks),
        leak_fraction=leaked / len(leaks) if leaks else math.nan,
        leak_ci=wilson_interval(leaked, len(leaks), confidence),
        leak_mean_ci=interval[budget, "leaked"],
        trap_efficiency_mean=_nanmean(vectors[budget, "trap_efficiency"]),
        trap_efficiency_ci=interval[budget, "trap_efficiency"],
        mean_decision_cpu_seconds=_per_decision_cpu(rows),
        changes=changes,
    )
