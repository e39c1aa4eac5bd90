"""The belief-updater interface solvers program against, and the choice of filter most solvers want."""

from __future__ import annotations

from collections.abc import Hashable
from typing import Protocol

import numpy as np

from ccsbench_core.beliefs.bootstrap import BootstrapFilter
from ccsbench_core.beliefs.particles import ParticleBelief
from ccsbench_core.beliefs.sir import SIRFilter
from ccsbench_core.planning import update_cpu_cap
from ccsbench_core.pomdp import POMDP, ReplayModel


class BeliefUpdater(Protocol):
    """What an agent needs from a belief updater (both ccsbench filters qualify)."""

    def initial_belief(self, rng: np.random.Generator) -> ParticleBelief: ...

    def update(
        self,
        belief: ParticleBelief,
        action: Hashable,
        observation: Hashable,
        rng: np.random.Generator,
    ) -> ParticleBelief: ...


def sir_or_bootstrap(
    pomdp: POMDP,
    n_particles: int,
    samples_per_iteration: int,
    max_cpu_seconds: float,
    decision_cpu_seconds: float | None = None,
) -> BeliefUpdater:
    """SIR over θ when ``pomdp`` is a ReplayModel (SIR proposes θ), else the bootstrap filter.

    With a CPU budget per decision, an SIR update may use at most half of it.
    """
    if not isinstance(pomdp, ReplayModel):
        return BootstrapFilter(pomdp, n_particles)
    cap = update_cpu_cap(max_cpu_seconds, decision_cpu_seconds, share=0.5)
    return SIRFilter(
        pomdp, n_particles=n_particles, samples_per_iteration=samples_per_iteration, max_cpu_seconds=cap
    )


#: The posterior updaters a solver can choose with its ``belief`` parameter: the paper's SIR filter (the
#: default of the paper's solvers) and the calibrated SMC posterior (``docs/calibration.md``).
POSTERIORS = ("paper-sir", "smc")


def posterior_updater(
    kind: str,
    pomdp: POMDP,
    n_particles: int,
    samples_per_iteration: int,
    max_cpu_seconds: float,
    decision_cpu_seconds: float | None = None,
) -> BeliefUpdater:
    """The updater named ``kind`` (one of :data:`POSTERIORS`) for ``pomdp``: ``paper-sir`` is
    :func:`sir_or_bootstrap`; ``smc`` is :class:`~ccsbench_core.beliefs.smc.SMCPosterior` with
    ``n_particles`` on a ReplayModel (else the bootstrap filter). ValueError for another kind."""
    if kind not in POSTERIORS:
        raise ValueError(f"belief: expected one of {', '.join(POSTERIORS)}, got {kind!r}")
    if kind == "paper-sir" or not isinstance(pomdp, ReplayModel):
        return sir_or_bootstrap(
            pomdp, n_particles, samples_per_iteration, max_cpu_seconds, decision_cpu_seconds
        )
    from ccsbench_core.beliefs.smc import SMCPosterior

    return SMCPosterior(pomdp, n_particles=n_particles)
