"""Imported by the agent server before it enters the sandbox: import ccsbench's core and run every
registered kernel warm-up (:func:`ccsbench_core.kernels.warm_all`), so each forked agent process starts
with every numba kernel of the core in memory. No solver plugin is imported here: plugin code runs only
inside the sandbox (``leaderboard.agentserver``)."""

from ccsbench_core import kernels

__all__ = ["WARMED"]

#: The warm-ups run, in order (``module.function``).
WARMED = kernels.warm_all()
