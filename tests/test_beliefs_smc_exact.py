"""The SMC posterior's tempering and acceptance checked on hand-computed inputs, and its posterior on
LightDark1D against the exact one (``tests/test_beliefs_smc.py`` checks it on CCS).

LightDark1D's posterior over y0 is one-dimensional and is computed on a grid of spacing 1e-4; an SMC update
there costs milliseconds, so the checks pool many seeds and are two-sided: a likelihood used at the wrong
temperature (its square root widens the posterior by √2, its square narrows it by 1/√2) or a wrong
Metropolis-Hastings target fails them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ccsbench_core.beliefs import ParticleBelief, SMCPosterior, normalised_log_weights
from ccsbench_core.beliefs.smc import _IncrementalRun, _SMCRun, ess_of_log_weights, next_temperature
from ccsbench_core.models.lightdark import LightDark1D
from tests.test_beliefs import _episode

SEEDS = range(10)
LEVELS = (0.1, 0.5, 0.9)


# ------------------------------------------------------------------------------------------ tempering


def _two_particle_step(a: float, target: float) -> float:
    """The step δ at which the weights (1, exp(-δ·a)) have ESS = target ∈ (1, 2): with e = exp(-δ·a),
    (1 + e)² / (1 + e²) = t is c·e² - 2e + c = 0 (c = t - 1), whose root in (0, 1) is
    e = (1 - √(1 - c²)) / c."""
    c = target - 1.0
    return -math.log((1.0 - math.sqrt(1.0 - c * c)) / c) / a


def test_next_temperature_solves_the_two_particle_ess_in_closed_form() -> None:
    """ℓ = (0, -a): β' = β + δ with δ in closed form (at ESS 1.5, e = 2 - √3 and δ = ln(2 + √3) / a),
    or 1 when the whole step to 1 keeps the ESS at or above the target."""
    a = 10.0
    loglik = np.array([0.0, -a])
    assert _two_particle_step(a, 1.5) == pytest.approx(math.log(2 + math.sqrt(3)) / a)
    for beta in (0.0, 0.2, 0.5):
        expected = beta + _two_particle_step(a, 1.5)
        assert next_temperature(loglik, beta, 1.5) == pytest.approx(expected, abs=1e-12)
    # ℓ = (0, -1): ESS(δ = 1) = (1 + e⁻¹)² / (1 + e⁻²) = 1.648, so a target of 1.6 takes the whole step
    # and a target of 1.7 stops at δ = 0.8956
    assert next_temperature(np.array([0.0, -1.0]), 0.0, 1.6) == 1.0
    assert next_temperature(np.array([0.0, -1.0]), 0.0, 1.7) == pytest.approx(_two_particle_step(1.0, 1.7))
    assert _two_particle_step(1.0, 1.7) == pytest.approx(0.8956, abs=1e-4)
    # ℓ = (0, 0, -1): ESS(δ = 1) = (2 + e⁻¹)² / (2 + e⁻²) = 2.626 >= 2.5 (the weights of -ℓ would give 2.371)
    assert next_temperature(np.array([0.0, 0.0, -1.0]), 0.0, 2.5) == 1.0
    # ℓ = (0, 0, 1), the mirror image: ESS(δ = 1) = 2.371 < 2.5 (the weights of -ℓ would give 2.626, and
    # take the whole step), so the step solves (2 + x)² / (2 + x²) = 2.5 for x = e^δ: 1.5x² - 4x + 1 = 0,
    # x = (4 + √10) / 3, δ = 0.8702
    step = next_temperature(np.array([0.0, 0.0, 1.0]), 0.0, 2.5)
    assert step == pytest.approx(math.log((4.0 + math.sqrt(10.0)) / 3.0), abs=1e-12)
    assert step == pytest.approx(0.8702, abs=1e-4)
    # near β = 1 the rest of the way is short: ESS(δ = 0.05) of ℓ = (0, -1) is 1.9994 > 1.5
    assert next_temperature(np.array([0.0, -1.0]), 0.95, 1.5) == 1.0


def test_next_temperature_puts_the_ess_of_a_partial_step_at_the_target() -> None:
    """ℓ = (−1/16, −1, −1, −1/2): the whole step's weights have ESS 3.42, below a target of 3.6, so the step
    stops short of 1 where the ESS is 3.6 (and each ℓ_i divides 1, so a remainder in place of the product
    would see equal weights, ESS 4, and take the whole step)."""
    loglik = np.array([-0.0625, -1.0, -1.0, -0.5])
    assert ess_of_log_weights(loglik) == pytest.approx(3.4228, abs=1e-4)
    beta = next_temperature(loglik, 0.0, 3.6)
    assert 0.0 < beta < 1.0 and ess_of_log_weights(beta * loglik) == pytest.approx(3.6, rel=1e-9)


def test_next_temperature_steps_forward_even_on_an_extremely_peaked_likelihood() -> None:
    """ℓ = (0, -1e300): any representable step leaves one particle (ESS 1 < 1.5), so the step is the
    smallest positive one, 1e-300."""
    step = next_temperature(np.array([0.0, -1e300]), 0.0, 1.5)
    assert 0.0 < step <= 1e-300 * (1 + 1e-12)


def test_ess_of_log_weights_on_known_ratios() -> None:
    """Weights (1, 1, 2, 4, 0): ESS = 8² / 22 = 2.909...; no finite log weight: 0."""
    log_weights = np.log(np.array([1.0, 1.0, 2.0, 4.0, 0.0]) + 1e-320) + 700.0
    log_weights[-1] = -np.inf
    assert ess_of_log_weights(log_weights) == pytest.approx(64 / 22)
    assert ess_of_log_weights(np.full(3, -np.inf)) == 0.0


# ------------------------------------------------------------------------------------------ moves


def _run(kind: type[_SMCRun] = _SMCRun) -> _SMCRun:
    smc = SMCPosterior(LightDark1D(), n_particles=10)
    return kind(smc, ()) if kind is _SMCRun else _IncrementalRun(smc, (), (), 0.1)


def test_acceptance_is_log_u_below_the_log_ratio_and_adapts_the_scale() -> None:
    """A log ratio of log 0.2 is accepted with probability 0.2; the scale moves by
    exp(acceptance - 0.3) and is clipped to [1e-3, 1e2]."""
    run = _run()
    accept, rate = run._accept(np.full(40_000, math.log(0.2)), "full", np.random.default_rng(0))
    assert rate == pytest.approx(0.2, abs=0.01) and accept.mean() == rate
    assert run.scales["full"] == pytest.approx(math.exp(rate - 0.3))
    assert run.scales["ridge"] == 1.0
    _, rate = run._accept(np.array([np.inf, np.inf, -np.inf, -np.inf]), "ridge", np.random.default_rng(1))
    assert rate == 0.5 and run.scales["ridge"] == pytest.approx(math.exp(0.2))
    run.scales["full"] = 99.0
    run._accept(np.full(4, np.inf), "full", np.random.default_rng(2))
    assert run.scales["full"] == 100.0
    run.scales["full"] = 1.1e-3
    run._accept(np.full(4, -np.inf), "full", np.random.default_rng(3))
    assert run.scales["full"] == 1e-3


def test_the_tempered_targets_by_hand() -> None:
    """From the prior: log π_β = lp + β·ℓ; incremental: lp + (1 - β)·ℓ + β·ℓ', the increment ℓ' - ℓ, and
    at β = 1 lp + ℓ'."""
    lp = np.array([-1.0, -2.0])
    run = _run()
    run.beta = 0.25
    assert run._score(lp, np.array([[-4.0], [-8.0]])).tolist() == [-2.0, -4.0]
    assert run._increment(np.array([[-4.0], [-8.0]])).tolist() == [-4.0, -8.0]
    incremental = _run(_IncrementalRun)
    stats = np.array([[-2.0, -6.0], [-4.0, -4.0]])
    incremental.beta = 0.25
    assert incremental._score(lp, stats).tolist() == [-4.0, -6.0]
    assert incremental._increment(stats).tolist() == [-4.0, 0.0]
    incremental.beta = 1.0
    assert incremental._score(lp, stats).tolist() == [-7.0, -6.0]


