"""Particle beliefs, low-variance resampling, the weighted KDE, and the bootstrap and SIR filters.

The filters are validated on LightDark1D, whose posterior over y0 is one-dimensional and can be computed
exactly on a fine grid: p(y0 | h) ∝ N(y0; 2, 3²) · Π_k N(o_k; y_k, σ(y_k)²).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from ccsbench_core.beliefs import (
    BootstrapFilter,
    ParticleBelief,
    SIRFilter,
    WeightedGaussianKDE,
    effective_sample_size,
    low_variance_resample,
    normalised_log_weights,
)
from ccsbench_core.models.lightdark import ACTIVE, LightDark1D, LightDarkState
from ccsbench_core.pomdp import POMDP, Step

TRUE_Y0 = -1.3
# Towards the light (y = 5), a few looks around it, then back towards the goal.
MOVES = (5, 1, 1, -1, 1, -5, -1)


# ------------------------------------------------------------------------------------------ helpers
def _episode(model: LightDark1D, seed: int, moves: Sequence[int] = MOVES):
    """True states and the (action, observation) history of moving from TRUE_Y0."""
    rng = np.random.default_rng(seed)
    state = LightDarkState(ACTIVE, TRUE_Y0, TRUE_Y0)
    history = []
    for a in moves:
        step = model.gen(state, a, rng)
        history.append((a, step.observation))
        state = step.next_state
    return state, history


def _grid_posterior(model: LightDark1D, history) -> tuple[float, float]:
    """Exact posterior mean and std of y0 on a grid of spacing 1e-4 over the prior's ±8σ."""
    grid = np.arange(2.0 - 24.0, 2.0 + 24.0, 1e-4)[:, None]
    logp = model.prior_logpdf(grid) + model.history_loglik(grid, history)
    w = normalised_log_weights(logp)
    mean = float(w @ grid[:, 0])
    return mean, float(math.sqrt(w @ (grid[:, 0] - mean) ** 2))


def _filter_moments(belief: ParticleBelief) -> tuple[float, float]:
    y0 = np.array([p.y0 for p in belief.particles])
    mean = float(belief.weights @ y0)
    return mean, float(math.sqrt(belief.weights @ (y0 - mean) ** 2))


def _run(filt, model: LightDark1D, history, seed: int) -> list[ParticleBelief]:
    rng = np.random.default_rng(seed)
    beliefs = [filt.initial_belief(rng)]
    for a, o in history:
        beliefs.append(filt.update(beliefs[-1], a, o, rng))
    return beliefs


class ImpossibleLightDark(LightDark1D):
    """LightDark1D in which the observation value IMPOSSIBLE has probability zero under every state."""

    IMPOSSIBLE = 1.0e6

    def obs_weight(self, state, action, next_state, observation) -> float:
        if observation == self.IMPOSSIBLE:
            return 0.0
        return super().obs_weight(state, action, next_state, observation)

    def history_loglik(self, params, history):
        loglik = super().history_loglik(params, history)
        if any(o == self.IMPOSSIBLE for _, o in history):
            loglik[:] = -np.inf
        return loglik


@dataclasses.dataclass(frozen=True)
class Counter:
    """State of CountingPOMDP: a hidden integer that each step increments."""

    value: int


class CountingPOMDP(POMDP[Counter, str, int]):
    """A generic (non-replay) POMDP: s0 uniform on 0..9, 'tick' adds 1, o = value exactly."""

    discount = 0.9

    def initial_state(self, rng: np.random.Generator) -> Counter:
        return Counter(int(rng.integers(10)))

    def actions(self, state: Counter) -> Sequence[str]:
        return ("tick",)

    def gen(self, state: Counter, action: str, rng: np.random.Generator) -> Step:
        nxt = Counter(state.value + 1)
        return Step(nxt, nxt.value, 0.0)

    def obs_weight(self, state, action, next_state, observation) -> float:
        return 1.0 if observation == next_state.value else 0.0

    def is_terminal(self, state: Counter) -> bool:
        return False


