"""The belief-updater interface solvers program against, and the choice of filter most solvers want."""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from typing import Any, Protocol

import numpy as np

from ccsbench_core.beliefs.bootstrap import BootstrapFilter
from ccsbench_core.beliefs.particles import ParticleBelief
from ccsbench_core.beliefs.sir import SIRFilter
from ccsbench_core.planning import update_cpu_cap
from ccsbench_core.pomdp import POMDP, ReplayModel

__all__ = [
    "POSTERIORS",
    "POSTERIOR_DESCRIPTIONS",
    "BeliefUpdater",
    "belief_parameter",
    "posterior_updater",
    "sir_or_bootstrap",
]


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
    mode: str = "paper",
) -> BeliefUpdater:
    """SIR over θ (its refit ``mode``) when ``pomdp`` is a ReplayModel (SIR proposes θ), else the
    bootstrap filter.

    With a CPU budget per decision, an SIR update may use at most half of it.
    """
    if not isinstance(pomdp, ReplayModel):
        return BootstrapFilter(pomdp, n_particles)
    cap = update_cpu_cap(max_cpu_seconds, decision_cpu_seconds, share=0.5)
    return SIRFilter(
        pomdp,
        n_particles=n_particles,
        samples_per_iteration=samples_per_iteration,
        max_cpu_seconds=cap,
        mode=mode,
    )


#: The posterior updaters a solver can choose with its ``belief`` parameter (``docs/ccs-pomdp.md``):
#:
#: * ``paper-sir``: the paper's SIR filter as ccsbench published it (:class:`SIRFilter`, mode "paper");
#: * ``sir-corrected``: the SIR filter with the refit of the paper's algorithm (mode "corrected");
#: * ``paper-bootstrap``: the paper's basic filter (:class:`BootstrapFilter`, recovery from total
#:   collapse only), the belief of the published ``pomcpow-basic``;
#: * ``bootstrap``: the bootstrap filter that also refills from the prior when its ESS is near 1;
#: * ``smc``: the calibrated SMC posterior (``docs/calibration.md``), rebuilt from the prior at every update;
#: * ``smc-incremental``: the same posterior updated from the previous particles (the new observation's
#:   likelihood tempered in), falling back to the prior when too few particles survive it.
#:
#: SIR and SMC need a ReplayModel; on another POMDP each of them falls back to the bootstrap filter.
POSTERIORS = ("paper-sir", "sir-corrected", "paper-bootstrap", "bootstrap", "smc", "smc-incremental")
#: One phrase per posterior updater, for the ``belief`` parameter's documentation.
POSTERIOR_DESCRIPTIONS = {
    "paper-sir": "the paper's SIR",
    "sir-corrected": "SIR refit as the paper's algorithm",
    "paper-bootstrap": "the paper's basic filter",
    "bootstrap": "with near-degeneracy refill",
    "smc": "calibrated SMC from the prior",
    "smc-incremental": "calibrated SMC, incremental",
}


def belief_parameter(default: str, choices: Sequence[str] = POSTERIORS) -> Any:
    """The ``belief`` parameter of a solver: one of ``choices`` (a subset of :data:`POSTERIORS`, all by
    default) with ``default``, documented from :data:`POSTERIOR_DESCRIPTIONS`; :func:`posterior_updater`
    builds the updater it names."""
    from ccsbench_core.agent import Parameter

    unknown = [c for c in (*choices, default) if c not in POSTERIORS]
    if unknown or default not in choices:
        raise ValueError(
            f"belief: choices and default must be among {list(POSTERIORS)}, got {unknown or default!r}"
        )
    doc = "posterior updater: " + ", ".join(f"{c} ({POSTERIOR_DESCRIPTIONS[c]})" for c in choices)
    return Parameter(str, default, doc, choices=tuple(choices))


def posterior_updater(
    kind: str,
    pomdp: POMDP,
    n_particles: int,
    samples_per_iteration: int,
    max_cpu_seconds: float,
    decision_cpu_seconds: float | None = None,
) -> BeliefUpdater:
    """The updater named ``kind`` (one of :data:`POSTERIORS`) for ``pomdp`` with ``n_particles``.

    ``paper-sir`` and ``sir-corrected`` are :func:`sir_or_bootstrap` (``samples_per_iteration``, the
    CPU cap ``max_cpu_seconds``, at most half of ``decision_cpu_seconds``); ``paper-bootstrap`` and
    ``bootstrap`` are :class:`BootstrapFilter` (without and with near-degeneracy recovery); ``smc`` and
    ``smc-incremental`` are :class:`~ccsbench_core.beliefs.smc.SMCPosterior` (modes "prior" and
    "incremental") on a ReplayModel, else the bootstrap filter.
    ValueError for another kind.
    """
    if kind not in POSTERIORS:
        raise ValueError(f"belief: expected one of {', '.join(POSTERIORS)}, got {kind!r}")
    if kind in ("paper-bootstrap", "bootstrap"):
        return BootstrapFilter(pomdp, n_particles, recover_near_degenerate=kind == "bootstrap")
    if not kind.startswith("smc") or not isinstance(pomdp, ReplayModel):
        mode = "corrected" if kind == "sir-corrected" else "paper"
        return sir_or_bootstrap(
            pomdp, n_particles, samples_per_iteration, max_cpu_seconds, decision_cpu_seconds, mode
        )
    from ccsbench_core.beliefs.smc import SMCPosterior

    return SMCPosterior(
        pomdp, n_particles=n_particles, mode="incremental" if kind == "smc-incremental" else "prior"
    )
