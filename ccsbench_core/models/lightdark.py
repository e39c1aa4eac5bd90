"""LightDark1D: the classic one-dimensional light-dark POMDP with continuous observations.

After Platt et al. (2010), with the numbers of POMDPModels.jl's ``LightDark1D`` and the larger move set
used in the POMCPOW paper (Sunberg & Kochenderfer, 2018). Exact numbers of this implementation:

* hidden start position θ = y0 ~ N(μ0, σ0²) with μ0 = 2, σ0 = 3 (POMDPModels.jl's initial distribution);
* actions: moves a ∈ {-10, -5, -1, 1, 5, 10} (y' = y + a) and ``0`` = stop (enter the goal), so
  A = (-10, -5, -1, 0, 1, 5, 10);
* observation after every step: o = y' + ε, ε ~ N(0, σ(y')²), σ(y) = |y - 5| / sqrt(2) + 0.01 (the light
  is at y = 5); observations are drawn on the stop step too (they carry no further use);
* reward R(s, a): +10 for stop at |y| < 1, -10 for stop elsewhere, -1 for every move (POMDPModels.jl has
  no move cost; the cost makes "go to the light, then to the goal" the only good plan);
* γ = 0.9; the state after stop is terminal.

State: :class:`LightDarkState` (status, y, y0), frozen and hashable by value. ``y0`` is carried so that
θ can be read back from a state (:meth:`LightDark1D.state_params`); all particles of one belief have
moved by the same known displacement, so ``y0`` adds no distinction that ``y`` does not already make.

LightDark1D also implements :class:`ccsbench_core.pomdp.ReplayModel` with θ = (y0,): the transitions are
deterministic given θ, so the state after a history is y0 plus the sum of the moves, and
log p(o_1..o_t | θ, a_1..a_t) = Σ_k log N(o_k; y_k, σ(y_k)²), evaluated for many θ at once.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from typing import SupportsInt, cast

import numpy as np

from ccsbench_core.pomdp import POMDP, Step

__all__ = ["ACTIVE", "STOPPED", "LightDark1D", "LightDarkState", "observation_std"]

#: Status of a state in which actions can still be taken.
ACTIVE = 0
#: Status after the stop action: terminal.
STOPPED = -1

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


@dataclass(frozen=True)
class LightDarkState:
    """A LightDark1D state: ``status`` (0 active, -1 stopped), position ``y`` and start ``y0``."""

    status: int
    y: float
    y0: float


def observation_std(y: np.ndarray | float) -> np.ndarray | float:
    """σ(y) = |y - 5| / sqrt(2) + 0.01: the observation noise is smallest at the light, y = 5."""
    return np.abs(np.asarray(y, dtype=float) - LightDark1D.light) / math.sqrt(2.0) + 0.01


def _normal_logpdf(x: np.ndarray, mean: np.ndarray | float, std: np.ndarray | float) -> np.ndarray:
    """log N(x; mean, std²), elementwise."""
    z = (x - mean) / std
    return -0.5 * z * z - np.log(std) - _LOG_SQRT_2PI


class LightDark1D(POMDP[LightDarkState, int, float]):
    """The LightDark1D POMDP (see the module docstring for every number)."""

    #: Position of the light, where observations are most precise.
    light: float = 5.0
    #: Moves and the stop action (0).
    action_set: tuple[int, ...] = (-10, -5, -1, 0, 1, 5, 10)
    #: Names of the components of θ.
    param_names: tuple[str, ...] = ("y0",)

    def __init__(
        self,
        discount: float = 0.9,
        prior_mean: float = 2.0,
        prior_std: float = 3.0,
        correct_reward: float = 10.0,
        incorrect_reward: float = -10.0,
        move_cost: float = 1.0,
        goal_radius: float = 1.0,
    ) -> None:
        if not 0.0 < discount <= 1.0:
            raise ValueError(f"discount: expected a value in (0, 1], got {discount!r}")
        if not (math.isfinite(prior_std) and prior_std > 0.0):
            raise ValueError(f"prior_std: expected a finite value > 0, got {prior_std!r}")
        if not math.isfinite(prior_mean):
            raise ValueError(f"prior_mean: expected a finite number, got {prior_mean!r}")
        if not (math.isfinite(goal_radius) and goal_radius > 0.0):
            raise ValueError(f"goal_radius: expected a finite value > 0, got {goal_radius!r}")
        self.discount = float(discount)
        self.prior_mean = float(prior_mean)
        self.prior_std = float(prior_std)
        self.correct_reward = float(correct_reward)
        self.incorrect_reward = float(incorrect_reward)
        self.move_cost = float(move_cost)
        self.goal_radius = float(goal_radius)

    # ----------------------------------------------------------------------------------- POMDP
    def initial_state(self, rng: np.random.Generator) -> LightDarkState:
        """s0 = (0, y0, y0) with y0 ~ N(μ0, σ0²)."""
        y0 = float(self.prior_mean + self.prior_std * rng.standard_normal())
        return LightDarkState(ACTIVE, y0, y0)

    def actions(self, state: LightDarkState) -> Sequence[int]:
        """All seven actions while active, none after stop."""
        return () if self.is_terminal(state) else self.action_set

    def is_terminal(self, state: LightDarkState) -> bool:
        """Terminal once stopped."""
        return state.status == STOPPED

    def transition(self, state: LightDarkState, action: int) -> LightDarkState:
        """The deterministic transition: stop sets status -1, a move adds ``action`` to y."""
        self._check_action(action)
        if self.is_terminal(state):
            raise ValueError("state: no action can be taken from a terminal (stopped) state")
        if action == 0:
            return LightDarkState(STOPPED, state.y, state.y0)
        return LightDarkState(state.status, state.y + action, state.y0)

    def reward(self, state: LightDarkState, action: int) -> float:
        """R(s, a) = ±10 on stop (inside / outside |y| < goal_radius), -move_cost per move."""
        if action != 0:
            return -self.move_cost
        inside = abs(state.y) < self.goal_radius
        return self.correct_reward if inside else self.incorrect_reward

    def gen(self, state: LightDarkState, action: int, rng: np.random.Generator) -> Step:
        """(s', o, r) with s' = T(s, a), o = y' + σ(y')·ε, r = R(s, a)."""
        next_state = self.transition(state, action)
        observation = float(next_state.y + observation_std(next_state.y) * rng.standard_normal())
        return Step(next_state, observation, self.reward(state, action))

    def obs_weight(
        self, state: LightDarkState, action: int, next_state: LightDarkState, observation: float
    ) -> float:
        """Z(o | s, a, s') = N(o; y', σ(y')²), a density."""
        std = abs(next_state.y - self.light) / math.sqrt(2.0) + 0.01
        z = (observation - next_state.y) / std
        return math.exp(-0.5 * z * z - _LOG_SQRT_2PI) / std

    # ----------------------------------------------------------------------------- ReplayModel
    def sample_prior_params(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """n draws of θ = (y0,) ~ N(μ0, σ0²), shape (n, 1)."""
        if not isinstance(n, int | np.integer) or n < 0:
            raise ValueError(f"n: expected an integer >= 0, got {n!r}")
        return (self.prior_mean + self.prior_std * rng.standard_normal(int(n)))[:, None]

    def prior_logpdf(self, params: np.ndarray) -> np.ndarray:
        """log N(y0; μ0, σ0²) per row, shape (n,)."""
        y0 = self._check_params(params)[:, 0]
        return _normal_logpdf(y0, self.prior_mean, np.full_like(y0, self.prior_std))

    def history_loglik(self, params: np.ndarray, history: Sequence[tuple[Hashable, Hashable]]) -> np.ndarray:
        """Σ_k log N(o_k; y_k, σ(y_k)²) with y_k = y0 + a_1 + ... + a_k (stop does not move)."""
        y = self._check_params(params)[:, 0].copy()
        loglik = np.zeros_like(y)
        for action, observation in self._check_history(history):
            y += action  # stop (0) leaves y unchanged, exactly as transition()
            loglik += _normal_logpdf(np.full_like(y, float(observation)), y, observation_std(y))
        return loglik

    def states_from_params(
        self, params: np.ndarray, history: Sequence[tuple[Hashable, Hashable]]
    ) -> list[LightDarkState]:
        """Replay the moves of ``history`` from each y0 (same float operations as :meth:`gen`)."""
        y0 = self._check_params(params)[:, 0]
        checked = self._check_history(history)
        y = y0.copy()
        for action, _ in checked:
            y += action
        status = STOPPED if checked and checked[-1][0] == 0 else ACTIVE
        return [LightDarkState(status, float(yi), float(y0i)) for yi, y0i in zip(y, y0, strict=True)]

    def state_params(self, state: LightDarkState) -> np.ndarray:
        """θ = (y0,) of ``state``."""
        return np.array([state.y0], dtype=float)

    # ------------------------------------------------------------------------------- checks
    def _check_action(self, action: Hashable) -> None:
        if action not in self.action_set or isinstance(action, bool):
            raise ValueError(f"action: expected one of {list(self.action_set)}, got {action!r}")

    def _check_params(self, params: np.ndarray) -> np.ndarray:
        arr = np.asarray(params, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != 1:
            raise ValueError(f"params: expected shape (n, 1) for θ = (y0,), got {arr.shape}")
        return arr

    def _check_history(self, history: Sequence[tuple[Hashable, Hashable]]) -> list[tuple[int, float]]:
        """Validate a history: legal actions, finite observations, nothing after a stop."""
        checked: list[tuple[int, float]] = []
        for k, (action, observation) in enumerate(history):
            if checked and checked[-1][0] == 0:
                raise ValueError(f"history: entry {k} follows a stop, which is terminal")
            self._check_action(action)
            if not isinstance(observation, int | float) or not math.isfinite(observation):
                raise ValueError(f"history: observation {k} must be a finite float, got {observation!r}")
            # _check_action: action is a member of action_set (ints), so int() accepts it
            checked.append((int(cast(SupportsInt, action)), float(observation)))
        return checked
