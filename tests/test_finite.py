"""Finite POMDPs as tables: Tiger's tables against its numbers and its gen, and the tables' validation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ccsbench_core._compiled import finite as compiled
from ccsbench_core.finite import FiniteModel, POMDPTables
from ccsbench_core.models import LightDark1D, Tiger
from ccsbench_core.models.tiger import ACTIONS, OBSERVATIONS, STATES


def test_tiger_is_a_finite_model_with_its_numbers():
    tiger = Tiger(p_correct=0.8)
    t = tiger.tables()
    assert isinstance(tiger, FiniteModel) and not isinstance(LightDark1D(), FiniteModel)
    assert (t.states, t.actions, t.observations, t.discount) == (STATES, ACTIONS, OBSERVATIONS, 0.95)
    listen, open_left, open_right = 0, 1, 2
    np.testing.assert_array_equal(t.transition[:, listen], np.eye(2))
    np.testing.assert_array_equal(t.transition[:, open_left], np.full((2, 2), 0.5))
    np.testing.assert_allclose(t.observation[listen], [[0.8, 0.2], [0.2, 0.8]])
    np.testing.assert_array_equal(t.observation[open_right], np.full((2, 2), 0.5))
    np.testing.assert_array_equal(t.reward[:, :, 0], [[-1.0, -100.0, 10.0], [-1.0, 10.0, -100.0]])
    np.testing.assert_array_equal(t.reward[:, :, 0], t.reward[:, :, 1])  # R(s, a) only
    assert not t.terminal.any() and t.legal.all()


@pytest.mark.parametrize("p_correct", [0.85, 0.5, 1.0])
def test_tiger_gen_draws_by_its_draw_table(p_correct):
    """One uniform per gen call, and the outcome the draw table maps it to."""
    tiger = Tiger(p_correct=p_correct)
    t = tiger.tables()
    for s, state in enumerate(STATES):
        for a, action in enumerate(ACTIONS):
            for seed in range(300):
                stepped, drawn = np.random.default_rng(seed), np.random.default_rng(seed)
                step = tiger.gen(state, action, stepped)
                nxt, obs, r = t.draw(s, a, drawn.random())
                assert tuple(step) == (STATES[nxt], OBSERVATIONS[obs], r)
                assert stepped.random() == drawn.random()


def test_the_draw_table_samples_transition_times_observation():
    t = Tiger().tables()
    for s in range(2):
        for a in range(3):
            k = t.outcome_count[s, a]
            joint = np.zeros((2, 2))
            np.add.at(
                joint,
                (t.outcome_next[s, a, :k], t.outcome_obs[s, a, :k]),
                np.diff(t.outcome_cum[s, a, :k], prepend=0.0),
            )
            np.testing.assert_allclose(joint, t.transition[s, a][:, None] * t.observation[a], atol=1e-12)


def _broken(**changes):
    return dataclasses.replace(Tiger().tables(), **changes)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda t: {"states": ("a", "a")}, "states"),
        (lambda t: {"discount": 1.5}, "discount"),
        (lambda t: {"reward": t.reward[:, :2]}, "reward"),
        (lambda t: {"transition": t.transition * 0.9}, "transition"),
        (lambda t: {"observation": t.observation[:, :, ::-1] * np.array([1.0, 0.5])}, "observation"),
        (lambda t: {"outcome_cum": t.outcome_cum * 0.99}, "outcome_cum"),
        (lambda t: {"outcome_obs": 1 - t.outcome_obs}, "outcome_cum"),  # samples the other observation
        (lambda t: {"outcome_next": t.outcome_next + 5}, "outcome_next"),
        (lambda t: {"legal": np.zeros_like(t.legal)}, "legal"),
        (lambda t: {"transition": t.transition * np.nan}, "transition"),
    ],
)
def test_bad_tables_are_rejected_by_name(change, message):
    with pytest.raises(ValueError, match=message):
        _broken(**change(Tiger().tables()))


def test_a_terminal_state_needs_no_rows():
    t = Tiger().tables()
    terminal = np.array([True, False])
    legal = t.legal.copy()
    legal[0] = False
    transition = t.transition.copy()
    transition[0] = 0.0  # not a distribution: ignored for a terminal state
    tables = _broken(terminal=terminal, legal=legal, transition=transition)
    assert tables.legal_actions(1) == [0, 1, 2] and tables.legal_actions(0) == []


def test_the_compiled_model_is_checked_against_the_pomdp():
    model = compiled.FiniteArrays(Tiger())
    terminal, legal_n, legal = model.arrays[:3]
    assert terminal.tolist() == [0, 0] and legal_n.tolist() == [3, 3] and legal[1].tolist() == [0, 1, 2]
    with pytest.raises(compiled.UnsupportedModelError, match="not a FiniteModel"):
        compiled.FiniteArrays(LightDark1D())

    class Discounted(Tiger):
        def tables(self) -> POMDPTables:
            return dataclasses.replace(super().tables(), discount=0.5)

    with pytest.raises(compiled.UnsupportedModelError, match="discount"):
        compiled.FiniteArrays(Discounted())


def test_the_kernel_warms_up():
    compiled.warm_up()
