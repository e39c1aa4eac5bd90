"""Baseline solvers of ccsbench: ``random`` and ``fixed-schedule`` (Corso et al. 2022, Table 1)."""

from importlib.metadata import PackageNotFoundError, version

__all__ = ["__version__"]

try:
    __version__ = version("ccsbench-baselines")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"
