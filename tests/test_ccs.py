"""The CCS POMDP: actions, transitions, rewards, observations and their likelihood, replay, config."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ccsbench_core import spillpoint
from ccsbench_core.ccs import (
    FLOAT32_EPS,
    CCSConfig,
    CCSObservation,
    CCSState,
    Drill,
    Inject,
    Observe,
    SpillpointPOMDP,
    Stop,
)

# a realization whose injector at 0.5 sits in a merging pair of regions (capacity ≈ 0.0798)
REALIZATION = (0.11, 0.24, 0.063, 1.0)


@pytest.fixture(scope="module")
def pomdp() -> SpillpointPOMDP:
    return SpillpointPOMDP(CCSConfig.paper())


@pytest.fixture
def drilled(pomdp):
    state = pomdp.state_from_realization(*REALIZATION)
    step = pomdp.gen(state, Drill(0.5), np.random.default_rng(0))
    return step.next_state


def _run(pomdp, state, actions, seed=0):
    rng = np.random.default_rng(seed)
    history, states, rewards = [], [state], []
    for action in actions:
        state, observation, reward = pomdp.gen(state, action, rng)
        history.append((action, observation))
        states.append(state)
        rewards.append(reward)
    return history, states, rewards


def test_paper_preset_numbers(pomdp):
    c = pomdp.config
    assert c.dt == 0.1
    assert c.drill_locations == (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
    assert c.injection_rates == (0.01, 0.07)
    assert c.observation_configurations == (
        (0.25, 0.5, 0.75),
        (0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875),
    )
    assert (c.lambda_obs, c.sigma_height, c.sigma_thickness, c.sigma_drill) == (-0.1, 0.01, 0.01, 0.001)
    assert (c.lambda_leak, c.lambda_exited, c.lambda_trapped, c.discount) == (-1000, -1000, 100, 0.9)
    assert c.leak_threshold == 2.0**-23  # eps(Float32) ≈ 1.19e-7
    assert c.prior_bounds.tolist() == [[0.05, 0.25], [0.05, 0.5], [0.05, 0.5], [0.5, 1.5]]
    assert (c.grid_nodes, c.max_steps) == (51, 50)
    assert pomdp.x.shape == (51,) and pomdp.x[1] == pytest.approx(0.02)


def test_presets_and_bad_config():
    assert CCSConfig.preset("paper") == CCSConfig.paper()
    original = CCSConfig.preset("original-package")
    assert (original.lambda_leak, original.lambda_exited, original.sigma_height) == (-10, -10000, 0.1)
    with pytest.raises(ValueError, match="preset"):
        CCSConfig.preset("nope")
    for kwargs, name in [
        ({"dt": 0}, "dt"),
        ({"discount": 1.5}, "discount"),
        ({"sigma_height": -1}, "sigma_height"),
        ({"drill_locations": (0.0,)}, "drill_locations"),
        ({"injection_rates": (-0.1,)}, "injection_rates"),
        ({"prior_lobe": (0.3, 0.1)}, "prior_lobe"),
        ({"grid_nodes": 2}, "grid_nodes"),
        ({"max_steps": 0}, "max_steps"),
    ]:
        with pytest.raises(ValueError, match=name):
            CCSConfig(**kwargs)


def test_legal_actions(pomdp, drilled):
    state = pomdp.state_from_realization(*REALIZATION)
    assert pomdp.actions(state) == tuple(Drill(x) for x in pomdp.config.drill_locations)
    after = pomdp.actions(drilled)
    assert after[0] == Stop()
    assert set(after) == {
        Stop(),
        Inject(0.01),
        Inject(0.07),
        Observe((0.25, 0.5, 0.75)),
        Observe((0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875)),
    }
    for action in after:
        with pytest.raises(ValueError, match="action"):
            pomdp.gen(state, action, np.random.default_rng(0))
    with pytest.raises(ValueError, match="action"):
        pomdp.gen(drilled, Drill(0.5), np.random.default_rng(0))
    with pytest.raises(ValueError, match="action"):
        pomdp.gen(drilled, Inject(0.5), np.random.default_rng(0))
    stopped = pomdp.gen(drilled, Stop(), np.random.default_rng(0)).next_state
    assert pomdp.is_terminal(stopped) and pomdp.actions(stopped) == ()
    with pytest.raises(ValueError, match="action"):
        pomdp.gen(stopped, Inject(0.07), np.random.default_rng(0))


def test_drill_observation_and_state(pomdp):
    state = pomdp.state_from_realization(*REALIZATION)
    next_state, observation, reward = pomdp.gen(state, Drill(0.3), np.random.default_rng(3))
    assert next_state.x_inj == 0.3 and next_state.curve is not None
    assert reward == 0.0
    _, h = spillpoint.paper_surface(*REALIZATION[:3])
    node = int(np.argmax(pomdp.x >= 0.3 - 1e-9))
    assert pomdp.x[node] == pytest.approx(0.3)
    assert abs(observation.drill_height - h[node]) < 6 * pomdp.config.sigma_drill
    assert (observation.leak_left, observation.leak_right, observation.sensors) == (False, False, ())


def test_drill_node_is_the_grid_node_at_each_drill_location(pomdp):
    for x in pomdp.config.drill_locations:
        node = pomdp.drill_node(x)
        assert pomdp.x[node] == pytest.approx(x, abs=1e-12)
    with pytest.raises(ValueError, match="x: expected one of the drill locations"):
        pomdp.drill_node(0.55)


def test_inject_volumes_and_rewards(pomdp, drilled):
    capacity = drilled.curve.capacity(drilled.porosity)
    assert capacity == pytest.approx(0.0798, abs=1e-4)
    actions = [Inject(0.07)] * 20
    _, states, rewards = _run(pomdp, drilled, actions)
    for before, after, reward, action in zip(states[:-1], states[1:], rewards, actions, strict=True):
        assert after.injected == pytest.approx(before.injected + action.rate * 0.1, rel=1e-12)
        assert after.trapped + after.exited == after.injected
        assert after.trapped == min(after.injected, capacity)
        d_exited, d_trapped = after.exited - before.exited, after.trapped - before.trapped
        expected = -1000 * d_exited + 100 * d_trapped + (-1000 if d_exited > FLOAT32_EPS else 0)
        assert reward == pytest.approx(expected, rel=1e-12, abs=1e-12)
    first_leak = next(i for i, s in enumerate(states) if s.exited > 0)
    assert rewards[first_leak - 1] < -1000  # the leak indicator fires in the step that starts the leak
    assert states[-1].exited > 0


def test_leak_indicator_threshold(pomdp, drilled):
    capacity = drilled.curve.capacity(drilled.porosity)
    below = drilled._replace(injected=capacity, trapped=capacity)
    tiny = below._replace(injected=capacity + 1e-8, exited=1e-8)
    assert pomdp.reward(below, Inject(0.01), tiny) == pytest.approx(-1000 * 1e-8)  # no indicator
    big = below._replace(injected=capacity + 1e-6, exited=1e-6)
    assert pomdp.reward(below, Inject(0.01), big) == pytest.approx(-1000 * 1e-6 - 1000)


def test_observe_costs_and_sensor_readings(pomdp, drilled):
    history, states, rewards = _run(pomdp, drilled, [Inject(0.07)] * 5 + [Observe((0.25, 0.5, 0.75))])
    assert rewards[-1] == pytest.approx(-0.3)
    _, _, seven = _run(pomdp, states[-1], [Observe(pomdp.config.observation_configurations[1])])
    assert seven[0] == pytest.approx(-0.7)
    observation = history[-1][1]
    state = states[-1]
    thickness = state.curve.thickness(state.injected, state.porosity, np.array([0.25, 0.5, 0.75]))
    for (height, thick), truth in zip(observation.sensors, thickness, strict=True):
        if truth == 0.0:
            assert (height, thick) == (0.0, 0.0)
        else:
            assert abs(thick - truth) < 6 * pomdp.config.sigma_thickness
    assert thickness[1] > 0 and thickness[0] == 0.0  # injector region wet, left region dry


def test_leak_sensors_side_and_cumulative(pomdp, drilled):
    history, states, _ = _run(pomdp, drilled, [Inject(0.07)] * 15 + [Observe((0.25, 0.5, 0.75)), Stop()])
    leaking = [s.exited > 0 for s in states[1:]]
    for (_, observation), leak in zip(history, leaking, strict=True):
        assert observation.leak_right == leak  # this surface leaks on the right
        assert observation.leak_left is False
    assert history[-1][1].leak_right  # cumulative: still on after injection stopped


def test_obs_weight_zero_and_nonzero_cases(pomdp, drilled):
    state = _run(pomdp, drilled, [Inject(0.07)] * 5)[1][-1]
    action = Observe((0.25, 0.5, 0.75))
    thickness = state.curve.thickness(state.injected, state.porosity, np.array(action.locations))
    top = state.curve.top_height(np.array(action.locations))
    assert thickness[0] == 0.0 and thickness[1] > 0.0
    exact = CCSObservation(False, False, None, ((0.0, 0.0), (top[1], thickness[1]), (0.0, 0.0)))
    weight = pomdp.obs_weight(state, action, state, exact)
    sh, st = pomdp.config.sigma_height, pomdp.config.sigma_thickness
    assert weight == pytest.approx(1 / (2 * math.pi * sh * st), rel=1e-9)
    # a sensor that saw CO2 where none is predicted, and the reverse
    wet_where_dry = exact._replace(sensors=((0.3, 0.01), exact.sensors[1], (0.0, 0.0)))
    assert pomdp.obs_weight(state, action, state, wet_where_dry) == 0.0
    dry_where_wet = exact._replace(sensors=((0.0, 0.0), (0.0, 0.0), (0.0, 0.0)))
    assert pomdp.obs_weight(state, action, state, dry_where_wet) == 0.0
    # wrong leak sensor, wrong sensor count
    assert pomdp.obs_weight(state, action, state, exact._replace(leak_left=True)) == 0.0
    assert pomdp.obs_weight(state, action, state, exact._replace(sensors=exact.sensors[:2])) == 0.0
    # a noisy reading has a smaller but positive density
    noisy = exact._replace(sensors=((0.0, 0.0), (top[1] + sh, thickness[1] - st), (0.0, 0.0)))
    assert 0 < pomdp.obs_weight(state, action, state, noisy) == pytest.approx(weight * math.exp(-1))
    # inject and stop observations: indicator of the leak sensors only
    assert pomdp.obs_weight(state, Inject(0.07), state, CCSObservation(False, False)) == 1.0
    assert pomdp.obs_weight(state, Inject(0.07), state, CCSObservation(False, True)) == 0.0


def test_obs_weight_drill(pomdp):
    state = pomdp.state_from_realization(*REALIZATION)
    next_state, observation, _ = pomdp.gen(state, Drill(0.5), np.random.default_rng(0))
    mean = next_state.curve.h[25]
    sigma = pomdp.config.sigma_drill
    expected = math.exp(-0.5 * ((observation.drill_height - mean) / sigma) ** 2) / (
        sigma * math.sqrt(2 * math.pi)
    )
    assert pomdp.obs_weight(state, Drill(0.5), next_state, observation) == pytest.approx(expected)
    assert pomdp.obs_weight(state, Drill(0.5), next_state, observation._replace(drill_height=None)) == 0.0


def test_determinism_with_seeded_generator(pomdp, drilled):
    actions = [Inject(0.07), Observe((0.25, 0.5, 0.75)), Inject(0.01), Observe((0.25, 0.5, 0.75))]
    assert _run(pomdp, drilled, actions, seed=7) == _run(pomdp, drilled, actions, seed=7)
    assert _run(pomdp, drilled, actions, seed=7)[0] != _run(pomdp, drilled, actions, seed=8)[0]
    a = pomdp.initial_state(np.random.default_rng(5))
    b = pomdp.initial_state(np.random.default_rng(5))
    assert a == b and hash(a) == hash(b)


def test_states_hash_by_value_and_curve_is_shared(pomdp):
    s1 = pomdp.gen(pomdp.state_from_realization(*REALIZATION), Drill(0.5), np.random.default_rng(0))[0]
    s2 = pomdp.gen(pomdp.state_from_realization(*REALIZATION), Drill(0.5), np.random.default_rng(1))[0]
    assert s1 == s2 and hash(s1) == hash(s2) and s1.curve is s2.curve
    assert s1 != s1._replace(injected=0.01)
    assert isinstance(s1, CCSState) and len({s1, s2}) == 1


def test_prior_sampling_and_density(pomdp):
    params = pomdp.sample_prior_params(np.random.default_rng(0), 5000)
    bounds = pomdp.config.prior_bounds
    assert params.shape == (5000, 4)
    assert np.all(params >= bounds[:, 0]) and np.all(params <= bounds[:, 1])
    assert np.allclose(params.mean(axis=0), bounds.mean(axis=1), atol=0.02)
    logp = pomdp.prior_logpdf(params)
    assert np.allclose(logp, -np.log(0.2 * 0.45 * 0.45 * 1.0))
    assert pomdp.prior_logpdf(np.array([[0.3, 0.2, 0.2, 1.0]]))[0] == -np.inf


def test_history_loglik_equals_sum_of_step_logweights(pomdp):
    state = pomdp.state_from_realization(*REALIZATION)
    seven = pomdp.config.observation_configurations[1]
    actions = [Drill(0.5)] + [Inject(0.07)] * 4 + [Observe(seven)] + [Inject(0.07)] * 8 + [Observe(seven)]
    history, states, _ = _run(pomdp, state, actions, seed=11)
    expected = sum(
        pomdp.obs_logweight(action, s_next, observation)
        for (action, observation), s_next in zip(history, states[1:], strict=True)
    )
    others = np.array([REALIZATION, [0.2, 0.3, 0.3, 1.0], [0.11, 0.24, 0.063, 0.7]])
    loglik = pomdp.history_loglik(others, history)
    assert loglik[0] == pytest.approx(expected, rel=1e-9)
    assert np.isfinite(expected) and loglik[1] == -np.inf
    # the replayed states equal the ones the episode reached
    replayed = pomdp.states_from_params(others[:1], history)[0]
    assert replayed == states[-1]
    # θ' with another porosity: the recorded observations weighted at the states θ' reaches
    other_states = _run(pomdp, pomdp.state_from_realization(*others[2]), actions)[1][1:]
    manual = sum(pomdp.obs_logweight(a, s, o) for (a, o), s in zip(history, other_states, strict=True))
    assert loglik[2] == pytest.approx(manual, rel=1e-9) or (loglik[2] == manual == -np.inf)


def test_appended_loglik_is_the_history_loglik_of_each_extended_history(pomdp, monkeypatch):
    """For candidate readings of one more Observe (simulated from other realizations, wet and dry, one with
    a leak flag set), each row equals history_loglik of the history extended by that reading, exactly, and
    the physics runs once for all of them."""
    state = pomdp.state_from_realization(*REALIZATION)
    seven = pomdp.config.observation_configurations[1]
    actions = [Drill(0.5)] + [Inject(0.07)] * 4 + [Observe(seven)] + [Inject(0.07)] * 6
    history = _run(pomdp, state, actions, seed=5)[0]
    rng = np.random.default_rng(8)
    realizations = [REALIZATION, [0.2, 0.3, 0.3, 1.0], [0.11, 0.24, 0.063, 0.7], [0.06, 0.4, 0.1, 0.55]]
    sources = [_run(pomdp, pomdp.state_from_realization(*r), actions)[1][-1] for r in realizations]
    readings = [pomdp.gen(s, Observe(seven), rng).observation for s in sources]
    readings.append(readings[0]._replace(leak_left=True))
    params = np.array([*realizations, [0.15, 0.2, 0.2, 1.2]])
    calls = []
    original = spillpoint.observe_batch
    monkeypatch.setattr(spillpoint, "observe_batch", lambda *a: calls.append(1) or original(*a))
    appended = pomdp.appended_loglik(params, history, Observe(seven), readings)
    assert appended.shape == (len(readings), len(params)) and len(calls) == 1
    for row, reading in zip(appended, readings, strict=True):
        expected = pomdp.history_loglik(params, (*history, (Observe(seven), reading)))
        np.testing.assert_array_equal(row, expected)
    assert np.isfinite(appended[0, 0]) and np.all(appended[-1] == -np.inf)  # REALIZATION does not leak here
    assert len({tuple(r) for r in appended[:-1]}) > 1  # the readings tell the realizations apart


def test_history_loglik_rejects_illegal_histories(pomdp):
    with pytest.raises(ValueError, match="history"):
        pomdp.history_loglik(np.array([REALIZATION]), [(Inject(0.07), CCSObservation(False, False))])


def test_remaining_capacity_and_records(pomdp, drilled):
    capacity = drilled.curve.capacity(drilled.porosity)
    assert pomdp.remaining_capacity(drilled) == pytest.approx(capacity)
    later = _run(pomdp, drilled, [Inject(0.07)] * 3)[1][-1]
    assert pomdp.remaining_capacity(later) == pytest.approx(capacity - 0.021)
    undrilled = pomdp.state_from_realization(*REALIZATION)
    best = max(
        spillpoint.capacity(pomdp.x, pomdp.surface(undrilled.params), x, 1.0)
        for x in pomdp.config.drill_locations
    )
    assert pomdp.remaining_capacity(undrilled) == pytest.approx(best)
    assert pomdp.state_record(later) == {"injected": later.injected, "trapped": later.trapped, "exited": 0.0}


def test_capacities_are_each_row_s_fill_curve_capacity(pomdp):
    """The batched capacities agree with each row's own fill sequence (FillCurve, another code path)."""
    theta = pomdp.sample_prior_params(np.random.default_rng(5), 40)
    for x in pomdp.config.drill_locations:
        expected = [pomdp.fill_curve(tuple(row), x).capacity(row[3]) for row in theta]
        assert pomdp.capacities(theta, x) == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_state_from_realization_validates(pomdp):
    for args, name in [((math.nan, 0.2, 0.2, 1.0), "lobe"), ((0.1, 0.2, 0.2, 0.0), "porosity")]:
        with pytest.raises(ValueError, match=name):
            pomdp.state_from_realization(*args)


