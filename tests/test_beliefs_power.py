"""Edge cases of the particle machinery where a wrong line changes the answer (found by mutation testing,
benchmarks/RESULTS.md "Test power"): rounding at the end of the cumulative weights, empty inputs, shapes."""

from __future__ import annotations

import numpy as np
import pytest

from ccsbench_core.beliefs import ParticleBelief, effective_sample_size, low_variance_resample
from ccsbench_core.models import LightDark1D


class HighestUniform(np.random.Generator):
    """A generator whose uniform draws are the largest value rounding can give: ``high`` itself from
    ``ParticleBelief`` (low + (high - low)·u rounds up for u near 1), the float below ``high`` for the
    offset of the low-variance resampler."""

    def __init__(self, exact_high: bool) -> None:
        super().__init__(np.random.PCG64(0))
        self.exact_high = exact_high

    def uniform(self, low=0.0, high=1.0, size=None):  # type: ignore[override]
        value = float(high) if self.exact_high else float(np.nextafter(high, low))
        return value if size is None else np.full(size, value)


def test_the_last_pointer_rounding_onto_the_total_picks_the_last_particle_of_positive_weight() -> None:
    """Weights (1, 0), n = 2: step 0.5, offset just below 0.5; the second pointer rounds to 1.0 = c_n, which
    ``searchsorted`` puts past the end. It belongs to particle 0, never to the zero-weight particle 1."""
    pointers = np.nextafter(0.5, 0.0) + 0.5 * np.arange(2)
    assert pointers[-1] == 1.0  # the rounding this test is about
    assert low_variance_resample(np.array([1.0, 0.0]), 2, HighestUniform(exact_high=False)).tolist() == [0, 0]
    weights = np.array([0.5, 0.5, 0.0, 0.0])
    assert set(low_variance_resample(weights, 4, HighestUniform(exact_high=False)).tolist()) <= {0, 1}


def test_a_draw_at_the_top_of_the_cumulative_weights_is_a_particle_of_positive_weight() -> None:
    belief = ParticleBelief(("a", "b", "c"), np.array([0.25, 0.75, 0.0]))
    assert belief.sample(HighestUniform(exact_high=True)) == "b"
    assert belief.sample_many(HighestUniform(exact_high=True), 3) == ["b", "b", "b"]


def test_draws_reach_every_particle_of_positive_weight_in_proportion() -> None:
    """The clip at the top is the last positive particle (index 3 here), not an earlier one; 40,000 draws
    over weights (0.25, 0, 0.15, 0.6, 0) match them by a chi-square test (p > 1e-4)."""
    from scipy.stats import chisquare

    belief = ParticleBelief(("a", "b", "c", "d", "e"), np.array([0.25, 0.0, 0.15, 0.6, 0.0]))
    assert belief.sample(HighestUniform(exact_high=True)) == "d"
    draws = belief.sample_many(np.random.default_rng(3), 40_000)
    counts = np.array([draws.count(name) for name in "abcde"])
    assert counts[1] == counts[4] == 0
    assert chisquare(counts[[0, 2, 3]], 40_000 * np.array([0.25, 0.15, 0.6])).pvalue > 1e-4


def test_the_resampler_refuses_a_scalar_weight() -> None:
    """A 0-d array has one element but is not a vector of weights."""
    with pytest.raises(ValueError, match="weights: expected a non-empty 1-d array, got shape"):
        low_variance_resample(np.array(1.0), 2, np.random.default_rng(0))


def test_normalised_log_weights_survive_log_weights_far_from_zero() -> None:
    """exp(l - max l): log weights of ±1000 neither overflow nor underflow; the result is the softmax
    computed in closed form, (1, e⁻¹, 0) / (1 + e⁻¹) for (1000, 999, −inf)."""
    from ccsbench_core.beliefs.particles import normalised_log_weights

    expected = np.array([1.0, np.exp(-1.0), 0.0]) / (1.0 + np.exp(-1.0))
    for shift in (1000.0, -1000.0):
        w = normalised_log_weights(np.array([shift, shift - 1.0, -np.inf]))
        assert np.allclose(w, expected, rtol=1e-12, atol=0.0)


