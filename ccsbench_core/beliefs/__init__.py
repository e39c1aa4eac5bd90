"""Belief updaters usable by any solver: weighted particle beliefs, bootstrap and SIR particle filters.

* :class:`ParticleBelief`: frozen weighted particle set plus the (action, observation) history.
* :class:`BootstrapFilter`: propagate with ``gen``, weight in log space (``obs_logweight`` of a
  :class:`LogObservationModel`, else ``obs_weight``), low-variance resample; depletion is recovered by a
  prior refill weighted by the whole history (ReplayModel) or by the one-step prediction, near-degeneracy
  (ESS near 1) is reported and, on request, refilled; both in ``belief.info``.
* :class:`SIRFilter`: the paper's sequential importance resampling over θ of a ReplayModel, with the
  proposal refit ccsbench published (``mode="paper"``) or the paper's algorithm as written
  (``mode="corrected"``).
* :class:`SMCPosterior`: resample-move SMC with adaptive tempering, from the prior or incremental.
* :func:`defensive_importance`: independent importance draws of a ReplayModel's posterior around a particle
  population (:class:`ImportanceDraws`), for tail probabilities below 1/N.
* :func:`low_variance_resample`: ParticleFilters.jl's low-variance (systematic) resampling.

Both filters offer ``initial_belief(rng)`` and ``update(belief, action, observation, rng)``
(:class:`BeliefUpdater`); :func:`sir_or_bootstrap` picks SIR for a ReplayModel, else bootstrap;
:func:`posterior_updater` builds the updater a solver's ``belief`` parameter names (:data:`POSTERIORS`).
"""

from ccsbench_core.beliefs.bootstrap import BootstrapFilter, LogObservationModel
from ccsbench_core.beliefs.importance import ImportanceDraws, defensive_importance
from ccsbench_core.beliefs.kde import WeightedGaussianKDE
from ccsbench_core.beliefs.particles import (
    ParticleBelief,
    effective_sample_size,
    low_variance_resample,
    normalised_log_weights,
)
from ccsbench_core.beliefs.recovery import prior_refill
from ccsbench_core.beliefs.sir import SIRFilter
from ccsbench_core.beliefs.smc import SMCPosterior
from ccsbench_core.beliefs.updater import (
    POSTERIOR_DESCRIPTIONS,
    POSTERIORS,
    BeliefUpdater,
    belief_parameter,
    posterior_updater,
    sir_or_bootstrap,
)

__all__ = [
    "POSTERIORS",
    "POSTERIOR_DESCRIPTIONS",
    "BeliefUpdater",
    "BootstrapFilter",
    "ImportanceDraws",
    "LogObservationModel",
    "ParticleBelief",
    "SIRFilter",
    "SMCPosterior",
    "WeightedGaussianKDE",
    "belief_parameter",
    "defensive_importance",
    "effective_sample_size",
    "low_variance_resample",
    "normalised_log_weights",
    "posterior_updater",
    "prior_refill",
    "sir_or_bootstrap",
]
