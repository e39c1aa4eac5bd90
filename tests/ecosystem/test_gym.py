"""The Gymnasium environment ccsbench/Spillpoint-v1: API conformance, determinism, and agreement with the
POMDP, the simulator and the leaderboard's seeds."""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium", reason="the gym extra (gymnasium) is not installed")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from ccsbench_core.ccs import CCSConfig, Drill, Inject, Observe, SpillpointPOMDP, Stop  # noqa: E402
from ccsbench_core.scenarios import resolve  # noqa: E402
from ccsbench_core.simulate import simulate  # noqa: E402
from leaderboard.gym import ENV_ID, SpillpointEnv  # noqa: E402

REALIZATION = {"lobe": 0.11, "center": 0.24, "elev": 0.063, "porosity": 1.0}


def _index(env: SpillpointEnv, action) -> int:
    return env.actions.index(action)


def _random_rollout(env, seed: int, policy_seed: int, options=None):
    """(observations, rewards, flags) of a masked random policy."""
    policy = np.random.default_rng(policy_seed)
    obs, info = env.reset(seed=seed, options=options)
    trace = [obs]
    rewards, flags = [], []
    while True:
        legal = np.flatnonzero(info["action_mask"])
        obs, reward, terminated, truncated, info = env.step(int(policy.choice(legal)))
        trace.append(obs)
        rewards.append(reward)
        flags.append((terminated, truncated))
        if terminated or truncated:
            return trace, rewards, flags, info


def test_registered_and_passes_the_gymnasium_checker():
    env = gymnasium.make(ENV_ID, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []
    assert isinstance(env.unwrapped, SpillpointEnv)


def test_module_prefixed_id_imports_the_module():
    env = gymnasium.make("leaderboard.gym:ccsbench/Spillpoint-v1")
    assert isinstance(env.unwrapped, SpillpointEnv)


def test_same_seed_same_rollout_and_different_seed_different_truth():
    a, b = SpillpointEnv(), SpillpointEnv()
    first = _random_rollout(a, seed=11, policy_seed=5)
    second = _random_rollout(b, seed=11, policy_seed=5)
    assert first[1] == second[1] and first[2] == second[2]
    for o1, o2 in zip(first[0], second[0], strict=True):
        assert o1.keys() == o2.keys()
        for key in o1:
            np.testing.assert_array_equal(o1[key], o2[key])
    a.reset(seed=11)
    truth_11 = a._state.params
    a.reset(seed=12)
    assert a._state.params != truth_11


def test_spaces_masks_and_observation_encoding():
    env = SpillpointEnv()
    config = env.config
    assert env.action_space.n == len(config.drill_locations) + 1 + len(config.injection_rates) + 2
    assert env.sensor_locations == tuple(0.125 * k for k in range(1, 8))
    obs, info = env.reset(seed=0, options={"realization": REALIZATION})
    assert obs in env.observation_space
    assert info["action_mask"].tolist() == [isinstance(a, Drill) for a in env.actions]
    obs, reward, _terminated, _truncated, info = env.step(_index(env, Drill(0.5)))
    assert obs["drill_height_valid"].tolist() == [1]
    assert abs(obs["drill_height"][0] - env.pomdp.surface(env._state.params)[25]) < 0.01
    assert info["action_mask"].tolist() == [not isinstance(a, Drill) for a in env.actions]
    env.step(_index(env, Inject(0.07)))
    three = config.observation_configurations[0]
    obs, reward, *_ = env.step(_index(env, Observe(three)))
    assert reward == pytest.approx(-0.1 * len(three))
    assert obs["sensors_valid"].tolist() == [int(x in three) for x in env.sensor_locations]
    assert np.all(obs["sensors"][obs["sensors_valid"] == 0] == 0.0)
    assert obs["drill_height_valid"].tolist() == [0]
    assert obs in env.observation_space


def test_terminated_on_stop_with_the_leaderboard_metrics():
    env = SpillpointEnv()
    env.reset(seed=0, options={"realization": REALIZATION})
    env.step(_index(env, Drill(0.3)))
    env.step(_index(env, Inject(0.07)))
    *_, terminated, truncated, info = env.step(_index(env, Stop()))
    assert terminated and not truncated
    assert info["action_mask"].sum() == 0
    metrics = info["episode_metrics"]
    assert metrics["steps"] == 3 and metrics["leaked"] == 0.0
    assert metrics["return"] == pytest.approx(100 * 0.007)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_truncated_after_max_steps():
    env = SpillpointEnv()
    env.reset(seed=1, options={"realization": REALIZATION})
    env.step(_index(env, Drill(0.5)))
    observe = _index(env, Observe(env.config.observation_configurations[0]))
    for step in range(2, env.config.max_steps + 1):
        *_, terminated, truncated, info = env.step(observe)
        assert not terminated
        assert truncated == (step == env.config.max_steps)
    assert info["step"] == 50 and info["episode_metrics"]["observe_actions"] == 49


def test_illegal_actions_are_ignored_or_raise():
    env = SpillpointEnv(illegal_action_reward=-1.0)
    env.reset(seed=0, options={"realization": REALIZATION})
    _obs, reward, terminated, _truncated, info = env.step(_index(env, Stop()))  # Stop before drilling
    assert info["illegal_action"] and reward == -1.0 and not terminated and info["step"] == 1
    assert env._state == env._initial
    strict = SpillpointEnv(illegal_action="raise")
    strict.reset(seed=0)
    with pytest.raises(ValueError, match="not legal"):
        strict.step(_index(strict, Stop()))
    for bad in (-1, 14, 1.0, True, "0"):
        with pytest.raises(ValueError, match="action"):
            strict.step(bad)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"render_mode": "human"}, "render_mode"),
        ({"illegal_action": "skip"}, "illegal_action"),
        ({"config": 3}, "config"),
        ({"illegal_action_reward": float("nan")}, "illegal_action_reward"),
    ],
)
def test_bad_constructor_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SpillpointEnv(**kwargs)


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"realisation": REALIZATION}, "unknown"),
        ({"realization": {"lobe": 0.1}}, "missing"),
        ({"realization": "flat"}, "realization"),
        ({"realization": REALIZATION, "scenario_set": "paper-v1"}, "either"),
        ({"scenario_set": "paper-v1", "scenario": 1.5}, "scenario"),
        ({"realization": [0.1, 0.2, 0.2, 0.0]}, "porosity"),
    ],
)
def test_bad_reset_options(options, match):
    with pytest.raises(ValueError, match=match):
        SpillpointEnv().reset(seed=0, options=options)


