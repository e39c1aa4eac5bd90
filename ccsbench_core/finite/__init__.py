"""Finite POMDPs stated as arrays: :class:`POMDPTables` and the :class:`FiniteModel` capability.

A POMDP with finitely many states, actions and observations can state its model as tables over indices
(states ``S[i]``, actions ``A[a]``, observations ``O[o]``):

* ``transition[s, a, s']`` = T(s' | s, a), ``observation[a, s', o]`` = Z(o | a, s') (Z may not depend on
  the state s the step started from), ``reward[s, a, s']`` = R(s, a, s'), ``discount`` γ;
* ``terminal[s]`` and ``legal[s, a]``: A(s) is the legal actions in the order of ``actions`` (``actions(s)``
  returns exactly this list);
* the **draw table** of ``gen``: ``gen(s, a, rng)`` draws one u = ``rng.random()`` and returns outcome k,
  (``outcome_next[s, a, k]``, ``outcome_obs[s, a, k]``, R(s, a, s'_k)), for the first k with
  u < ``outcome_cum[s, a, k]``. The outcome probabilities (differences of ``outcome_cum``, summed per
  (s', o)) are T(s' | s, a)·Z(o | a, s'), and the last of the ``outcome_count[s, a]`` entries is 1.

The draw table is what lets compiled code reproduce a model's ``gen`` draw for draw, so that a compiled
planner consumes the same random stream as the generic one (``ccsbench_core._compiled.finite``). Models
implement :class:`FiniteModel` (a ``tables()`` method); planners test ``isinstance(pomdp, FiniteModel)``.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["PROBABILITY_TOLERANCE", "FiniteModel", "POMDPTables", "draw_table"]

#: tolerance of the probability checks (sums to 1, outcome table against T·Z)
PROBABILITY_TOLERANCE = 1e-9


@dataclass(frozen=True, eq=False)
class POMDPTables:
    """The arrays of a finite POMDP; see the module docstring for each one's meaning.

    Rows of ``transition``, ``observation`` and the draw table are checked only where they matter:
    non-terminal states and their legal actions. Bad input raises ValueError naming the array.
    """

    states: tuple[Hashable, ...]
    actions: tuple[Hashable, ...]
    observations: tuple[Hashable, ...]
    transition: np.ndarray
    observation: np.ndarray
    reward: np.ndarray
    discount: float
    terminal: np.ndarray
    legal: np.ndarray
    outcome_next: np.ndarray
    outcome_obs: np.ndarray
    outcome_cum: np.ndarray
    outcome_count: np.ndarray
    state_index: dict[Hashable, int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n_s, n_a, n_o = len(self.states), len(self.actions), len(self.observations)
        for name, labels in (
            ("states", self.states),
            ("actions", self.actions),
            ("observations", self.observations),
        ):
            if not labels or len(set(labels)) != len(labels):
                raise ValueError(f"{name}: expected a non-empty tuple of distinct labels, got {labels!r}")
        if not 0.0 < self.discount <= 1.0:
            raise ValueError(f"discount: expected a value in (0, 1], got {self.discount!r}")
        shapes = {
            "transition": (n_s, n_a, n_s), "observation": (n_a, n_s, n_o), "reward": (n_s, n_a, n_s),
            "terminal": (n_s,), "legal": (n_s, n_a), "outcome_count": (n_s, n_a),
        }  # fmt: skip
        for name, shape in shapes.items():
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"{name}: expected shape {shape}, got {np.shape(getattr(self, name))}")
        width = np.shape(self.outcome_cum)
        if len(width) != 3 or width[:2] != (n_s, n_a) or width[2] < 1:
            raise ValueError(f"outcome_cum: expected shape ({n_s}, {n_a}, K) with K >= 1, got {width}")
        for name in ("outcome_next", "outcome_obs"):
            if np.shape(getattr(self, name)) != width:
                raise ValueError(f"{name}: expected the shape of outcome_cum {width}")
        for name in ("transition", "observation", "reward", "outcome_cum"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"{name}: expected finite numbers")
        object.__setattr__(self, "state_index", {s: i for i, s in enumerate(self.states)})
        for s in range(n_s):
            if self.terminal[s]:
                continue
            if not np.any(self.legal[s]):
                raise ValueError(f"legal: non-terminal state {self.states[s]!r} has no legal action")
            for a in np.flatnonzero(self.legal[s]):
                self._check_row(s, int(a), n_s, n_o)

    def _check_row(self, s: int, a: int, n_s: int, n_o: int) -> None:
        """T(·|s, a) and Z(·|a, s') are distributions and the draw table of (s, a) samples T·Z."""
        where = f"state {self.states[s]!r}, action {self.actions[a]!r}"
        row = self.transition[s, a]
        if np.any(row < 0) or abs(row.sum() - 1.0) > PROBABILITY_TOLERANCE:
            raise ValueError(f"transition: T(.|s, a) of {where} is not a distribution")
        z = self.observation[a]
        if np.any(z < 0) or np.any(np.abs(z.sum(axis=1) - 1.0) > PROBABILITY_TOLERANCE):
            raise ValueError(f"observation: Z(.|a, s') of action {self.actions[a]!r} is not a distribution")
        k = int(self.outcome_count[s, a])
        if not 1 <= k <= self.outcome_cum.shape[2]:
            raise ValueError(f"outcome_count: expected 1..{self.outcome_cum.shape[2]} at {where}, got {k}")
        cum = self.outcome_cum[s, a, :k]
        nxt, obs = self.outcome_next[s, a, :k], self.outcome_obs[s, a, :k]
        if np.any(np.diff(cum) < 0) or cum[0] < 0 or cum[-1] != 1.0:
            raise ValueError(f"outcome_cum: expected non-decreasing values ending at 1.0 at {where}")
        if np.any((nxt < 0) | (nxt >= n_s)) or np.any((obs < 0) | (obs >= n_o)):
            raise ValueError(f"outcome_next, outcome_obs: index out of range at {where}")
        drawn = np.zeros((n_s, n_o))
        np.add.at(drawn, (nxt, obs), np.diff(cum, prepend=0.0))
        joint = row[:, None] * z
        if np.any(np.abs(drawn - joint) > PROBABILITY_TOLERANCE):
            raise ValueError(f"outcome_cum: the draw table of {where} does not sample T(s'|s,a)·Z(o|a,s')")

    def draw(self, s: int, a: int, u: float) -> tuple[int, int, float]:
        """The outcome (s', o, r) that ``gen`` returns for the uniform draw ``u`` (indices, reward)."""
        k = 0
        while u >= self.outcome_cum[s, a, k]:
            k += 1
        sp = int(self.outcome_next[s, a, k])
        return sp, int(self.outcome_obs[s, a, k]), float(self.reward[s, a, sp])

    def legal_actions(self, s: int) -> list[int]:
        """Indices of A(s), in the order ``actions(s)`` lists them."""
        return [int(a) for a in np.flatnonzero(self.legal[s])]


@runtime_checkable
class FiniteModel(Protocol):
    """A POMDP that can state itself as :class:`POMDPTables` (finitely many states, actions and
    observations, and ``gen`` drawing by the draw table)."""

    def tables(self) -> POMDPTables:
        """The model as arrays; see :mod:`ccsbench_core.finite`."""
        ...


def draw_table(
    outcomes: Sequence[Sequence[Sequence[tuple[int, int, float]]]], n_states: int, n_actions: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(outcome_next, outcome_obs, outcome_cum, outcome_count) from per-(s, a) lists of
    (s', o, cumulative probability) in ``gen``'s draw order (missing rows of terminal states: empty)."""
    width = max(1, *(len(row) for per_state in outcomes for row in per_state))
    nxt = np.zeros((n_states, n_actions, width), np.int64)
    obs = np.zeros((n_states, n_actions, width), np.int64)
    cum = np.ones((n_states, n_actions, width))
    count = np.zeros((n_states, n_actions), np.int64)
    for s, per_state in enumerate(outcomes):
        for a, row in enumerate(per_state):
            count[s, a] = len(row)
            for k, (sp, o, c) in enumerate(row):
                nxt[s, a, k], obs[s, a, k], cum[s, a, k] = sp, o, c
    return nxt, obs, cum, count
