"""Tests of the Tiger POMDP: model numbers, sampling frequencies, exact finite-horizon values."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ccsbench_core.models import Tiger
from ccsbench_core.models.tiger import (
    ACTIONS,
    HEAR_LEFT,
    HEAR_RIGHT,
    LISTEN,
    OBSERVATIONS,
    OPEN_LEFT,
    OPEN_RIGHT,
    STATES,
    TIGER_LEFT,
    TIGER_RIGHT,
)
from ccsbench_core.pomdp import POMDP


def test_is_a_pomdp_with_the_classic_numbers():
    t = Tiger()
    assert isinstance(t, POMDP)
    assert t.discount == 0.95
    assert t.reward(TIGER_LEFT, LISTEN) == -1.0
    assert t.reward(TIGER_LEFT, OPEN_LEFT) == -100.0
    assert t.reward(TIGER_LEFT, OPEN_RIGHT) == 10.0
    assert t.reward(TIGER_RIGHT, OPEN_RIGHT) == -100.0
    assert t.reward(TIGER_RIGHT, OPEN_LEFT) == 10.0
    assert all(tuple(t.actions(s)) == ACTIONS for s in STATES)
    assert not any(t.is_terminal(s) for s in STATES)
    assert len({*STATES, *ACTIONS, *OBSERVATIONS}) == 7


def test_obs_weight_is_a_distribution():
    t = Tiger()
    for s, a, sp in itertools.product(STATES, ACTIONS, STATES):
        assert sum(t.obs_weight(s, a, sp, o) for o in OBSERVATIONS) == pytest.approx(1.0)
    assert t.obs_weight(TIGER_LEFT, LISTEN, TIGER_LEFT, HEAR_LEFT) == 0.85
    assert t.obs_weight(TIGER_LEFT, OPEN_LEFT, TIGER_RIGHT, HEAR_LEFT) == 0.5


def test_gen_frequencies_match_the_model():
    t = Tiger()
    rng = np.random.default_rng(1)
    n = 20_000
    listens = [t.gen(TIGER_LEFT, LISTEN, rng) for _ in range(n)]
    assert all(step.next_state == TIGER_LEFT and step.reward == -1.0 for step in listens)
    heard = sum(step.observation == HEAR_LEFT for step in listens) / n
    assert heard == pytest.approx(0.85, abs=0.01)
    opens = [t.gen(TIGER_RIGHT, OPEN_LEFT, rng) for _ in range(n)]
    assert all(step.reward == 10.0 for step in opens)
    left = np.array([step.next_state == TIGER_LEFT for step in opens])
    hear_left = np.array([step.observation == HEAR_LEFT for step in opens])
    # s' and o are independent fair coins after opening.
    for a, b in itertools.product([True, False], repeat=2):
        assert np.mean((left == a) & (hear_left == b)) == pytest.approx(0.25, abs=0.01)


def _draws(seed: int) -> list:
    t = Tiger()
    rng = np.random.default_rng(seed)
    return [t.gen(t.initial_state(rng), a, rng) for a in ACTIONS * 5]


def test_same_seed_same_draws():
    assert _draws(7) == _draws(7)
    assert _draws(7) != _draws(8)


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="p_correct"):
        Tiger(p_correct=1.5)
    with pytest.raises(ValueError, match="discount"):
        Tiger(discount=0.0)
    with pytest.raises(ValueError, match="state, action"):
        Tiger().reward("tiger-up", LISTEN)
    with pytest.raises(ValueError, match="horizon"):
        Tiger().optimal_value(0.5, 0)
    with pytest.raises(ValueError, match="p_left"):
        Tiger().optimal_value(1.2, 3)


def _brute_force_value(t: Tiger, joint: dict[str, float], steps: int) -> float:
    """Max over actions of the expected return, the belief kept as an unnormalised joint P(s, h).

    Independent of Tiger.update_belief: it sums the joint probability of every history.
    """
    if steps == 0:
        return 0.0
    best = -np.inf
    for a in ACTIONS:
        value = sum(p * t.reward(s, a) for s, p in joint.items())
        for o in OBSERVATIONS:
            nxt = dict.fromkeys(STATES, 0.0)
            for s, p in joint.items():
                for sp in STATES:
                    trans = (1.0 if sp == s else 0.0) if a == LISTEN else 0.5
                    nxt[sp] += p * trans * t.obs_weight(s, a, sp, o)
            if sum(nxt.values()) > 0:
                value += t.discount * _brute_force_value(t, nxt, steps - 1)
        best = max(best, value)
    return best


@pytest.mark.parametrize("p_left", [0.5, 0.3, 0.95])
@pytest.mark.parametrize("horizon", [1, 2, 3, 4, 6])
def test_optimal_value_matches_brute_force(p_left, horizon):
    t = Tiger()
    q = t.optimal_value(p_left, horizon)
    expected = _brute_force_value(t, {TIGER_LEFT: p_left, TIGER_RIGHT: 1 - p_left}, horizon)
    assert max(q.values()) == pytest.approx(expected, abs=1e-9)


def test_optimal_value_known_numbers():
    t = Tiger()
    assert t.optimal_value(0.5, 1) == {LISTEN: -1.0, OPEN_LEFT: -45.0, OPEN_RIGHT: -45.0}
    # Two listens are worth less than nothing, a third makes opening worth it.
    assert max(t.optimal_value(0.5, 2).values()) == pytest.approx(-1.95)
    assert max(t.optimal_value(0.5, 3).values()) > 0
    # The value grows with the horizon towards the infinite-horizon value (about 19.4).
    values = [max(t.optimal_value(0.5, h).values()) for h in (10, 30, 90)]
    assert values == sorted(values)
    assert 17.0 < values[-1] < 19.5


def test_update_belief_is_bayes():
    t = Tiger()
    b = t.update_belief(0.5, LISTEN, HEAR_LEFT)
    assert b == pytest.approx(0.85)
    assert t.update_belief(b, LISTEN, HEAR_RIGHT) == pytest.approx(0.5)
    assert t.update_belief(0.9, OPEN_LEFT, HEAR_RIGHT) == 0.5