class Contradicted(LightDark1D):
    """LightDark1D whose newest observation (the second) is impossible for y0 < 0."""

    def history_loglik(self, params, history):
        loglik = np.asarray(super().history_loglik(params, history), dtype=float)
        if len(history) == 2:
            loglik = np.where(np.asarray(params)[:, 0] < 0.0, -np.inf, loglik)
        return loglik


def test_the_incremental_start_weighs_the_survivors_and_falls_back_below_min_alive() -> None:
    """Particles whose new factor is 0 are dropped; alive_fraction is the previous weight of the others,
    and below ``min_alive`` the run returns None."""

    model = Contradicted()
    base = ((1, 2.0),)
    theta = np.array([[-1.0], [-0.5], [0.5], [1.0]])
    weights = np.array([0.4, 0.3, 0.2, 0.1])
    for min_alive, survives in ((0.25, True), (0.35, False)):
        smc = SMCPosterior(model, n_particles=4, mode="incremental", min_alive=min_alive)
        run = _IncrementalRun(smc, base, (*base, (1, 2.5)), min_alive)
        out = run.run_from(theta, weights, np.random.default_rng(0))
        assert run.alive_fraction == pytest.approx(0.3)
        assert (out is not None) == survives
        if out is not None:
            assert np.all(out[:, 0] >= 0.0)


