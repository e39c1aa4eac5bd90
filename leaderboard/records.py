"""The record of one evaluated episode, as the results store keeps it and the ranking reads it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ccsbench_core.agent import PLANNER_ERROR

__all__ = [
    "FAULT_KINDS",
    "INFRASTRUCTURE_FAULTS",
    "REPLACEABLE_FAULTS",
    "SOLVER_FAULTS",
    "EpisodeKey",
    "EpisodeRow",
]

#: Kinds of fault an episode can end with (``EpisodeRow.fault``); None means the episode completed.
FAULT_KINDS = (
    "factory-error",  # the solver's factory raised
    "act-error",  # act() raised
    "observe-error",  # observe() raised
    "illegal-action",  # act() returned an action not legal in the true state
    "malformed-action",  # act() returned something that is not an action of the POMDP
    "deadline",  # a decision took longer than the per-decision deadline (agent process killed)
    "cpu-budget",  # a decision used more CPU than the budget allows (measured from outside; killed)
    "crash",  # the agent process died (exit, signal, segfault)
    "memory",  # the agent process exceeded its memory cap (MemoryError, or died near the cap)
    "plugin-broken",  # the solver's plugin failed to load (the episode was not played)
    "worker-lost",  # the environment worker died twice while playing the episode
    "environment-error",  # ccsbench itself failed while playing the episode (a bug to report)
)
#: Faults that are not the solver's doing: retried, never scored; the episode stays to be played.
INFRASTRUCTURE_FAULTS = ("worker-lost", "environment-error")
#: Faults of the solver: the episode ends at the fault as if the agent had stopped, and keeps its metrics.
SOLVER_FAULTS = tuple(kind for kind in FAULT_KINDS if kind not in INFRASTRUCTURE_FAULTS)
#: Stored faults that a later run replaces by playing the episode again (the plugin may have been fixed).
REPLACEABLE_FAULTS = ("plugin-broken", *INFRASTRUCTURE_FAULTS)


@dataclass(frozen=True)
class EpisodeKey:
    """Identity of an episode in a run: the same key is never stored twice."""

    solver: str  # the solver string with its parameter overrides, e.g. "pomcpow-sir[tree_queries=1000]"
    scenario_set: str
    scenario_set_hash: str
    scenario_index: int
    repetition: int


@dataclass(frozen=True)
class EpisodeRow:
    """One stored episode with its provenance.

    ``metrics`` holds the POMDP's episode metrics (see ``ccsbench_core.metrics``: return, discounted_return,
    observations, observe_actions, leaked, trap_efficiency, trapped, exited, steps) and the decision-time
    figures ``mean_decision_seconds`` / ``max_decision_seconds`` / ``mean_decision_cpu_seconds`` (CPU
    measured from outside the agent). A solver fault (:data:`SOLVER_FAULTS`) ends the episode as if the
    agent had stopped: the metrics are those of the steps played before the fault, computed by the
    environment. Only an infrastructure fault (:data:`INFRASTRUCTURE_FAULTS`) leaves them empty.
    ``trajectory`` holds the JSON form of the episode (actions, observations, rewards, state_records,
    act/observe wall and measured CPU seconds, agent_info) as far as it got. ``seed`` holds the episode's
    environment and agent seeds (hex, see ``ccsbench_core.episode``).
    """

    key: EpisodeKey
    solver_name: str
    solver_version: str
    distribution: str
    parameters: dict[str, Any]
    budget: dict[str, Any]
    ccsbench_version: str
    pomdp_config: dict[str, Any]
    config_hash: str
    seed: dict[str, str]
    metrics: dict[str, float]
    trajectory: dict[str, Any]
    fault: str | None
    fault_detail: str
    machine: dict[str, Any]
    started_at: str
    finished_at: str
    wall_seconds: float
    scenario: dict[str, Any] = field(default_factory=dict)  # the realization (lobe, center, elev, porosity)

    def identity(self) -> dict[str, Any]:
        """The columns that identify the episode (the store's unique key, and the set's id): solver,
        scenario_set, scenario_set_hash, config_hash, scenario_index, repetition."""
        return {
            "solver": self.key.solver,
            "scenario_set": self.key.scenario_set,
            "scenario_set_hash": self.key.scenario_set_hash,
            "config_hash": self.config_hash,
            "scenario_index": self.key.scenario_index,
            "repetition": self.key.repetition,
        }

    @property
    def planner_errors(self) -> int:
        """Decisions the agent reported as fallbacks on an internal error (``info["planner_error"]``,
        :data:`ccsbench_core.agent.PLANNER_ERROR`)."""
        infos = self.trajectory.get("agent_info") or ()
        return sum(1 for info in infos if isinstance(info, dict) and info.get(PLANNER_ERROR))

    @property
    def ok(self) -> bool:
        """Played to its end without a fault."""
        return self.fault is None

    @property
    def scored(self) -> bool:
        """Counts in the solver's statistics: completed, or ended by a fault of the solver."""
        return self.fault not in INFRASTRUCTURE_FAULTS
