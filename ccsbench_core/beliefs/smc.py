"""Resample-move SMC with adaptive likelihood tempering: the posterior over θ of a ReplayModel.

For a :class:`~ccsbench_core.pomdp.ReplayModel` the belief after the history h is the posterior
p(θ | h) ∝ p0(θ) · L(θ; h), log L = ℓ(θ) = ``history_loglik(θ, h)``. Every update rebuilds it from the
prior over the whole history (kept in the belief), through the tempered targets

    π_β(θ) ∝ p0(θ) · exp(β·ℓ(θ)) · 1{ℓ(θ) > -∞},   0 = β_0 < β_1 < ... < β_K = 1.

1. **Support.** θ_i ~ p0, i = 1..N0 (``n_initial``), in batches until at least N0·``ess_target`` of
   them have ℓ > -∞ (leak sensors and dry sensor readings make ℓ = -∞ off a region) or
   ``max_prior_draws`` are drawn. The particles with finite ℓ are i.i.d. draws of π_0.
2. **Tempering.** Given β_k, the next β_{k+1} ∈ (β_k, 1] is found by bisection so that the incremental
   weights w_i = exp((β_{k+1} - β_k)·ℓ_i) have ESS = (Σ w_i)² / Σ w_i² = ``ess_target`` · N
   (β_{k+1} = 1 when even that keeps the ESS above it). All weights are kept in log space.
3. **Resample** N = ``n_particles`` by low-variance resampling (the first stage from the N0 support
   draws, later ones from the population of N).
4. **Move.** ``moves_per_stage`` Metropolis-Hastings moves that leave π_{β_{k+1}} invariant, alternating
   two symmetric random-walk proposals built from the current particles' covariance Σ (plus a floor of
   ``cov_floor`` × the prior's standard deviation per dimension, so a collapsed population can spread):
   * full: θ' = θ + λ_rw · (2.38/√d) · chol(Σ) z, z ~ N(0, I_d);
   * ridge: θ' = θ + λ_ax · √μ_j · z · v_j with (μ_j, v_j) an eigenpair of Σ picked uniformly per
     particle, z ~ N(0, 1): one principal direction at a time, so a step can travel the full length of a
     thin ridge (the drill reading pins lobe + center + elev/2 to σ = 0.001) instead of being held to
     the ridge's width by the other directions.
   Acceptance: log u < log π_β(θ') - log π_β(θ); θ' outside the prior or with ℓ(θ') = -∞ is rejected
   (ℓ is not evaluated outside the prior). After each move the scale of its kind is adapted,
   log λ ← log λ + (acceptance - ``acceptance_target``), so the proposals follow the shrinking posterior.
   After β = 1, ``final_moves`` more moves decorrelate the final population.
5. The belief is the final population, equally weighted, with states ``states_from_params(θ, h)``.

**Incremental mode** (``mode="incremental"``): instead of starting from the prior, an update starts from
the previous belief's particles (draws of p(θ | h)) and tempers in only the new observation's factor
L(θ; h') / L(θ; h) (iterated batch importance sampling, Chopin 2002), with the same schedule, resampling
and moves; the first update, and any update after which less than ``min_alive`` of the weight survives the
new observation, runs from the prior (``info["incremental_fallback"]``). Its cost does not grow with the
prior draws a long history needs (a planner's update: about 4 times cheaper measured on the
chance-constrained planner's episodes); its calibration is measured in docs/calibration.md.
:meth:`SMCPosterior.posterior_moves` makes more moves at β = 1 from a belief, and
:meth:`SMCPosterior.posterior_importance` independent importance draws around it, for tail probabilities.

After ``max_stages`` stages the last one jumps to β = 1 (``info["forced_final"]``). If no prior draw has
finite ℓ, the belief is depleted; recovery ``"predictive"`` as :class:`~.sir.SIRFilter`: the current
particles' θ are replayed through h with their weights. Every draw comes from the ``rng`` passed in, so an
update is deterministic given it; ``info`` has the tempering schedule, ESS and acceptance per stage, the
number of likelihood evaluations (rows of θ given to ``history_loglik``) and the CPU seconds.
"""

from __future__ import annotations

