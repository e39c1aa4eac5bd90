"""ccsbench core: the generic POMDP interface, exact spillpoint physics, the CCS POMDP, beliefs, metrics.

A solver author needs one import::

    from ccsbench_core import Agent, BeliefTrackingAgent, Budget, Parameter, SolverSpec, belief_parameter

The names below are re-exported lazily: ``import ccsbench_core`` loads none of their modules (nor numpy or
numba) until a name is used.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import Any

try:
    __version__ = version("ccsbench")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

#: Public name -> the module that defines it.
_EXPORTS = {
    # the agent API
    "Agent": "ccsbench_core.agent",
    "Budget": "ccsbench_core.agent",
    "Parameter": "ccsbench_core.agent",
    "SolverSpec": "ccsbench_core.agent",
    "PLANNER_ERROR": "ccsbench_core.agent",
    "planner_error": "ccsbench_core.agent",
    "BeliefTrackingAgent": "ccsbench_core.planning",
    "leak_alarm": "ccsbench_core.planning",
    # plugins
    "hookimpl": "ccsbench_core.plugins",
    "discover": "ccsbench_core.plugins",
    # problems
    "POMDP": "ccsbench_core.pomdp",
    "SpillpointPOMDP": "ccsbench_core.ccs",
    "CCSConfig": "ccsbench_core.ccs",
    "Drill": "ccsbench_core.ccs",
    "Inject": "ccsbench_core.ccs",
    "Observe": "ccsbench_core.ccs",
    "Stop": "ccsbench_core.ccs",
    # beliefs
    "POSTERIORS": "ccsbench_core.beliefs",
    "belief_parameter": "ccsbench_core.beliefs",
    "posterior_updater": "ccsbench_core.beliefs",
    # checking (``simulate`` stays in ccsbench_core.simulate: a re-export would clash with that module)
    "conformance_tests": "ccsbench_core.testing",
}

__all__ = ["__version__", *sorted(_EXPORTS)]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'ccsbench_core' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # resolved once
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})