# ------------------------------------------------------------------------------ low-variance resampling
@settings(max_examples=60, deadline=None)
@given(
    weights=st.lists(st.floats(0.0, 10.0), min_size=1, max_size=40).filter(lambda w: sum(w) > 0),
    n=st.integers(1, 300),
    seed=st.integers(0, 2**32 - 1),
)
def test_low_variance_counts_are_within_one_of_expectation(weights, n, seed) -> None:
    w = np.array(weights)
    idx = low_variance_resample(w, n, np.random.default_rng(seed))
    assert idx.shape == (n,) and idx.dtype.kind == "i"
    counts = np.bincount(idx, minlength=w.size)
    expected = n * w / w.sum()
    assert np.all(np.abs(counts - expected) < 1.0 + 1e-9)
    assert np.all(counts[w == 0.0] == 0)


def test_low_variance_is_deterministic_and_unbiased() -> None:
    w = np.array([0.1, 0.0, 0.6, 0.3])
    a = low_variance_resample(w, 7, np.random.default_rng(11))
    b = low_variance_resample(w, 7, np.random.default_rng(11))
    np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(0)
    counts = [np.bincount(low_variance_resample(w, 7, rng), minlength=4) for _ in range(4000)]
    mean_counts = np.mean(counts, axis=0)
    np.testing.assert_allclose(mean_counts, 7 * w, atol=0.05)


@pytest.mark.parametrize("scale", [5e-324, 1e-300, 1e300])
def test_low_variance_handles_extreme_weight_scales(scale: float) -> None:
    counts = np.bincount(low_variance_resample(np.array([scale, scale, 0.0]), 4, np.random.default_rng(0)))
    assert counts.tolist() == [2, 2]


def test_low_variance_accepts_unnormalised_weights() -> None:
    rng = np.random.default_rng(1)
    np.testing.assert_array_equal(
        low_variance_resample(np.array([2.0, 6.0]), 4, rng),
        low_variance_resample(np.array([0.25, 0.75]), 4, np.random.default_rng(1)),
    )


@pytest.mark.parametrize(
    ("weights", "n", "name"),
    [
        (np.array([0.0, 0.0]), 3, "weights"),
        (np.array([1.0, -0.1]), 3, "weights"),
        (np.array([1.0, np.nan]), 3, "weights"),
        (np.array([]), 3, "weights"),
        (np.ones((2, 2)), 3, "weights"),
        (np.array([1.0]), 0, "n"),
        (np.array([1.0]), 2.5, "n"),
    ],
)
def test_low_variance_bad_input(weights, n, name) -> None:
    with pytest.raises(ValueError, match=name):
        low_variance_resample(weights, n, np.random.default_rng(0))


def test_low_variance_needs_a_generator() -> None:
    with pytest.raises(ValueError, match="rng"):
        low_variance_resample(np.ones(3), 3, 42)


def test_weight_helpers() -> None:
    assert effective_sample_size(np.ones(8)) == pytest.approx(8.0)
    assert effective_sample_size(np.zeros(3)) == 0.0
    w = normalised_log_weights(np.array([-np.inf, 0.0, math.log(3.0), -1e6]))
    np.testing.assert_allclose(w, [0.0, 0.25, 0.75, 0.0])
    assert normalised_log_weights(np.array([-np.inf, np.nan])).tolist() == [0.0, 0.0]


# ------------------------------------------------------------------------------------ particle belief
def test_particle_belief_is_frozen_and_validated() -> None:
    b = ParticleBelief(("a", "b", "a"), np.array([0.2, 0.5, 0.3]), (("x", 1),), {"k": 1})
    assert b.n_unique == 2 and len(b) == 3
    assert b.ess == pytest.approx(1.0 / (0.04 + 0.25 + 0.09))
    with pytest.raises(dataclasses.FrozenInstanceError):
        b.particles = ("c",)
    with pytest.raises(ValueError):
        b.weights[0] = 1.0
    with pytest.raises(ValueError, match="weights"):
        ParticleBelief(("a", "b"), np.array([0.5, 0.6]))
    with pytest.raises(ValueError, match="weights"):
        ParticleBelief(("a", "b"), np.array([1.0]))
    with pytest.raises(ValueError, match="weights"):
        ParticleBelief(("a", "b"), np.array([1.5, -0.5]))
    with pytest.raises(ValueError, match="particles"):
        ParticleBelief((), np.array([]))


