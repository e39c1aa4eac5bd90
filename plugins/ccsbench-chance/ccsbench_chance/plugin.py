"""Hook implementation: the ``chance-constrained`` solver of ccsbench-chance."""

from __future__ import annotations

from ccsbench_core.agent import SolverSpec
from ccsbench_core.plugins import hookimpl

from ccsbench_chance import __version__
from ccsbench_chance.agent import PARAMETERS, build_chance_constrained  # cvxpy loads in the factory only

__all__ = ["CHANCE_CONSTRAINED", "ccsbench_solvers"]

CHANCE_CONSTRAINED = SolverSpec(
    name="chance-constrained",
    version=__version__,
    description=(
        "Chance-constrained LP over the SMC posterior: inject the CVaR-safe optimum while each step's leak "
        "probability pays for itself (or P(leak) <= eps), drill where the drill book's race of the planner "
        "says, observe where the step check would stop when the posterior after the reading is expected to "
        "release more than the reading costs."
    ),
    factory=build_chance_constrained,
    parameters=PARAMETERS,
    implies={"eps": {"risk_source": "eps"}},  # a stated ε is the risk limit, not the reward's
)


@hookimpl
def ccsbench_solvers() -> list[SolverSpec]:
    """The solvers of this distribution."""
    return [CHANCE_CONSTRAINED]
