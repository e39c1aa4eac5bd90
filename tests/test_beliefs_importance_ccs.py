"""Defensive importance sampling on the 4-parameter CCS posterior, against a large prior importance sample.

After a drill reading the posterior is a thin ridge (lobe + center + elev/2 pinned to σ = 0.001) across
four correlated parameters, so a covariance factor used the wrong way round (its transpose in the draws or
in the whitening of the density) changes the answers, which a one-dimensional model cannot show. The
reference is 2,000,000 prior draws weighted by the likelihood (an effective sample of about 8,600); the
estimates come from 300 particles resampled from it, with the SMC posterior's covariance floor. Tail
probabilities of single parameters and of linear combinations at the reference's 2% and 50% quantiles
must agree both ways within four combined standard errors; the draws must keep an effective sample of at
least 5% of their number. Broken on purpose (benchmarks/RESULTS.md, "Test power"): the transposed
whitening puts P(ridge < q2%) at 0.006 instead of 0.020 (about 6 standard errors), transposed draws
collapse the effective sample to 0.6% of the draws.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import numpy as np
import pytest

from ccsbench_core.beliefs import normalised_log_weights
from ccsbench_core.beliefs.importance import ImportanceDraws, defensive_importance
from ccsbench_core.beliefs.smc import SMCPosterior
from ccsbench_core.ccs import Drill, SpillpointPOMDP

REFERENCE_DRAWS = 2_000_000
PARTICLES = 300
REPEATS = 12
DRAWS = 8_000
#: Functions of θ = (lobe, center, elev, porosity) whose tails are checked.
FUNCTIONS = {
    "lobe": np.array([1.0, 0.0, 0.0, 0.0]),
    "center": np.array([0.0, 1.0, 0.0, 0.0]),
    "elev": np.array([0.0, 0.0, 1.0, 0.0]),
    "porosity": np.array([0.0, 0.0, 0.0, 1.0]),
    "ridge": np.array([1.0, 1.0, 0.5, 0.0]),  # what the drill reading pins
    "lobe - center": np.array([1.0, -1.0, 0.0, 0.0]),
    "elev - porosity": np.array([0.0, 0.0, 1.0, -1.0]),
}
LEVELS = (0.02, 0.5)


#: A file that keeps the reference between runs (set by benchmarks/mutation.py only: the mutation run of
#: importance.py reruns these tests once per mutant, and the reference, which does not use importance.py,
#: costs about 30 s). Unset, as in CI, the reference is computed afresh.
REFERENCE_CACHE = os.environ.get("CCSBENCH_IMPORTANCE_REFERENCE_CACHE")


@pytest.fixture(scope="module")
def ccs_case():
    pomdp = SpillpointPOMDP()
    rng = np.random.default_rng(1)
    state = pomdp.state_from_realization(0.25, 0.45, 0.15, 0.9)
    history = ((Drill(0.5), pomdp.gen(state, Drill(0.5), rng).observation),)
    if REFERENCE_CACHE is not None and Path(REFERENCE_CACHE).exists():
        with Path(REFERENCE_CACHE).open("rb") as cached:
            particles, ess, checks = pickle.load(cached)
        return pomdp, history, particles, SMCPosterior(pomdp)._floor_var, ess, checks
    theta = np.asarray(pomdp.sample_prior_params(rng, REFERENCE_DRAWS), dtype=float)
    loglik = np.asarray(pomdp.history_loglik(theta, history), dtype=float)
    weights = normalised_log_weights(np.where(np.isnan(loglik), -np.inf, loglik))
    ess = 1.0 / float(np.sum(weights**2))
    particles = theta[rng.choice(REFERENCE_DRAWS, PARTICLES, p=weights)]
    checks = []  # (function name, direction, threshold, reference probability, its standard error)
    for name, direction in FUNCTIONS.items():
        values = theta @ direction
        order = np.argsort(values)
        cumulative = np.cumsum(weights[order])
        for level in LEVELS:
            threshold = float(values[order][np.searchsorted(cumulative, level)])
            p = float(weights[values < threshold].sum())
            checks.append((name, direction, threshold, p, float(np.sqrt(p * (1 - p) / ess))))
    if REFERENCE_CACHE is not None:
        with Path(REFERENCE_CACHE).open("wb") as cache:
            pickle.dump((particles, ess, checks), cache)
    return pomdp, history, particles, SMCPosterior(pomdp)._floor_var, ess, checks


def _estimates(case):
    pomdp, history, particles, floor, _, checks = case
    table, ess = [], []
    for seed in range(REPEATS):
        draws = defensive_importance(
            pomdp, particles, history, np.random.default_rng(100 + seed), DRAWS, floor
        )
        table.append([draws.weights[draws.theta @ d < t].sum() for _, d, t, _, _ in checks])
        ess.append(draws.ess)
    return np.array(table), np.array(ess)


def test_the_reference_resolves_the_tails(ccs_case):
    *_, ess, checks = ccs_case
    assert ess > 5_000
    assert all(se < 0.0025 for *_, p, se in checks if p < 0.1)


def test_tail_probabilities_of_parameters_and_their_combinations_match_the_reference(ccs_case):
    *_, checks = ccs_case
    table, _ = _estimates(ccs_case)
    mean, se = table.mean(axis=0), table.std(axis=0, ddof=1) / np.sqrt(REPEATS)
    failures = []
    for (name, _, _, p, p_se), estimate, estimate_se in zip(checks, mean, se, strict=True):
        bound = 4.0 * np.hypot(p_se, estimate_se)
        if abs(estimate - p) > bound:
            failures.append(f"P({name} < q{p:.3f}) = {estimate:.4f}, reference {p:.4f} ± {bound:.4f}")
    assert failures == []


def test_the_draws_keep_an_effective_sample_of_at_least_five_percent(ccs_case):
    _, ess = _estimates(ccs_case)
    assert ess.min() >= 0.05 * DRAWS


def test_weights_and_effective_sample_size_on_known_ratios():
    """w_j ∝ exp(log ratio), impossible draws (-inf) weigh 0; ESS = (Σw)²/Σw² exactly; pooling two
    batches gives the weights of their concatenated ratios."""
    ratios = np.log(np.array([1.0, 1.0, 2.0, 4.0]))
    draws = ImportanceDraws(np.zeros((5, 1)), np.append(ratios, -np.inf))
    assert draws.weights == pytest.approx([0.125, 0.125, 0.25, 0.5, 0.0])
    assert draws.ess == pytest.approx(1 / (2 * 0.125**2 + 0.25**2 + 0.5**2))  # 64 / 22 = 2.909...
    shifted = ImportanceDraws(np.zeros((4, 1)), ratios + 700.0)  # no overflow: weights are relative
    assert shifted.weights == pytest.approx([0.125, 0.125, 0.25, 0.5]) and shifted.ess == pytest.approx(
        64 / 22
    )
    pooled = ImportanceDraws.concatenate(
        [ImportanceDraws(np.zeros((2, 1)), ratios[:2]), ImportanceDraws(np.ones((2, 1)), ratios[2:])]
    )
    assert pooled.weights == pytest.approx(draws.weights[:4]) and pooled.ess == pytest.approx(64 / 22)
    assert pooled.theta[:, 0].tolist() == [0.0, 0.0, 1.0, 1.0]
    nothing = ImportanceDraws(np.zeros((2, 1)), np.array([-np.inf, -np.inf]))
    assert nothing.ess == 0.0 and nothing.weights.tolist() == [0.0, 0.0]