import math
import time
from collections.abc import Hashable
from typing import Any

import numpy as np

from ccsbench_core.beliefs.importance import ImportanceDraws, defensive_importance
from ccsbench_core.beliefs.particles import (
    ParticleBelief,
    _check_rng,
    effective_sample_size,
    low_variance_resample,
    normalised_log_weights,
    prior_belief,
)
from ccsbench_core.pomdp import ReplayModel

__all__ = ["SMC_MODES", "SMCPosterior", "ess_of_log_weights", "next_temperature"]

# Prior draws used once per updater to measure the prior's spread per dimension (for the covariance floor).
_PRIOR_SCALE_SAMPLES = 4096
_PRIOR_SCALE_SEED = 20220101
_BISECTION_STEPS = 60
#: Update modes: from the prior over the whole history at every update, or from the previous particles.
SMC_MODES = ("prior", "incremental")


def _int_at_least(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
        raise ValueError(f"{name}: expected an integer >= {low}, got {value!r}")
    return int(value)


def _open_unit(name: str, value: Any) -> float:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and 0.0 < value < 1.0
    if not ok:
        raise ValueError(f"{name}: expected a number in (0, 1), got {value!r}")
    return float(value)


def _positive(name: str, value: Any) -> float:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value) and value > 0
    if not ok:
        raise ValueError(f"{name}: expected a finite number > 0, got {value!r}")
    return float(value)


def ess_of_log_weights(log_weights: np.ndarray) -> float:
    """ESS = (Σ w_i)² / Σ w_i² of w_i = exp(l_i), computed in log space (0 when no l_i is finite)."""
    return effective_sample_size(normalised_log_weights(log_weights))


def next_temperature(loglik: np.ndarray, beta: float, target_ess: float) -> float:
    """The β' ∈ (β, 1] whose incremental weights exp((β' - β)·ℓ) have ESS = ``target_ess`` (bisection).

    ``loglik`` must be finite. Returns 1 when the ESS at β' = 1 is still >= ``target_ess``.
    """
    if ess_of_log_weights((1.0 - beta) * loglik) >= target_ess:
        return 1.0
    low, high = 0.0, 1.0 - beta  # ESS(low) = n >= target > ESS(high); ESS decreases with the step
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (low + high)
        if ess_of_log_weights(mid * loglik) >= target_ess:
            low = mid
        else:
            high = mid
    return beta + max(low, 1e-300)  # a strictly positive step even when ℓ is extremely peaked


