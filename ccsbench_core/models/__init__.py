"""Classic POMDPs on the ccsbench interface, for validating solvers independently of CCS.

* :class:`Tiger`: two states, three actions, two observations (discrete; exact values available).
* :class:`LightDark1D`: continuous observations whose noise depends on the position.
"""

from ccsbench_core.models.lightdark import LightDark1D
from ccsbench_core.models.tiger import Tiger

__all__ = ["LightDark1D", "Tiger"]
