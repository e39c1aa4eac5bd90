"""The SIR filter's two refit modes and the bootstrap filter's log-space weights and near-degeneracy.

* ``mode="paper"`` must reproduce the SIR filter ccsbench published (and ``pomcpow-sir``'s Table 1): the
  numbers pinned here were recorded with the code before the mode switch existed.
* ``mode="corrected"`` refits on the current iteration only (the paper's algorithm as written).
* The bootstrap filter weights in log space: a drill reading 50σ from every particle has a linear density
  of exactly 0.0 under all of them, yet its log weights rank them; near-degeneracy is reported and, when
  asked, refilled from the prior.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ccsbench_core.beliefs import (
    POSTERIORS,
    BootstrapFilter,
    ParticleBelief,
    SIRFilter,
    WeightedGaussianKDE,
    posterior_updater,
)
from ccsbench_core.beliefs.sir import _SIRRun
from ccsbench_core.ccs import Drill, Inject, Observe, SpillpointPOMDP
from ccsbench_core.models.lightdark import LightDark1D
from ccsbench_core.models.tiger import Tiger

TRUTH = (0.15, 0.3, 0.25, 1.0)
SIGMA_DRILL = 0.001


@pytest.fixture(scope="module")
def pomdp() -> SpillpointPOMDP:
    return SpillpointPOMDP()


@pytest.fixture(scope="module")
def history(pomdp: SpillpointPOMDP):
    """Drill at 0.5, inject twice at the high rate, observe with the 7 sensors (environment seed 0)."""
    seven = next(c for c in pomdp.config.observation_configurations if len(c) == 7)
    state = pomdp.state_from_realization(*TRUTH)
    rng = np.random.default_rng(0)
    steps = []
    for action in (Drill(0.5), Inject(0.07), Inject(0.07), Observe(seven)):
        step = pomdp.gen(state, action, rng)
        steps.append((action, step.observation))
        state = step.next_state
    return steps


def _run(filt, history, seed: int) -> list[ParticleBelief]:
    rng = np.random.default_rng(seed)
    beliefs = [filt.initial_belief(rng)]
    for a, o in history:
        beliefs.append(filt.update(beliefs[-1], a, o, rng))
    return beliefs[1:]


def _theta(belief: ParticleBelief) -> np.ndarray:
    return np.array([p.params for p in belief.particles])


# ------------------------------------------------------------------------------------ SIR paper mode
# (iterations, elite refits, distinct particles, stop rule, θ of the first particle, Σ θ over particles)
# after each of the four updates, SIRFilter(n_particles=40, samples_per_iteration=20), agent seed 7,
# recorded before the mode switch was added.
PAPER_PINS = [
    (63, 48, 21, "unique",
     [0.21093012279134468, 0.2504051324348692, 0.2302401303697324, 0.7642715660250498],
     [6.585540823726077, 11.83247296292631, 9.166990588346764, 42.00928988348623]),
    (80, 54, 21, "unique",
     [0.09627232394339867, 0.24587740567520033, 0.4665029893157535, 1.1389556505390823],
     [6.308268181292176, 9.865462421016094, 13.673043071656297, 41.31668996969833]),
    (101, 33, 20, "unique",
     [0.1600968356044138, 0.30593841435796676, 0.22001830624655516, 1.325341630237878],
     [4.7461841077558, 13.802730072960086, 8.943970395696095, 47.77597967892848]),
    (200, 158, 16, "iterations",
     [0.13747681311491, 0.39240988813081773, 0.09248601917280666, 0.8965933334449012],
     [6.8655901713060326, 9.217902769379268, 13.866788041919378, 46.60864866146194]),
]  # fmt: skip


@pytest.mark.parametrize("explicit", [False, True])
def test_paper_mode_reproduces_the_published_filter(pomdp, history, explicit: bool) -> None:
    kwargs = {"mode": "paper"} if explicit else {}
    sir = SIRFilter(pomdp, n_particles=40, samples_per_iteration=20, max_cpu_seconds=1e6, **kwargs)
    for belief, pin in zip(_run(sir, history, seed=7), PAPER_PINS, strict=True):
        iterations, elite_refits, n_unique, stopped_by, first, total = pin
        info = belief.info
        assert (info["iterations"], info["elite_refits"], info["n_unique"], info["stopped_by"]) == (
            iterations, elite_refits, n_unique, stopped_by,
        )  # fmt: skip
        assert info["mode"] == "paper"
        theta = _theta(belief)
        np.testing.assert_allclose(theta[0], first, rtol=1e-12, atol=0)
        np.testing.assert_allclose(theta.sum(axis=0), total, rtol=1e-12, atol=0)


def test_paper_mode_at_the_papers_settings_first_update(pomdp, history) -> None:
    """N = 200, 100 samples per iteration: the drill update, pinned the same way."""
    sir = SIRFilter(pomdp, max_cpu_seconds=1e6)
    rng = np.random.default_rng(7)
    belief = sir.update(sir.initial_belief(rng), *history[0], rng)
    assert (belief.info["iterations"], belief.info["elite_refits"], belief.n_unique) == (33, 32, 100)
    np.testing.assert_allclose(
        _theta(belief).sum(axis=0),
        [30.38902128203059, 56.32477242408719, 56.64529982146425, 205.59942445153828],
        rtol=1e-12,
        atol=0,
    )


# -------------------------------------------------------------------------------- SIR corrected mode
def _two_iteration_store(mode: str) -> _SIRRun:
    """A LightDark store whose first iteration holds the best samples and whose second does not.

    Iteration 1 proposes from a KDE at the posterior (y0 near 1.3 after observing 1.3 at the start);
    iteration 2 from a KDE far away (y0 = 20) with no prior samples: every sample of iteration 2 has a
    far smaller weight than the good ones of iteration 1.
    """
    model = LightDark1D()
    sir = SIRFilter(model, n_particles=50, samples_per_iteration=40, prior_fraction=0.0, mode=mode)
    history = ((0, 1.3),)
    floor = np.array([0.05])
    near = WeightedGaussianKDE(np.array([[1.3]]), None, 0.5, floor)
    run = _SIRRun(sir, history, near)
    rng = np.random.default_rng(11)
    run.iterate(rng)
    run.kde = WeightedGaussianKDE(np.array([[20.0]]), None, 0.5, np.array([0.5]))
    run.iterate(rng)
    run.resample(rng)
    return run


def test_corrected_elites_are_the_top_of_the_current_iteration() -> None:
    run = _two_iteration_store("corrected")
    n_elite = math.ceil(0.3 * 40)
    second = slice(40, 80)
    # independent: the n_e largest log weights among the 40 samples of iteration 2
    expected = 40 + np.argsort(run.log_weights[second])[::-1][:n_elite]
    assert run.params.shape == (80, 1) and run.iteration_start == 40
    run.refit()
    assert run.elite_refits == 1
    np.testing.assert_array_equal(np.sort(run.kde.points[:, 0]), np.sort(run.params[expected, 0]))
    assert np.all(run.kde.points[:, 0] > 10.0)  # all from the far iteration


def test_paper_mode_refits_on_all_stored_samples() -> None:
    """The published refit, for contrast: on the same store it fits the resample of all stored samples
    (each distinct resampled sample once, weighted by its count), i.e. iteration 1's good samples."""
    run = _two_iteration_store("paper")
    assert run.indices is not None
    distinct, counts = np.unique(run.indices, return_counts=True)
    assert np.all(distinct < 40)  # the resample holds only iteration 1's samples
    run.refit()
    assert run.elite_refits == 0
    order = np.argsort(run.params[distinct, 0])
    kde_order = np.argsort(run.kde.points[:, 0])
    np.testing.assert_array_equal(run.kde.points[kde_order, 0], run.params[distinct, 0][order])
    np.testing.assert_allclose(run.kde.weights[kde_order], (counts / counts.sum())[order], rtol=1e-12)


