"""ccsbench core: the generic POMDP interface, exact spillpoint physics, the CCS POMDP, beliefs, metrics."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("ccsbench")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"
