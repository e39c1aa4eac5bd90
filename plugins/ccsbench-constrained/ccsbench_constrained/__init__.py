"""Planners for constrained POMDPs in ccsbench: CPOMCPOW, CPFT-DPW and CPOMCP-DPW (Jamgochian, Corso &
Kochenderfer, ICAPS 2023) and COBeTS (Jamgochian et al., ICRA 2024).

* :class:`CPOMCPOW` / :class:`CPOMCPOWConfig`: POMCPOW with dual ascent on λ, on any ccsbench POMDP;
* :class:`~ccsbench_constrained.cpft.CPFTDPW`: particle-filter-tree DPW with dual ascent;
* :class:`~ccsbench_constrained.cpomcp.CPOMCPDPW`: POMCP with double progressive widening and dual ascent;
* :class:`~ccsbench_constrained.agent.ConstrainedSearchAgent`: particle belief, remaining budget, one
  search per decision;
* :class:`~ccsbench_constrained.cobets.COBeTS`: constrained options belief tree search, with the options of
  :mod:`ccsbench_constrained.options` and :class:`~ccsbench_constrained.agent.COBeTSAgent`;
* solvers ``cpomcpow``, ``cpft-dpw``, ``cpomcp-dpw`` and ``cobets`` (entry point
  ``ccsbench_constrained.plugin``).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("ccsbench-constrained")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

from ccsbench_constrained.cpomcpow import (
    CPOMCPOW,
    CPOMCPOWConfig,
    CPOMCPOWResult,
    CPOMCPOWTree,
    select_best,
    updated_budget,
)

__all__ = [
    "CPOMCPOW",
    "CPOMCPOWConfig",
    "CPOMCPOWResult",
    "CPOMCPOWTree",
    "__version__",
    "select_best",
    "updated_budget",
]