def test_corrected_refit_weights_the_current_iteration_without_duplicates() -> None:
    """With ESS_k >= n_e the next proposal is the weighted KDE of the iteration's own samples."""
    model = LightDark1D()
    sir = SIRFilter(model, n_particles=50, samples_per_iteration=40, prior_fraction=0.0, mode="corrected")
    # a flat likelihood (one observation far in the dark, σ large) keeps the weights near uniform
    broad = WeightedGaussianKDE(np.array([[2.0]]), None, 0.5, np.array([1.0]))
    run = _SIRRun(sir, ((0, 2.0),), broad)
    rng = np.random.default_rng(3)
    run.iterate(rng)
    run.iterate(rng)
    run.resample(rng)
    current = run.log_weights[40:]
    w = np.exp(current - current.max())
    w /= w.sum()
    assert 1.0 / np.sum(w**2) >= math.ceil(0.3 * 40)
    run.refit()
    assert run.elite_refits == 0
    order = np.argsort(run.params[40:, 0])
    kde_order = np.argsort(run.kde.points[:, 0])
    np.testing.assert_allclose(run.kde.points[kde_order, 0], run.params[40:, 0][order], rtol=0, atol=0)
    np.testing.assert_allclose(run.kde.weights[kde_order], w[order], rtol=1e-9)


