"""POMCPOW: partially observable Monte Carlo planning with observation widening.

Sunberg & Kochenderfer (2018), with the semantics of POMCPOW.jl (v0.3). The tree alternates belief
nodes h (node 0 is the root, whose belief is the agent's) and action nodes ha. One tree query samples
s ~ b(root) and descends:

* return 0 when s is terminal or the depth budget d is spent (d starts at the maximum depth
  ``ceil(log ε / log γ)`` unless given);
* **action widening**: if |C(h)| <= k_a · N(h)^α_a, add an action drawn uniformly from the legal
  actions of h's belief that h has not tried yet;
* **selection**: a = argmax v(ha) + c·sqrt(log N(h) / n(ha)), +inf for n(ha) = 0, ties broken
  uniformly at random;
* **observation widening**: if |C(ha)| <= k_o · n(ha)^α_o, draw (s', o, r) ~ G(s, a). A repeated
  observation reuses its node; a new one gets a node whose weighted belief holds (s', r) with weight
  Z(o | s, a, s'). Either way the child is appended to ha's list, so later draws from the list are
  frequency weighted. A new node ends the query with r + γ·V̂(s') (0 when s' is terminal);
* otherwise (no new node) draw a child h' uniformly from ha's list, add the (s', r) just generated to
  its belief with weight Z(o_h' | s, a, s'), resample (s', r) from that belief by weight, and recurse
  with R = r + γ·simulate(h', s', d - 1);
* back up with running means: n(ha) += 1, N(h) += 1, v(ha) += (R - v(ha)) / n(ha).

The decision is the root action of largest v among the visited ones. Root samples that are terminal are
skipped; if every sample was terminal, :class:`AllSamplesTerminalError` is raised.

Differences from POMCPOW.jl, all deliberate: widening draws only untried actions (POMCPOW.jl draws from
all actions and drops repeats), an unvisited action scores +inf even while N(h) <= 1 (POMCPOW.jl scores
it by its initial value 0 then), the final choice ignores never-visited root actions, and a leaf that is
terminal is worth 0 without calling the estimator.

The tree is kept in flat lists indexed by node id (no per-node objects) and the search loop is one
function with local aliases: in CPython attribute look-ups and calls are what a tree query spends its
time on, so this layout is several times faster than a node-object tree.
"""

from __future__ import annotations

import math
import time
from bisect import bisect_right
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ccsbench_core.planning import (
    AllSamplesTerminalError,
    LeafEstimator,
    best_root_action,
    max_depth_from_eps,
    root_sampler,
    root_statistics,
    search_budget,
    uniform_stream,
)
from ccsbench_core.pomdp import POMDP

__all__ = ["POMCPOW", "SEARCH_CORES", "POMCPOWConfig", "POMCPOWTree", "SearchResult"]

#: values of ``POMCPOWConfig.search_core``
SEARCH_CORES = ("auto", "generic", "compiled")


