"""The bootstrap particle filter (the paper's "basic" filter, appendix B, algorithm 2).

Update of b = {(s_i, w_i)} after action a and observation o:

1. propagate s'_i ~ T(· | s_i, a) with ``pomdp.gen`` (terminal particles get weight 0);
2. weight w'_i ∝ w_i · Z(o | s_i, a, s'_i) with ``pomdp.obs_weight``;
3. resample ``n_particles`` by low-variance resampling; the result is equally weighted.

Particle depletion: when Σ w'_i is 0 or not finite no particle explains o. Recovery, reported in
``belief.info`` as ``{"depleted": True, "depletion": "all-zero" | "non-finite", "recovery": ...}``:

* ``"prior-refill"`` for a :class:`~ccsbench_core.pomdp.ReplayModel`: the belief is rebuilt from fresh
  prior samples weighted by the likelihood of the whole history (see :mod:`.recovery`);
* ``"predictive"`` otherwise, or when no prior sample explains the history either: the propagated
  particles s'_i are resampled with their previous weights w_i, i.e. the observation is ignored and the
  belief is the one-step prediction. This keeps the belief's diversity (never n copies of one particle)
  and the flag tells the agent that its belief no longer matches the data.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from typing import Any

import numpy as np

from ccsbench_core.beliefs.particles import (
    ParticleBelief,
    _check_count,
    _check_rng,
    effective_sample_size,
    low_variance_resample,
)
from ccsbench_core.beliefs.recovery import prior_refill
from ccsbench_core.pomdp import POMDP, ReplayModel


class BootstrapFilter:
    """Bootstrap particle filter with low-variance resampling and defined depletion recovery.

    ``refill_max_samples`` (default 10·n_particles) bounds the prior samples drawn by a refill and
    ``refill_target_ess`` (default n_particles/10) is the effective sample size at which it stops early.
    For a ReplayModel, whose transitions are deterministic given θ, each distinct particle is propagated
    once and its copies share the result.
    """

    def __init__(
        self,
        pomdp: POMDP,
        n_particles: int = 2000,
        refill_max_samples: int | None = None,
        refill_target_ess: float | None = None,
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
        next_states, likelihood = self._propagate(belief, action, observation, rng)
        weights = belief.weights * likelihood
        total = float(weights.sum())
        info: dict[str, Any] = {"filter": "bootstrap", "n_particles": self.n_particles}
        if math.isfinite(total) and total > 0.0:
            idx = low_variance_resample(weights, self.n_particles, rng)
            info |= {"depleted": False, "ess": effective_sample_size(weights)}
            particles = [next_states[i] for i in idx]
        else:
            depletion = "all-zero" if total == 0.0 else "non-finite"
            info |= {"depleted": True, "depletion": depletion, "ess": 0.0}
            particles = self._recover(belief, next_states, history, rng, info)
        info["n_unique"] = len(set(particles))
        return ParticleBelief.uniform(particles, history, info)

    def _propagate(
        self,
        belief: ParticleBelief,
        action: Hashable,
        observation: Hashable,
        rng: np.random.Generator,
    ) -> tuple[list[Hashable | None], np.ndarray]:
        """s'_i ~ T(· | s_i, a) and Z(o | s_i, a, s'_i) for every particle (None, 0 if terminal)."""
        pomdp = self.pomdp
        cache: dict[Hashable, tuple[Hashable, float]] = {}
        next_states: list[Hashable | None] = []
        likelihood = np.zeros(len(belief))
        for i, state in enumerate(belief.particles):
            if belief.weights[i] == 0.0 or pomdp.is_terminal(state):
                next_states.append(None)
                continue
            if self._replay and state in cache:
                next_state, lik = cache[state]
            else:
                next_state = pomdp.gen(state, action, rng).next_state
                lik = float(pomdp.obs_weight(state, action, next_state, observation))
                if self._replay:
                    cache[state] = (next_state, lik)
            next_states.append(next_state)
            likelihood[i] = lik
        if all(s is None for s in next_states):
            raise ValueError("belief: every particle is terminal; no action can be taken")
        return next_states, likelihood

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
            refilled, refill_info = prior_refill(
                self._replay_model,
                history,
                self.n_particles,
                rng,
                batch_size=self.n_particles,
                max_samples=self.refill_max_samples,
                target_ess=self.refill_target_ess,
            )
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
