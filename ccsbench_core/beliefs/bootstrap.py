"""The bootstrap particle filter (the paper's "basic" filter, appendix B, algorithm 2).

Update of b = {(s_i, w_i)} after action a and observation o:

1. propagate s'_i ~ T(· | s_i, a) with ``pomdp.gen`` (terminal particles get weight 0);
2. weight in log space: log w'_i = log w_i + log Z(o | s_i, a, s'_i), with ``pomdp.obs_logweight(a, s'_i,
   o)`` when the POMDP offers it (:class:`LogObservationModel`; the CCS POMDP does), else
   log ``pomdp.obs_weight``; the normalised weights are w'_i = exp(log w'_i - max_j log w'_j) / Σ_k ...
   Linear products underflow: a reading 38σ from every particle has density exp(-38²/2) < 1e-308 = 0.0
   in double precision under all of them, while its log weights are finite and still rank them;
3. resample ``n_particles`` by low-variance resampling; the result is equally weighted.

Particle depletion: when no log w'_i is finite (Σ w'_i = 0) no particle explains o; when one is NaN or
+inf the weights are not finite. Recovery, reported in ``belief.info`` as ``{"depleted": True,
"depletion": "all-zero" | "non-finite", "recovery": ...}``:

* ``"prior-refill"`` for a :class:`~ccsbench_core.pomdp.ReplayModel`: the belief is rebuilt from fresh
  prior samples weighted by the likelihood of the whole history (see :mod:`.recovery`);
* ``"predictive"`` otherwise, or when no prior sample explains the history either: the propagated
  particles s'_i are resampled with their previous weights w_i, i.e. the observation is ignored and the
  belief is the one-step prediction. This keeps the belief's diversity (never n copies of one particle)
  and the flag tells the agent that its belief no longer matches the data.

Near-degeneracy: the weights are valid but carried by almost one hypothesis. The effective sample size is
ESS = (Σ w'_i)² / Σ w'_i², over distinct states for a ReplayModel (its transitions are deterministic given
θ, so equal particles are one hypothesis and their weights are pooled), over particles otherwise. Below
``min_ess`` (default max(2, 0.01·N)) ``info`` reports ``"near_degenerate": True`` on every update, and
with ``recover_near_degenerate=True`` on a ReplayModel the filter draws a prior refill as above and keeps
it when its ESS is larger than the update's (``"recovery": "prior-refill"``), else the update
(``"recovery": "none"``, ``"refill_rejected": True``). The default, ``False``, is the paper's filter
(recovery from total collapse only), with which ``pomcpow-basic`` was published.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ccsbench_core.beliefs.particles import (
    ParticleBelief,
    _check_count,
    _check_rng,
    effective_sample_size,
    low_variance_resample,
    normalised_log_weights,
)
from ccsbench_core.beliefs.recovery import prior_refill
from ccsbench_core.pomdp import POMDP, ReplayModel

__all__ = ["BootstrapFilter", "LogObservationModel"]


@runtime_checkable
class LogObservationModel(Protocol):
    """A POMDP that evaluates its observation density in log space (no underflow in the tails)."""

    def obs_logweight(self, action: Any, next_state: Any, observation: Any) -> float:
        """log Z(o | a, s'); -inf for an impossible observation."""
        ...


class BootstrapFilter:
    """Bootstrap particle filter with log-space weights, low-variance resampling and defined recoveries.

    ``refill_max_samples`` (default 10·n_particles) bounds the prior samples drawn by a refill and
    ``refill_target_ess`` (default n_particles/10) is the effective sample size at which it stops early.
    ``min_ess`` (default max(2, 0.01·n_particles)) is the near-degeneracy threshold and
    ``recover_near_degenerate`` (default False, the paper's filter) whether a near-degenerate update of a
    ReplayModel is refilled from the prior (module docstring). For a ReplayModel, whose transitions are
    deterministic given θ, each distinct particle is propagated once and its copies share the result.
    """

    def __init__(
        self,
        pomdp: POMDP,
        n_particles: int = 2000,
        refill_max_samples: int | None = None,
        refill_target_ess: float | None = None,
        min_ess: float | None = None,
        recover_near_degenerate: bool = False,
    ) -> None:
        if not isinstance(pomdp, POMDP):
            raise ValueError(f"pomdp: expected a ccsbench POMDP, got {type(pomdp).__name__}")
        self.pomdp = pomdp
        self.n_particles = _check_count("n_particles", n_particles)
        self.refill_max_samples = _check_count(
            "refill_max_samples",
            10 * self.n_particles if refill_max_samples is None else refill_max_samples,
        )
        target = self.n_particles / 10 if refill_target_ess is None else refill_target_ess
        if not (isinstance(target, int | float) and math.isfinite(target) and target >= 1.0):
            raise ValueError(f"refill_target_ess: expected a finite number >= 1, got {target!r}")
        self.refill_target_ess = float(target)
        threshold = max(2.0, 0.01 * self.n_particles) if min_ess is None else min_ess
        if isinstance(threshold, bool) or not (
            isinstance(threshold, int | float) and math.isfinite(threshold) and threshold >= 1.0
        ):
            raise ValueError(f"min_ess: expected a finite number >= 1, got {min_ess!r}")
        self.min_ess = float(threshold)
        if not isinstance(recover_near_degenerate, bool):
            raise ValueError(
                f"recover_near_degenerate: expected True or False, got {recover_near_degenerate!r}"
            )
        self.recover_near_degenerate = recover_near_degenerate
        self._log_observation = isinstance(pomdp, LogObservationModel)
        #: the POMDP as a ReplayModel when it is one (batched prior draws, prior refill), else None
        self._replay_model: ReplayModel | None = pomdp if isinstance(pomdp, ReplayModel) else None
        self._replay = self._replay_model is not None

    def initial_belief(self, rng: np.random.Generator) -> ParticleBelief:
        """``n_particles`` draws from b0, equally weighted (batched through the prior for a ReplayModel)."""
        rng = _check_rng(rng)
        if self._replay_model is not None:
            theta = self._replay_model.sample_prior_params(rng, self.n_particles)
            particles = self._replay_model.states_from_params(theta, ())
        else:
            particles = [self.pomdp.initial_state(rng) for _ in range(self.n_particles)]
        return ParticleBelief.uniform(particles, (), {"filter": "bootstrap", "initial": True})

    def update(
        self,
        belief: ParticleBelief,
        action: Hashable,
        observation: Hashable,
        rng: np.random.Generator,
    ) -> ParticleBelief:
        """b' after ``action`` and ``observation`` (see the module docstring for the steps)."""
        if not isinstance(belief, ParticleBelief):
            raise ValueError(f"belief: expected a ParticleBelief, got {type(belief).__name__}")
        rng = _check_rng(rng)
        history = (*belief.history, (action, observation))
        next_states, loglik = self._propagate(belief, action, observation, rng)
        with np.errstate(divide="ignore"):
            log_weights = np.log(belief.weights) + loglik
        info: dict[str, Any] = {"filter": "bootstrap", "n_particles": self.n_particles}
        finite = np.isfinite(log_weights)
        valid = not np.any(np.isnan(log_weights) | (log_weights == np.inf))
        if valid and finite.any():
            weights = normalised_log_weights(log_weights)
            idx = low_variance_resample(weights, self.n_particles, rng)
            particles: list[Hashable] = [next_states[i] for i in idx]
            info |= {"depleted": False, "ess": effective_sample_size(weights)}
            particles = self._check_degeneracy(next_states, weights, history, particles, rng, info)
        else:
            depletion = "non-finite" if not valid else "all-zero"
            info |= {"depleted": True, "depletion": depletion, "ess": 0.0}
            particles = self._recover(belief, next_states, history, rng, info)
        info["n_unique"] = len(set(particles))
        return ParticleBelief.uniform(particles, history, info)

    def _check_degeneracy(
        self,
        next_states: list[Hashable | None],
        weights: np.ndarray,
        history: tuple[tuple[Hashable, Hashable], ...],
        particles: list[Hashable],
        rng: np.random.Generator,
        info: dict[str, Any],
    ) -> list[Hashable]:
        """Report near-degeneracy (ESS < ``min_ess``) and, when asked on a ReplayModel, refill."""
        ess = self._hypothesis_ess(next_states, weights)
        info |= {"degeneracy_ess": ess, "near_degenerate": ess < self.min_ess}
        if not info["near_degenerate"] or not self.recover_near_degenerate or self._replay_model is None:
            return particles
        refilled, refill_info = self._refill(history, rng)
        info |= refill_info
        if refilled is not None and refill_info["refill_ess"] > ess:
            return refilled
        info |= {"recovery": "none", "refill_rejected": True}
        return particles

    def _hypothesis_ess(self, next_states: list[Hashable | None], weights: np.ndarray) -> float:
        """ESS of the weights, over distinct states for a ReplayModel (module docstring)."""
        if not self._replay:
            return effective_sample_size(weights)
        pooled: dict[Hashable, float] = {}
        for state, weight in zip(next_states, weights.tolist(), strict=True):
            if weight > 0.0:
                pooled[state] = pooled.get(state, 0.0) + weight
        return effective_sample_size(np.fromiter(pooled.values(), dtype=float))

    def _propagate(
        self,
        belief: ParticleBelief,
        action: Hashable,
        observation: Hashable,
        rng: np.random.Generator,
    ) -> tuple[list[Hashable | None], np.ndarray]:
        """s'_i ~ T(· | s_i, a) and log Z(o | s_i, a, s'_i) for every particle (None, -inf if terminal)."""
        pomdp = self.pomdp
        cache: dict[Hashable, tuple[Hashable, float]] = {}
        next_states: list[Hashable | None] = []
        loglik = np.full(len(belief), -np.inf)
        for i, state in enumerate(belief.particles):
            if belief.weights[i] == 0.0 or pomdp.is_terminal(state):
                next_states.append(None)
                continue
            if self._replay and state in cache:
                next_state, lik = cache[state]
            else:
                next_state = pomdp.gen(state, action, rng).next_state
                lik = self._log_obs_weight(state, action, next_state, observation)
                if self._replay:
                    cache[state] = (next_state, lik)
            next_states.append(next_state)
            loglik[i] = lik
        if all(s is None for s in next_states):
            raise ValueError("belief: every particle is terminal; no action can be taken")
        return next_states, loglik

    def _log_obs_weight(
        self, state: Hashable, action: Hashable, next_state: Hashable, observation: Hashable
    ) -> float:
        """log Z(o | s, a, s'): the model's own log density when it has one, else log of ``obs_weight``."""
        if self._log_observation:
            return float(self.pomdp.obs_logweight(action, next_state, observation))  # type: ignore[attr-defined]
        weight = float(self.pomdp.obs_weight(state, action, next_state, observation))
        if weight > 0.0 or math.isnan(weight):
            return math.log(weight)  # log(inf) = inf, log(nan) = nan: reported as non-finite weights
        return -math.inf  # zero, or an (invalid) negative density: impossible

    def _recover(
        self,
        belief: ParticleBelief,
        next_states: list[Hashable | None],
        history: tuple[tuple[Hashable, Hashable], ...],
        rng: np.random.Generator,
        info: dict[str, Any],
    ) -> list[Hashable]:
        """Particles after depletion: prior refill if possible, else the one-step prediction."""
        if self._replay_model is not None:
            refilled, refill_info = self._refill(history, rng)
            info |= refill_info
            if refilled is not None:
                return refilled
            info["refill_failed"] = True
        info["recovery"] = "predictive"
        prior = np.array(
            [w if s is not None else 0.0 for s, w in zip(next_states, belief.weights, strict=True)]
        )
        idx = low_variance_resample(prior, self.n_particles, rng)
        return [next_states[i] for i in idx]

    def _refill(
        self, history: tuple[tuple[Hashable, Hashable], ...], rng: np.random.Generator
    ) -> tuple[list[Hashable] | None, dict[str, Any]]:
        """A prior refill weighted by the whole history (:func:`~.recovery.prior_refill`)."""
        assert self._replay_model is not None  # callers check
        return prior_refill(
            self._replay_model,
            history,
            self.n_particles,
            rng,
            batch_size=self.n_particles,
            max_samples=self.refill_max_samples,
            target_ess=self.refill_target_ess,
        )