class SMCPosterior:
    """Posterior over θ of a ReplayModel by resample-move SMC with adaptive tempering (module docstring).

    ``n_particles`` (N >= 2) particles in the belief; ``n_initial`` (N0 >= N, default 10·N) prior draws per
    batch of the support stage; ``ess_target`` ∈ (0, 1) the ESS fraction kept per tempering stage;
    ``moves_per_stage`` >= 1 and ``final_moves`` >= 0 MCMC moves per stage and at β = 1;
    ``acceptance_target`` ∈ (0, 1); ``max_stages`` >= 1; ``max_prior_draws`` >= N0 prior draws at most in the
    support stage (default 50·N0); ``cov_floor`` > 0 the proposal covariance floor as a fraction of the
    prior's standard deviation.
    """

    def __init__(
        self,
        pomdp: ReplayModel,
        n_particles: int = 200,
        n_initial: int | None = None,
        ess_target: float = 0.5,
        moves_per_stage: int = 4,
        final_moves: int = 16,
        acceptance_target: float = 0.3,
        max_stages: int = 100,
        max_prior_draws: int | None = None,
        cov_floor: float = 1e-4,
        mode: str = "prior",
        min_alive: float = 0.1,
    ) -> None:
        if not isinstance(pomdp, ReplayModel):
            raise ValueError(
                f"pomdp: the SMC posterior needs a ReplayModel (param_names, sample_prior_params, "
                f"prior_logpdf, history_loglik, states_from_params, state_params); got {type(pomdp).__name__}"
            )
        self.pomdp = pomdp
        self.n_particles = _int_at_least("n_particles", n_particles, 2)
        self.n_initial = _int_at_least(
            "n_initial", 10 * self.n_particles if n_initial is None else n_initial, self.n_particles
        )
        self.ess_target = _open_unit("ess_target", ess_target)
        self.moves_per_stage = _int_at_least("moves_per_stage", moves_per_stage, 1)
        self.final_moves = _int_at_least("final_moves", final_moves, 0)
        self.acceptance_target = _open_unit("acceptance_target", acceptance_target)
        self.max_stages = _int_at_least("max_stages", max_stages, 1)
        draws_cap = 50 * self.n_initial if max_prior_draws is None else max_prior_draws
        self.max_prior_draws = _int_at_least("max_prior_draws", draws_cap, self.n_initial)
        self.cov_floor = _positive("cov_floor", cov_floor)
        if mode not in SMC_MODES:
            raise ValueError(f"mode: expected one of {', '.join(SMC_MODES)}, got {mode!r}")
        self.mode = mode
        self.min_alive = _open_unit("min_alive", min_alive)
        draws = np.asarray(
            pomdp.sample_prior_params(np.random.default_rng(_PRIOR_SCALE_SEED), _PRIOR_SCALE_SAMPLES), float
        )
        std = draws.std(axis=0)
        positive = std[std > 0.0]
        std = np.where(std > 0.0, std, float(positive.min()) if positive.size else 1.0)
        self._floor_var = (self.cov_floor * std) ** 2

    def initial_belief(self, rng: np.random.Generator) -> ParticleBelief:
        """``n_particles`` states from θ ~ p0 (batched), equally weighted, empty history."""
        return prior_belief(self.pomdp, self.n_particles, rng, "smc")

    def update(
        self,
        belief: ParticleBelief,
        action: Hashable,
        observation: Hashable,
        rng: np.random.Generator,
    ) -> ParticleBelief:
        """b' = p(θ | h + ((action, observation),)) by tempered SMC from the prior (module docstring)."""
        if not isinstance(belief, ParticleBelief):
            raise ValueError(f"belief: expected a ParticleBelief, got {type(belief).__name__}")
        rng = _check_rng(rng)
        start = time.process_time()
        history = (*belief.history, (action, observation))
        theta: np.ndarray | None = None
        info: dict[str, Any] = {}
        if self.mode == "incremental" and belief.history:
            theta, info = self._incremental(belief, history, rng)
        if theta is None:
            fallback = info.get("alive_fraction")
            theta, info = self.posterior_params(history, rng)
            if fallback is not None:
                info |= {"incremental_fallback": True, "alive_fraction": fallback}
        if theta is None:
            current = np.stack([self.pomdp.state_params(s) for s in belief.particles]).astype(float)
            info |= {"depleted": True, "depletion": "all-zero", "recovery": "predictive"}
            theta = current[low_variance_resample(belief.weights, self.n_particles, rng)]
        particles = self.pomdp.states_from_params(theta, history)
        info["n_unique"] = len(set(particles))
        info["cpu_seconds"] = time.process_time() - start
        return ParticleBelief.uniform(particles, history, info)

    def _incremental(
        self, belief: ParticleBelief, history: tuple, rng: np.random.Generator
    ) -> tuple[np.ndarray | None, dict[str, Any]]:
        """The update from the belief's particles (:class:`_IncrementalRun`); None when too few survive."""
        theta = np.stack([self.pomdp.state_params(s) for s in belief.particles]).astype(float)
        run = _IncrementalRun(self, tuple(belief.history), history, self.min_alive)
        out = run.run_from(theta, np.asarray(belief.weights, dtype=float), rng)
        return out, run.info()

    def posterior_params(
        self, history: tuple[tuple[Hashable, Hashable], ...], rng: np.random.Generator
    ) -> tuple[np.ndarray | None, dict[str, Any]]:
        """N draws of θ approximately from p(θ | history) (rows), and diagnostics; None when depleted."""
        run = _SMCRun(self, history)
        theta = run.run(_check_rng(rng))
        return theta, run.info()

    def posterior_moves(
        self,
        theta: np.ndarray,
        history: tuple[tuple[Hashable, Hashable], ...],
        rng: np.random.Generator,
        moves: int,
        scales: dict[str, float] | None = None,
    ) -> list[np.ndarray]:
        """``moves`` more Metropolis-Hastings moves at β = 1 from the rows ``theta`` (draws of
        p(θ | history), e.g. a belief's θ) and the population after each move. Each population is again a
        set of posterior draws (the moves leave the posterior invariant), correlated with the previous
        one: together they resolve tail probabilities below 1/N. ``scales``: the proposal scales to start
        from (an update's ``info["scales"]``)."""
        moves = _int_at_least("moves", moves, 0)
        run = _SMCRun(self, tuple(history))
        run.beta = 1.0
        run.scales.update(scales or {})
        theta = np.asarray(theta, dtype=float)
        lp = np.asarray(self.pomdp.prior_logpdf(theta), dtype=float)
        stats = run._stats(theta)
        populations = []
        for m in range(moves):
            theta, lp, stats, _ = run._move(
                theta, lp, stats, "full" if m % 2 == 0 else "ridge", _check_rng(rng)
            )
            populations.append(theta)
        return populations

    def posterior_importance(
        self,
        theta: np.ndarray,
        history: tuple[tuple[Hashable, Hashable], ...],
        rng: np.random.Generator,
        size: int,
        **proposal: Any,
    ) -> ImportanceDraws:
        """``size`` independent importance draws of p(θ | history) from the defensive mixture around the
        rows ``theta`` (e.g. a belief's θ), with this updater's covariance floor
        (:func:`~ccsbench_core.beliefs.importance.defensive_importance`; ``proposal``: its options). Unlike
        :meth:`posterior_moves` the draws are independent and their weights correct the particles' errors,
        so they resolve tail probabilities to about 1/ESS."""
        return defensive_importance(
            self.pomdp, theta, history, _check_rng(rng), size, self._floor_var, **proposal
        )


