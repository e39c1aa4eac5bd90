"""The belief updaters on the CCS POMDP: drill at 0.5, inject, observe with the 7-sensor configuration.

The reference posterior is self-normalised importance sampling with the prior as proposal:
100,000 θ ~ p0 weighted by the likelihood of the whole history (one batched ``history_loglik``).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from ccsbench_core.beliefs import (
    BootstrapFilter,
    ParticleBelief,
    SIRFilter,
    effective_sample_size,
    normalised_log_weights,
)
from ccsbench_core.ccs import Drill, Inject, Observe, SpillpointPOMDP

TRUTH = (0.15, 0.3, 0.25, 1.0)  # (lobe, center, elev, porosity), inside the paper's prior


@pytest.fixture(scope="module")
def pomdp() -> SpillpointPOMDP:
    return SpillpointPOMDP()


@pytest.fixture(scope="module")
def history(pomdp: SpillpointPOMDP):
    """Drill at 0.5, inject at the high rate three times, observe twice with the 7 sensors."""
    seven = next(c for c in pomdp.config.observation_configurations if len(c) == 7)
    actions = [Drill(0.5), Inject(0.07), Inject(0.07), Observe(seven), Inject(0.07), Observe(seven)]
    rng = np.random.default_rng(0)
    state = pomdp.state_from_realization(*TRUTH)
    steps = []
    for a in actions:
        step = pomdp.gen(state, a, rng)
        steps.append((a, step.observation))
        state = step.next_state
    assert state.exited == 0.0  # no leak: the belief updates see only CO2 that stays
    # the scenario is informative: some sensor sees CO2
    assert any(reading != (0.0, 0.0) for _, o in steps for reading in o.sensors)
    return steps


@pytest.fixture(scope="module")
def reference(pomdp: SpillpointPOMDP, history):
    theta = pomdp.sample_prior_params(np.random.default_rng(123), 100_000)
    w = normalised_log_weights(pomdp.history_loglik(theta, history))
    assert effective_sample_size(w) > 50
    mean = w @ theta
    return mean, np.sqrt(w @ (theta - mean) ** 2)


def _params(belief: ParticleBelief) -> np.ndarray:
    return np.array([p.params for p in belief.particles])


def _drill_height(theta: np.ndarray) -> np.ndarray:
    """Top height at x = 0.5: lobe·sin(2.5π) + center·sin(π/2) + elev·0.5."""
    return theta[:, 0] + theta[:, 1] + 0.5 * theta[:, 2]


def _run(filt, history, seed: int) -> list[ParticleBelief]:
    rng = np.random.default_rng(seed)
    beliefs = [filt.initial_belief(rng)]
    for a, o in history:
        beliefs.append(filt.update(beliefs[-1], a, o, rng))
    return beliefs


def _concentrates(pomdp: SpillpointPOMDP, beliefs, history) -> None:
    """The final belief explains the history and is far narrower than the prior where the data speak."""
    prior, post = _params(beliefs[0]), _params(beliefs[-1])
    truth = np.array(TRUTH)
    # the drill reading pins lobe + center + elev/2 to σ_drill = 0.001; the prior spreads it ~0.16
    assert _drill_height(post).std() < 0.005 < 0.1 < _drill_height(prior).std()
    assert abs(_drill_height(post).mean() - _drill_height(truth[None, :])[0]) < 0.005
    # porosity is learned from the thickness readings
    assert post[:, 3].std() < 0.7 * prior[:, 3].std()
    final = beliefs[-1]
    assert final.history == tuple(history)
    assert all(p.x_inj == 0.5 for p in final.particles)
    assert all(p.injected == pytest.approx(0.021) for p in final.particles)
    assert np.all(np.isfinite(pomdp.history_loglik(post, history)))  # every particle explains it
    json.dumps(final.info)


def test_sir_posterior_contains_the_truth(pomdp: SpillpointPOMDP, history, reference) -> None:
    sir = SIRFilter(pomdp, n_particles=200, max_cpu_seconds=10.0)
    beliefs = _run(sir, history, seed=1)
    _concentrates(pomdp, beliefs, history)
    post = _params(beliefs[-1])
    truth = np.array(TRUTH)
    assert np.all(post.min(axis=0) <= truth) and np.all(truth <= post.max(axis=0))
    ref_mean, ref_std = reference
    assert np.all(np.abs(post.mean(axis=0) - ref_mean) < 0.75 * ref_std)
    assert np.all((0.4 * ref_std < post.std(axis=0)) & (post.std(axis=0) < 1.6 * ref_std))
    for b in beliefs[1:]:
        assert not b.info["depleted"] and b.info["stopped_by"] == "unique"
        assert b.n_unique >= 100


def test_bootstrap_posterior_depletes(pomdp: SpillpointPOMDP, history) -> None:
    """The basic filter's particle depletion, as the paper shows it: of 2000 prior particles only a
    few dozen survive the drill reading (σ = 0.001), and without rejuvenation the later readings can
    only reweight those. The belief still explains the data and concentrates, but with so few
    distinct surfaces that its range need not contain the true parameters."""
    beliefs = _run(BootstrapFilter(pomdp, n_particles=2000), history, seed=1)
    _concentrates(pomdp, beliefs, history)
    assert not any(b.info["depleted"] for b in beliefs[1:])  # some weight at every step: no refill
    unique = [b.n_unique for b in beliefs]
    assert unique[0] == 2000 and unique[-1] < 50 and unique == sorted(unique, reverse=True)
    assert beliefs[-1].info["n_unique"] == beliefs[-1].n_unique
    assert beliefs[1].info["ess"] < 100  # the drill reading leaves an ESS of a few dozen


LEAKY = (0.08, 0.25, 0.41, 0.73)  # a small trap at x = 0.5: CO2 leaks on the right after a few steps


@pytest.fixture(scope="module")
def leak_history(pomdp: SpillpointPOMDP):
    """Drill at 0.5, then inject at the high rate until the right leak sensor fires."""
    rng = np.random.default_rng(0)
    state = pomdp.state_from_realization(*LEAKY)
    steps = []
    for a in [Drill(0.5)] + [Inject(0.07)] * 8:
        step = pomdp.gen(state, a, rng)
        steps.append((a, step.observation))
        state = step.next_state
        if state.exited > 0.0:
            break
    assert steps[-1][1].leak_right and len(steps) >= 3
    return steps


def test_bootstrap_refills_from_the_prior_after_an_unpredicted_leak(pomdp: SpillpointPOMDP, leak_history):
    """200 particles: none of the few that survive the drill reading leaks at this volume, so every
    weight is zero. The refill draws prior surfaces weighted by the whole history (drill reading, no
    leak so far, right leak now): every refilled particle leaks on the right at this volume."""
    bf = BootstrapFilter(pomdp, n_particles=200, refill_max_samples=10_000)
    beliefs = _run(bf, leak_history, seed=1)
    info = beliefs[-1].info
    assert not any(b.info["depleted"] for b in beliefs[1:-1])
    assert info["depleted"] is True and info["depletion"] == "all-zero"
    assert info["recovery"] == "prior-refill" and info["refill_positive"] > 0
    assert info["refill_samples"] <= 10_000
    final = beliefs[-1]
    assert all(pomdp.leak_sensors(p) == (False, True) for p in final.particles)
    post = _params(final)
    assert np.all(np.isfinite(pomdp.history_loglik(post, leak_history)))
    assert abs(_drill_height(post).mean() - _drill_height(np.array([LEAKY]))[0]) < 0.005
    json.dumps(info)


def test_sir_follows_the_leak_without_depletion(pomdp: SpillpointPOMDP, leak_history) -> None:
    beliefs = _run(SIRFilter(pomdp, n_particles=200, max_cpu_seconds=10.0), leak_history, seed=1)
    final = beliefs[-1]
    assert not any(b.info["depleted"] for b in beliefs[1:])
    assert final.n_unique >= 100
    assert all(pomdp.leak_sensors(p) == (False, True) for p in final.particles)
    truth = np.array(LEAKY)
    post = _params(final)
    assert np.all(post.min(axis=0) <= truth) and np.all(truth <= post.max(axis=0))