def test_the_effective_sample_size_of_no_weight_is_zero() -> None:
    assert effective_sample_size(np.array([])) == 0.0
    assert effective_sample_size(np.zeros(2)) == 0.0


def test_a_belief_refuses_weights_of_another_shape() -> None:
    """More weights than particles, or one column of weights per particle, are refused like fewer."""
    with pytest.raises(ValueError, match=r"weights: expected shape \(2,\)"):
        ParticleBelief(("a", "b"), np.array([0.25, 0.25, 0.5]))
    with pytest.raises(ValueError, match=r"weights: expected shape \(2,\)"):
        ParticleBelief(("a", "b"), np.array([[0.5], [0.5]]))


# ------------------------------------------------------------------------------------------ updater choice


def test_the_belief_parameter_documents_its_choices_and_refuses_a_default_outside_them() -> None:
    from ccsbench_core.beliefs import belief_parameter

    parameter = belief_parameter("smc", ("smc", "bootstrap"))
    assert parameter.default == "smc" and parameter.choices == ("smc", "bootstrap")
    assert parameter.doc == (
        "posterior updater: smc (calibrated SMC from the prior), bootstrap (with near-degeneracy refill)"
    )
    with pytest.raises(ValueError, match="belief: choices and default"):
        belief_parameter("bootstrap", ("smc",))  # a known default that is not a choice
    with pytest.raises(ValueError, match="got 'bootstrap'"):
        belief_parameter("bootstrap", ("smc",))
    with pytest.raises(ValueError, match="belief: choices and default"):
        belief_parameter("smc", ("smc", "kalman"))  # an unknown choice


def test_a_belief_named_at_run_time_builds_its_updater() -> None:
    """The kind compares by value: a name assembled at run time (from a command line, a preset file) is
    not the same string object as the literal."""
    from ccsbench_core.beliefs import posterior_updater

    kind = "-".join(["smc", "incremental"])
    assert posterior_updater(kind, LightDark1D(), 50, 20, 5.0).mode == "incremental"
    assert posterior_updater("".join(["boot", "strap"]), LightDark1D(), 50, 20, 5.0).recover_near_degenerate
    assert posterior_updater("-".join(["smc", ""])[:-1], LightDark1D(), 50, 20, 5.0).mode == "prior"


# ------------------------------------------------------------------------------------------ prior refill


class CountingLightDark(LightDark1D):
    """LightDark1D that records the size of each batch of prior draws."""

    def __init__(self) -> None:
        super().__init__()
        self.drawn: list[int] = []

    def sample_prior_params(self, rng: np.random.Generator, n: int) -> np.ndarray:
        self.drawn.append(int(n))
        return super().sample_prior_params(rng, n)


def test_the_refill_draws_whole_batches_and_stops_at_the_sample_budget_or_the_ess() -> None:
    """Batches of 30 under a budget of 100 draw 30, 30, 30, 10 (the last one cut to the budget) when the
    ESS target is out of reach; with an empty history every weight is equal (ESS = 30 after one batch),
    so a target of 20 stops after the first batch."""
    from ccsbench_core.beliefs import prior_refill

    model = CountingLightDark()
    history = ((1, 2.0), (1, 3.0))
    states, info = prior_refill(model, history, 5, np.random.default_rng(0), 30, 100, target_ess=1e9)
    assert model.drawn == [30, 30, 30, 10] and info["refill_samples"] == 100 and len(states) == 5
    model = CountingLightDark()
    _, info = prior_refill(model, (), 5, np.random.default_rng(0), 30, 100, target_ess=20.0)
    assert model.drawn == [30] and info["refill_samples"] == 30 and info["refill_ess"] == pytest.approx(30.0)
    model = CountingLightDark()  # a target equal to the ESS, 30.0 exactly, is reached: one batch
    _, info = prior_refill(model, (), 5, np.random.default_rng(0), 30, 100, target_ess=30.0)
    assert info["refill_ess"] == 30.0 and model.drawn == [30]
