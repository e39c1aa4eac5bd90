"""The agent API: what a solver plugin builds and what the simulator talks to.

An agent sees only what a real operator would: it is asked for an action with :meth:`Agent.act` and then
told the action's observation with :meth:`Agent.observe`. It never receives the true state. It may use the
POMDP it was built with as a generative model for planning.

A solver plugin offers :class:`SolverSpec` objects; ``spec.factory(pomdp, params, budget, rng)`` builds an
agent for one episode.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ccsbench_core.pomdp import POMDP

__all__ = [
    "CPU_GRACE_SECONDS",
    "CPU_TOLERANCE",
    "MAX_INFO_BYTES",
    "PLANNER_ERROR",
    "PROBLEMS",
    "Agent",
    "AgentFactory",
    "Budget",
    "Parameter",
    "SolverSpec",
    "decision_cpu_limit",
    "planner_error",
    "unsupported_reason",
]

#: The key of :attr:`Agent.info` by which an agent reports that this decision is a fallback: it caught an
#: error of its own planner and played a safe action instead. The value is a one-line description, such as
#: :func:`planner_error` makes. Every report counts these decisions per solver and flags them like faults.
PLANNER_ERROR = "planner_error"


def planner_error(error: BaseException) -> str:
    """The one-line :data:`PLANNER_ERROR` description of ``error``: ``"TypeName: message"``."""
    return f"{type(error).__name__}: {error}"


#: The most bytes of JSON (``json.dumps`` of its JSON types) one decision's :attr:`Agent.info` may take in
#: the leaderboard; a larger info is the fault ``malformed-action`` (``leaderboard.isolation``).
MAX_INFO_BYTES = 64 * 1024


#: A decision that uses more CPU than ``decision_cpu_limit(cpu_seconds)`` is stopped by the leaderboard
#: (the fault ``cpu-budget``): the budget, plus this relative tolerance and these absolute seconds (the
#: kernel's accounting has a resolution of one clock tick, and a search checks its clock between
#: iterations). The conformance kit holds every decision to the same bound.
CPU_TOLERANCE, CPU_GRACE_SECONDS = 0.10, 0.10


def decision_cpu_limit(cpu_seconds: float | None) -> float | None:
    """The CPU seconds one decision may use under a budget of ``cpu_seconds`` (None: no limit)."""
    return None if cpu_seconds is None else cpu_seconds * (1 + CPU_TOLERANCE) + CPU_GRACE_SECONDS


@dataclass(frozen=True)
class Budget:
    """Planning budget for one decision, set by the caller; ``None`` means the solver's own default.

    ``tree_queries`` bounds the number of simulations a tree search may run per decision;
    ``cpu_seconds`` bounds the process CPU time spent in one ``act()`` call (belief updates included).
    An agent must respect both when given.
    """

    tree_queries: int | None = None
    cpu_seconds: float | None = None

    def __post_init__(self) -> None:
        if self.tree_queries is not None and (
            not isinstance(self.tree_queries, int) or self.tree_queries < 1
        ):
            raise ValueError(f"tree_queries: expected an integer >= 1 or None, got {self.tree_queries!r}")
        if self.cpu_seconds is not None and not (
            isinstance(self.cpu_seconds, int | float) and self.cpu_seconds > 0
        ):
            raise ValueError(f"cpu_seconds: expected a number > 0 or None, got {self.cpu_seconds!r}")

    def to_dict(self) -> dict[str, int | float]:
        """The limits that are set, as JSON (what a stored episode records and the agent process gets)."""
        return {
            k: v
            for k, v in (("tree_queries", self.tree_queries), ("cpu_seconds", self.cpu_seconds))
            if v is not None
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> Budget:
        """The inverse of :meth:`to_dict` (validated; unknown keys are a ValueError)."""
        data = dict(data or {})
        unknown = sorted(set(data) - {"tree_queries", "cpu_seconds"})
        if unknown:
            raise ValueError(
                f"budget: unknown limit(s) {', '.join(unknown)} (known: tree_queries, cpu_seconds)"
            )
        return cls(**data)


class Agent(ABC):
    """One episode's decision maker."""

    @abstractmethod
    def act(self) -> Hashable:
        """Choose the next action from the agent's current belief."""

    @abstractmethod
    def observe(self, action: Hashable, observation: Hashable) -> None:
        """Update the belief with the observation that followed ``action``."""

    @property
    def info(self) -> dict[str, Any]:
        """Diagnostics of the last decision (tree statistics, belief health, ...): JSON-serialisable.

        A decision that falls back on an internal error carries ``info[PLANNER_ERROR]`` (see
        :data:`PLANNER_ERROR`): an agent may recover from its own errors, but never silently."""
        return {}


#: Builds an agent: factory(pomdp, params, budget, rng) -> Agent.
AgentFactory = Callable[[POMDP, Mapping[str, Any], Budget, np.random.Generator], Agent]