def test_particle_belief_sampling() -> None:
    b = ParticleBelief(("a", "b", "c"), np.array([0.0, 0.25, 0.75]))
    assert b.n_unique == 2  # zero-weight particles do not count
    draws = b.sample_many(np.random.default_rng(4), 4000)
    assert "a" not in draws
    assert draws.count("c") / 4000 == pytest.approx(0.75, abs=0.03)
    assert b.sample_many(np.random.default_rng(9), 5) == b.sample_many(np.random.default_rng(9), 5)
    assert b.sample(np.random.default_rng(2)) in ("b", "c")
    assert b.sample_many(np.random.default_rng(2), 0) == []
    with pytest.raises(ValueError, match="n"):
        b.sample_many(np.random.default_rng(2), -1)


# -------------------------------------------------------------------------------------- weighted KDE
def test_kde_matches_scipy_with_silverman_bandwidth() -> None:
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(60, 2)) @ np.array([[1.0, 0.0], [0.8, 0.3]])
    w = rng.uniform(0.1, 1.0, 60)
    ours = WeightedGaussianKDE(pts, w, bandwidth_scale=1.0, floor_std=np.full(2, 1e-12))
    ref = stats.gaussian_kde(pts.T, bw_method="silverman", weights=w)
    x = rng.normal(size=(25, 2))
    np.testing.assert_allclose(ours.logpdf(x), ref.logpdf(x.T), rtol=1e-10)
    half = WeightedGaussianKDE(pts, w, bandwidth_scale=0.5, floor_std=np.full(2, 1e-12))
    np.testing.assert_allclose(half.covariance, 0.25 * ours.covariance, rtol=1e-10)


def test_kde_floor_spreads_a_collapsed_sample() -> None:
    kde = WeightedGaussianKDE(np.full((5, 2), 3.0), None, 0.5, np.array([0.1, 0.2]))
    np.testing.assert_allclose(kde.covariance, np.diag([0.01, 0.04]), atol=1e-15)
    draws = kde.sample(np.random.default_rng(0), 5000)
    np.testing.assert_allclose(draws.std(axis=0), [0.1, 0.2], rtol=0.05)
    expected = stats.multivariate_normal([3.0, 3.0], np.diag([0.01, 0.04])).logpdf([[3.1, 2.9]])
    assert kde.logpdf(np.array([[3.1, 2.9]]))[0] == pytest.approx(expected, rel=1e-12)


def test_kde_is_a_density() -> None:
    rng = np.random.default_rng(1)
    kde = WeightedGaussianKDE(rng.normal(size=(30, 1)), rng.uniform(size=30), 0.5, np.array([1e-3]))
    grid = np.linspace(-10, 10, 20001)[:, None]
    assert np.trapezoid(np.exp(kde.logpdf(grid)), grid[:, 0]) == pytest.approx(1.0, abs=1e-6)


# ------------------------------------------------------------------------------ convergence on LightDark
@pytest.fixture(scope="module")
def model() -> LightDark1D:
    return LightDark1D()


@pytest.fixture(scope="module")
def episode(model: LightDark1D):
    return _episode(model, seed=7)


def _check_converged(model: LightDark1D, beliefs: list[ParticleBelief], history) -> None:
    exact_mean, exact_std = _grid_posterior(model, history)
    mean, std = _filter_moments(beliefs[-1])
    # the exact posterior contains the truth, and the filter matches the exact posterior
    assert abs(exact_mean - TRUE_Y0) < 3.0 * exact_std
    assert abs(mean - exact_mean) < 0.4 * exact_std + 0.02
    assert 0.5 * exact_std < std < 2.0 * exact_std
    assert std < 0.1 * model.prior_std
    stds = [_filter_moments(b)[1] for b in beliefs]
    assert stds[-1] < stds[1] < stds[0]
    final = beliefs[-1]
    true_y = TRUE_Y0 + sum(a for a, _ in history)
    ys = np.array([p.y for p in final.particles])
    assert abs(float(final.weights @ ys) - true_y) < 3.0 * exact_std + 0.02
    assert final.history == tuple(history)
    json.dumps(final.info)