@dataclass(frozen=True)
class POMCPOWConfig:
    """Search parameters (POMCPOW.jl names; defaults are POMCPOW.jl's except where the paper's differ).

    ``tree_queries`` and ``cpu_seconds`` bound one search (stop when either is spent; ``None`` = no
    bound, but at least one must be set). ``max_depth`` of ``None`` means ceil(log ε / log γ).
    With ``enable_action_pw`` false every legal action is added when a node is first visited.
    ``search_core``: ``auto`` runs a compiled core where one applies (:mod:`ccsbench_pomcpow.ccs_core`:
    the CCS POMDP with the zero or capacity leaf value; :mod:`ccsbench_pomcpow.finite_core`: a POMDP with
    ``tables()``, such as Tiger, with the zero or random-rollout leaf value), the generic path elsewhere
    (``POMCPOW.unsupported_reason`` says why); ``generic`` always runs the generic path; ``compiled``
    requires a compiled core (ValueError where none applies).
    """

    tree_queries: int | None = 1000
    cpu_seconds: float | None = None
    c: float = 1.0
    k_action: float = 10.0
    alpha_action: float = 0.5
    k_observation: float = 10.0
    alpha_observation: float = 0.5
    enable_action_pw: bool = True
    check_repeat_obs: bool = True
    eps: float = 0.01
    max_depth: int | None = None
    search_core: str = "auto"

    def __post_init__(self) -> None:
        if self.search_core not in SEARCH_CORES:
            raise ValueError(f"search_core: expected one of {list(SEARCH_CORES)}, got {self.search_core!r}")
        if self.tree_queries is None and self.cpu_seconds is None:
            raise ValueError("tree_queries, cpu_seconds: at least one budget must be set")
        if self.tree_queries is not None and (
            not isinstance(self.tree_queries, int) or self.tree_queries < 1
        ):
            raise ValueError(f"tree_queries: expected an integer >= 1, got {self.tree_queries!r}")
        if self.cpu_seconds is not None and not self.cpu_seconds > 0:
            raise ValueError(f"cpu_seconds: expected a number > 0, got {self.cpu_seconds!r}")
        for name in ("c", "k_action", "k_observation"):
            value = getattr(self, name)
            if not (math.isfinite(value) or value == math.inf) or value < 0:
                raise ValueError(f"{name}: expected a number >= 0, got {value!r}")
        for name in ("alpha_action", "alpha_observation"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name}: expected a value in [0, 1], got {value!r}")
        if not 0.0 < self.eps < 1.0:
            raise ValueError(f"eps: expected a value in (0, 1), got {self.eps!r}")
        if self.max_depth is not None and (not isinstance(self.max_depth, int) or self.max_depth < 1):
            raise ValueError(f"max_depth: expected an integer >= 1 or None, got {self.max_depth!r}")


class POMCPOWTree:
    """The search tree as parallel lists indexed by node id.

    Belief nodes: ``total_n`` N(h), ``tried`` C(h) (action-node ids), ``untried`` (legal actions not
    yet added; ``None`` until first needed), ``o_labels``, and the weighted belief ``b_states``,
    ``b_rewards``, ``b_cumw`` (cumulative weights). Action nodes: ``n``, ``v``, ``a_labels``,
    ``generated`` (child ids, repeats included), ``lookup`` (observation -> child id), ``n_children``.
    """

    __slots__ = (
        "a_labels",
        "b_cumw",
        "b_rewards",
        "b_states",
        "generated",
        "lookup",
        "n",
        "n_children",
        "o_labels",
        "root_actions",
        "total_n",
        "tried",
        "untried",
        "v",
    )

    def __init__(self, root_actions: Sequence[Hashable]) -> None:
        self.root_actions = list(root_actions)
        self.total_n: list[int] = [0]
        self.tried: list[list[int]] = [[]]
        self.untried: list[list[Hashable] | None] = [None]
        self.o_labels: list[Hashable] = [None]
        self.b_states: list[list[Any]] = [[]]
        self.b_rewards: list[list[float]] = [[]]
        self.b_cumw: list[list[float]] = [[]]
        self.n: list[int] = []
        self.v: list[float] = []
        self.a_labels: list[Hashable] = []
        self.generated: list[list[int]] = []
        self.lookup: list[dict[Hashable, int] | None] = []
        self.n_children: list[int] = []

    @property
    def n_belief_nodes(self) -> int:
        """Number of belief (observation) nodes, the root included."""
        return len(self.total_n)

    @property
    def n_action_nodes(self) -> int:
        """Number of action nodes."""
        return len(self.n)

    def add_action(self, h: int, action: Hashable) -> int:
        """Append a new action node for ``action`` under belief node ``h``; return its id."""
        ha = len(self.n)
        self.n.append(0)
        self.v.append(0.0)
        self.a_labels.append(action)
        self.generated.append([])
        self.lookup.append(None)
        self.n_children.append(0)
        self.tried[h].append(ha)
        return ha

    def add_belief(self, observation: Hashable, state: Any, reward: float, weight: float) -> int:
        """Append a new belief node holding (state, reward) with ``weight``; return its id."""
        h = len(self.total_n)
        self.total_n.append(0)
        self.tried.append([])
        self.untried.append(None)
        self.o_labels.append(observation)
        self.b_states.append([state])
        self.b_rewards.append([reward])
        self.b_cumw.append([weight])
        return h

    def root_stats(self) -> list[dict[str, Any]]:
        """Per root action: its label (repr), visit count n and value estimate Q."""
        return root_statistics(self.tried[0], self.n, self.v, self.a_labels)

    def structure(self, lazy: bool = False) -> dict[str, list[Any]]:
        """The tree's nodes without their particles (the arguments of ``planning.bounded_tree``); its
        lists are at hand, so ``lazy`` changes nothing."""
        return {
            "total_n": self.total_n, "tried": self.tried, "n": self.n, "v": self.v,
            "a_labels": self.a_labels, "generated": self.generated,
        }  # fmt: skip

    def as_lists(self) -> dict[str, list[Any]]:
        """The tree's lists (fields ``total_n``, ``tried``, ``n``, ``v``, ``a_labels``, ``generated``,
        ``b_rewards``, ``b_cumw``), the layout the compiled trees' ``as_lists`` reproduce."""
        return {
            "total_n": self.total_n, "tried": self.tried, "n": self.n, "v": self.v,
            "a_labels": self.a_labels, "generated": self.generated, "b_rewards": self.b_rewards,
            "b_cumw": self.b_cumw,
        }  # fmt: skip

    def best_action(self) -> Hashable:
        """argmax_a v(root, a) among visited root actions (all added ones if none was visited)."""
        return best_root_action(self.tried[0], self.n, self.v, self.a_labels)


