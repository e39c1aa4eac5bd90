"""The ranking's data model: per-solver figures, comparisons, exclusions and the whole Ranking, with their
flat (CSV) and JSON forms (definitions: the docstring of :mod:`leaderboard.ranking`)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from leaderboard.records import FAULT_KINDS, INFRASTRUCTURE_FAULTS, EpisodeRow

__all__ = [
    "COLUMNS",
    "CONSTRAINT_COLUMNS",
    "Comparison",
    "ConstraintStats",
    "Exclusion",
    "Improvement",
    "Ranking",
    "SolverStats",
]

#: Stable column names of one solver's row in the CSV and JSON outputs, in order.
COLUMNS: tuple[str, ...] = (
    "rank",
    "rank_label",
    "tied",
    "solver",
    "solver_names",
    "versions",
    "distributions",
    "episodes",
    "completed",
    "scored",
    "faulted",
    "solver_faults",
    "infrastructure_faults",
    "flagged",
    "planner_error_episodes",
    "planner_error_decisions",
    "scenarios",
    "return_mean",
    "return_ci_low",
    "return_ci_high",
    "return_std",
    "return_fraction_of_bound",
    "diff_to_above_mean",
    "diff_to_above_ci_low",
    "diff_to_above_ci_high",
    "diff_to_above_scenarios",
    "discounted_return_mean",
    "discounted_return_std",
    "leaked_episodes",
    "leak_fraction",
    "leak_ci_low",
    "leak_ci_high",
    "trap_efficiency_mean",
    "trap_efficiency_std",
    "observations_mean",
    "observations_std",
    "observe_actions_mean",
    "steps_mean",
    "mean_decision_seconds",
    "max_decision_seconds",
    "mean_decision_cpu_seconds",
    *(f"faults_{kind.replace('-', '_')}" for kind in FAULT_KINDS),
    "faults_other",
)

#: Columns added after :data:`COLUMNS` when the ranked POMDP has a constraint (a constrained variant).
CONSTRAINT_COLUMNS: tuple[str, ...] = (
    "constraint_kind",
    "constraint_budget",
    "cost_mean",
    "cost_se",
    "exceeded_episodes",
    "exceeded_fraction",
    "exceeded_ci_low",
    "exceeded_ci_high",
    "over_budget",
)


@dataclass(frozen=True)
class ConstraintStats:
    """One solver's constraint figures (:func:`ccsbench_core.metrics.constraint_summary` of its scored
    episodes): mean discounted cost and its standard error, the episodes over budget (for a chance
    constraint: that failed) with a Wilson interval, and ``over_budget``: the violation is significantly
    above the budget."""

    kind: str
    budget: float
    cost_mean: float
    cost_se: float
    exceeded: int
    episodes: int
    exceeded_fraction: float
    exceeded_ci: tuple[float, float]
    over_budget: bool

    def to_row(self) -> dict[str, Any]:
        return {
            "constraint_kind": self.kind,
            "constraint_budget": self.budget,
            "cost_mean": self.cost_mean,
            "cost_se": self.cost_se,
            "exceeded_episodes": self.exceeded,
            "exceeded_fraction": self.exceeded_fraction,
            "exceeded_ci_low": self.exceeded_ci[0],
            "exceeded_ci_high": self.exceeded_ci[1],
            "over_budget": self.over_budget,
        }


@dataclass(frozen=True)
class Comparison:
    """Paired difference of per-scenario mean returns, ``upper − lower``, over their common scenarios."""

    upper: str
    lower: str
    mean: float
    ci_low: float
    ci_high: float
    scenarios: int

    @property
    def significant(self) -> bool:
        """True when the CI excludes 0 (a NaN CI is not significant)."""
        return bool(self.ci_low > 0 or self.ci_high < 0)


@dataclass(frozen=True)
class SolverStats:
    """Every figure of one leaderboard entry (see the module docstring for the definitions)."""

    solver: str
    rank: int
    rank_label: str
    tied: bool  # tied with the solver directly above
    episodes: int
    completed: int
    scenarios: int
    faults: dict[str, int]
    return_mean: float
    return_ci: tuple[float, float]
    return_std: float
    discounted_return_mean: float
    discounted_return_std: float
    leaked_episodes: int
    leak_fraction: float
    leak_ci: tuple[float, float]
    trap_efficiency_mean: float
    trap_efficiency_std: float
    observations_mean: float
    observations_std: float
    observe_actions_mean: float
    steps_mean: float
    mean_decision_seconds: float
    max_decision_seconds: float
    diff_to_above: Comparison | None
    scored: int = 0  # completed episodes plus those a solver fault ended
    mean_decision_cpu_seconds: float = math.nan
    return_fraction_of_bound: float = math.nan  # return_mean / the omniscient bound on the same scenarios
    solver_names: tuple[str, ...] = ()
    versions: tuple[str, ...] = ()
    distributions: tuple[str, ...] = ()
    constraint: ConstraintStats | None = None  # on a constrained POMDP only
    planner_error_episodes: int = 0  # episodes with a decision the agent reported as an error fallback
    planner_error_decisions: int = 0  # such decisions over all episodes

    @property
    def over_budget(self) -> bool:
        """The solver's constraint violation is significantly above the budget (constrained POMDPs)."""
        return self.constraint is not None and self.constraint.over_budget

    @property
    def faulted(self) -> int:
        return sum(self.faults.values())

    @property
    def infrastructure_faults(self) -> int:
        return sum(n for kind, n in self.faults.items() if kind in INFRASTRUCTURE_FAULTS)

    @property
    def solver_faults(self) -> int:
        return self.faulted - self.infrastructure_faults

    @property
    def flagged(self) -> bool:
        """A fault of the solver ended at least one of its episodes, or the solver reported a decision as a
        fallback on an internal error of its own."""
        return self.solver_faults > 0 or self.planner_error_episodes > 0

    def to_row(self) -> dict[str, Any]:
        """One flat record with the keys of :data:`COLUMNS` (NaN kept as float NaN)."""
        diff = self.diff_to_above
        nan = math.nan
        row: dict[str, Any] = {
            "rank": self.rank,
            "rank_label": self.rank_label,
            "tied": self.tied,
            "solver": self.solver,
            "solver_names": ";".join(self.solver_names),
            "versions": ";".join(self.versions),
            "distributions": ";".join(self.distributions),
            "episodes": self.episodes,
            "completed": self.completed,
            "scored": self.scored,
            "faulted": self.faulted,
            "solver_faults": self.solver_faults,
            "infrastructure_faults": self.infrastructure_faults,
            "flagged": self.flagged,
            "planner_error_episodes": self.planner_error_episodes,
            "planner_error_decisions": self.planner_error_decisions,
            "scenarios": self.scenarios,
            "return_mean": self.return_mean,
            "return_ci_low": self.return_ci[0],
            "return_ci_high": self.return_ci[1],
            "return_std": self.return_std,
            "return_fraction_of_bound": self.return_fraction_of_bound,
            "diff_to_above_mean": diff.mean if diff else nan,
            "diff_to_above_ci_low": diff.ci_low if diff else nan,
            "diff_to_above_ci_high": diff.ci_high if diff else nan,
            "diff_to_above_scenarios": diff.scenarios if diff else 0,
            "discounted_return_mean": self.discounted_return_mean,
            "discounted_return_std": self.discounted_return_std,
            "leaked_episodes": self.leaked_episodes,
            "leak_fraction": self.leak_fraction,
            "leak_ci_low": self.leak_ci[0],
            "leak_ci_high": self.leak_ci[1],
            "trap_efficiency_mean": self.trap_efficiency_mean,
            "trap_efficiency_std": self.trap_efficiency_std,
            "observations_mean": self.observations_mean,
            "observations_std": self.observations_std,
            "observe_actions_mean": self.observe_actions_mean,
            "steps_mean": self.steps_mean,
            "mean_decision_seconds": self.mean_decision_seconds,
            "max_decision_seconds": self.max_decision_seconds,
            "mean_decision_cpu_seconds": self.mean_decision_cpu_seconds,
        }
        for kind in FAULT_KINDS:
            row[f"faults_{kind.replace('-', '_')}"] = self.faults.get(kind, 0)
        row["faults_other"] = sum(n for kind, n in self.faults.items() if kind not in FAULT_KINDS)
        if self.constraint is not None:
            row |= self.constraint.to_row()
        return row

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe record: the :data:`COLUMNS` (NaN as None) plus the fault counts by kind."""
        out = {key: _json_safe(value) for key, value in self.to_row().items()}
        out["faults"] = dict(sorted(self.faults.items()))
        return out


@dataclass(frozen=True)
class Improvement:
    """P(row solver > column solver) over common scenarios, with its paired bootstrap CI.

    Indexing follows ``solvers`` (the ranking order): ``probability[i][j]`` = P(solvers[i] > solvers[j]).
    """

    solvers: tuple[str, ...]
    probability: tuple[tuple[float, ...], ...]
    ci_low: tuple[tuple[float, ...], ...]
    ci_high: tuple[tuple[float, ...], ...]
    scenarios: tuple[tuple[int, ...], ...]  # number of common scenarios of each pair

    def get(self, better: str, worse: str) -> tuple[float, float, float]:
        """(P(better > worse), CI low, CI high) for two solver strings."""
        i, j = self.solvers.index(better), self.solvers.index(worse)
        return self.probability[i][j], self.ci_low[i][j], self.ci_high[i][j]

    def to_dict(self) -> dict[str, Any]:
        return {
            "solvers": list(self.solvers),
            "probability": _json_safe(self.probability),
            "ci_low": _json_safe(self.ci_low),
            "ci_high": _json_safe(self.ci_high),
            "scenarios": [list(r) for r in self.scenarios],
        }


@dataclass(frozen=True)
class Exclusion:
    """Rows left out of a ranking: one group of (scenario set, content hash, config hash)."""

    scenario_set: str
    scenario_set_hash: str
    config_hash: str
    rows: int
    solvers: int
    latest_finished_at: str
    reason_code: str  # "scenario-set", "scenario-set-hash", "config-hash" or "scenario-set-hash+config-hash"
    reason: str

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Ranking:
    """The ranked leaderboard of one compatible group of episode rows."""

    scenario_set: str
    scenario_set_hash: str
    config_hash: str
    n_scenarios: int  # distinct scenario indices among the ranked rows (completed or faulted)
    n_rows: int
    entries: tuple[SolverStats, ...]
    improvement: Improvement
    excluded: tuple[Exclusion, ...]
    confidence: float
    n_bootstrap: int
    bootstrap_seed: int
    latest_finished_at: str
    pomdp_config: dict[str, Any] = field(default_factory=dict)
    fault_penalty: float = 0.0
    public_set: bool | None = None  # True: a registered set whose realizations are published
    secret_status: str = ""  # how the store's seed secret came about, and whether it was revealed
    omniscient_bound: float = math.nan  # mean return of the omniscient reference policy over the scenarios
    constraint_description: str = ""  # the ranked POMDP's constraint, "" for an unconstrained one
    #: (isolation level of the agents, episodes played under it) over the ranked rows (``isolation_levels``)
    isolation: tuple[tuple[str, int], ...] = ()
    #: what the results store says about the ranked set: which numbers are in-sample (``ccsbench tune``)
    notes: tuple[str, ...] = ()

    @property
    def constrained(self) -> bool:
        return bool(self.constraint_description)

    @property
    def columns(self) -> tuple[str, ...]:
        """The columns of one entry's row: :data:`COLUMNS`, plus :data:`CONSTRAINT_COLUMNS` if constrained."""
        return COLUMNS + CONSTRAINT_COLUMNS if self.constrained else COLUMNS

    def selects(self, row: EpisodeRow) -> bool:
        """True for a row of the ranked group (same scenario set, content hash and config hash)."""
        return (row.key.scenario_set, row.key.scenario_set_hash, row.config_hash) == (
            self.scenario_set,
            self.scenario_set_hash,
            self.config_hash,
        )

    def entry(self, solver: str) -> SolverStats:
        """The entry of a solver string; ValueError if it is not ranked."""
        for entry in self.entries:
            if entry.solver == solver:
                return entry
        raise ValueError(f"solver: expected one of {[e.solver for e in self.entries]}, got {solver!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dictionary of the whole ranking (NaN as None)."""
        return {
            "scenario_set": self.scenario_set,
            "scenario_set_hash": self.scenario_set_hash,
            "config_hash": self.config_hash,
            "n_scenarios": self.n_scenarios,
            "n_rows": self.n_rows,
            "latest_finished_at": self.latest_finished_at,
            "confidence": self.confidence,
            "n_bootstrap": self.n_bootstrap,
            "bootstrap_seed": self.bootstrap_seed,
            "columns": list(self.columns),
            "entries": [entry.to_dict() for entry in self.entries],
            "improvement": self.improvement.to_dict(),
            "excluded": [ex.to_dict() for ex in self.excluded],
            "pomdp_config": _json_safe(dict(self.pomdp_config)),
            "fault_penalty": self.fault_penalty,
            "public_set": self.public_set,
            "secret_status": self.secret_status,
            "omniscient_bound": _json_safe(self.omniscient_bound),
            "isolation": [{"level": level, "episodes": n} for level, n in self.isolation],
            "notes": list(self.notes),
        } | ({"constraint": self.constraint_description} if self.constrained else {})


def _json_safe(value: Any) -> Any:
    """NaN and ±inf become None; tuples become lists (strict JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, tuple | list):
        return [_json_safe(v) for v in value]
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    return value