@dataclass(frozen=True)
class Parameter:
    """Declared solver parameter: type, default, accepted range or choices, and a one-line meaning."""

    kind: type
    default: Any
    doc: str
    low: float | None = None
    high: float | None = None
    choices: tuple[Any, ...] | None = None

    def validate(self, name: str, value: Any) -> Any:
        """Return ``value`` coerced to ``kind``; raise ValueError naming ``name`` and the accepted range."""
        if self.kind is bool:
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.lower() in ("true", "false", "1", "0"):
                return value.lower() in ("true", "1")
            raise ValueError(f"{name}: expected true or false, got {value!r}")
        if self.kind in (int, float) and isinstance(value, int | float | str) and not isinstance(value, bool):
            try:
                as_float = float(value)
            except (OverflowError, ValueError):  # ints beyond a double, or text that is no number
                as_float = 0.0
            if not math.isfinite(as_float):
                raise ValueError(f"{name}: expected a finite number, got {value!r}")
        try:
            coerced = self.kind(value)
        except (TypeError, ValueError, OverflowError):
            raise ValueError(f"{name}: expected {self.kind.__name__}, got {value!r}") from None
        if self.kind is int and isinstance(value, float) and value != int(value):
            raise ValueError(f"{name}: expected an integer, got {value!r}")
        if self.kind is int and not -(2**63) <= coerced < 2**63:
            raise ValueError(f"{name}: expected an integer in [-2**63, 2**63), got {value!r}")
        if self.choices is not None and coerced not in self.choices:
            raise ValueError(f"{name}: expected one of {list(self.choices)}, got {value!r}")
        if self.low is not None and coerced < self.low:
            raise ValueError(f"{name}: expected a value in [{self.low}, {self.high}], got {value!r}")
        if self.high is not None and coerced > self.high:
            raise ValueError(f"{name}: expected a value in [{self.low}, {self.high}], got {value!r}")
        return coerced


#: The problems a solver may declare it plays (:attr:`SolverSpec.problems`): ``"any"`` POMDP, or only
#: ``"constrained"`` ones (a POMDP with a constraint: costs per step and a budget, see
#: :func:`ccsbench_core.pomdp.constraint_of`).
PROBLEMS = ("any", "constrained")


@dataclass(frozen=True)
class SolverSpec:
    """What a plugin declares about one solver.

    ``problems`` (one of :data:`PROBLEMS`) says which POMDPs the solver is built for: a solver that needs a
    constraint declares ``"constrained"``, and the leaderboard then leaves it out of a run on a POMDP
    without one (saying so) instead of ranking it there.

    ``implies`` maps a parameter to the values that giving it sets for other parameters not given
    themselves: ``{"eps": {"risk_source": "eps"}}`` makes ``solver[eps=0.01]`` mean the stated risk level
    whatever the default ``risk_source``.
    """

    name: str
    version: str
    description: str
    factory: AgentFactory
    parameters: Mapping[str, Parameter] = field(default_factory=dict)
    problems: str = "any"
    implies: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.problems not in PROBLEMS:
            raise ValueError(f"problems: expected one of {list(PROBLEMS)}, got {self.problems!r}")
        for given, implied in self.implies.items():
            unknown = sorted({given, *implied} - set(self.parameters))
            if unknown:
                raise ValueError(f"implies: names parameters {self.name} does not declare: {unknown}")

    def unsupported_reason(self, pomdp: POMDP) -> str | None:
        """Why this solver does not play ``pomdp`` (None when it does)."""
        return unsupported_reason(self.problems, pomdp)

    def defaults(self) -> dict[str, Any]:
        """The default value of every declared parameter."""
        return {name: p.default for name, p in self.parameters.items()}

    def resolve(self, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Defaults updated with validated ``overrides`` and what they imply (``implies``) for parameters
        not given; unknown names are a ValueError."""
        params = self.defaults()
        overrides = dict(overrides or {})
        for name, value in overrides.items():
            if name not in self.parameters:
                known = ", ".join(sorted(self.parameters)) or "none"
                raise ValueError(f"{self.name}: unknown parameter {name!r} (known: {known})")
            params[name] = self.parameters[name].validate(name, value)
        for given in overrides.keys() & self.implies.keys():
            for name, value in self.implies[given].items():
                if name not in overrides:
                    params[name] = self.parameters[name].validate(name, value)
        return params

    def build(
        self,
        pomdp: POMDP,
        overrides: Mapping[str, Any] | None,
        budget: Budget,
        rng: np.random.Generator,
    ) -> Agent:
        """Build an agent with validated parameters."""
        return self.factory(pomdp, self.resolve(overrides), budget, rng)


def unsupported_reason(problems: str, pomdp: POMDP) -> str | None:
    """Why a solver declaring ``problems`` (:data:`PROBLEMS`) does not play ``pomdp`` (None when it does)."""
    from ccsbench_core.pomdp import constraint_of

    if problems == "constrained" and constraint_of(pomdp) is None:
        return "it plays constrained problems only and this POMDP has no constraint"
    return None
