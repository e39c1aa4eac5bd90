"""The generic POMDP interface every problem in ccsbench implements.

A POMDP is the tuple (S, A, O, T, Z, R, γ, b0). ccsbench uses the generative form of POMDPs.jl:

* ``initial_state(rng)`` draws s0 ~ b0;
* ``actions(s)`` lists A(s), the actions legal in state s (``belief_actions`` for a belief);
* ``gen(s, a, rng)`` draws (s', o, r) with s' ~ T(·|s, a), o ~ Z(·|a, s'), r = R(s, a, s');
* ``obs_weight(s, a, s', o)`` evaluates Z(o | s, a, s'): a probability for discrete observations, a density
  for continuous ones (possibly a product of both, consistently for the same (a, s'));
* ``is_terminal(s)``: no action is taken from a terminal state and its value is zero;
* ``discount`` is γ.

States, actions and observations must be hashable by value (frozen dataclasses, tuples, numbers), so that
search trees can merge equal nodes and a belief can count unique particles.

Problems whose hidden part is a fixed parameter vector θ (the CCS surface and porosity, LightDark's start)
can also implement :class:`ReplayModel`, which lets the SIR filter propose θ directly and weight it by the
likelihood of the whole action-observation history. Problems that store a volume in a reservoir of limited
capacity (the CCS POMDP) implement :class:`CapacityModel`, which gives tree searches an optimistic leaf value.
Problems that can move many states under one action at once implement :class:`BatchTransitionModel`
(the next states of successive ``gen`` calls, with the same random draws). Solvers test these capabilities
with ``isinstance(pomdp, ReplayModel)`` / ``isinstance(pomdp, CapacityModel)`` rather than with the
concrete class, so any problem offering them gets the same treatment.

Constrained POMDPs (CPOMDPs) add a cost vector c(s, a, s') in R^m to each step and a
:class:`ConstraintSpec`: budgets β on the expected cost totals, E[Σ_t γ_c^t c_t] <= β component-wise. A
chance constraint P(failure) <= Δ is the special case of a failure-indicator cost charged once, at the
step where the failure happens, with γ_c = 1. A problem offers costs by implementing
:class:`ConstrainedModel` and returning :class:`CostStep` (a :class:`Step` that carries the cost but still
unpacks as (s', o, r)) from ``gen``; :func:`constraint_of` and :func:`step_cost` read them from any POMDP,
so unconstrained problems need no change.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from typing import Any, Generic, NamedTuple, Protocol, TypeVar, runtime_checkable

import numpy as np

__all__ = [
    "CONSTRAINT_KINDS",
    "POMDP",
    "A",
    "BatchTransitionModel",
    "CapacityConfig",
    "CapacityModel",
    "ConstrainedModel",
    "ConstraintSpec",
    "CostStep",
    "O",
    "ReplayModel",
    "S",
    "Step",
    "constraint_of",
    "step_cost",
]

S = TypeVar("S", bound=Hashable)
A = TypeVar("A", bound=Hashable)
O = TypeVar("O", bound=Hashable)  # noqa: E741


class Step(NamedTuple, Generic[S, O]):
    """One generative transition: s' ~ T(·|s,a), o ~ Z(·|a,s'), r = R(s,a,s')."""

    next_state: S
    observation: O
    reward: float


class CostStep(Step[S, O]):
    """A :class:`Step` of a constrained POMDP: also the cost vector c(s, a, s') (``cost``).

    It unpacks as (s', o, r) like any step, so code that ignores costs needs no change.
    """

    cost: tuple[float, ...]

    def __new__(cls, next_state: S, observation: O, reward: float, cost: tuple[float, ...]) -> CostStep[S, O]:
        step = tuple.__new__(cls, (next_state, observation, reward))
        step.cost = cost
        return step

    def __repr__(self) -> str:
        return (
            f"CostStep(next_state={self.next_state!r}, observation={self.observation!r}, "
            f"reward={self.reward!r}, cost={self.cost!r})"
        )

    def __getnewargs__(self) -> tuple[S, O, float, tuple[float, ...]]:
        """Pickling (and copying) keeps the cost."""
        return (self.next_state, self.observation, self.reward, self.cost)

    def _replace(self, **changes: object) -> CostStep[S, O]:
        """A copy with some fields changed (``cost`` included), still a CostStep."""
        fields = {"next_state": self.next_state, "observation": self.observation, "reward": self.reward}
        fields |= {"cost": self.cost} | changes
        return CostStep(**fields)  # type: ignore[arg-type]


def step_cost(step: Step) -> tuple[float, ...]:
    """The cost vector a step carries; () for the steps of an unconstrained POMDP."""
    return step.cost if isinstance(step, CostStep) else ()


#: Kinds of constraint: a budget on expected discounted costs, or a chance constraint on a failure event.
CONSTRAINT_KINDS = ("expected-cost", "chance")


@dataclass(frozen=True)
class ConstraintSpec:
    """Budgets β_i on the expected cost totals: E[Σ_t γ_c^t c_{t,i}] <= β_i for every component i.

    ``kind`` ``"expected-cost"``: c is a cost rate (e.g. a leaked volume), ``cost_discount`` γ_c is
    usually the reward's γ. ``kind`` ``"chance"``: c is the indicator of a failure event, charged at
    the step where it happens (at most once per episode), and γ_c = 1, so the episode's total is the
    failure indicator and the constraint reads P(failure) <= β.
    """

    kind: str
    cost_names: tuple[str, ...]
    budgets: tuple[float, ...]
    cost_discount: float
    description: str = ""

    def __post_init__(self) -> None:
        if self.kind not in CONSTRAINT_KINDS:
            raise ValueError(f"kind: expected one of {list(CONSTRAINT_KINDS)}, got {self.kind!r}")
        if not self.cost_names or len(self.cost_names) != len(self.budgets):
            raise ValueError(
                f"budgets: expected one budget per cost ({len(self.cost_names)} names), got {self.budgets!r}"
            )
        if any(not (math.isfinite(b) and b >= 0) for b in self.budgets):
            raise ValueError(f"budgets: expected finite values >= 0, got {self.budgets!r}")
        if self.kind == "chance" and any(b > 1 for b in self.budgets):
            raise ValueError(
                f"budgets: a chance constraint's budgets are probabilities in [0, 1], got {self.budgets}"
            )
        if not 0 < self.cost_discount <= 1:
            raise ValueError(f"cost_discount: expected a value in (0, 1], got {self.cost_discount!r}")

    @property
    def n_costs(self) -> int:
        """m, the number of cost components."""
        return len(self.cost_names)

    def totals(self, costs: Sequence[Sequence[float]]) -> tuple[float, ...]:
        """Σ_t γ_c^t c_{t,i} of one episode's per-step cost vectors, per component i."""
        totals = [0.0] * self.n_costs
        for cost in reversed(costs):
            if len(cost) != self.n_costs:
                raise ValueError(f"costs: expected vectors of {self.n_costs} components, got {cost!r}")
            totals = [c + self.cost_discount * t for c, t in zip(cost, totals, strict=True)]
        return tuple(totals)

    def exceeded(self, totals: Sequence[float]) -> bool:
        """Whether one episode's cost totals exceed a budget (for a chance constraint: it failed)."""
        if self.kind == "chance":
            return any(t > 0 for t in totals)
        return any(t > b for t, b in zip(totals, self.budgets, strict=True))


class POMDP(ABC, Generic[S, A, O]):
    """A partially observable Markov decision process in generative form."""

    #: Discount factor γ in (0, 1].
    discount: float

    @abstractmethod
    def initial_state(self, rng: np.random.Generator) -> S:
        """Draw s0 from the initial state distribution b0."""

    @abstractmethod
    def actions(self, state: S) -> Sequence[A]:
        """A(s): the actions legal in ``state`` (empty only for terminal states)."""

    def belief_actions(self, particles: Sequence[S]) -> Sequence[A]:
        """Actions legal for a belief, given some of its particles.

        The default assumes that legality depends only on the observable part of the state, which all
        particles of one belief share, and returns the actions of the first particle.
        """
        if not particles:
            raise ValueError("particles: need at least one particle to list belief actions")
        return self.actions(particles[0])

    @abstractmethod
    def gen(self, state: S, action: A, rng: np.random.Generator) -> Step[S, O]:
        """Draw (s', o, r): s' ~ T(·|s, a), o ~ Z(·|a, s'), r = R(s, a, s')."""

    @abstractmethod
    def obs_weight(self, state: S, action: A, next_state: S, observation: O) -> float:
        """Z(o | s, a, s'): probability (discrete) or density (continuous) of ``observation``."""

    @abstractmethod
    def is_terminal(self, state: S) -> bool:
        """True when no further action can be taken from ``state``."""


@runtime_checkable
class ReplayModel(Protocol):
    """A POMDP whose hidden state is a static parameter vector θ in R^d plus an observable part.

    Given θ and the history ((a_1, o_1), ..., (a_t, o_t)) the state after the history is determined by
    the actions alone (transitions are deterministic given θ), so the posterior over θ is
    p(θ | h) ∝ p0(θ) · Π_k Z(o_k | a_k, s_k(θ)). The SIR filter uses exactly these functions.
    """

    #: Names of the components of θ, in order.
    param_names: tuple[str, ...]

    def sample_prior_params(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Draw ``n`` parameter vectors θ ~ p0, shape (n, d)."""
        ...

    def prior_logpdf(self, params: np.ndarray) -> np.ndarray:
        """log p0(θ) for each row of ``params`` (shape (n, d)); -inf outside the prior's support."""
        ...

    def history_loglik(self, params: np.ndarray, history: Sequence[tuple[Hashable, Hashable]]) -> np.ndarray:
        """Σ_k log Z(o_k | a_k, s_k(θ)) for each row θ of ``params`` (shape (n,)), -inf if impossible."""
        ...

    def states_from_params(
        self, params: np.ndarray, history: Sequence[tuple[Hashable, Hashable]]
    ) -> list[Hashable]:
        """The state reached by replaying the actions of ``history`` from θ, for each row of ``params``."""
        ...

    def state_params(self, state: Hashable) -> np.ndarray:
        """θ of ``state`` (shape (d,))."""
        ...


@runtime_checkable
class CapacityConfig(Protocol):
    """The price of storage: ``lambda_trapped`` is the reward R earns per unit of volume stored (trapped)."""

    lambda_trapped: float


@runtime_checkable
class CapacityModel(Protocol):
    """A POMDP that stores a volume in a reservoir of limited capacity, paid per unit stored.

    ``remaining_capacity(s)`` >= 0 is the volume still storable from ``s`` before any is lost (CCS: the
    capacity of the structure at the injector minus the trapped volume; before drilling, the largest capacity
    over the drill sites). ``config.lambda_trapped`` prices a stored unit, so the optimistic value of ``s`` is
    λ_trapped · remaining_capacity(s): all the storage reward still to come, undiscounted and free of costs
    and penalties (tree searches scale it down as a leaf value).

    ``isinstance`` checks that both members exist; :func:`ccsbench_core.planning.offers_capacity_bound` also
    checks the config's price.
    """

    config: CapacityConfig

    def remaining_capacity(self, state: Hashable) -> float:
        """Volume still storable from ``state`` before any loss (>= 0)."""
        ...


@runtime_checkable
class BatchTransitionModel(Protocol):
    """A POMDP that moves many states under one action at once: ``propagate(states, a, rng)`` returns
    ``[gen(s, a, rng).next_state for s in states]`` and leaves ``rng`` where those calls leave it, without
    building the observations, rewards and costs (particle filters inside a search need the next states
    only). On a ValueError (an action illegal in one of the states) the state of ``rng`` is unspecified."""

    def propagate(self, states: Sequence[Any], action: Any, rng: np.random.Generator) -> list[Any]:
        """The next states of ``states`` under ``action`` (see the class docstring)."""
        ...


@runtime_checkable
class ConstrainedModel(Protocol):
    """A constrained POMDP: ``constraint`` (None when the instance is configured without one) and the cost
    vector ``costs(s, a, s')`` that its ``gen`` attaches to every :class:`CostStep`."""

    constraint: ConstraintSpec | None

    def costs(self, state: Hashable, action: Hashable, next_state: Hashable) -> tuple[float, ...]:
        """c(s, a, s'), one entry per ``constraint.cost_names``."""
        ...


def constraint_of(pomdp: object) -> ConstraintSpec | None:
    """The constraint of a POMDP, or None for an unconstrained one."""
    if isinstance(pomdp, ConstrainedModel):
        return pomdp.constraint
    return None