def test_bootstrap_converges_on_lightdark(model: LightDark1D, episode) -> None:
    _, history = episode
    beliefs = _run(BootstrapFilter(model, n_particles=2000), model, history, seed=1)
    _check_converged(model, beliefs, history)
    assert not any(b.info.get("depleted") for b in beliefs[1:])
    assert beliefs[-1].info["filter"] == "bootstrap"


def test_sir_converges_on_lightdark(model: LightDark1D, episode) -> None:
    _, history = episode
    beliefs = _run(SIRFilter(model, n_particles=200), model, history, seed=1)
    _check_converged(model, beliefs, history)
    for b in beliefs[1:]:
        info = b.info
        assert info["filter"] == "sir" and not info["depleted"]
        assert info["stopped_by"] == "unique" and info["n_unique"] >= 100
        assert info["samples"] == 100 * info["iterations"]
        assert info["cpu_seconds"] >= 0.0 and info["budget_stopped"] is False


@pytest.mark.parametrize("prior_fraction", [0.0, 1.0])
def test_sir_extreme_prior_fractions(model: LightDark1D, episode, prior_fraction: float) -> None:
    _, history = episode
    sir = SIRFilter(model, n_particles=200, prior_fraction=prior_fraction, max_iterations=400)
    beliefs = _run(sir, model, history[:3], seed=2)
    exact_mean, exact_std = _grid_posterior(model, history[:3])
    mean, std = _filter_moments(beliefs[-1])
    assert abs(mean - exact_mean) < 0.4 * exact_std + 0.02
    assert 0.5 * exact_std < std < 2.0 * exact_std


def test_sir_all_proposals_weighting_converges(model: LightDark1D, episode) -> None:
    _, history = episode
    beliefs = _run(SIRFilter(model, n_particles=200, weighting="all-proposals"), model, history, seed=1)
    _check_converged(model, beliefs, history)
    assert all(b.info["weighting"] == "all-proposals" for b in beliefs[1:])


@pytest.mark.parametrize(
    "kwargs",
    [{"max_iterations": 1}, {"prior_fraction": 1.0, "n_particles": 2000, "max_iterations": 4}],
)
def test_sir_weightings_agree_where_they_must(model: LightDark1D, episode, kwargs: dict) -> None:
    """With one iteration K̄ = K_1 in both weightings; with f = 1 the KDE plays no part (w = L)."""
    _, history = episode
    a, b = (
        _run(SIRFilter(model, weighting=w, **kwargs), model, history[:2], seed=5)
        for w in ("per-iteration", "all-proposals")
    )
    for x, y in zip(a, b, strict=True):
        assert x.particles == y.particles


def test_sir_uses_the_whole_history(model: LightDark1D, episode) -> None:
    """A belief that carries the history but is told only the newest observation still gets it all."""
    _, history = episode
    sir = SIRFilter(model, n_particles=200)
    rng = np.random.default_rng(3)
    prior = sir.initial_belief(rng)
    # the prior particles, but with the history of all but the last step attached
    start = ParticleBelief(prior.particles, prior.weights, tuple(history[:-1]))
    belief = sir.update(start, *history[-1], rng)
    exact_mean, exact_std = _grid_posterior(model, history)
    mean, _ = _filter_moments(belief)
    assert abs(mean - exact_mean) < 0.4 * exact_std + 0.02


# ---------------------------------------------------------------------------------------- determinism
def _same(a: ParticleBelief, b: ParticleBelief) -> bool:
    strip = {"cpu_seconds"}
    return (
        a.particles == b.particles
        and np.array_equal(a.weights, b.weights)
        and {k: v for k, v in a.info.items() if k not in strip}
        == {k: v for k, v in b.info.items() if k not in strip}
    )


@pytest.mark.parametrize("make", [lambda m: BootstrapFilter(m, 500), lambda m: SIRFilter(m, 100)])
def test_filters_are_deterministic(model: LightDark1D, episode, make) -> None:
    _, history = episode
    first = _run(make(model), model, history[:4], seed=21)
    second = _run(make(model), model, history[:4], seed=21)
    other = _run(make(model), model, history[:4], seed=22)
    assert all(_same(a, b) for a, b in zip(first, second, strict=True))
    assert not _same(first[-1], other[-1])


