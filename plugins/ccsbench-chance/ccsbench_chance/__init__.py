"""ccsbench-chance: the chance-constrained convex injection planner (solver ``chance-constrained``).

The injection over the next T steps is a linear program over the SIR belief's particles: maximise the
particle-average discounted reward subject to a CVaR (or scenario) form of P(leak) <= ε. See
:mod:`ccsbench_chance.program` for the formulation, :mod:`ccsbench_chance.voi` for the value of information
and :mod:`ccsbench_chance.agent` for the decisions.
"""

from importlib.metadata import PackageNotFoundError, version

__all__ = ["__version__"]

try:
    __version__ = version("ccsbench-chance")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"
