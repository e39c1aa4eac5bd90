"""UCT Monte Carlo tree search on a fully observed state (MCTS.jl's vanilla ``MCTSSolver``).

The planner treats the state it is given as the truth and searches the MDP (S, A, T, R, γ) obtained by
ignoring the observations of the POMDP's generative model. Each of ``iterations`` simulations starts at
the root state s with ``depth`` steps to go:

* return 0 if s is terminal; return V̂(s) when no step is left;
* a new state node gets one action node per a ∈ A(s) with n = 0, Q = 0;
* a = argmax Q(s, a) + c·sqrt(log N(s) / n(s, a)), an unvisited action scoring +inf (the score is Q
  alone while N(s) = 0, or N(s) = 1 and n = 0, as in MCTS.jl); ties go to the first action;
* (s', r) ~ G(s, a); if s' has no node yet, create it and use q = r + γ·V̂(s') (0 if s' is terminal),
  else q = r + γ·simulate(s', depth - 1);
* N(s) += 1, n(s, a) += 1, Q(s, a) += (q - Q(s, a)) / n(s, a).

The decision is the root action of largest Q among the visited ones.

State nodes are keyed **by value**, by default by the state alone, as MCTS.jl's ``state_map``: equal
states reached along different paths share one node and its statistics (in a deterministic MDP such
as the CCS POMDP with θ fixed, every repeated action sequence and every reordering that ends in the
same state), whatever the remaining depth; an action that leaves the state unchanged (CCS
``Observe``, Tiger's ``listen``) loops back to its own node. Values of different horizons are then
averaged in one node, which suits discounted problems whose value hardly depends on the steps left.
With ``share_across_depths=False`` the key is (state, steps to go) instead: nodes are shared only
between equal states at equal depth, and the tree is a DAG without loops.

The paper's best-guess MDP ran MCTS.jl on a state type that hashed by object identity, so there every
generated state was a new node and the search was in effect a one-step UCB over the root actions plus
the leaf estimate.

Search cores (``UCTConfig.search_core``): on the CCS POMDP with the zero or capacity leaf value, ``auto``
runs the compiled core (:mod:`ccsbench_mcts.ccs_core`, kernel :mod:`ccsbench_core._compiled.ccs_uct`),
which builds the same tree as the generic loop below for the same random stream; elsewhere, and for a
state the compiled model cannot represent, the generic loop runs.
"""

from __future__ import annotations

import math
import time
from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ccsbench_core.planning import (
    LazySequence,
    LeafEstimator,
    best_root_action,
    root_statistics,
    search_budget,
)
from ccsbench_core.pomdp import POMDP

__all__ = ["SEARCH_CORES", "UCT", "UCTConfig", "UCTResult", "UCTTree"]

#: values of ``UCTConfig.search_core``
SEARCH_CORES = ("auto", "generic", "compiled")


@dataclass(frozen=True)
class UCTConfig:
    """``iterations`` and/or ``cpu_seconds`` bound a search; ``depth`` steps per simulation.

    ``share_across_depths``: key state nodes by the state alone (MCTS.jl) rather than by
    (state, steps to go). ``search_core``: ``auto`` runs the compiled core where it applies (the CCS
    POMDP with the zero or capacity leaf value), the generic path elsewhere; ``generic`` always the
    generic path; ``compiled`` requires the compiled core (ValueError where it does not apply).
    """

    iterations: int | None = 100
    depth: int = 10
    c: float = 1.0
    cpu_seconds: float | None = None
    share_across_depths: bool = True
    search_core: str = "auto"

    def __post_init__(self) -> None:
        if self.search_core not in SEARCH_CORES:
            raise ValueError(f"search_core: expected one of {list(SEARCH_CORES)}, got {self.search_core!r}")
        if self.iterations is None and self.cpu_seconds is None:
            raise ValueError("iterations, cpu_seconds: at least one budget must be set")
        if self.iterations is not None and (not isinstance(self.iterations, int) or self.iterations < 1):
            raise ValueError(f"iterations: expected an integer >= 1, got {self.iterations!r}")
        if not isinstance(self.depth, int) or self.depth < 1:
            raise ValueError(f"depth: expected an integer >= 1, got {self.depth!r}")
        if not (self.c >= 0 and math.isfinite(self.c)):
            raise ValueError(f"c: expected a finite number >= 0, got {self.c!r}")
        if self.cpu_seconds is not None and not self.cpu_seconds > 0:
            raise ValueError(f"cpu_seconds: expected a number > 0, got {self.cpu_seconds!r}")


