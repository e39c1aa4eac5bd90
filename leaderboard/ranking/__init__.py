"""Ranking of leaderboard solvers with paired bootstrap statistics.

Input: ``EpisodeRow`` records as the results store keeps them. Output: a frozen :class:`Ranking`.

**Compatible rows only.** Rows of different scenario-set ids, scenario-set content hashes or POMDP config
hashes are never mixed. :func:`rank` ranks one group (scenario set id, scenario_set_hash, config_hash):
the requested scenario set (default: the set of the most recently finished row), restricted to the requested
content hash when one is given, and, when several hashes or configs remain, the group holding the most
recently finished row. Every other group is
listed in ``Ranking.excluded`` with its row count and the reason.

**Faults.** Every episode counts. An episode ended by a fault of the solver (``records.SOLVER_FAULTS``)
is *scored*: its metrics are those of the steps played before the fault, as if the agent had stopped
there (computed by the environment), minus ``fault_penalty`` on the return and the discounted return (0
by default). Such a solver is *flagged* (``SolverStats.flagged``) and its faults are counted by kind in
``SolverStats.faults``. A solver is flagged too when one of its decisions reports a fallback on an error
of its own planner (``info["planner_error"]``, counted in ``planner_error_episodes`` and
``planner_error_decisions``): the episode is scored as played, but never as a silent policy. An
infrastructure fault (``records.INFRASTRUCTURE_FAULTS``) is not the solver's: it is counted apart
(``infrastructure_faults``) and takes part in no statistic, so that scenario is missing for that solver.
Paired comparisons (difference to the solver above, probability of improvement) use only the scenarios
where both solvers have at least one scored episode. A solver without any scored episode
is ranked after every solver with data, with its faults shown.

**Statistics per solver** (over its scored episodes; a missing or non-finite metric value is ignored):

* per-scenario return m_s = mean return over the scored repetitions of scenario s;
* ``return_mean`` = mean of m_s over the solver's scenarios (equal to the episode mean when every scenario
  has the same number of completed repetitions), with a percentile bootstrap CI over scenarios;
* ``return_std``, ``discounted_return``, ``trap_efficiency``, ``observations``: mean ± sample std
  (ddof = 1, as in the paper's Table 1) over episodes; NaN std for a single episode;
* ``leak_fraction`` = k / n (k episodes with ``leaked`` = 1 among n) with the Wilson score interval
  ((p̂ + z²/2n) ± z·sqrt(p̂(1 − p̂)/n + z²/4n²)) / (1 + z²/n), z = Φ⁻¹(1 − (1 − confidence)/2);
* ``mean_decision_seconds`` = Σ (episode mean decision time × steps) / Σ steps (the mean per decision);
  ``mean_decision_cpu_seconds`` likewise, with the CPU time measured over the agent's process tree.

**Paired bootstrap.** B replicates resample the S scenario indices of the ranked group with replacement,
jointly for every solver and pair: replicate b gives scenario s the multiplicity w_bs (a multinomial draw,
the same distribution as resampling indices). For a per-scenario vector v (NaN where undefined) the
replicate statistic is Σ_s w_bs v_s / Σ_s w_bs [v_s defined], and the CI is the (α/2, 1 − α/2) percentile
of the replicates. Fewer than two defined scenarios give a NaN CI (a single scenario says nothing about
spread). The draws come from ``numpy.random.default_rng(seed)`` with ``seed`` = :data:`BOOTSTRAP_SEED`
by default, so the same rows always give the same report.

**Rank and ties.** Solvers with data are sorted by ``return_mean`` (descending; equal means by solver
string). A solver is *tied* with the solver directly above when the CI of the paired difference
m_s(above) − m_s(solver) contains 0 (or cannot be computed: a rank is only claimed with evidence). Tied
solvers share the rank number of the one above (ties chain down a run of tied solvers) and every member
of a tie group gets the label ``"<rank>="``, e.g. ranks 1, 2=, 2=, 4. Solvers without completed episodes
share one tie group after the others.

**Constrained POMDPs** (a preset with a cost model, docs/variants.md). Each solver also gets
:class:`ConstraintStats` from its scored episodes' ``discounted_cost`` and ``constraint_exceeded``
(:func:`ccsbench_core.metrics.constraint_summary`): it is *over budget* when its violation is
significantly above the budget (chance constraint: the Wilson interval of the failure fraction lies above
Δ; cost budget: the mean discounted cost exceeds β by more than z standard errors). Solvers within budget
are ranked first, by return as above; the solvers over budget follow, ranked by return among themselves
and marked; no tie is claimed across the two groups.

**Probability of improvement.** P(X > Y) = mean over common scenarios of [m_s(X) > m_s(Y)] + ½[m_s(X) =
m_s(Y)], with its paired bootstrap CI; NaN on the diagonal and for pairs without common scenarios.
"""

from leaderboard.ranking.model import (
    COLUMNS,
    CONSTRAINT_COLUMNS,
    Comparison,
    ConstraintStats,
    Exclusion,
    Improvement,
    Ranking,
    SolverStats,
)
from leaderboard.ranking.ranker import (
    BOOTSTRAP_SEED,
    DEFAULT_BOOTSTRAP,
    isolation_levels,
    pomdp_constraint,
    rank,
)
from leaderboard.ranking.statistics import bootstrap_weights, mean_std, wilson_interval

__all__ = [
    "BOOTSTRAP_SEED",
    "COLUMNS",
    "CONSTRAINT_COLUMNS",
    "DEFAULT_BOOTSTRAP",
    "Comparison",
    "ConstraintStats",
    "Exclusion",
    "Improvement",
    "Ranking",
    "SolverStats",
    "bootstrap_weights",
    "isolation_levels",
    "mean_std",
    "pomdp_constraint",
    "rank",
    "wilson_interval",
]