def test_the_incremental_start_takes_a_particle_that_holds_all_the_weight() -> None:
    """Weights (0, 0, 1, 0), the third particle alive: its previous weight, 1, survives whole."""
    model = LightDark1D()
    base = ((1, 2.0),)
    smc = SMCPosterior(model, n_particles=4, mode="incremental", min_alive=0.5)
    run = _IncrementalRun(smc, base, (*base, (1, 2.5)), 0.5)
    theta = np.array([[-1.0], [-0.5], [0.5], [1.0]])
    out = run.run_from(theta, np.array([0.0, 0.0, 1.0, 0.0]), np.random.default_rng(0))
    assert run.alive_fraction == 1.0 and out is not None


# ------------------------------------------------------------------------------------------ posterior


@pytest.fixture(scope="module")
def lightdark():
    model = LightDark1D()
    _, history = _episode(model, seed=3)
    grid = np.arange(-22.0, 26.0, 1e-4)
    weights = normalised_log_weights(
        model.prior_logpdf(grid[:, None]) + model.history_loglik(grid[:, None], history)
    )
    mean = float(weights @ grid)
    std = math.sqrt(float(weights @ (grid - mean) ** 2))
    quantiles = grid[np.searchsorted(np.cumsum(weights), LEVELS)]
    return model, history, std, quantiles


@pytest.mark.parametrize("mode", ["prior", "incremental"])
def test_the_posterior_matches_the_exact_one_on_lightdark(lightdark, mode: str) -> None:
    """Over 10 seeds of 500 particles: the pooled fraction below the exact 10%, 50% and 90% quantiles
    within ±0.04 of them, and the median ratio of the belief's std to the exact std in [0.85, 1.15]
    (unbroken: fractions within 0.02 of them, ratio 0.95; from the likelihood's square root 0.18 and
    0.83 at the 10% and 90% quantiles, from its square 0.05 and 0.96)."""
    model, history, std, quantiles = lightdark
    smc = SMCPosterior(model, n_particles=500, mode=mode)
    values, ratios = [], []
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        belief = smc.initial_belief(rng)
        if mode == "prior":
            belief = smc.update(
                ParticleBelief.uniform(belief.particles, tuple(history[:-1])), *history[-1], rng
            )
        else:
            for action, observation in history:
                belief = smc.update(belief, action, observation, rng)
        y0 = np.array([p.y0 for p in belief.particles])
        values.append(y0)
        ratios.append(y0.std() / std)
    pooled = np.concatenate(values)
    fractions = [float(np.mean(pooled < q)) for q in quantiles]
    assert fractions == pytest.approx(LEVELS, abs=0.04)
    assert 0.85 <= float(np.median(ratios)) <= 1.15


@pytest.mark.parametrize("final_moves", [0, 3])
def test_every_stage_makes_its_moves_and_the_last_its_final_moves_too(lightdark, final_moves: int) -> None:
    """LightDark's prior has no edge, so every move evaluates ℓ once per particle: the evaluations are
    the support's prior draws plus N · (stages · moves_per_stage + final_moves). With one move per stage
    each stage's first (and only) move is a full move: the ridge move's scale is never adapted."""
    model, history, *_ = lightdark
    smc = SMCPosterior(model, n_particles=50, ess_target=0.9, moves_per_stage=1, final_moves=final_moves)
    _, info = smc.posterior_params(tuple(history), np.random.default_rng(0))
    assert info["stages"] >= 3  # intermediate stages, where only moves_per_stage moves are made
    assert info["loglik_evaluations"] == info["prior_draws"] + 50 * (info["stages"] + final_moves)
    if final_moves == 0:
        assert info["scales"]["ridge"] == 1.0 and info["scales"]["full"] != 1.0
    assert info["forced_final"] is False
    # with two moves per stage the second is a ridge move
    smc = SMCPosterior(model, n_particles=50, ess_target=0.9, moves_per_stage=2, final_moves=0)
    _, info = smc.posterior_params(tuple(history), np.random.default_rng(0))
    assert info["scales"]["ridge"] != 1.0


def test_the_last_allowed_stage_jumps_to_one_and_says_so(lightdark) -> None:
    """With max_stages = 1 a history that needs several stages is tempered in one jump to β = 1."""
    model, history, *_ = lightdark
    smc = SMCPosterior(model, n_particles=50, max_stages=1)
    _, info = smc.posterior_params(tuple(history), np.random.default_rng(0))
    assert info["betas"] == [1.0] and info["forced_final"] is True
    _, info = SMCPosterior(model, n_particles=50, max_stages=2, ess_target=0.9).posterior_params(
        tuple(history), np.random.default_rng(0)
    )
    assert len(info["betas"]) == 2 and info["betas"][-1] == 1.0 and info["forced_final"] is True
    _, free = SMCPosterior(model, n_particles=50).posterior_params(tuple(history), np.random.default_rng(0))
    assert len(free["betas"]) >= 2 and free["forced_final"] is False


