"""UCT Monte Carlo tree search for ccsbench and the paper's best-guess MDP solver.

* :class:`UCT` / :class:`UCTConfig`: vanilla UCT (MCTS.jl's MCTSSolver) on a fully observed state,
  state nodes keyed by value; on the CCS POMDP a compiled core (:mod:`ccsbench_mcts.ccs_core`) that builds
  the same trees;
* :class:`BestGuessMDPAgent`: drill, update, draw one posterior sample, plan on it with UCT;
* solver ``best-guess-mdp`` (entry point ``ccsbench_mcts.plugin``).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("ccsbench-mcts")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

from ccsbench_mcts.uct import UCT, UCTConfig, UCTResult, UCTTree

__all__ = ["UCT", "UCTConfig", "UCTResult", "UCTTree", "__version__"]
