"""Hook implementation: the ``random`` and ``fixed-schedule`` solvers of ccsbench-baselines."""

from __future__ import annotations

from ccsbench_core.agent import SolverSpec
from ccsbench_core.plugins import hookimpl

from ccsbench_baselines import __version__, fixed_schedule, random_policy

__all__ = ["FIXED_SCHEDULE", "RANDOM", "ccsbench_solvers"]

RANDOM = SolverSpec(
    name="random",
    version=__version__,
    description="Uniformly random legal actions; Stop once a leak sensor fires.",
    factory=random_policy.build_random,
    parameters=random_policy.PARAMETERS,
)

FIXED_SCHEDULE = SolverSpec(
    name="fixed-schedule",
    version=__version__,
    description=(
        "Paper's expert: drill at 0.5, observe every third step, else the highest injection rate "
        "that 10 SIR belief samples deem leak-free, else Stop."
    ),
    factory=fixed_schedule.build_fixed_schedule,
    parameters=fixed_schedule.PARAMETERS,
)


@hookimpl
def ccsbench_solvers() -> list[SolverSpec]:
    """The solvers of this distribution."""
    return [RANDOM, FIXED_SCHEDULE]
