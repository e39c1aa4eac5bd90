"""The Tiger POMDP (Kaelbling, Littman & Cassandra 1998), numbers as in POMDPModels.jl's TigerPOMDP.

A tiger sits behind the left or the right door, each with probability 1/2. The agent may listen or
open a door:

* S = {tiger-left, tiger-right}, A = {listen, open-left, open-right}, O = {hear-left, hear-right};
* R(s, listen) = -1; opening the tiger's door gives -100, opening the other door +10;
* listening leaves the state unchanged and hears the correct side with probability 0.85;
* opening a door resets the problem: s' is uniform over both doors and the observation is uniform
  (it carries no information);
* γ = 0.95; no state is terminal (the problem is infinite-horizon).

All labels are plain strings, so states, actions and observations are hashable by value and cheap
to hash.
:meth:`Tiger.optimal_value` solves the finite-horizon problem exactly, for validating planners.
:meth:`Tiger.tables` states the model as arrays (a :class:`~ccsbench_core.finite.FiniteModel`), which
lets compiled planners run it.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from ccsbench_core.finite import POMDPTables, draw_table
from ccsbench_core.pomdp import POMDP, Step

__all__ = [
    "ACTIONS",
    "HEAR_LEFT",
    "HEAR_RIGHT",
    "LISTEN",
    "OBSERVATIONS",
    "OPEN_LEFT",
    "OPEN_RIGHT",
    "STATES",
    "TIGER_LEFT",
    "TIGER_RIGHT",
    "Tiger",
]

TIGER_LEFT = "tiger-left"
TIGER_RIGHT = "tiger-right"
LISTEN = "listen"
OPEN_LEFT = "open-left"
OPEN_RIGHT = "open-right"
HEAR_LEFT = "hear-left"
HEAR_RIGHT = "hear-right"

STATES: tuple[str, str] = (TIGER_LEFT, TIGER_RIGHT)
ACTIONS: tuple[str, str, str] = (LISTEN, OPEN_LEFT, OPEN_RIGHT)
OBSERVATIONS: tuple[str, str] = (HEAR_LEFT, HEAR_RIGHT)

_HEARD = {TIGER_LEFT: HEAR_LEFT, TIGER_RIGHT: HEAR_RIGHT}
_MISHEARD = {TIGER_LEFT: HEAR_RIGHT, TIGER_RIGHT: HEAR_LEFT}


class Tiger(POMDP[str, str, str]):
    """The classic Tiger problem; see the module docstring for the model.

    Parameters are those of Kaelbling et al. (1998) and POMDPModels.jl: ``r_listen`` = -1,
    ``r_tiger`` = -100, ``r_escape`` = +10, ``p_correct`` = 0.85, ``discount`` = 0.95.
    """

    def __init__(
        self,
        r_listen: float = -1.0,
        r_tiger: float = -100.0,
        r_escape: float = 10.0,
        p_correct: float = 0.85,
        discount: float = 0.95,
    ) -> None:
        if not 0.5 <= p_correct <= 1.0:
            raise ValueError(f"p_correct: expected a probability in [0.5, 1], got {p_correct!r}")
        if not 0.0 < discount <= 1.0:
            raise ValueError(f"discount: expected a value in (0, 1], got {discount!r}")
        self.r_listen = float(r_listen)
        self.r_tiger = float(r_tiger)
        self.r_escape = float(r_escape)
        self.p_correct = float(p_correct)
        self.discount = float(discount)
        # R(s, a) as a dict: one lookup per step in the planners' inner loops.
        self._reward = {
            (TIGER_LEFT, LISTEN): self.r_listen,
            (TIGER_RIGHT, LISTEN): self.r_listen,
            (TIGER_LEFT, OPEN_LEFT): self.r_tiger,
            (TIGER_RIGHT, OPEN_RIGHT): self.r_tiger,
            (TIGER_LEFT, OPEN_RIGHT): self.r_escape,
            (TIGER_RIGHT, OPEN_LEFT): self.r_escape,
        }

    def initial_state(self, rng: np.random.Generator) -> str:
        """s0 uniform over the two doors."""
        return TIGER_LEFT if rng.random() < 0.5 else TIGER_RIGHT

    def actions(self, state: str) -> Sequence[str]:
        """All three actions are legal in every state."""
        return ACTIONS

    def reward(self, state: str, action: str) -> float:
        """R(s, a): -1 to listen, -100 to open the tiger's door, +10 to open the other."""
        try:
            return self._reward[(state, action)]
        except KeyError:
            raise ValueError(
                f"state, action: expected one of {STATES} and {ACTIONS}, got {state!r}, {action!r}"
            ) from None

    def gen(self, state: str, action: str, rng: np.random.Generator) -> Step[str, str]:
        """Draw (s', o, r): listening keeps s and hears it right w.p. p_correct; opening resets."""
        r = self.reward(state, action)
        u = rng.random()
        if action == LISTEN:
            obs = _HEARD[state] if u < self.p_correct else _MISHEARD[state]
            return Step(state, obs, r)
        # After opening, s' and o are independent fair coins; one uniform draw serves both.
        nxt = TIGER_LEFT if u < 0.5 else TIGER_RIGHT
        obs = HEAR_LEFT if (u < 0.25 or u >= 0.75) else HEAR_RIGHT
        return Step(nxt, obs, r)

    def obs_weight(self, state: str, action: str, next_state: str, observation: str) -> float:
        """Z(o | a, s'): p_correct / 1 - p_correct after listening, 1/2 after opening a door."""
        if action != LISTEN:
            return 0.5
        return self.p_correct if observation == _HEARD[next_state] else 1.0 - self.p_correct

    def is_terminal(self, state: str) -> bool:
        """Tiger has no terminal state."""
        return False

    def tables(self) -> POMDPTables:
        """Tiger as arrays (:mod:`ccsbench_core.finite`); Z and R are this model's own ``obs_weight`` and
        ``reward`` values. The draw table is ``gen``'s: listening hears the true side for u < p_correct;
        opening a door gives (tiger-left, hear-left) for u < 1/4, (tiger-left, hear-right) for u < 1/2,
        (tiger-right, hear-right) for u < 3/4, else (tiger-right, hear-left)."""
        n_s, n_a = len(STATES), len(ACTIONS)
        listen = ACTIONS.index(LISTEN)
        left, right = STATES.index(TIGER_LEFT), STATES.index(TIGER_RIGHT)
        hear_left, hear_right = OBSERVATIONS.index(HEAR_LEFT), OBSERVATIONS.index(HEAR_RIGHT)
        transition = np.zeros((n_s, n_a, n_s))
        transition[:, :, :] = 0.5  # opening a door resets the tiger uniformly
        transition[:, listen, :] = np.eye(n_s)
        observation = np.array(
            [[[self.obs_weight(STATES[0], a, sp, o) for o in OBSERVATIONS] for sp in STATES] for a in ACTIONS]
        )
        reward = np.array([[[self.reward(s, a)] * n_s for a in ACTIONS] for s in STATES])
        heard = {left: (hear_left, hear_right), right: (hear_right, hear_left)}
        reset = [
            (left, hear_left, 0.25),
            (left, hear_right, 0.5),
            (right, hear_right, 0.75),
            (right, hear_left, 1.0),
        ]
        outcomes = [
            [
                [(s, heard[s][0], self.p_correct), (s, heard[s][1], 1.0)] if a == LISTEN else reset
                for a in ACTIONS
            ]
            for s in (left, right)
        ]
        nxt, obs, cum, count = draw_table(outcomes, n_s, n_a)
        return POMDPTables(
            states=STATES, actions=ACTIONS, observations=OBSERVATIONS, transition=transition,
            observation=observation, reward=reward, discount=self.discount, terminal=np.zeros(n_s, bool),
            legal=np.ones((n_s, n_a), bool), outcome_next=nxt, outcome_obs=obs, outcome_cum=cum,
            outcome_count=count,
        )  # fmt: skip

    def update_belief(self, p_left: float, action: str, observation: str) -> float:
        """Exact Bayes update of b = P(tiger-left): b' ∝ Z(o | a, s') Σ_s T(s' | s, a) b(s)."""
        if action != LISTEN:
            return 0.5
        like_left = self.obs_weight(TIGER_LEFT, action, TIGER_LEFT, observation)
        like_right = self.obs_weight(TIGER_RIGHT, action, TIGER_RIGHT, observation)
        num = like_left * p_left
        return num / (num + like_right * (1.0 - p_left))

    def optimal_value(self, p_left: float, horizon: int) -> dict[str, float]:
        """Exact optimal Q-values Q_H(b, a) of the H-step problem from belief b = P(tiger-left).

        V_0 = 0 and Q_H(b, a) = R(b, a) + γ Σ_o P(o | b, a) V_{H-1}(b'_{a,o}) with V_H = max_a Q_H.
        After listening k more times "left" than "right" the odds of tiger-left are
        odds(b) · (p / (1 - p))^k, so the recursion is memoised on (k, steps left): O(H^2) work.
        Returns {action: Q_H(b, action)}; the optimal value is the maximum.
        """
        if not 0.0 <= p_left <= 1.0:
            raise ValueError(f"p_left: expected a probability in [0, 1], got {p_left!r}")
        if not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon: expected an integer >= 1, got {horizon!r}")
        return _TigerSolver(self, p_left).q_values(0, horizon)