@dataclass(frozen=True)
class SearchResult:
    """The decision of one search and its statistics."""

    action: Hashable
    tree: Any  # POMCPOWTree, or ccs_core.CompiledTree from the compiled core
    stats: dict[str, Any]


class POMCPOW:
    """POMCPOW over any :class:`~ccsbench_core.pomdp.POMDP`; see the module docstring for the algorithm.

    ``estimate`` is the leaf value V̂(s) of a state at a new belief node (default: 0).
    ``unsupported_reason`` is why no compiled core runs this planner's searches (None when one does).
    """

    def __init__(self, pomdp: POMDP, config: POMCPOWConfig, estimate: LeafEstimator | None = None) -> None:
        if not isinstance(pomdp, POMDP):
            raise ValueError(f"pomdp: expected a ccsbench POMDP, got {type(pomdp).__name__}")
        self.pomdp = pomdp
        self.config = config
        self.estimate = estimate
        self.max_depth = (
            config.max_depth
            if config.max_depth is not None
            else max_depth_from_eps(pomdp.discount, config.eps)
        )
        self.unsupported_reason: str | None = "search_core is 'generic'"
        self._compiled = self._compiled_search() if config.search_core != "generic" else None

    def _compiled_search(self) -> Any:
        """The compiled search core that applies to this POMDP and leaf value (the finite core for a
        POMDP with tables, else the CCS core), or None with the reason in ``unsupported_reason``."""
        # numba compiles (or loads) the kernels on first use only
        from ccsbench_core.finite import FiniteModel
        from ccsbench_pomcpow import ccs_core, finite_core

        search: Any = None
        if isinstance(self.pomdp, FiniteModel):
            search, reason = finite_core.compiled_search(self.pomdp, self.estimate)
        else:
            reason = ccs_core.unsupported_reason(self.pomdp, self.estimate)
            if reason is None:
                factor = ccs_core.leaf_factor(self.pomdp, self.estimate)
                assert factor is not None  # unsupported_reason checked it
                search = ccs_core.CompiledSearch(self.pomdp, factor)  # type: ignore[arg-type]
        self.unsupported_reason = reason
        if search is None and self.config.search_core == "compiled":
            raise ValueError(f"search_core: 'compiled' does not apply here: {reason}")
        return search

    def search(
        self,
        particles: Sequence[Any],
        weights: Sequence[float] | np.ndarray | None,
        rng: np.random.Generator,
        tree_queries: int | None = None,
        cpu_seconds: float | None = None,
    ) -> SearchResult:
        """Plan from the weighted particle belief (``weights`` None = uniform); return the decision.

        ``tree_queries`` / ``cpu_seconds`` override the configured budget for this search.
        """
        if len(particles) == 0:
            raise ValueError("particles: the root belief needs at least one particle")
        queries, seconds = search_budget(
            tree_queries, cpu_seconds, self.config.tree_queries, self.config.cpu_seconds
        )
        start = time.process_time()
        packed = self._compiled.pack(particles, weights) if self._compiled is not None else None
        tree: Any
        if packed is not None:
            tree, done, terminal, depth = self._compiled.run(
                packed, self.config, self.max_depth, rng, queries, seconds, start
            )
            core = "compiled"
        else:
            if self.config.search_core == "compiled":
                raise ValueError("search_core: 'compiled' cannot represent these particles")
            sample_root = root_sampler(particles, weights)
            tree = POMCPOWTree(self.pomdp.belief_actions(particles))
            start = time.process_time()
            done, terminal, depth = self._grow(tree, sample_root, rng, queries, seconds, start)
            core = "generic"
        elapsed = time.process_time() - start
        if done == terminal:
            raise AllSamplesTerminalError(
                f"all {done} states sampled from the root belief were terminal: nothing to plan"
            )
        stats = {
            "tree_queries": done,
            "terminal_root_samples": terminal,
            "belief_nodes": tree.n_belief_nodes,
            "action_nodes": tree.n_action_nodes,
            "max_depth_reached": depth,
            "max_depth": self.max_depth,
            "cpu_seconds": elapsed,
            # None when too fast to time: JSON has no inf
            "queries_per_second": done / elapsed if elapsed > 0 else None,
            "root": tree.root_stats(),
            "search_core": core,
        }
        return SearchResult(tree.best_action(), tree, stats)

    def _grow(
        self,
        tree: POMCPOWTree,
        sample_root: Callable[[float], Any],
        rng: np.random.Generator,
        queries: int | None,
        seconds: float | None,
        start: float,
    ) -> tuple[int, int, int]:
        """Run tree queries until the budget is spent; return (queries, terminal roots, depth)."""
        cfg = self.config
        pomdp = self.pomdp
        gen, obs_weight, is_terminal = pomdp.gen, pomdp.obs_weight, pomdp.is_terminal
        belief_actions = pomdp.belief_actions
        estimate = self.estimate
        gamma = pomdp.discount
        c = cfg.c
        k_a, alpha_a, k_o, alpha_o = (
            cfg.k_action,
            cfg.alpha_action,
            cfg.k_observation,
            cfg.alpha_observation,
        )
        action_pw, repeat_obs = cfg.enable_action_pw, cfg.check_repeat_obs
        max_depth = self.max_depth
        uniform = uniform_stream(rng)
        log, sqrt, inf, clock = math.log, math.sqrt, math.inf, time.process_time
        total_n, tried, untried = tree.total_n, tree.tried, tree.untried
        b_states, b_rewards, b_cumw = tree.b_states, tree.b_rewards, tree.b_cumw
        n, v, a_labels = tree.n, tree.v, tree.a_labels
        generated, lookup, n_children, o_labels = (
            tree.generated,
            tree.lookup,
            tree.n_children,
            tree.o_labels,
        )
        add_action, add_belief = tree.add_action, tree.add_belief
        limit = queries if queries is not None else math.inf
        deadline = start + seconds if seconds is not None else inf
        done = terminal = deepest = 0
        path: list[tuple[int, int, float]] = []  # (belief node, action node, reward) per step
        push = path.append
        # The first query always runs, so a search with a spent clock still returns a decision.
        while done < limit and (done == 0 or clock() < deadline):
            done += 1
            s = sample_root(uniform())
            if is_terminal(s):
                terminal += 1
                continue
            h = 0
            d = max_depth
            leaf = 0.0
            while d > 0 and not is_terminal(s):
                # --- action widening / full expansion
                children = tried[h]
                if action_pw:
                    pool = untried[h]
                    # pool == [] once every legal action is in the tree: skip the widening test
                    # (an empty node always widens: k = inf would give inf · 0^α = nan)
                    if (pool is None or pool) and (
                        not children or len(children) <= k_a * total_n[h] ** alpha_a
                    ):
                        if pool is None:
                            pool = list(tree.root_actions if h == 0 else belief_actions(b_states[h]))
                            untried[h] = pool
                        if pool:
                            j = int(uniform() * len(pool))
                            pool[j], pool[-1] = pool[-1], pool[j]
                            add_action(h, pool.pop())
                elif not children:
                    for a in tree.root_actions if h == 0 else belief_actions(b_states[h]):
                        add_action(h, a)
                if not children:
                    raise ValueError(f"pomdp.belief_actions: no legal action for a non-terminal state {s!r}")
                # --- UCB selection, +inf for unvisited children, random tie-breaking
                N = total_n[h]
                ltn = log(N) if N > 0 else 0.0
                best = -inf
                ha = tied = 0
                for child in children:
                    nn = n[child]
                    score = v[child] + c * sqrt(ltn / nn) if nn else inf
                    if score > best:
                        best, ha, tied = score, child, 1
                    elif score == best:
                        # reservoir sampling: the k-th tied child replaces the pick w.p. 1/k
                        tied += 1
                        if uniform() * tied < 1.0:
                            ha = child
                a = a_labels[ha]
                # --- observation widening
                sp, o, r = gen(s, a, rng)
                if not n_children[ha] or n_children[ha] <= k_o * n[ha] ** alpha_o:
                    table = lookup[ha]
                    child = table.get(o) if table is not None and repeat_obs else None
                    if child is None:
                        child = add_belief(o, sp, r, obs_weight(s, a, sp, o))
                        if repeat_obs:
                            if table is None:
                                lookup[ha] = table = {}
                            table[o] = child
                        n_children[ha] += 1
                        generated[ha].append(child)
                        push((h, ha, r))
                        if estimate is not None and not is_terminal(sp):
                            leaf = estimate(sp)
                        break
                    generated[ha].append(child)
                # --- no new node: move to a child drawn from the list, resample its belief
                kids = generated[ha]
                child = kids[int(uniform() * len(kids))]
                states, rewards, cumw = b_states[child], b_rewards[child], b_cumw[child]
                states.append(sp)
                rewards.append(r)
                cumw.append(cumw[-1] + obs_weight(s, a, sp, o_labels[child]))
                total = cumw[-1]
                if total > 0.0:
                    k = bisect_right(cumw, uniform() * total)
                    if k == len(cumw):  # u · total rounded up to total
                        k -= 1
                else:  # every weight zero: no evidence either way, draw uniformly
                    k = int(uniform() * len(states))
                s = states[k]
                push((h, ha, rewards[k]))
                h = child
                d -= 1
            if len(path) > deepest:
                deepest = len(path)
            # --- back up running means along the path
            R = leaf
            for h, ha, r in reversed(path):
                R = r + gamma * R
                total_n[h] += 1
                nn = n[ha] + 1
                n[ha] = nn
                v[ha] += (R - v[ha]) / nn
            path.clear()
        return done, terminal, deepest