def test_realization_forms_agree():
    env = SpillpointEnv()
    values = tuple(REALIZATION.values())
    for form in (REALIZATION, list(values), np.array(values)):
        env.reset(seed=0, options={"realization": form})
        assert env._state.params == values


def test_scenario_option_reproduces_the_simulator_with_the_public_seeds():
    """Same actions, same observations and rewards: the env uses the episode's public environment stream."""
    from ccsbench_core.ccs.policies import ScheduleAgent

    scenario_set = resolve("paper-v1")
    pomdp = SpillpointPOMDP(scenario_set.config)
    r = scenario_set.realizations[2]
    truth = pomdp.state_from_realization(r.lobe, r.center, r.elev, r.porosity)
    episode = simulate(pomdp, ScheduleAgent(pomdp), truth, scenario_set.public_seeds(2, 0).environment_rng())
    env = SpillpointEnv(scenario_set.config)
    env.reset(options={"scenario_set": "paper-v1", "scenario": 2})
    assert env._state == truth
    for action, observation, reward in zip(
        episode.actions, episode.observations, episode.rewards, strict=True
    ):
        obs, env_reward, terminated, truncated, info = env.step(_index(env, action))
        assert env_reward == reward
        assert obs["leak"].tolist() == [observation.leak_left, observation.leak_right]
        if observation.sensors:
            assert obs["sensors"][obs["sensors_valid"] == 1].tolist() == [
                list(s) for s in observation.sensors
            ]
    assert terminated or truncated
    assert info["episode_metrics"] == episode.metrics | {"illegal_actions": 0.0}


def test_scenario_set_config_must_match_the_env():
    env = SpillpointEnv(CCSConfig.original_package())
    with pytest.raises(ValueError, match="config"):
        env.reset(options={"scenario_set": "paper-v1"})


def test_render_rgb_array():
    env = SpillpointEnv(render_mode="rgb_array")
    env.reset(seed=0, options={"realization": REALIZATION})
    before = env.render()
    env.step(_index(env, Drill(0.3)))
    env.step(_index(env, Inject(0.07)))
    after = env.render()
    assert before.dtype == np.uint8 and before.ndim == 3 and before.shape[2] == 3
    assert before.shape == after.shape and not np.array_equal(before, after)
    with pytest.warns(UserWarning, match="render_mode"):
        assert SpillpointEnv().render() is None


def test_a_constrained_variant_reports_the_step_costs():
    env = gymnasium.make(ENV_ID, variant="cpomdp-icaps23").unwrapped
    assert env.config == CCSConfig.preset("cpomdp-icaps23") and env.config.max_steps == 25
    _, info = env.reset(seed=0, options={"realization": REALIZATION})
    assert "cost" not in info
    exited, costs = [0.0], []
    for action in [Drill(0.5), *([Inject(0.07)] * 20), Stop()]:
        _, _, terminated, truncated, info = env.step(_index(env, action))
        costs.append(info["cost"][0])
        exited.append(env._state.exited)
        if terminated or truncated:
            break
    assert costs == [after - before for before, after in itertools.pairwise(exited)]
    assert sum(costs) > 0  # the 20 injections overflow the capacity (about 0.08)
    discounted = sum(0.9**t * c for t, c in enumerate(costs))
    assert info["episode_metrics"]["discounted_cost"] == pytest.approx(discounted, rel=1e-12)
    assert info["episode_metrics"]["constraint_exceeded"] == 1.0


def test_unconstrained_env_has_no_cost_and_variant_excludes_config():
    env = SpillpointEnv()
    env.reset(seed=0)
    *_, info = env.step(0)
    assert "cost" not in info
    with pytest.raises(ValueError, match="variant"):
        SpillpointEnv(config="paper", variant="cobets-icra24")
