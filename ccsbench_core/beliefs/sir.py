"""The SIR particle filter of the paper's appendix B (sequential importance resampling over θ).

For a :class:`~ccsbench_core.pomdp.ReplayModel` the hidden state is a static θ, and the posterior after
the history h' = h + ((a, o),) is p(θ | h') ∝ p0(θ) · L(θ; h'), L(θ; h') = Π_k Z(o_k | a_k, s_k(θ)): every
observation so far is weighted, not only the newest (the paper's second design decision). One update:

1. q_1 = K_1, a weighted Gaussian KDE (:class:`~.kde.WeightedGaussianKDE`, bandwidth
   ``bandwidth_scale`` × Silverman, floor ``bandwidth_floor`` × prior std per dimension) of the current
   belief's θ with the belief's weights.
2. Iteration k draws ``samples_per_iteration`` = N_k samples: n_p = round(f·N_k) from the prior p0 and
   N_k - n_p from K_k, f = ``prior_fraction``. As a whole they are a stratified sample of the mixture
   q_k = f·p0 + (1 - f)·K_k, and every sample gets the importance weight of that mixture
   (deterministic-mixture weights, whichever component drew it), in log space:
       log w = log p0(θ) + log L(θ; h') - log(f·p0(θ) + (1 - f)·K̄(θ)),
   with K̄ = K_k for ``weighting="per-iteration"`` (the default: the paper's algorithm, each sample
   weighted against the proposal of its own iteration), or K̄ = (1/k)·Σ_{j≤k} K_j for
   ``weighting="all-proposals"`` (the balance heuristic over all iterations, as in adaptive multiple
   importance sampling: every stored weight is recomputed each iteration). "all-proposals" avoids that
   a lucky sample of a broad proposal outweighs better samples of a narrow one, and needs far fewer
   iterations; on CCS histories it stops earlier with a narrower (over-confident) posterior, so it is
   not the default. Samples outside the prior support (log p0 = -inf) get w = 0 without evaluating L.
   log L is computed with one batched ``history_loglik`` call per iteration.
3. All samples and weights of all iterations are stored. A low-variance resample of N = ``n_particles``
   from all stored samples (self-normalised weights) is drawn; the update stops when it has >= N/2
   distinct samples, when ``max_iterations`` iterations are done (default 200: 20,000 samples, the
   sample cap of the paper's code), or when the process CPU time of the update
   (``time.process_time``) reaches ``max_cpu_seconds``.
4. Otherwise K_{k+1} is fitted, with n_e = ceil(``elite_fraction`` · N_k), by the filter's ``mode``:

   * ``"paper"`` (the default, ccsbench's published behaviour): when the weights of *all* stored
     samples have an effective sample size of at least n_e ("enough diversity"), to the resample of
     step 3 (its distinct samples weighted by their counts, at most N kernels); else, equally weighted,
     to the elite samples, the n_e samples of highest weight among *all* stored samples of positive
     weight (fewer when fewer have positive weight, and the floor spreads them).
   * ``"corrected"`` (the paper's algorithm 3 and third design decision as written): only the N_k
     samples of the current iteration k count. With their self-normalised weights w̃_i
     (Σ_{i in k} w̃_i = 1) of effective sample size ESS_k = 1 / Σ w̃_i², K_{k+1} is the weighted KDE of
     those samples with weights w̃_i when ESS_k >= n_e (each sample once, no resampled duplicates);
     else the equally weighted KDE of the elite samples, the top n_e of the current iteration (those of
     positive weight; "the top 30th percentile of samples").

   With no positive weight yet (among all stored samples in ``"paper"`` mode, among the current
   iteration's in ``"corrected"`` mode), K_k is kept.
5. The final belief is the last resample, equally weighted, with states ``states_from_params(θ, h')``.

If no stored sample has positive weight when the update stops (the history is impossible under every
sample drawn), the belief is depleted; recovery ``"predictive"``: the current particles' θ are
replayed through h' with their weights, the newest observation ignored, and ``info`` says so.

The CPU budget makes the result depend on the machine when it binds; ``info["stopped_by"]`` tells
which criterion stopped the update ("unique", "iterations" or "cpu").
"""

from __future__ import annotations

import math
import time
from collections.abc import Hashable
from typing import Any

import numpy as np
from scipy.special import logsumexp

from ccsbench_core.beliefs.kde import WeightedGaussianKDE
from ccsbench_core.beliefs.particles import (
    ParticleBelief,
    _check_count,
    _check_rng,
    effective_sample_size,
    low_variance_resample,
    normalised_log_weights,
    prior_belief,
)
from ccsbench_core.pomdp import ReplayModel