def test_corrected_mode_on_the_ccs_history_explains_the_data(pomdp, history) -> None:
    sir = SIRFilter(pomdp, n_particles=100, max_cpu_seconds=1e6, mode="corrected")
    beliefs = _run(sir, history, seed=2)
    final = beliefs[-1]
    theta = _theta(final)
    drill = theta[:, 0] + theta[:, 1] + 0.5 * theta[:, 2]  # top height at x = 0.5
    assert abs(drill.mean() - history[0][1].drill_height) < 5 * SIGMA_DRILL
    assert np.all(np.isfinite(pomdp.history_loglik(theta, history)))
    assert all(b.info["mode"] == "corrected" and not b.info["depleted"] for b in beliefs)
    json.dumps(final.info)


def test_sir_rejects_an_unknown_mode(pomdp) -> None:
    with pytest.raises(ValueError, match="mode: expected one of"):
        SIRFilter(pomdp, mode="julia")


# ------------------------------------------------------------------------ bootstrap: log-space weights
def _drill_belief(pomdp: SpillpointPOMDP, heights: np.ndarray) -> ParticleBelief:
    """Undrilled particles whose top height at x = 0.5 (lobe + center + elev/2) is ``heights``."""
    lobe, center = 0.1, 0.2
    elev = 2.0 * (heights - lobe - center)
    theta = np.column_stack([np.full_like(heights, lobe), np.full_like(heights, center), elev,
                             np.ones_like(heights)])  # fmt: skip
    return ParticleBelief.uniform(pomdp.states_from_params(theta, ()))


def _drill_observation(pomdp: SpillpointPOMDP, height: float):
    truth = pomdp.state_from_realization(*TRUTH)
    observation = pomdp.gen(truth, Drill(0.5), np.random.default_rng(0)).observation
    return observation._replace(drill_height=height)


def test_bootstrap_survives_a_50_sigma_reading(pomdp) -> None:
    """Five particles 50σ, 50.01σ, ... below the reading: linear densities are all 0.0 (they would
    deplete the filter); the log weights give w_k ∝ exp(-d_k² / 2σ²), computed here independently."""
    distances = SIGMA_DRILL * (50.0 + 0.01 * np.arange(5))
    heights = 0.55 - distances
    belief = _drill_belief(pomdp, heights)
    observation = _drill_observation(pomdp, 0.55)
    drill = Drill(0.5)
    for state in belief.particles:
        after = pomdp.gen(state, drill, np.random.default_rng(0)).next_state
        assert pomdp.obs_weight(state, drill, after, observation) == 0.0  # linear space underflows
    log_w = -0.5 * (distances / SIGMA_DRILL) ** 2
    expected = np.exp(log_w - log_w.max())
    expected /= expected.sum()
    assert expected[0] / expected[1] == pytest.approx(math.exp(0.5 * (50.01**2 - 50.0**2)))
    n = 1000
    bf = BootstrapFilter(pomdp, n_particles=n)
    after = bf.update(belief, drill, observation, np.random.default_rng(1))
    assert after.info["depleted"] is False
    index = {tuple(p.params): k for k, p in enumerate(belief.particles)}
    counts = np.bincount([index[tuple(p.params)] for p in after.particles], minlength=5)
    # low-variance resampling selects particle k floor(n w_k) or ceil(n w_k) times
    assert np.all(np.abs(counts - n * expected) <= 1.0), (counts, n * expected)
    assert after.info["ess"] == pytest.approx(1.0 / np.sum(expected**2), rel=1e-9)


