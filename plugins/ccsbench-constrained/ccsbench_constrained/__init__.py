"""Planners for constrained POMDPs in ccsbench: CPOMCPOW (Jamgochian, Corso & Kochenderfer, ICAPS 2023).

* :class:`CPOMCPOW` / :class:`CPOMCPOWConfig`: the search with dual ascent on λ, on any ccsbench POMDP;
* :class:`CPOMCPOWAgent`: particle belief, remaining budget, one search per decision;
* solver ``cpomcpow`` (entry point ``ccsbench_constrained.plugin``).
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