__all__ = ["MODES", "WEIGHTINGS", "SIRFilter"]

# Prior draws used once per filter to measure the prior's per-dimension spread for the bandwidth floor.
# They come from a fixed seed: the floor is a constant of the model, not a random quantity of a run.
_PRIOR_SCALE_SAMPLES = 4096
_PRIOR_SCALE_SEED = 20220101

#: Importance weightings: against the mixture of every proposal so far, or the paper's own iteration's.
WEIGHTINGS = ("all-proposals", "per-iteration")

#: Proposal refits: ccsbench's published one (elite of all stored samples, fit to the resample) or the
#: paper's algorithm as written (the current iteration's weighted samples, or its elite).
MODES = ("paper", "corrected")


def _check_fraction(name: str, value: Any, low_open: bool, high_open: bool) -> float:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if ok:
        ok = (value > 0.0 if low_open else value >= 0.0) and (value < 1.0 if high_open else value <= 1.0)
    if not ok:
        lo, hi = ("(" if low_open else "["), (")" if high_open else "]")
        raise ValueError(f"{name}: expected a value in {lo}0, 1{hi}, got {value!r}")
    return float(value)


def _check_positive(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0.0:
        raise ValueError(f"{name}: expected a number > 0, got {value!r}")
    return float(value)


class SIRFilter:
    """SIR particle filter over the parameters θ of a ReplayModel (see the module docstring).

    Defaults are the paper's: N = ``n_particles`` = 200, ``samples_per_iteration`` = 100, a 60 s CPU cap,
    elite fraction 0.3, 50% prior samples per iteration, bandwidth 0.5 × Silverman. ``bandwidth_floor``
    is the kernel's minimum standard deviation per dimension as a fraction of the prior's standard
    deviation (estimated once from a fixed-seed batch of prior draws). ``mode`` chooses the proposal
    refit of step 4: ``"paper"`` (default: the published ``pomcpow-sir``) or ``"corrected"``.
    """

    def __init__(
        self,
        pomdp: ReplayModel,
        n_particles: int = 200,
        samples_per_iteration: int = 100,
        max_cpu_seconds: float = 60.0,
        elite_fraction: float = 0.3,
        prior_fraction: float = 0.5,
        bandwidth_scale: float = 0.5,
        bandwidth_floor: float = 1e-3,
        max_iterations: int = 200,
        weighting: str = "per-iteration",
        mode: str = "paper",
    ) -> None:
        if not isinstance(pomdp, ReplayModel):
            raise ValueError(
                f"pomdp: the SIR filter needs a ReplayModel (param_names, sample_prior_params, "
                f"prior_logpdf, history_loglik, states_from_params, state_params); "
                f"got {type(pomdp).__name__}"
            )
        self.pomdp = pomdp
        self.n_particles = _check_count("n_particles", n_particles)
        self.samples_per_iteration = _check_count("samples_per_iteration", samples_per_iteration)
        self.max_cpu_seconds = _check_positive("max_cpu_seconds", max_cpu_seconds)
        self.elite_fraction = _check_fraction("elite_fraction", elite_fraction, True, False)
        self.prior_fraction = _check_fraction("prior_fraction", prior_fraction, False, False)
        self.bandwidth_scale = _check_positive("bandwidth_scale", bandwidth_scale)
        self.bandwidth_floor = _check_positive("bandwidth_floor", bandwidth_floor)
        self.max_iterations = _check_count("max_iterations", max_iterations)
        if weighting not in WEIGHTINGS:
            raise ValueError(f"weighting: expected one of {list(WEIGHTINGS)}, got {weighting!r}")
        self.weighting = weighting
        if mode not in MODES:
            raise ValueError(f"mode: expected one of {list(MODES)}, got {mode!r}")
        self.mode = mode
        self.n_elite = max(1, math.ceil(self.elite_fraction * self.samples_per_iteration))
        self.n_prior = round(self.prior_fraction * self.samples_per_iteration)
        self.floor_std = self.bandwidth_floor * self._prior_std()

    def _prior_std(self) -> np.ndarray:
        """Per-dimension standard deviation of the prior (from a fixed-seed batch of prior draws)."""
        draws = self.pomdp.sample_prior_params(np.random.default_rng(_PRIOR_SCALE_SEED), _PRIOR_SCALE_SAMPLES)
        std = np.asarray(draws, dtype=float).std(axis=0)
        # A degenerate (fixed) component still needs a positive kernel width; use the others' scale.
        positive = std[std > 0.0]
        fallback = float(positive.min()) if positive.size else 1.0
        return np.where(std > 0.0, std, fallback)

    def initial_belief(self, rng: np.random.Generator) -> ParticleBelief:
        """``n_particles`` states from θ ~ p0 (batched), equally weighted, empty history."""
        return prior_belief(self.pomdp, self.n_particles, rng, "sir")

    def update(
        self,
        belief: ParticleBelief,
        action: Hashable,
        observation: Hashable,
        rng: np.random.Generator,
    ) -> ParticleBelief:
        """b' after ``action`` and ``observation`` by SIR over θ (steps in the module docstring)."""
        if not isinstance(belief, ParticleBelief):
            raise ValueError(f"belief: expected a ParticleBelief, got {type(belief).__name__}")
        rng = _check_rng(rng)
        start = time.process_time()
        history = (*belief.history, (action, observation))
        current = np.stack([self.pomdp.state_params(s) for s in belief.particles]).astype(float)
        kde = WeightedGaussianKDE(current, belief.weights, self.bandwidth_scale, self.floor_std)
        run = _SIRRun(self, history, kde)
        stopped_by = "iterations"
        for _ in range(self.max_iterations):
            run.iterate(rng)
            run.resample(rng)
            if run.n_unique * 2 >= self.n_particles:
                stopped_by = "unique"
                break
            if time.process_time() - start >= self.max_cpu_seconds:
                stopped_by = "cpu"
                break
            run.refit()
        info = run.info(stopped_by)
        if run.indices is None:
            info |= {"depleted": True, "depletion": "all-zero", "recovery": "predictive"}
            idx = low_variance_resample(belief.weights, self.n_particles, rng)
            particles = self.pomdp.states_from_params(current[idx], history)
        else:
            info["depleted"] = False
            particles = self.pomdp.states_from_params(run.params[run.indices], history)
        info["cpu_seconds"] = time.process_time() - start
        return ParticleBelief.uniform(particles, history, info)


class _SIRRun:
    """The growing sample store of one SIR update.

    Per stored sample: θ, log p0(θ), log L(θ; h') and the log proposal density of its weight. Samples
    outside the prior support or with L = 0 are "dead": weight 0, never evaluated again.
    """

    def __init__(
        self, sir: SIRFilter, history: tuple[tuple[Hashable, Hashable], ...], kde: WeightedGaussianKDE
    ) -> None:
        self.sir = sir
        self.history = history
        self.kde = kde
        self.params = np.empty((0, kde.dim))
        self.log_target = np.empty(0)  # log p0 + log L, -inf for dead samples
        self.log_proposal = np.empty(0)  # per-iteration: log q_k(θ); all-proposals: log Σ_j c_j K_j(θ)
        self.log_weights = np.empty(0)
        self.proposals: list[list[Any]] = []  # [K_j, c_j]: proposal and the iterations it served
        self.iterations = 0
        self.iteration_start = 0  # index of the current iteration's first stored sample
        self.elite_refits = 0
        self.indices: np.ndarray | None = None
        self.n_unique = 0

    def iterate(self, rng: np.random.Generator) -> None:
        """Draw one iteration's samples from q_k = f·p0 + (1-f)·K_k; store them; update all weights."""
        sir, model = self.sir, self.sir.pomdp
        theta = np.concatenate(
            [
                np.asarray(model.sample_prior_params(rng, sir.n_prior), dtype=float),
                self.kde.sample(rng, sir.samples_per_iteration - sir.n_prior),
            ]
        )
        log_target = np.asarray(model.prior_logpdf(theta), dtype=float)
        inside = np.isfinite(log_target)
        if inside.any():
            log_target[inside] += np.asarray(model.history_loglik(theta[inside], self.history), float)
        log_target[~np.isfinite(log_target)] = -np.inf  # NaN from an impossible history: weight 0
        alive = np.isfinite(log_target)
        log_proposal = np.full(theta.shape[0], -np.inf)
        if sir.weighting == "all-proposals":
            self._add_proposal(self.kde)
            log_proposal[alive] = self._log_proposal_sum(theta[alive])
        else:
            log_proposal[alive] = self.kde.logpdf(theta[alive])
        self.iteration_start = self.params.shape[0]
        self.params = np.concatenate([self.params, theta])
        self.log_target = np.concatenate([self.log_target, log_target])
        self.log_proposal = np.concatenate([self.log_proposal, log_proposal])
        self.iterations += 1
        self._update_weights()

    def _add_proposal(self, kde: WeightedGaussianKDE) -> None:
        """Count K_k as the proposal of one more iteration and add it to every stored sample's sum."""
        if self.proposals and self.proposals[-1][0] is kde:
            self.proposals[-1][1] += 1
        else:
            self.proposals.append([kde, 1])
        alive = np.flatnonzero(np.isfinite(self.log_target))
        if alive.size:
            self.log_proposal[alive] = np.logaddexp(self.log_proposal[alive], kde.logpdf(self.params[alive]))

    def _log_proposal_sum(self, theta: np.ndarray) -> np.ndarray:
        """log Σ_j c_j K_j(θ) over every proposal used so far."""
        terms = [math.log(count) + kde.logpdf(theta) for kde, count in self.proposals]
        return logsumexp(np.stack(terms), axis=0)

    def _update_weights(self) -> None:
        """log w = log p0 + log L - log(f·p0 + (1-f)·K̄), K̄ = K_k or (1/k)·Σ_j c_j K_j."""
        alive = np.isfinite(self.log_target)
        log_kde = self.log_proposal[alive]
        if self.sir.weighting == "all-proposals":
            log_kde = log_kde - math.log(self.iterations)
        log_prior = np.asarray(self.sir.pomdp.prior_logpdf(self.params[alive]), dtype=float)
        self.log_weights = np.full(self.log_target.shape, -np.inf)
        self.log_weights[alive] = self.log_target[alive] - self._log_mixture(log_prior, log_kde)

    def _log_mixture(self, log_prior: np.ndarray, log_kde: np.ndarray) -> np.ndarray:
        """log(f·p0 + (1-f)·K), exact also for f = 0 and f = 1."""
        f = self.sir.prior_fraction
        if f == 0.0:
            return log_kde
        if f == 1.0:
            return log_prior
        return np.logaddexp(math.log(f) + log_prior, math.log1p(-f) + log_kde)

    def resample(self, rng: np.random.Generator) -> None:
        """Low-variance resample of N from all stored samples; counts its distinct samples."""
        weights = normalised_log_weights(self.log_weights)
        if not weights.any():
            self.indices, self.n_unique = None, 0
            return
        self.indices = low_variance_resample(weights, self.sir.n_particles, rng)
        self.n_unique = int(np.unique(self.indices).size)

    def refit(self) -> None:
        """K_{k+1} by the filter's ``mode`` (module docstring, step 4)."""
        if self.sir.mode == "corrected":
            self._refit_current_iteration()
        else:
            self._refit_paper()

    def _refit_paper(self) -> None:
        """K_{k+1}: fit to the resample (distinct samples weighted by their counts), or to the elite of
        all stored samples when the stored weights' ESS is below n_e; kept while no sample has positive
        weight."""
        if self.indices is None:
            return
        weights = normalised_log_weights(self.log_weights)
        sir = self.sir
        if effective_sample_size(weights) >= sir.n_elite:
            distinct, counts = np.unique(self.indices, return_counts=True)
            points, point_weights = self.params[distinct], counts.astype(float)
        else:
            points, point_weights = self.params[_top_positive(weights, sir.n_elite)], None
            self.elite_refits += 1
        self.kde = WeightedGaussianKDE(points, point_weights, sir.bandwidth_scale, sir.floor_std)

    def _refit_current_iteration(self) -> None:
        """K_{k+1} from the current iteration only: its weighted samples when their ESS is at least n_e,
        else its elite (top n_e of positive weight), equally weighted; kept when none has positive
        weight."""
        start, sir = self.iteration_start, self.sir
        weights = normalised_log_weights(self.log_weights[start:])
        if not weights.any():
            return
        points = self.params[start:]
        if effective_sample_size(weights) >= sir.n_elite:
            positive = weights > 0.0
            points, point_weights = points[positive], weights[positive]
        else:
            points, point_weights = points[_top_positive(weights, sir.n_elite)], None
            self.elite_refits += 1
        self.kde = WeightedGaussianKDE(points, point_weights, sir.bandwidth_scale, sir.floor_std)

    def info(self, stopped_by: str) -> dict[str, Any]:
        """JSON-serialisable diagnostics of the run."""
        weights = normalised_log_weights(self.log_weights)
        return {
            "filter": "sir",
            "mode": self.sir.mode,
            "weighting": self.sir.weighting,
            "n_particles": self.sir.n_particles,
            "iterations": self.iterations,
            "samples": int(self.params.shape[0]),
            "n_positive": int(np.count_nonzero(weights)),
            "n_unique": self.n_unique,
            "ess": effective_sample_size(weights),
            "elite_refits": self.elite_refits,
            "stopped_by": stopped_by,
            "budget_stopped": stopped_by == "cpu",
        }


def _top_positive(weights: np.ndarray, n: int) -> np.ndarray:
    """Indices of the (at most) ``n`` largest positive ``weights``, largest first."""
    positive = np.flatnonzero(weights > 0.0)
    return positive[np.argsort(weights[positive])[::-1]][:n]