def test_bootstrap_reports_near_degeneracy_and_can_refill(pomdp) -> None:
    """Two particles 50σ and 52σ from the reading: ESS = 1 + e^-101 ≈ 1 < max(2, 0.01 N)."""
    heights = 0.55 - SIGMA_DRILL * np.array([50.0, 52.0])
    belief = _drill_belief(pomdp, heights)
    observation = _drill_observation(pomdp, 0.55)
    paper = BootstrapFilter(pomdp, n_particles=200)
    kept = paper.update(belief, Drill(0.5), observation, np.random.default_rng(2))
    assert kept.info["near_degenerate"] is True and kept.info["degeneracy_ess"] == pytest.approx(1.0)
    assert "recovery" not in kept.info and kept.n_unique == 1  # the paper's filter keeps the collapse
    recovering = BootstrapFilter(pomdp, n_particles=200, recover_near_degenerate=True)
    refilled = recovering.update(belief, Drill(0.5), observation, np.random.default_rng(2))
    info = refilled.info
    assert info["near_degenerate"] is True and info["recovery"] == "prior-refill"
    assert info["depleted"] is False and info["refill_ess"] > 1.0 and refilled.n_unique > 5
    theta = _theta(refilled)
    drill = theta[:, 0] + theta[:, 1] + 0.5 * theta[:, 2]
    # the refill follows the reading, not the two particles 50σ away
    assert abs(drill.mean() - 0.55) < 5 * SIGMA_DRILL and np.all(np.abs(drill - 0.55) < 10 * SIGMA_DRILL)
    json.dumps(info)


def test_bootstrap_keeps_a_healthy_update_and_flags_nothing(pomdp, history) -> None:
    bf = BootstrapFilter(pomdp, n_particles=2000, recover_near_degenerate=True)
    rng = np.random.default_rng(4)
    belief = bf.update(bf.initial_belief(rng), *history[0], rng)  # the drill
    inject = bf.update(belief, *history[1], rng)  # leak sensors only: every particle agrees
    assert inject.info["near_degenerate"] is False and "recovery" not in inject.info
    assert inject.info["degeneracy_ess"] >= bf.min_ess


def test_bootstrap_threshold_and_arguments(pomdp) -> None:
    assert BootstrapFilter(pomdp, 2000).min_ess == 20.0
    assert BootstrapFilter(pomdp, 100).min_ess == 2.0
    assert BootstrapFilter(pomdp, 100, min_ess=7).min_ess == 7.0
    with pytest.raises(ValueError, match="min_ess"):
        BootstrapFilter(pomdp, 100, min_ess=0.5)
    with pytest.raises(ValueError, match="recover_near_degenerate"):
        BootstrapFilter(pomdp, 100, recover_near_degenerate="yes")


def test_a_model_without_log_density_weights_by_the_log_of_obs_weight() -> None:
    """Tiger offers only obs_weight (0.85 for the correct side): Bayes on the particle counts."""
    tiger = Tiger()
    n = 1000
    bf = BootstrapFilter(tiger, n_particles=n)
    rng = np.random.default_rng(0)
    prior = bf.initial_belief(rng)
    left = sum(p == "tiger-left" for p in prior.particles)
    belief = bf.update(prior, "listen", "hear-left", rng)
    expected = 0.85 * left / (0.85 * left + 0.15 * (n - left))
    assert abs(sum(p == "tiger-left" for p in belief.particles) - n * expected) <= 1.0
    assert belief.info["near_degenerate"] is False and belief.info["depleted"] is False


# ------------------------------------------------------------------------------- posterior_updater
def test_posterior_updater_builds_every_kind(pomdp) -> None:
    assert POSTERIORS[0] == "paper-sir"
    assert {"paper-sir", "sir-corrected", "paper-bootstrap", "bootstrap", "smc"} <= set(POSTERIORS)
    paper = posterior_updater("paper-sir", pomdp, 50, 20, 5.0, 4.0)
    corrected = posterior_updater("sir-corrected", pomdp, 50, 20, 5.0, 4.0)
    assert isinstance(paper, SIRFilter) and paper.mode == "paper" and paper.max_cpu_seconds == 2.0
    assert isinstance(corrected, SIRFilter) and corrected.mode == "corrected"
    assert corrected.max_cpu_seconds == 2.0 and corrected.n_particles == 50
    basic = posterior_updater("paper-bootstrap", pomdp, 300, 20, 5.0)
    rejuvenating = posterior_updater("bootstrap", pomdp, 300, 20, 5.0)
    assert isinstance(basic, BootstrapFilter) and basic.recover_near_degenerate is False
    assert isinstance(rejuvenating, BootstrapFilter) and rejuvenating.recover_near_degenerate is True
    assert basic.n_particles == rejuvenating.n_particles == 300
    # SIR needs a ReplayModel: on Tiger it falls back to the bootstrap filter
    assert isinstance(posterior_updater("sir-corrected", Tiger(), 50, 20, 5.0), BootstrapFilter)
    with pytest.raises(ValueError, match="belief: expected one of paper-sir, sir-corrected"):
        posterior_updater("kalman", pomdp, 50, 20, 5.0)
