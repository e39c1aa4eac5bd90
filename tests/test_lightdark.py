"""LightDark1D: dynamics, rewards, observation density, and consistency of the replay form with gen."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, stats

from ccsbench_core.models.lightdark import (
    ACTIVE,
    STOPPED,
    LightDark1D,
    LightDarkState,
    observation_std,
)
from ccsbench_core.pomdp import POMDP, ReplayModel

MOVES = (-10, -5, -1, 1, 5, 10)


@pytest.fixture
def model() -> LightDark1D:
    return LightDark1D()


def test_is_a_pomdp_and_a_replay_model(model: LightDark1D) -> None:
    assert isinstance(model, POMDP)
    assert isinstance(model, ReplayModel)
    assert model.param_names == ("y0",)
    assert model.discount == 0.9


def test_initial_state_follows_the_prior(model: LightDark1D) -> None:
    rng = np.random.default_rng(3)
    y0 = np.array([model.initial_state(rng).y0 for _ in range(4000)])
    # mean 2, std 3: the sample mean is within 4 standard errors, the std within 5%.
    assert abs(y0.mean() - 2.0) < 4 * 3.0 / math.sqrt(y0.size)
    assert abs(y0.std() - 3.0) < 0.15
    state = model.initial_state(np.random.default_rng(0))
    assert state.status == ACTIVE and state.y == state.y0


def test_noise_is_smallest_at_the_light() -> None:
    assert observation_std(5.0) == pytest.approx(0.01)
    assert observation_std(np.array([3.0, 7.0])) == pytest.approx(2.0 / math.sqrt(2.0) + 0.01)


def test_moves_cost_one_and_stop_scores_the_goal(model: LightDark1D) -> None:
    rng = np.random.default_rng(0)
    s = LightDarkState(ACTIVE, 0.4, 0.4)
    step = model.gen(s, 5, rng)
    assert step.next_state == LightDarkState(ACTIVE, 5.4, 0.4)
    assert step.reward == -1.0
    stop_inside = model.gen(s, 0, rng)
    assert stop_inside.reward == 10.0
    assert stop_inside.next_state.status == STOPPED and model.is_terminal(stop_inside.next_state)
    assert model.gen(LightDarkState(ACTIVE, -1.0, 0.0), 0, rng).reward == -10.0  # |y| < 1 is strict
    assert model.actions(s) == (-10, -5, -1, 0, 1, 5, 10)
    assert model.actions(stop_inside.next_state) == ()


def test_no_action_from_a_terminal_state(model: LightDark1D) -> None:
    with pytest.raises(ValueError, match="state"):
        model.gen(LightDarkState(STOPPED, 0.0, 0.0), 1, np.random.default_rng(0))


def test_obs_weight_is_the_normal_density(model: LightDark1D) -> None:
    s = LightDarkState(ACTIVE, 2.0, 2.0)
    sp = LightDarkState(ACTIVE, 3.0, 2.0)
    sigma = float(observation_std(3.0))
    assert model.obs_weight(s, 1, sp, 3.4) == pytest.approx(stats.norm.pdf(3.4, 3.0, sigma), rel=1e-12)
    total, _ = integrate.quad(lambda o: model.obs_weight(s, 1, sp, o), -30, 36, points=[3.0])
    assert total == pytest.approx(1.0, abs=1e-8)


def test_observations_have_the_modelled_spread(model: LightDark1D) -> None:
    rng = np.random.default_rng(5)
    s = LightDarkState(ACTIVE, 1.0, 1.0)
    obs = np.array([model.gen(s, 1, rng).observation for _ in range(4000)])
    assert abs(obs.mean() - 2.0) < 4 * float(observation_std(2.0)) / math.sqrt(obs.size)
    assert obs.std() == pytest.approx(float(observation_std(2.0)), rel=0.05)


def test_prior_logpdf(model: LightDark1D) -> None:
    theta = np.array([[-3.0], [2.0], [11.5]])
    np.testing.assert_allclose(model.prior_logpdf(theta), stats.norm.logpdf(theta[:, 0], 2.0, 3.0))
    draws = model.sample_prior_params(np.random.default_rng(1), 7)
    assert draws.shape == (7, 1)


def _rollout(model: LightDark1D, y0: float, actions: list[int], seed: int):
    rng = np.random.default_rng(seed)
    state = LightDarkState(ACTIVE, y0, y0)
    history, loglik = [], 0.0
    for a in actions:
        step = model.gen(state, a, rng)
        loglik += math.log(model.obs_weight(state, a, step.next_state, step.observation))
        history.append((a, step.observation))
        state = step.next_state
    return state, history, loglik


@settings(max_examples=50, deadline=None)
@given(
    y0=st.floats(-20, 20),
    actions=st.lists(st.sampled_from(MOVES), max_size=8),
    stop=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
)
def test_replay_matches_gen(y0: float, actions: list[int], stop: bool, seed: int) -> None:
    model = LightDark1D()
    actions = [*actions, 0] if stop else actions
    state, history, loglik = _rollout(model, y0, actions, seed)
    theta = np.array([[y0]])
    assert model.states_from_params(theta, history) == [state]
    assert model.history_loglik(theta, history)[0] == pytest.approx(loglik, rel=1e-12, abs=1e-12)
    np.testing.assert_array_equal(model.state_params(state), [y0])


def test_history_loglik_is_vectorised(model: LightDark1D) -> None:
    _, history, _ = _rollout(model, 1.0, [5, -1, 1, -5], seed=2)
    theta = np.array([[-2.0], [1.0], [4.5]])
    rows = [model.history_loglik(theta[i : i + 1], history)[0] for i in range(3)]
    np.testing.assert_allclose(model.history_loglik(theta, history), rows, rtol=1e-14)
    assert np.argmax(model.history_loglik(theta, history)) == 1  # the truth explains the data best
    assert model.history_loglik(theta, ()).tolist() == [0.0, 0.0, 0.0]


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"discount": 0.0}, "discount"),
        ({"discount": 1.5}, "discount"),
        ({"prior_std": 0.0}, "prior_std"),
        ({"prior_mean": math.inf}, "prior_mean"),
        ({"goal_radius": -1.0}, "goal_radius"),
    ],
)
def test_bad_configuration_names_the_argument(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        LightDark1D(**kwargs)


def test_bad_inputs_name_the_argument(model: LightDark1D) -> None:
    s = LightDarkState(ACTIVE, 0.0, 0.0)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="action"):
        model.gen(s, 2, rng)
    with pytest.raises(ValueError, match="params"):
        model.history_loglik(np.zeros(3), [])
    with pytest.raises(ValueError, match="history"):
        model.history_loglik(np.zeros((1, 1)), [(0, 1.0), (1, 1.0)])
    with pytest.raises(ValueError, match="history"):
        model.history_loglik(np.zeros((1, 1)), [(1, math.nan)])
    with pytest.raises(ValueError, match="n"):
        model.sample_prior_params(rng, -1)