class _TigerSolver:
    """Finite-horizon Tiger value recursion over (listening count difference, steps to go)."""

    def __init__(self, tiger: Tiger, p_left: float) -> None:
        self.tiger = tiger
        self.p_left = p_left
        self.value = lru_cache(maxsize=None)(self._value)
        # Opening a door resets the belief to 1/2 whatever p_left was.
        self.reset = self if p_left == 0.5 else _TigerSolver(tiger, 0.5)

    def belief(self, k: int) -> float:
        """P(tiger-left) after hearing left k more times than right, starting from p_left."""
        b = self.p_left
        for _ in range(abs(k)):
            b = self.tiger.update_belief(b, LISTEN, HEAR_LEFT if k > 0 else HEAR_RIGHT)
        return b

    def q_values(self, k: int, steps: int) -> dict[str, float]:
        """Q_steps(b_k, a) for the three actions."""
        t = self.tiger
        b = self.belief(k)
        p = t.p_correct
        p_hear_left = p * b + (1.0 - p) * (1.0 - b)
        after_left = self.value(k + 1, steps - 1)
        after_right = self.value(k - 1, steps - 1)
        future_listen = p_hear_left * after_left + (1.0 - p_hear_left) * after_right
        reset = self.reset.value(0, steps - 1)
        return {
            LISTEN: t.r_listen + t.discount * future_listen,
            OPEN_LEFT: b * t.r_tiger + (1.0 - b) * t.r_escape + t.discount * reset,
            OPEN_RIGHT: b * t.r_escape + (1.0 - b) * t.r_tiger + t.discount * reset,
        }

    def _value(self, k: int, steps: int) -> float:
        if steps == 0:
            return 0.0
        return max(self.q_values(k, steps).values())