# ----------------------------------------------------------------------------------------- depletion
def test_bootstrap_refills_from_the_prior_on_depletion(model: LightDark1D, episode) -> None:
    _, history = episode
    bf = BootstrapFilter(model, n_particles=300)
    rng = np.random.default_rng(5)
    belief = bf.update(bf.initial_belief(rng), *history[0], rng)
    # y is near 3.7: an observation at 1e4 has density exp(-~1e8) = 0.0 under every particle,
    # yet a finite log-likelihood, so a refill weighted in log space recovers a belief
    a, o = 1, 1.0e4
    depleted = bf.update(belief, a, o, rng)
    info = depleted.info
    assert info["depleted"] is True and info["depletion"] == "all-zero"
    assert info["recovery"] == "prior-refill"
    assert 300 <= info["refill_samples"] <= 3000 and info["refill_positive"] > 0
    assert depleted.n_unique == info["n_unique"] >= 1
    assert depleted.history == (history[0], (a, o))
    # the refill follows the likelihood of the whole history: particles far out towards 1e4
    assert np.mean([p.y for p in depleted.particles]) > 10.0
    json.dumps(info)


def test_bootstrap_predictive_recovery_when_the_history_is_impossible() -> None:
    model = ImpossibleLightDark()
    bf = BootstrapFilter(model, n_particles=200, refill_max_samples=400)
    rng = np.random.default_rng(6)
    prior = bf.initial_belief(rng)
    belief = bf.update(prior, 1, model.IMPOSSIBLE, rng)
    info = belief.info
    assert info["depleted"] is True and info["recovery"] == "predictive"
    assert info["refill_failed"] is True and info["refill_samples"] == 400
    # the one-step prediction: every prior particle moved by +1, diversity kept
    assert belief.n_unique > 150
    assert sorted(p.y0 for p in belief.particles) == sorted(p.y0 for p in prior.particles)


def test_bootstrap_generic_pomdp_recovers_predictively() -> None:
    pomdp = CountingPOMDP()
    bf = BootstrapFilter(pomdp, n_particles=100)
    rng = np.random.default_rng(0)
    b0 = bf.initial_belief(rng)
    b1 = bf.update(b0, "tick", 4, rng)
    assert b1.info["depleted"] is False
    assert {p.value for p in b1.particles} == {4}
    b2 = bf.update(b1, "tick", 99, rng)  # impossible: the counter is 5
    assert b2.info["depleted"] is True and b2.info["recovery"] == "predictive"
    assert {p.value for p in b2.particles} == {5}
    assert "refill_samples" not in b2.info


def test_sir_reports_depletion_and_keeps_the_prediction() -> None:
    model = ImpossibleLightDark()
    sir = SIRFilter(model, n_particles=50, samples_per_iteration=20, max_iterations=3)
    rng = np.random.default_rng(8)
    prior = sir.initial_belief(rng)
    belief = sir.update(prior, 1, model.IMPOSSIBLE, rng)
    info = belief.info
    assert info["depleted"] is True and info["recovery"] == "predictive"
    assert info["iterations"] == 3 and info["n_positive"] == 0
    assert sorted(p.y0 for p in belief.particles) == sorted(p.y0 for p in prior.particles)
    assert all(p.y == pytest.approx(p.y0 + 1) for p in belief.particles)


# ----------------------------------------------------------------------------------- stopping rules
def test_sir_stops_at_max_iterations(model: LightDark1D, episode) -> None:
    _, history = episode
    # 10 samples per iteration can never give 1000 distinct particles in 3 iterations
    sir = SIRFilter(model, n_particles=2000, samples_per_iteration=10, max_iterations=3)
    rng = np.random.default_rng(0)
    b = sir.update(sir.initial_belief(rng), *history[0], rng)
    assert b.info["stopped_by"] == "iterations" and b.info["iterations"] == 3
    assert b.info["samples"] == 30 and len(b) == 2000