class _SMCRun:
    """One SMC run: the population (θ, log p0, ℓ), the temperature, the adapted scales, diagnostics."""

    def __init__(self, smc: SMCPosterior, history: tuple[tuple[Hashable, Hashable], ...]) -> None:
        self.smc = smc
        self.model = smc.pomdp
        self.history = history
        self.beta = 0.0
        self.scales = {"full": 1.0, "ridge": 1.0}
        self.evaluations = 0
        self.prior_draws = 0
        self.support_fraction = 0.0
        self.betas: list[float] = []
        self.ess: list[float] = []
        self.acceptance: list[float] = []
        self.forced_final = False
        self.depleted = False

    def _loglik(self, theta: np.ndarray) -> np.ndarray:
        self.evaluations += theta.shape[0]
        ll = np.asarray(self.model.history_loglik(theta, self.history), dtype=float)
        return np.where(np.isnan(ll), -np.inf, ll)

    def _support(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Prior draws in batches of N0 until N0·ess_target have finite ℓ (or the draw budget is spent)."""
        smc = self.smc
        kept_theta, kept_lp, kept_ll = [], [], []
        alive = 0
        while self.prior_draws < smc.max_prior_draws and alive < smc.ess_target * smc.n_initial:
            size = min(smc.n_initial, smc.max_prior_draws - self.prior_draws)
            theta = np.asarray(self.model.sample_prior_params(rng, size), dtype=float)
            self.prior_draws += size
            lp = np.asarray(self.model.prior_logpdf(theta), dtype=float)
            ll = np.full(size, -np.inf)
            inside = np.isfinite(lp)
            ll[inside] = self._loglik(theta[inside])
            ok = np.isfinite(ll)
            kept_theta.append(theta[ok])
            kept_lp.append(lp[ok])
            kept_ll.append(ll[ok])
            alive += int(ok.sum())
        self.support_fraction = alive / self.prior_draws
        if alive == 0:
            return None
        return np.concatenate(kept_theta), np.concatenate(kept_lp), np.concatenate(kept_ll)

    def run(self, rng: np.random.Generator) -> np.ndarray | None:
        smc = self.smc
        support = self._support(rng)
        if support is None:
            self.depleted = True
            return None
        theta, lp, ll = support
        theta = self._temper(theta, lp, ll[:, None], rng)
        if theta.shape[0] != smc.n_particles:  # a history without data: β = 1 at once, no resample needed
            theta = theta[low_variance_resample(np.ones(theta.shape[0]), smc.n_particles, rng)]
        return theta

    def _propose(self, theta: np.ndarray, kind: str, rng: np.random.Generator) -> np.ndarray:
        """Symmetric random-walk proposals of ``kind`` (full or ridge) from the population's covariance."""
        n, d = theta.shape
        cov = np.cov(theta, rowvar=False).reshape(d, d) + np.diag(self.smc._floor_var)
        scale = self.scales[kind]
        if kind == "full":
            chol = np.linalg.cholesky(cov)
            step = (scale * 2.38 / math.sqrt(d)) * (rng.standard_normal((n, d)) @ chol.T)
        else:
            mu, vectors = np.linalg.eigh(cov)
            axis = rng.integers(0, d, size=n)
            step = (scale * np.sqrt(np.maximum(mu[axis], 0.0)) * rng.standard_normal(n))[:, None]
            step = step * vectors[:, axis].T
        return theta + step

    def _accept(self, log_ratio: np.ndarray, kind: str, rng: np.random.Generator) -> tuple[np.ndarray, float]:
        """Metropolis-Hastings acceptances of ``log_ratio`` and the adaptation of the scale of ``kind``."""
        accept = np.log(rng.uniform(size=log_ratio.size)) < log_ratio
        rate = float(accept.mean())
        scale = self.scales[kind]
        self.scales[kind] = float(np.clip(scale * math.exp(rate - self.smc.acceptance_target), 1e-3, 1e2))
        return accept, rate

    # The population carries per-particle likelihood statistics (rows of ``stats``): here ℓ, one column;
    # the incremental run keeps (ℓ at h, ℓ at h'). Three hooks say what they mean for tempering.

    def _stats(self, theta: np.ndarray) -> np.ndarray:
        """The likelihood statistics of rows θ (-inf where a likelihood is 0)."""
        return self._loglik(theta)[:, None]

    def _increment(self, stats: np.ndarray) -> np.ndarray:
        """The log-likelihood that the temperature β multiplies."""
        return stats[:, 0]

    def _score(self, lp: np.ndarray, stats: np.ndarray) -> np.ndarray:
        """log π_β up to a constant."""
        return lp + self.beta * stats[:, 0]

    def _temper(
        self, theta: np.ndarray, lp: np.ndarray, stats: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        """Adaptive tempering from the current β to 1: per stage the next β by the ESS target, a
        low-variance resample and the MCMC moves (module docstring, steps 2-4)."""
        smc = self.smc
        stage = 0
        while self.beta < 1.0:
            stage += 1
            increment = self._increment(stats)
            target = smc.ess_target * smc.n_particles
            beta = 1.0 if stage >= smc.max_stages else next_temperature(increment, self.beta, target)
            self.forced_final = stage >= smc.max_stages and beta == 1.0
            log_w = (beta - self.beta) * increment
            self.ess.append(ess_of_log_weights(log_w))
            self.betas.append(beta)
            idx = low_variance_resample(normalised_log_weights(log_w), smc.n_particles, rng)
            theta, lp, stats = theta[idx], lp[idx], stats[idx]
            self.beta = beta
            moves = smc.moves_per_stage + (smc.final_moves if beta == 1.0 else 0)
            rates = []
            for m in range(moves):
                theta, lp, stats, rate = self._move(theta, lp, stats, "full" if m % 2 == 0 else "ridge", rng)
                rates.append(rate)
            self.acceptance.append(float(np.mean(rates)))
        return theta

    def _move(
        self, theta: np.ndarray, lp: np.ndarray, stats: np.ndarray, kind: str, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """One Metropolis-Hastings move of every particle with a proposal of ``kind``, leaving π_β invariant
        (proposals outside the prior or with a likelihood 0 are rejected); adapts the scale of ``kind``."""
        n = theta.shape[0]
        proposal = self._propose(theta, kind, rng)
        lp_new = np.asarray(self.model.prior_logpdf(proposal), dtype=float)
        stats_new = np.full(stats.shape, -np.inf)
        inside = np.isfinite(lp_new)
        if inside.any():
            stats_new[inside] = self._stats(proposal[inside])
        ok = np.all(np.isfinite(stats_new), axis=1)
        log_ratio = np.full(n, -np.inf)
        log_ratio[ok] = self._score(lp_new[ok], stats_new[ok]) - self._score(lp[ok], stats[ok])
        accept, rate = self._accept(log_ratio, kind, rng)
        theta, lp, stats = theta.copy(), lp.copy(), stats.copy()
        theta[accept], lp[accept], stats[accept] = proposal[accept], lp_new[accept], stats_new[accept]
        return theta, lp, stats, rate

    def info(self) -> dict[str, Any]:
        """JSON-serialisable diagnostics of the run."""
        smc = self.smc
        return {
            "filter": "smc",
            "n_particles": smc.n_particles,
            "n_initial": smc.n_initial,
            "prior_draws": self.prior_draws,
            "support_fraction": self.support_fraction,
            "stages": len(self.betas),
            "betas": self.betas,
            "ess": self.ess,
            "acceptance": self.acceptance,
            "scales": dict(self.scales),
            "loglik_evaluations": self.evaluations,
            "forced_final": self.forced_final,
            "depleted": self.depleted,
        }


class _IncrementalRun(_SMCRun):
    """One incremental update (iterated batch importance sampling, Chopin 2002): from draws of
    p(θ | h) to p(θ | h') with h' = h + (a, o), tempering only the new factor
    L(θ; h') / L(θ; h) = exp(ℓ'(θ) - ℓ(θ)):

        π_β(θ) ∝ p0(θ) · exp(ℓ(θ) + β·(ℓ'(θ) - ℓ(θ))),   0 = β_0 < ... < β_K = 1,

    with the same adaptive schedule, resampling and moves as the update from the prior. Particles whose
    new factor is 0 (a leak or dry reading they contradict) are dropped first; when fewer than
    ``min_alive`` of the weight survives, :meth:`run_from` returns None and the update starts from the prior.
    """

    def __init__(self, smc: SMCPosterior, base: tuple, history: tuple, min_alive: float) -> None:
        super().__init__(smc, history)
        self.base = base
        self.min_alive = min_alive
        self.alive_fraction = 0.0

    def _stats(self, theta: np.ndarray) -> np.ndarray:
        """(ℓ at h, ℓ at h'), NaN as -inf; ℓ at h only while β < 1 (the target needs it then, 0 after)."""
        self.evaluations += theta.shape[0]
        new = np.asarray(self.model.history_loglik(theta, self.history), dtype=float)
        new = np.where(np.isnan(new), -np.inf, new)
        if self.beta >= 1.0:
            return np.column_stack([np.zeros_like(new), new])
        self.evaluations += theta.shape[0]
        old = np.asarray(self.model.history_loglik(theta, self.base), dtype=float)
        return np.column_stack([np.where(np.isnan(old), -np.inf, old), new])

    def _increment(self, stats: np.ndarray) -> np.ndarray:
        return stats[:, 1] - stats[:, 0]

    def _score(self, lp: np.ndarray, stats: np.ndarray) -> np.ndarray:
        """log π_β = lp + (1 - β)·ℓ + β·ℓ' (lp + ℓ' at β = 1)."""
        if self.beta >= 1.0:
            return lp + stats[:, 1]
        return lp + (1.0 - self.beta) * stats[:, 0] + self.beta * stats[:, 1]

    def run_from(self, theta: np.ndarray, weights: np.ndarray, rng: np.random.Generator) -> np.ndarray | None:
        smc = self.smc
        lp = np.asarray(self.model.prior_logpdf(theta), dtype=float)
        stats = self._stats(theta)
        alive = np.isfinite(lp) & np.all(np.isfinite(stats), axis=1)
        w = np.asarray(weights, dtype=float) / np.sum(weights)
        self.alive_fraction = float(w[alive].sum())
        if self.alive_fraction < self.min_alive:
            return None
        idx = low_variance_resample(np.where(alive, w, 0.0), smc.n_particles, rng)
        return self._temper(theta[idx], lp[idx], stats[idx], rng)

    def info(self) -> dict[str, Any]:
        return super().info() | {"incremental": True, "alive_fraction": self.alive_fraction}