@pytest.mark.parametrize("preset", ["paper", "cpomdp-icaps23"])
def test_propagate_is_successive_gen_next_states_with_the_same_draws(preset):
    """propagate(states, a, rng) == [gen(s, a, rng).next_state ...] field by field (curve included), for
    every action kind, and leaves the generator where the successive gen calls leave it."""
    model = SpillpointPOMDP(CCSConfig.preset(preset))
    rng = np.random.default_rng(5)
    fresh = [model.initial_state(rng) for _ in range(12)]
    drilled = [
        model.gen(s, Drill(model.config.drill_locations[i % 3]), rng).next_state for i, s in enumerate(fresh)
    ]
    # and half of them after one injection at the largest rate
    filled = [model.gen(s, Inject(max(model.config.injection_rates)), rng).next_state for s in drilled[::2]]
    cases = [(fresh, Drill(model.config.drill_locations[0]))]
    cases += [(drilled + filled, action) for action in model.actions(drilled[0])]
    for states, action in cases:
        by_gen, by_propagate = np.random.default_rng(9), np.random.default_rng(9)
        expected = [model.gen(s, action, by_gen).next_state for s in states]
        got = model.propagate(states, action, by_propagate)
        assert [tuple(s[:6]) for s in got] == [tuple(s[:6]) for s in expected]
        assert all(a.curve is b.curve for a, b in zip(got, expected, strict=True))
        assert by_gen.random() == by_propagate.random()  # the same number of draws were taken
    with pytest.raises(ValueError, match="action"):
        model.propagate(fresh, Stop(), np.random.default_rng(0))
