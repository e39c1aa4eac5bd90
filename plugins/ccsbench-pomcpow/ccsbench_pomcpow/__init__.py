"""POMCPOW (Sunberg & Kochenderfer, 2018) for ccsbench: a generic planner and two solver specs.

* :class:`POMCPOW` / :class:`POMCPOWConfig`: the search, usable on any ccsbench POMDP;
* :class:`POMCPOWAgent`: particle-filter belief + one search per decision;
* solvers ``pomcpow-basic`` and ``pomcpow-sir`` (entry point ``ccsbench_pomcpow.plugin``).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("ccsbench-pomcpow")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

from ccsbench_pomcpow.search import (
    POMCPOW,
    AllSamplesTerminalError,
    POMCPOWConfig,
    POMCPOWTree,
    SearchResult,
    max_depth_from_eps,
)

__all__ = [
    "POMCPOW",
    "AllSamplesTerminalError",
    "POMCPOWConfig",
    "POMCPOWTree",
    "SearchResult",
    "__version__",
    "max_depth_from_eps",
]