def test_each_intermediate_stage_resamples_by_its_own_tempering_step(lightdark) -> None:
    """Every stage but the last resamples with the weights exp((β_k − β_{k−1})·ℓ), whose ESS the bisection
    puts at the target (0.9 · 50 = 45), and the last at least that; weights from the temperature itself
    instead of the step give other ESS values (a one-stage posterior, from β = 0 to 1, cannot tell them
    apart)."""
    model, history, *_ = lightdark
    smc = SMCPosterior(model, n_particles=50, ess_target=0.9)
    _, info = smc.posterior_params(tuple(history), np.random.default_rng(0))
    assert info["stages"] >= 3
    assert info["ess"][:-1] == pytest.approx([45.0] * (info["stages"] - 1), rel=1e-6)
    assert info["ess"][-1] >= 45.0 * (1 - 1e-9)


def test_a_forced_last_stage_is_reported_past_the_small_integers(lightdark, monkeypatch) -> None:
    """A tempering that never reaches β = 1 by itself (each step 1e-6) is forced there at stage 300 and says
    so: the stage count is compared by value, not by identity (CPython shares small integers up to 256)."""
    from ccsbench_core.beliefs import smc as smc_module

    model, history, *_ = lightdark
    monkeypatch.setattr(smc_module, "next_temperature", lambda loglik, beta, target: beta + 1e-6)
    smc = SMCPosterior(model, n_particles=10, max_stages=300, moves_per_stage=1, final_moves=0)
    _, info = smc.posterior_params(tuple(history), np.random.default_rng(0))
    assert info["stages"] == 300 and info["betas"][-1] == 1.0 and info["forced_final"] is True


def test_the_moves_alternate_full_and_ridge_from_a_full_one(monkeypatch) -> None:
    """With four moves per stage and three final moves: full, ridge, full, ridge in every stage, and the
    last stage's seven moves alternate the same way."""
    run = _run()
    kinds: list[str] = []
    move = run._move

    def recorded(theta, lp, stats, kind, rng):
        kinds.append(kind)
        return move(theta, lp, stats, kind, rng)

    monkeypatch.setattr(run, "_move", recorded)
    run.smc.moves_per_stage, run.smc.final_moves = 4, 3
    theta = np.linspace(-1.0, 1.0, 10)[:, None]
    stats = np.linspace(-3.0, 0.0, 10)[:, None]
    run._temper(theta, np.zeros(10), stats, np.random.default_rng(0))
    stages = len(run.betas)
    assert len(kinds) == 4 * stages + 3
    per_stage = [kinds[4 * k : 4 * k + 4] for k in range(stages - 1)]
    assert all(s == ["full", "ridge", "full", "ridge"] for s in per_stage)
    assert kinds[4 * (stages - 1) :] == ["full", "ridge"] * 3 + ["full"]


def test_the_incremental_start_normalises_the_weights_it_is_given() -> None:
    """The previous weights (0.8, 0.6, 0.4, 0.2), summing to 2, survive as 0.3 where the first two die."""
    base = ((1, 2.0),)
    smc = SMCPosterior(Contradicted(), n_particles=4, mode="incremental", min_alive=0.25)
    run = _IncrementalRun(smc, base, (*base, (1, 2.5)), 0.25)
    theta = np.array([[-1.0], [-0.5], [0.5], [1.0]])
    out = run.run_from(theta, np.array([0.8, 0.6, 0.4, 0.2]), np.random.default_rng(0))
    assert run.alive_fraction == pytest.approx(0.3) and out is not None


def test_the_incremental_start_resamples_the_survivors_only_and_keeps_an_alive_fraction_at_min_alive(
    monkeypatch,
) -> None:
    """Four particles of weight 1/4, the first two contradicted: the restart resamples with weights
    (0, 0, 1/4, 1/4), and an alive fraction of exactly 0.5 is not below a min_alive of 0.5."""
    from ccsbench_core.beliefs import smc as smc_module

    seen: list[np.ndarray] = []
    resample = smc_module.low_variance_resample

    def recorded(weights, n, rng):
        seen.append(np.asarray(weights, dtype=float).copy())
        return resample(weights, n, rng)

    monkeypatch.setattr(smc_module, "low_variance_resample", recorded)
    base = ((1, 2.0),)
    smc = SMCPosterior(Contradicted(), n_particles=4, mode="incremental", min_alive=0.5)
    run = _IncrementalRun(smc, base, (*base, (1, 2.5)), 0.5)
    theta = np.array([[-1.0], [-0.5], [0.5], [1.0]])
    out = run.run_from(theta, np.full(4, 0.25), np.random.default_rng(0))
    assert run.alive_fraction == 0.5 and out is not None
    assert seen[0].tolist() == [0.0, 0.0, 0.25, 0.25]
