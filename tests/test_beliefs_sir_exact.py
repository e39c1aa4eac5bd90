"""The SIR filter's stored importance weights against their definition, and its refits at their boundaries.

The weight of every stored sample is recomputed from its definition (module docstring of
``ccsbench_core.beliefs.sir``), directly from the densities of the prior, the likelihood and the proposals
the run used: log w = log p0 + ℓ − log(f·p0 + (1 − f)·K̄), with K̄ the proposal of the sample's own
iteration (``per-iteration``) or the average over iterations of the proposals, each counted once per
iteration it served (``all-proposals``). The run accumulates these sums one iteration at a time; the test
sums them once, at the end. The refit rule "ESS >= n_e" is checked where the ESS equals n_e exactly
(four equal weights: ESS = 4.0 in floating point).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from scipy.special import logsumexp

from ccsbench_core.beliefs import SIRFilter, WeightedGaussianKDE
from ccsbench_core.beliefs.sir import _SIRRun


class ToyReplay:
    """θ ~ N(0, 2²) with no prior mass above 3; each reading at 1.0 with σ = 0.7; NaN (impossible) below
    −2.5; a reading None is impossible everywhere. A state is the tuple (θ,)."""

    param_names = ("x",)

    def sample_prior_params(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return 2.0 * rng.standard_normal((n, 1))

    def prior_logpdf(self, params: np.ndarray) -> np.ndarray:
        x = np.asarray(params)[:, 0]
        return np.where(x > 3.0, -np.inf, stats.norm.logpdf(x, scale=2.0))

    def history_loglik(self, params: np.ndarray, history) -> np.ndarray:
        x = np.asarray(params)[:, 0]
        if any(o is None for _, o in history):
            return np.full(x.shape, -np.inf)
        ll = len(history) * stats.norm.logpdf(x, loc=1.0, scale=0.7)
        return np.where(x < -2.5, np.nan, ll)

    def states_from_params(self, params: np.ndarray, history) -> list:
        return [tuple(row) for row in np.asarray(params)]

    def state_params(self, state) -> np.ndarray:
        return np.asarray(state, dtype=float)


FLOOR = np.array([0.3])
#: the proposals of the iterations: K1, K2, K2 again (a refit that kept it), K3, K3 again
PROPOSALS = [
    WeightedGaussianKDE(np.array([[-2.2], [0.4]]), None, 1.0, FLOOR),
    WeightedGaussianKDE(np.array([[2.6], [1.0], [2.9]]), np.array([0.5, 0.2, 0.3]), 1.0, FLOOR),
    None,
    WeightedGaussianKDE(np.array([[-3.5]]), None, 1.0, np.array([1.5])),
    None,
]


def _store(weighting: str, prior_fraction: float) -> tuple[_SIRRun, list[WeightedGaussianKDE]]:
    model = ToyReplay()
    weighting = "".join(list(weighting))  # built at run time: equal to the literal, not the same object
    sir = SIRFilter(model, n_particles=20, samples_per_iteration=40, prior_fraction=prior_fraction,
                    weighting=weighting)  # fmt: skip
    run = _SIRRun(sir, (("read", 1.0),), PROPOSALS[0])
    rng = np.random.default_rng(9)
    used = []
    for kde in PROPOSALS:
        run.kde = run.kde if kde is None else kde
        used.append(run.kde)
        run.iterate(rng)
    return run, used


@pytest.mark.parametrize("prior_fraction", [0.0, 0.3, 1.0])
@pytest.mark.parametrize("weighting", ["per-iteration", "all-proposals"])
def test_sir_stored_weights_are_their_definition(weighting: str, prior_fraction: float) -> None:
    run, used = _store(weighting, prior_fraction)
    model, f = ToyReplay(), prior_fraction
    theta = run.params
    assert theta.shape == (200, 1) and run.iterations == 5 and run.iteration_start == 160
    log_prior = model.prior_logpdf(theta)
    ll = model.history_loglik(theta, (("read", 1.0),))
    alive = np.isfinite(log_prior) & np.isfinite(ll)
    assert 0 < np.count_nonzero(~alive) < 100  # both kinds of dead sample occur, and live ones
    if weighting == "all-proposals":  # (1/5)·(K1 + 2·K2 + 2·K3) at every stored sample
        kbar = logsumexp([k.logpdf(theta) for k in used], axis=0) - np.log(5)
    else:  # each sample against its own iteration's proposal
        kbar = np.concatenate([k.logpdf(theta[40 * i : 40 * (i + 1)]) for i, k in enumerate(used)])
    with np.errstate(divide="ignore", invalid="ignore"):  # dead samples: q may be 0 there
        expected = log_prior + ll - np.log(f * np.exp(log_prior) + (1.0 - f) * np.exp(kbar))
    np.testing.assert_allclose(run.log_weights[alive], expected[alive], rtol=1e-9, atol=1e-12)
    assert np.all(run.log_weights[~alive] == -np.inf)


def _hand_store(mode: str, positive: int) -> _SIRRun:
    """Ten samples of one iteration, ``positive`` of them with equal weight; n_e = ceil(0.4·10) = 4."""
    sir = SIRFilter(ToyReplay(), n_particles=10, samples_per_iteration=10, elite_fraction=0.4, mode=mode)
    assert sir.n_elite == 4
    run = _SIRRun(sir, (("read", 1.0),), PROPOSALS[0])
    run.params = np.arange(10.0)[:, None]
    run.log_weights = np.where(np.arange(10) < positive, 0.0, -np.inf)
    run.iteration_start = 0
    run.resample(np.random.default_rng(0))
    return run


@pytest.mark.parametrize("mode", ["paper", "corrected"])
def test_sir_refit_at_an_ess_of_exactly_n_elite_keeps_the_weighted_samples(mode: str) -> None:
    """ESS = 4 = n_e: 'ESS >= n_e' holds, so the refit is the weighted one (no elite refit); with three
    equal weights (ESS 3 < 4) it is the elite refit. Either way the kernels sit on the positive samples."""
    run = _hand_store(mode, positive=4)
    run.refit()
    assert run.elite_refits == 0
    np.testing.assert_array_equal(np.sort(run.kde.points[:, 0]), [0.0, 1.0, 2.0, 3.0])
    run = _hand_store(mode, positive=3)
    run.refit()
    assert run.elite_refits == 1
    np.testing.assert_array_equal(np.sort(run.kde.points[:, 0]), [0.0, 1.0, 2.0])


def test_sir_depletion_of_two_particles_runs_every_iteration() -> None:
    """No sample ever has a positive weight: no distinct particle (n_unique 0), so even two particles do
    not stop the update as 'unique'; it runs its three iterations and recovers predictively."""
    model = ToyReplay()
    sir = SIRFilter(model, n_particles=2, samples_per_iteration=5, max_iterations=3)
    rng = np.random.default_rng(1)
    prior = sir.initial_belief(rng)
    belief = sir.update(prior, "read", None, rng)
    info = belief.info
    assert info["depleted"] is True and info["n_unique"] == 0
    assert info["iterations"] == 3 and info["stopped_by"] == "iterations"


def test_sir_corrected_mode_named_at_run_time_refits_on_the_current_iteration() -> None:
    """A mode equal to "corrected" but built at run time refits on the current iteration: ten stored
    samples of weight 1, then an iteration with four of weight e⁻⁵. The corrected refit fits those four
    (their ESS is 4 = n_e); the paper's would fit the resample of all stored samples, the first ten."""
    mode = "".join(["corr", "ected"])
    assert mode == "corrected" and mode is not "corrected"  # noqa: F632
    sir = SIRFilter(ToyReplay(), n_particles=10, samples_per_iteration=10, elite_fraction=0.4, mode=mode)
    run = _SIRRun(sir, (("read", 1.0),), PROPOSALS[0])
    run.params = np.arange(20.0)[:, None]
    run.log_weights = np.concatenate([np.zeros(10), np.where(np.arange(10) < 4, -5.0, -np.inf)])
    run.iteration_start = 10
    run.resample(np.random.default_rng(0))
    run.refit()
    assert run.elite_refits == 0
    np.testing.assert_array_equal(np.sort(run.kde.points[:, 0]), [10.0, 11.0, 12.0, 13.0])
