"""The resample-move SMC posterior (:class:`SMCPosterior`) on the CCS POMDP.

The reference posterior is self-normalised importance sampling from the prior (θ ~ p0 weighted by
exp(history_loglik)); the calibration check uses the probability integral transform (PIT) of the true θ,
which is Uniform(0, 1) when the belief's particles are draws of the exact posterior.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ccsbench_core.beliefs import (
    ParticleBelief,
    SMCPosterior,
    effective_sample_size,
    normalised_log_weights,
)
from ccsbench_core.beliefs.smc import ess_of_log_weights, next_temperature
from ccsbench_core.ccs import CCSObservation, Drill, Inject, Observe, SpillpointPOMDP, Stop

TRUTH = (0.15, 0.3, 0.25, 1.0)
LEAKY = (0.08, 0.25, 0.41, 0.73)


@pytest.fixture(scope="module")
def pomdp() -> SpillpointPOMDP:
    return SpillpointPOMDP()


def _play(pomdp: SpillpointPOMDP, theta, actions, seed: int, stop_on_leak: bool = True) -> list:
    rng = np.random.default_rng(seed)
    state = pomdp.state_from_realization(*theta)
    steps = []
    for a in actions:
        step = pomdp.gen(state, a, rng)
        steps.append((a, step.observation))
        state = step.next_state
        if stop_on_leak and step.observation.leak:
            break
    return steps


def _seven(pomdp: SpillpointPOMDP) -> tuple[float, ...]:
    return next(c for c in pomdp.config.observation_configurations if len(c) == 7)


def _update(smc: SMCPosterior, history, seed: int) -> ParticleBelief:
    """The SMC belief after ``history`` (it rebuilds from the prior, so one update suffices)."""
    rng = np.random.default_rng(seed)
    prefix = ParticleBelief.uniform(smc.initial_belief(rng).particles, tuple(history[:-1]))
    return smc.update(prefix, *history[-1], rng)


def _params(belief: ParticleBelief) -> np.ndarray:
    return np.array([p.params for p in belief.particles])


# ------------------------------------------------------------------------------------------ mechanics


def test_same_seed_same_belief_and_every_particle_explains_the_history(pomdp: SpillpointPOMDP) -> None:
    seven = _seven(pomdp)
    history = _play(pomdp, TRUTH, [Drill(0.5), Inject(0.07), Observe(seven)], seed=0)
    smc = SMCPosterior(pomdp, n_particles=100)
    a, b = _update(smc, history, seed=3), _update(smc, history, seed=3)
    assert a.particles == b.particles
    info_a = {k: v for k, v in a.info.items() if k != "cpu_seconds"}
    assert info_a == {k: v for k, v in b.info.items() if k != "cpu_seconds"}
    c = _update(smc, history, seed=4)
    assert c.particles != a.particles
    assert len(a) == 100 and a.history == tuple(history)
    assert np.all(np.isfinite(pomdp.history_loglik(_params(a), history)))  # -inf region never entered
    info = a.info
    json.dumps(info)
    assert info["filter"] == "smc" and not info["depleted"]
    assert info["betas"][-1] == 1.0 and np.all(np.diff(info["betas"]) > 0)
    assert info["stages"] == len(info["betas"]) == len(info["ess"]) == len(info["acceptance"])
    assert all(0.0 <= r <= 1.0 for r in info["acceptance"])
    assert info["loglik_evaluations"] >= info["prior_draws"] * info["support_fraction"]
    assert info["cpu_seconds"] >= 0.0
    # every stage but the last keeps the ESS at the target (0.5 N); the last may keep more
    assert all(e == pytest.approx(50.0, rel=1e-3) for e in info["ess"][:-1])
    assert info["ess"][-1] >= 50.0 * (1 - 1e-3)


def test_next_temperature_hits_the_ess_target() -> None:
    loglik = np.random.default_rng(0).normal(0.0, 30.0, size=1000)
    beta = next_temperature(loglik, 0.2, 500.0)
    assert 0.2 < beta < 1.0
    assert ess_of_log_weights((beta - 0.2) * loglik) == pytest.approx(500.0, rel=1e-6)
    assert next_temperature(np.zeros(10), 0.0, 5.0) == 1.0  # no information: straight to β = 1


def test_an_impossible_history_depletes_and_falls_back_to_the_prediction(pomdp: SpillpointPOMDP) -> None:
    history = _play(pomdp, TRUTH, [Drill(0.5)], seed=0)
    history.append((Inject(0.07), CCSObservation(True, True)))  # both leak sensors: impossible for every θ
    smc = SMCPosterior(pomdp, n_particles=20, n_initial=20, max_prior_draws=100)
    belief = _update(smc, history, seed=0)
    assert belief.info["depleted"] and belief.info["recovery"] == "predictive"
    assert belief.info["prior_draws"] == 100 and belief.info["support_fraction"] == 0.0
    assert len(belief) == 20 and belief.history == tuple(history)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"n_particles": 1}, "n_particles"),
        ({"n_particles": 10.0}, "n_particles"),
        ({"n_particles": True}, "n_particles"),
        ({"n_particles": 10, "n_initial": 5}, "n_initial"),
        ({"ess_target": 0.0}, "ess_target"),
        ({"ess_target": 1.0}, "ess_target"),
        ({"moves_per_stage": 0}, "moves_per_stage"),
        ({"final_moves": -1}, "final_moves"),
        ({"acceptance_target": 1.5}, "acceptance_target"),
        ({"max_stages": 0}, "max_stages"),
        ({"n_particles": 10, "n_initial": 100, "max_prior_draws": 99}, "max_prior_draws"),
        ({"cov_floor": 0.0}, "cov_floor"),
        ({"cov_floor": math.inf}, "cov_floor"),
    ],
)
def test_invalid_parameters_name_the_argument_and_range(pomdp: SpillpointPOMDP, kwargs, name) -> None:
    with pytest.raises(ValueError, match=rf"^{name}: expected"):
        SMCPosterior(pomdp, **kwargs)


def test_invalid_inputs(pomdp: SpillpointPOMDP) -> None:
    with pytest.raises(ValueError, match="pomdp: the SMC posterior needs a ReplayModel"):
        SMCPosterior(object())  # type: ignore[arg-type]
    smc = SMCPosterior(pomdp, n_particles=10)
    with pytest.raises(ValueError, match="rng"):
        smc.initial_belief(0)  # type: ignore[arg-type]
    belief = smc.initial_belief(np.random.default_rng(0))
    with pytest.raises(ValueError, match="belief"):
        smc.update(None, Drill(0.5), None, np.random.default_rng(0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="rng"):
        smc.update(belief, Drill(0.5), None, 1)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------ accuracy


def _histories(pomdp: SpillpointPOMDP) -> dict[str, list]:
    seven = _seven(pomdp)
    hi, lo = Inject(0.07), Inject(0.01)
    return {
        "drill-only": _play(pomdp, TRUTH, [Drill(0.3)], seed=1),
        "observed": _play(pomdp, TRUTH, [Drill(0.5), hi, hi, Observe(seven), hi, Observe(seven)], seed=0),
        "leak": _play(pomdp, LEAKY, [Drill(0.5)] + [hi] * 8, seed=0),
        "early-stop": _play(pomdp, TRUTH, [Drill(0.7), lo, Observe(seven), Stop()], seed=2),
    }


def _sequential(smc: SMCPosterior, history, seed: int) -> ParticleBelief:
    """The belief after updating step by step from the initial belief (what an agent does)."""
    rng = np.random.default_rng(seed)
    belief = smc.initial_belief(rng)
    for action, observation in history:
        belief = smc.update(belief, action, observation, rng)
    return belief


@pytest.mark.parametrize("mode", ["prior", "incremental"])
@pytest.mark.parametrize("case", ["drill-only", "observed", "leak", "early-stop"])
def test_posterior_mean_and_spread_agree_with_importance_sampling(pomdp: SpillpointPOMDP, case, mode) -> None:
    """Mean and standard deviation of each θ component against prior IS with 200,000 draws.

    Monte Carlo error: the reference mean has standard error sd/√ESS_ref; the SMC mean sd/√N_eff with
    N_eff = N/4 (the final population is N = 400 correlated MCMC draws; an integrated autocorrelation of
    up to 4 is allowed). The tolerance is 4 standard errors of the difference. A standard deviation
    estimated from n_e draws has relative standard error ≈ 1/√(2 n_e); 4 of those are allowed."""
    history = _histories(pomdp)[case]
    theta = pomdp.sample_prior_params(np.random.default_rng(123), 200_000)
    w = normalised_log_weights(pomdp.history_loglik(theta, history))
    ess_ref = effective_sample_size(w)
    assert ess_ref > 50  # the tolerances below grow with 1/ESS_ref
    ref_mean = w @ theta
    ref_sd = np.sqrt(w @ (theta - ref_mean) ** 2)
    smc = SMCPosterior(pomdp, n_particles=400, mode=mode)
    post = _params(
        _sequential(smc, history, seed=7) if mode == "incremental" else _update(smc, history, seed=7)
    )
    n_eff = 400 / 4
    se_mean = ref_sd * math.sqrt(1 / ess_ref + 1 / n_eff)
    assert np.all(np.abs(post.mean(axis=0) - ref_mean) <= 4 * se_mean), (post.mean(axis=0), ref_mean)
    rel = 4 * math.sqrt(1 / (2 * ess_ref) + 1 / (2 * n_eff))
    ratio = post.std(axis=0) / ref_sd
    assert np.all(np.abs(ratio - 1.0) <= rel), ratio


# ------------------------------------------------------------------------------------------ calibration


def _calibration_cases(pomdp: SpillpointPOMDP, n_histories: int) -> list[tuple[np.ndarray, list]]:
    """(true θ ~ p0, history) pairs: drill at a random site, inject at a random rate and observe (7
    sensors) twice; Stop after a leak."""
    rng = np.random.default_rng(2024)
    seven = _seven(pomdp)
    cases = []
    for _ in range(n_histories):
        theta = pomdp.sample_prior_params(rng, 1)[0]
        rate = float(rng.choice(pomdp.config.injection_rates))
        drill = Drill(float(rng.choice(pomdp.config.drill_locations)))
        actions = [drill, Inject(rate), Observe(seven), Inject(rate), Observe(seven)]
        cases.append((theta, _play(pomdp, theta, actions, seed=int(rng.integers(2**31)))))
    return cases


def _pit(values: np.ndarray, truth: float, rng: np.random.Generator) -> float:
    """Randomised PIT (#{v < t} + V·(#{v = t} + 1)) / (N + 1): Uniform(0, 1) for exchangeable draws."""
    less, equal = int(np.sum(values < truth)), int(np.sum(values == truth))
    return (less + rng.uniform() * (equal + 1)) / (values.size + 1)


def _tail_fraction(pomdp: SpillpointPOMDP, smc: SMCPosterior, cases) -> tuple[float, float]:
    """Fraction of PIT values of the 4 components of θ outside the central 90% interval (nominal 0.10),
    and the fraction of those within the central 50% interval (nominal 0.50)."""
    rng = np.random.default_rng(0)
    u = []
    for k, (theta, history) in enumerate(cases):
        post = _params(_update(smc, history, seed=100 + k))
        u += [_pit(post[:, j], theta[j], rng) for j in range(4)]
    u_arr = np.array(u)
    return float(np.mean(np.abs(u_arr - 0.5) > 0.45)), float(np.mean(np.abs(u_arr - 0.5) <= 0.25))


@pytest.fixture(scope="module")
def calibration_cases(pomdp: SpillpointPOMDP):
    return _calibration_cases(pomdp, 20)


def test_pit_of_the_truth_is_close_to_uniform(pomdp: SpillpointPOMDP, calibration_cases) -> None:
    """20 histories × 4 components = 80 PIT values. For exact posterior draws, the fraction outside the
    central 90% interval is Binomial(80, 0.1)/80 if the values were independent; the 4 components of one
    history are not, so count only 20 independent values: sd ≈ √(0.1·0.9/20) ≈ 0.067, and the bound
    0.10 + 3 sd ≈ 0.30 is generous. The same holds for the 50% interval: 0.5 ± 3·0.11, i.e. [0.17, 0.83]."""
    tails, central = _tail_fraction(pomdp, SMCPosterior(pomdp, n_particles=100), calibration_cases)
    assert tails <= 0.30, tails
    assert 0.17 <= central <= 0.83, central


def test_the_calibration_check_rejects_an_updater_without_tempering(
    pomdp: SpillpointPOMDP, calibration_cases
) -> None:
    """The same check with tempering skipped (one stage: β jumps from 0 to 1, i.e. importance resampling
    of the prior draws, and one move): the few prior draws of noticeable weight are copied N times, the
    belief is far too narrow and the truth falls outside it most of the time."""
    broken = SMCPosterior(pomdp, n_particles=100, max_stages=1, moves_per_stage=1, final_moves=0)
    tails, _ = _tail_fraction(pomdp, broken, calibration_cases)
    assert tails > 0.30, tails


def test_posterior_updater_names_the_solvers_belief_choices():
    from ccsbench_core.beliefs import POSTERIORS, BootstrapFilter, SIRFilter, posterior_updater
    from ccsbench_core.models.tiger import Tiger

    ccs = SpillpointPOMDP()
    assert POSTERIORS[0] == "paper-sir" and "smc" in POSTERIORS
    assert isinstance(posterior_updater("paper-sir", ccs, 50, 20, 5.0), SIRFilter)
    assert isinstance(posterior_updater("smc", ccs, 50, 20, 5.0), SMCPosterior)
    assert isinstance(posterior_updater("smc", Tiger(), 50, 20, 5.0), BootstrapFilter)  # not a ReplayModel
    with pytest.raises(ValueError, match=r"belief: expected one of paper-sir, .*smc"):
        posterior_updater("kalman", ccs, 50, 20, 5.0)


def test_extra_posterior_moves_are_draws_of_the_same_posterior(pomdp: SpillpointPOMDP) -> None:
    """The populations of ``posterior_moves`` pooled (8 × 200 draws) agree with prior IS (200,000 draws)
    in mean and spread per θ component (tolerances as in the IS test, N_eff = 1600 / 16)."""
    history = _histories(pomdp)["observed"]
    theta = pomdp.sample_prior_params(np.random.default_rng(123), 200_000)
    w = normalised_log_weights(pomdp.history_loglik(theta, history))
    ess_ref = effective_sample_size(w)
    ref_mean = w @ theta
    ref_sd = np.sqrt(w @ (theta - ref_mean) ** 2)
    smc = SMCPosterior(pomdp, n_particles=200)
    belief = _update(smc, history, seed=5)
    populations = smc.posterior_moves(
        _params(belief), history, np.random.default_rng(6), 8, belief.info["scales"]
    )
    assert len(populations) == 8 and all(p.shape == (200, 4) for p in populations)
    assert np.all(np.isfinite(pomdp.history_loglik(populations[-1], history)))
    pooled = np.concatenate(populations)
    n_eff = pooled.shape[0] / 16
    se_mean = ref_sd * math.sqrt(1 / ess_ref + 1 / n_eff)
    assert np.all(np.abs(pooled.mean(axis=0) - ref_mean) <= 4 * se_mean), (pooled.mean(axis=0), ref_mean)
    ratio = pooled.std(axis=0) / ref_sd
    assert np.all(np.abs(ratio - 1.0) <= 4 * math.sqrt(1 / (2 * ess_ref) + 1 / (2 * n_eff))), ratio


def test_incremental_update_falls_back_to_the_prior_when_the_particles_contradict_the_reading(
    pomdp: SpillpointPOMDP,
) -> None:
    """After the drill reading of TRUTH, a leak alarm at the first small injection contradicts (almost)
    every particle: the incremental update restarts from the prior and says so; an update the particles
    explain stays incremental."""
    from ccsbench_core.ccs import CCSObservation

    smc = SMCPosterior(pomdp, n_particles=100, mode="incremental")
    rng = np.random.default_rng(3)
    history = _histories(pomdp)["observed"]
    belief = smc.update(smc.initial_belief(rng), *history[0], rng)
    assert "incremental" not in belief.info  # the first update always starts from the prior
    second = smc.update(belief, *history[1], rng)
    assert second.info["incremental"] is True and second.info["alive_fraction"] > 0.99
    alarm = smc.update(belief, Inject(0.01), CCSObservation(True, False, None, ()), rng)
    assert alarm.info["incremental_fallback"] is True and alarm.info["alive_fraction"] < 0.1
