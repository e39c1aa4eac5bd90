"""The compiled search kernels of the shipped solver plugins: numba functions written for one plugin each,
with no stability promise (they change with the plugin that uses them, within the core's minor series too).

* :mod:`ccsbench_core._compiled.ccs`: the CCS POMDP as numba functions over packed states and POMCPOW's
  tree kernel on them (``ccsbench-pomcpow``'s compiled core);
* :mod:`ccsbench_core._compiled.ccs_uct`: UCT on the MDP of one known CCS state (``ccsbench-mcts``'s
  ``best-guess-mdp``);
* :mod:`ccsbench_core._compiled.finite`: POMCPOW on a finite POMDP's tables (``ccsbench-pomcpow`` on
  Tiger).

Each module registers its warm-up with :mod:`ccsbench_core.kernels`, which the agent server runs before it
forks agents.
"""