class UCTTree:
    """State nodes (``state_map`` from key to id, ``children``, ``total_n``, ``s_labels``) and action
    nodes (``n``, ``q``, ``a_labels``) as parallel lists indexed by node id; ``successors[a]``, kept
    only when a search is asked to (its keys in the order first reached), are the state nodes action
    node a led to."""

    __slots__ = ("a_labels", "children", "n", "q", "s_labels", "state_map", "successors", "total_n")

    def __init__(self) -> None:
        self.state_map: dict[Hashable, int] = {}
        self.children: list[list[int]] = []
        self.total_n: list[int] = []
        self.s_labels: list[Hashable] = []
        self.n: list[int] = []
        self.q: list[float] = []
        self.a_labels: list[Hashable] = []
        self.successors: dict[int, dict[int, None]] | None = None

    def add_state(self, key: Hashable, state: Hashable, actions: Any) -> int:
        """Insert a node for ``state`` under ``key`` with one action node per action; return its id."""
        sid = len(self.total_n)
        self.state_map[key] = sid
        self.s_labels.append(state)
        self.total_n.append(0)
        first = len(self.n)
        for a in actions:
            self.n.append(0)
            self.q.append(0.0)
            self.a_labels.append(a)
        self.children.append(list(range(first, len(self.n))))
        return sid

    def root_stats(self) -> list[dict[str, Any]]:
        """Per root action: label (repr), visit count n and value estimate Q."""
        return root_statistics(self.children[0], self.n, self.q, self.a_labels)

    def best_action(self) -> Hashable:
        """argmax_a Q(root, a) among visited root actions (first on ties, as MCTS.jl)."""
        return best_root_action(self.children[0], self.n, self.q, self.a_labels)

    def structure(self) -> dict[str, Any]:
        """The tree as the arguments of :func:`ccsbench_core.planning.bounded_tree` (``kind`` "state");
        ValueError when the search kept no successors (``UCT.search(..., keep_successors=True)``)."""
        if self.successors is None:
            raise ValueError("keep_successors: the search did not keep the successors of its action nodes")
        successors = self.successors
        return {
            "total_n": self.total_n, "tried": self.children, "n": self.n, "v": self.q,
            "a_labels": self.a_labels, "kind": "state",
            "generated": LazySequence(lambda a: list(successors.get(a, ())), len(self.n)),
        }  # fmt: skip


@dataclass(frozen=True)
class UCTResult:
    """The decision of one search and its statistics."""

    action: Hashable
    tree: Any  # UCTTree, or compiled_uct.CompiledUCTTree from the compiled core
    stats: dict[str, Any]


