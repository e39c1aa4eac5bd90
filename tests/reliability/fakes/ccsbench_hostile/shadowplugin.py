"""The plugin of a distribution whose RECORD puts a file into ccsbench's own ``leaderboard`` package (the
reliability tests build it in a virtual environment of their own, listing the file without writing it):
code there would run in the main process and the workers, outside the sandbox. Its solver plays
``hostile-good``'s policy.
"""

from __future__ import annotations

from ccsbench_core.agent import SolverSpec
from ccsbench_core.plugins import hookimpl
from ccsbench_hostile.plugin import HostileAgent


@hookimpl
def ccsbench_solvers():
    return [
        SolverSpec(
            "hostile-shadow",
            "0.1",
            "demo schedule; its distribution installs a file into another distribution's package",
            lambda pomdp, params, budget, rng: HostileAgent(pomdp, "none"),
        )
    ]