def test_sir_stops_at_the_cpu_budget(model: LightDark1D, episode) -> None:
    _, history = episode
    sir = SIRFilter(model, n_particles=2000, samples_per_iteration=10, max_cpu_seconds=1e-9)
    rng = np.random.default_rng(0)
    b = sir.update(sir.initial_belief(rng), *history[0], rng)
    assert b.info["stopped_by"] == "cpu" and b.info["budget_stopped"] is True
    assert b.info["iterations"] == 1


def test_sir_elite_refit_when_diversity_is_low(model: LightDark1D, episode) -> None:
    _, history = episode
    beliefs = _run(SIRFilter(model, n_particles=200), model, history, seed=4)
    assert sum(b.info["elite_refits"] for b in beliefs[1:]) >= 1


# -------------------------------------------------------------------------------------- bad arguments
@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"n_particles": 0}, "n_particles"),
        ({"n_particles": 10.5}, "n_particles"),
        ({"samples_per_iteration": 0}, "samples_per_iteration"),
        ({"max_cpu_seconds": 0.0}, "max_cpu_seconds"),
        ({"elite_fraction": 0.0}, "elite_fraction"),
        ({"elite_fraction": 1.2}, "elite_fraction"),
        ({"prior_fraction": -0.1}, "prior_fraction"),
        ({"prior_fraction": 1.5}, "prior_fraction"),
        ({"bandwidth_scale": -1.0}, "bandwidth_scale"),
        ({"bandwidth_floor": 0.0}, "bandwidth_floor"),
        ({"max_iterations": 0}, "max_iterations"),
        ({"weighting": "mixture"}, "weighting"),
    ],
)
def test_sir_bad_arguments(model: LightDark1D, kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        SIRFilter(model, **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"n_particles": 0}, "n_particles"),
        ({"refill_max_samples": 0}, "refill_max_samples"),
        ({"refill_target_ess": 0.5}, "refill_target_ess"),
    ],
)
def test_bootstrap_bad_arguments(model: LightDark1D, kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        BootstrapFilter(model, **kwargs)


def test_filters_reject_bad_models_beliefs_and_rngs(model: LightDark1D) -> None:
    with pytest.raises(ValueError, match="pomdp"):
        SIRFilter(CountingPOMDP())
    with pytest.raises(ValueError, match="pomdp"):
        BootstrapFilter(object())
    for filt in (BootstrapFilter(model, 10), SIRFilter(model, 10)):
        with pytest.raises(ValueError, match="rng"):
            filt.initial_belief(0)
        belief = filt.initial_belief(np.random.default_rng(0))
        with pytest.raises(ValueError, match="belief"):
            filt.update(list(belief.particles), 1, 0.0, np.random.default_rng(0))
        with pytest.raises(ValueError, match="rng"):
            filt.update(belief, 1, 0.0, None)


def test_bootstrap_rejects_an_all_terminal_belief(model: LightDark1D) -> None:
    bf = BootstrapFilter(model, 10)
    rng = np.random.default_rng(0)
    stopped = bf.update(bf.initial_belief(rng), 0, 0.0, rng)
    assert all(model.is_terminal(p) for p in stopped.particles)
    with pytest.raises(ValueError, match="terminal"):
        bf.update(stopped, 1, 0.0, rng)


def test_effective_sample_size_of_tiny_weights_does_not_underflow():
    from ccsbench_core.beliefs.particles import effective_sample_size

    assert effective_sample_size(np.full(20, 1e-170)) == pytest.approx(20.0)
    assert effective_sample_size(np.array([1e-300, 0.0, 1e-300])) == pytest.approx(2.0)
    assert effective_sample_size(np.zeros(5)) == 0.0


def test_sir_or_bootstrap_picks_by_model_and_halves_the_decision_budget():
    from ccsbench_core.beliefs import BootstrapFilter, SIRFilter, sir_or_bootstrap
    from ccsbench_core.models import LightDark1D, Tiger

    assert isinstance(sir_or_bootstrap(Tiger(), 50, 20, 60.0, 4.0), BootstrapFilter)
    sir = sir_or_bootstrap(LightDark1D(), 50, 20, 60.0, 4.0)
    assert isinstance(sir, SIRFilter) and sir.max_cpu_seconds == 2.0
    assert sir_or_bootstrap(LightDark1D(), 50, 20, 60.0).max_cpu_seconds == 60.0