class UCT:
    """Vanilla UCT over the generative model of ``pomdp`` (observations ignored); see the module doc.

    ``estimate`` is the leaf value V̂(s) (default 0).
    """

    def __init__(self, pomdp: POMDP, config: UCTConfig, estimate: LeafEstimator | None = None) -> None:
        if not isinstance(pomdp, POMDP):
            raise ValueError(f"pomdp: expected a ccsbench POMDP, got {type(pomdp).__name__}")
        self.pomdp = pomdp
        self.config = config
        self.estimate = estimate
        #: why the generic path runs instead of the compiled core (None where the compiled core applies)
        self.generic_reason: str | None = "search_core='generic'"
        self._compiled = self._compiled_uct() if config.search_core != "generic" else None

    def _compiled_uct(self) -> Any:
        """The compiled CCS core when it applies to this POMDP and leaf value, else None."""
        try:
            from ccsbench_mcts import ccs_core  # numba compiles (or loads) its kernels on first use only
        except ImportError as error:  # a core without the compiled UCT kernel
            ccs_core, reason = None, f"the installed ccsbench has no compiled UCT core ({error})"
        else:
            reason = ccs_core.unsupported_reason(self.pomdp, self.estimate)
        self.generic_reason = reason
        if ccs_core is None or reason is not None:
            if self.config.search_core == "compiled":
                raise ValueError(f"search_core: 'compiled' does not apply here: {reason}")
            return None
        factor = ccs_core.leaf_factor(self.pomdp, self.estimate) if self.estimate is not None else None
        return ccs_core.CompiledUCT(self.pomdp, factor)  # type: ignore[arg-type]

    def search(
        self,
        state: Hashable,
        rng: np.random.Generator,
        iterations: int | None = None,
        cpu_seconds: float | None = None,
        keep_successors: bool = False,
    ) -> UCTResult:
        """Plan from the fully observed ``state``; ``iterations``/``cpu_seconds`` override the config.

        ``keep_successors`` has the generic path note which state nodes each action node led to, for
        the tree's ``structure()`` (the compiled tree derives them after the search, from its steps,
        which are deterministic given θ); it changes no decision and no random draw."""
        if self.pomdp.is_terminal(state):
            raise ValueError(f"state: cannot plan from a terminal state {state!r}")
        legal = self.pomdp.actions(state)
        if not legal:
            raise ValueError(f"state: no legal action in the non-terminal state {state!r}")
        budget, seconds = search_budget(
            iterations, cpu_seconds, self.config.iterations, self.config.cpu_seconds, "iterations"
        )
        start = time.process_time()  # packing the state counts in the compiled search's CPU time
        packed = self._compiled.pack(state) if self._compiled is not None else None
        tree: Any
        if packed is not None:
            tree, done, deepest = self._compiled.run(packed, self.config, rng, budget, seconds, start)
            core, state_nodes, action_nodes = "compiled", tree.n_state_nodes, tree.n_action_nodes
            reason = None
        else:
            reason = self.generic_reason or "the compiled model cannot represent this state"
            if self.config.search_core == "compiled":
                raise ValueError(f"search_core: 'compiled' cannot represent the state {state!r}")
            tree = UCTTree()
            if keep_successors:
                tree.successors = {}
            depth = self.config.depth
            tree.add_state(state if self.config.share_across_depths else (state, depth), state, legal)
            start = time.process_time()
            done, deepest = self._grow(tree, rng, budget, seconds, start)
            core, state_nodes, action_nodes = "generic", len(tree.total_n), len(tree.n)
        elapsed = time.process_time() - start
        stats = {
            "iterations": done,
            "state_nodes": state_nodes,
            "action_nodes": action_nodes,
            "max_depth_reached": deepest,
            "depth": self.config.depth,
            "cpu_seconds": elapsed,
            # None when too fast to time: JSON has no inf
            "iterations_per_second": done / elapsed if elapsed > 0 else None,
            "root": tree.root_stats(),
            "search_core": core,
        }
        if reason is not None:
            stats["search_core_reason"] = reason
        return UCTResult(tree.best_action(), tree, stats)

    def _grow(
        self,
        tree: UCTTree,
        rng: np.random.Generator,
        iterations: int | None,
        seconds: float | None,
        start: float,
    ) -> tuple[int, int]:
        """Run simulations from node 0 until the budget is spent; return (count, deepest path).

        One flat loop with local aliases (CPython calls and attribute look-ups dominate the cost). Where
        the tree keeps ``successors``, every step notes the state node it led to.
        """
        pomdp = self.pomdp
        gen, actions, is_terminal = pomdp.gen, pomdp.actions, pomdp.is_terminal
        estimate, gamma, c = self.estimate, pomdp.discount, self.config.c
        state_map, children, total_n, s_labels = (
            tree.state_map,
            tree.children,
            tree.total_n,
            tree.s_labels,
        )
        n, q, add_state, successors = tree.n, tree.q, tree.add_state, tree.successors
        by_state = self.config.share_across_depths
        log, sqrt, inf, clock = math.log, math.sqrt, math.inf, time.process_time
        limit = iterations if iterations is not None else inf
        deadline = start + seconds if seconds is not None else inf
        done = deepest = 0
        path: list[tuple[int, int, float]] = []  # (state node, action node, reward) per step
        # The first simulation always runs, so a spent clock still yields a decision.
        while done < limit and (done == 0 or clock() < deadline):
            done += 1
            sid, d, leaf = 0, self.config.depth, 0.0
            while True:
                s = s_labels[sid]
                if is_terminal(s):
                    break
                if d == 0:
                    leaf = estimate(s) if estimate is not None else 0.0
                    break
                sn = total_n[sid]
                ltn = log(sn) if sn > 1 else 0.0
                best, ai = -inf, -1
                for child in children[sid]:
                    nn = n[child]
                    if nn:
                        score = q[child] + c * sqrt(ltn / nn)
                    elif sn <= 1 or c == 0:  # MCTS.jl: an unvisited action scores Q here
                        score = q[child]
                    else:
                        score = inf
                    if score > best:
                        best, ai = score, child
                sp, _, r = gen(s, tree.a_labels[ai], rng)
                path.append((sid, ai, r))
                key = sp if by_state else (sp, d - 1)
                spid = state_map.get(key)
                if spid is None:
                    created = add_state(key, sp, actions(sp))
                    if successors is not None:
                        successors.setdefault(ai, {})[created] = None
                    if estimate is not None and not is_terminal(sp):
                        leaf = estimate(sp)
                    break
                if successors is not None:
                    successors.setdefault(ai, {})[spid] = None
                sid, d = spid, d - 1
            if len(path) > deepest:
                deepest = len(path)
            R = leaf
            for sid, ai, r in reversed(path):
                R = r + gamma * R
                total_n[sid] += 1
                nn = n[ai] + 1
                n[ai] = nn
                q[ai] += (R - q[ai]) / nn
            path.clear()
        return done, deepest
