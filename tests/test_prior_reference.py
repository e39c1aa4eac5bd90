"""The prior Monte Carlo reference of ``benchmarks/tail_reference.py`` (``benchmarks/step_calibration.py``
holds the planner's step claims against): dropping the rows the drill reading excludes changes nothing,
and on a history with a sensor reading it agrees with defensive importance draws, an estimator of the same
tail that shares none of its draws."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import numpy as np
import pytest

from ccsbench_core.beliefs.importance import defensive_importance
from ccsbench_core.ccs import Drill, Inject, Observe, SpillpointPOMDP
from ccsbench_core.ccs.config import CCSConfig

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
#: A formation the prior holds and three full steps do not fill.
TRUTH = (0.15, 0.3, 0.25, 0.8)


@pytest.fixture(scope="module")
def reference():
    sys.path.insert(0, str(BENCHMARKS))
    try:
        yield importlib.import_module("tail_reference")
    finally:
        sys.path.remove(str(BENCHMARKS))


@pytest.fixture(scope="module")
def pomdp():
    return SpillpointPOMDP(CCSConfig.paper())


def _history(pomdp, actions, seed=1):
    state, rng, history = pomdp.state_from_realization(*TRUTH), np.random.default_rng(seed), []
    for action in actions:
        state, observation, _ = pomdp.gen(state, action, rng)
        history.append((action, observation))
    return tuple(history)


def test_dropping_the_rows_the_drill_excludes_changes_nothing(reference, pomdp):
    history = _history(pomdp, [Drill(0.3), Inject(0.07), Inject(0.07), Inject(0.07)])
    n = 400_000
    draws = reference.prior_draws(pomdp, history, n, np.random.default_rng(3))
    assert 0 < draws.theta.shape[0] < n / 10  # the drill reading excludes most of the prior
    rng = np.random.default_rng(3)
    every = np.vstack(
        [pomdp.sample_prior_params(rng, reference.PRIOR_CHUNK) for _ in range(n // reference.PRIOR_CHUNK)]
    )
    loglik = pomdp.history_loglik(every, history)
    weights = np.exp(loglik - loglik.max())
    injected = 3 * 0.07 * pomdp.config.dt
    for volume in (0.02, 0.05, 0.1):
        tail = (pomdp.capacities(every, 0.3) - injected) < volume
        full = weights[tail].sum() / weights.sum()
        estimate = reference.prior_tail(pomdp, draws, history, volume, injected)
        assert 0.0 < full < 1.0
        assert estimate.probability == pytest.approx(full, abs=1e-9)
        assert estimate.ess == pytest.approx(weights.sum() ** 2 / np.sum(weights**2), rel=1e-6)


def test_agrees_with_importance_draws_after_a_reading(reference, pomdp):
    sensors = Observe(pomdp.config.observation_configurations[0])
    history = _history(pomdp, [Drill(0.3), Inject(0.07), Inject(0.07), sensors])
    injected = 2 * 0.07 * pomdp.config.dt
    draws = reference.prior_draws(pomdp, history, 2_000_000, np.random.default_rng(4))
    # the importance draws: kernels around 200 rows resampled from another prior sample by likelihood
    other = reference.prior_draws(pomdp, history, 400_000, np.random.default_rng(5))
    loglik = pomdp.history_loglik(other.theta, history)
    p = np.exp(loglik - loglik.max())
    centres = other.theta[np.random.default_rng(6).choice(len(p), 200, p=p / p.sum())]
    spread = np.var(centres, axis=0) * 0.01 + 1e-8
    importance = defensive_importance(pomdp, centres, history, np.random.default_rng(7), 40_000, spread)
    alive = importance.weights > 0
    remaining = pomdp.capacities(importance.theta[alive], 0.3) - injected
    for volume in (0.02, 0.05):
        estimate = reference.prior_tail(pomdp, draws, history, volume, injected)
        tail = remaining < volume
        w = importance.weights[alive]
        other_p = w[tail].sum()
        other_se = np.sqrt(np.sum((w * (tail - other_p)) ** 2))
        assert 0.01 < estimate.probability < 0.99 and estimate.ess > 200
        assert abs(estimate.probability - other_p) <= 4 * np.hypot(estimate.se, other_se)
