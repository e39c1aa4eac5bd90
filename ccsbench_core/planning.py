"""Solver plumbing shared by the ccsbench planners: one owner per concept.

* :func:`leak_alarm`: the leak alarm of an observation (CCS: a sensor at either end fired; never on problems
  without leak sensors);
* :class:`BeliefTrackingAgent`: a particle belief updated lazily, so that the CPU budget of a decision covers
  the belief update it needs, and what is left of the budget goes to the search;
* budgets: :func:`search_budget` (the caller's bound, else the solver's own), :func:`search_cpu_seconds`
  (the decision's CPU budget minus its belief update), :func:`update_cpu_cap` (the CPU cap of a belief
  update under a decision budget);
* tree searches: :func:`uniform_stream` (block-drawn uniforms), :func:`root_sampler` (a root state by
  weight), :func:`max_depth_from_eps`, :class:`AllSamplesTerminalError`, :func:`best_root_action` (the
  decision) and :func:`root_statistics` (its diagnostics);
* search trees for inspection: :func:`bounded_tree` (a decision's tree as size-capped JSON, in
  ``info[TREE_INFO]``, within the bytes :func:`tree_bytes` leaves it), :data:`RECORD_TREE_PARAMETER` (the
  solvers' ``record_tree``) and
  :class:`LazySequence` (tree nodes built when read);
* leaf values V̂(s): :data:`LEAF_KINDS`, :func:`offers_capacity_bound`, :func:`capacity_estimator` (the
  paper's optimistic 0.1·λ_trapped·(capacity − trapped)) and :func:`leaf_estimator`.

Capabilities are tested with the protocols of :mod:`ccsbench_core.pomdp`
(``isinstance(pomdp, CapacityModel)``), never with a concrete problem class. Imports: numpy and core modules
only (no leaderboard, no plugin).
"""

from __future__ import annotations

import json
import math
import time
from abc import abstractmethod
from bisect import bisect_right
from collections.abc import Callable, Hashable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from itertools import accumulate
from typing import TYPE_CHECKING, Any

import numpy as np

from ccsbench_core.agent import MAX_INFO_BYTES, Agent, Budget, Parameter
from ccsbench_core.codec import to_jsonable
from ccsbench_core.pomdp import POMDP, CapacityConfig, CapacityModel

if TYPE_CHECKING:  # the filters are needed for annotations only; agents import them themselves
    from ccsbench_core.beliefs import BeliefUpdater

__all__ = [
    "LEAF_KINDS",
    "MAX_TREE_NODES",
    "MIN_SEARCH_CPU_SECONDS",
    "NODE_KINDS",
    "RECORD_TREE_PARAMETER",
    "TREE_INFO",
    "UNIFORM_BLOCK",
    "AllSamplesTerminalError",
    "BeliefTrackingAgent",
    "LazySequence",
    "LeafEstimator",
    "RootListedTree",
    "best_root_action",
    "bounded_tree",
    "capacity_estimator",
    "leaf_estimator",
    "leak_alarm",
    "max_depth_from_eps",
    "offers_capacity_bound",
    "root_sampler",
    "root_statistics",
    "search_budget",
    "search_cpu_seconds",
    "tree_bytes",
    "uniform_stream",
    "update_cpu_cap",
]

# ---------------------------------------------------------------------------------------------------------
# observations


def leak_alarm(observation: Hashable) -> bool:
    """Whether ``observation`` raises the leak alarm: its ``leak`` attribute when it has one, else False.

    On CCS, ``CCSObservation.leak`` = leak_left or leak_right (a sensor at either end of the domain fired);
    observations of problems without leak sensors (Tiger's strings, LightDark's floats) never alarm.
    """
    return bool(getattr(observation, "leak", False))


# ---------------------------------------------------------------------------------------------------------
# budgets

#: The smallest CPU budget handed to a search: the planners refuse cpu_seconds <= 0, and they always run
#: one query, so a decision whose belief update used up its budget still gets a (minimal) search.
MIN_SEARCH_CPU_SECONDS = 1e-6


def search_budget(
    queries: int | None,
    cpu_seconds: float | None,
    default_queries: int | None,
    default_cpu_seconds: float | None,
    queries_name: str = "tree_queries",
) -> tuple[int | None, float | None]:
    """The (queries, cpu_seconds) bounding one search: each bound given by the caller (a :class:`Budget`
    field; ``None`` = not given) replaces the solver's configured one, the other stays configured.

    A search stops when either bound is spent, so at least one must be set: ValueError (naming
    ``queries_name`` and ``cpu_seconds``) otherwise.
    """
    resolved_queries = queries if queries is not None else default_queries
    resolved_seconds = cpu_seconds if cpu_seconds is not None else default_cpu_seconds
    if resolved_queries is None and resolved_seconds is None:
        raise ValueError(f"{queries_name}, cpu_seconds: at least one budget must be set")
    return resolved_queries, resolved_seconds


def search_cpu_seconds(decision_cpu_seconds: float | None, spent: float) -> float | None:
    """CPU seconds left for the search of a decision: max(c − spent, 1e-6), or None without a budget c.

    ``spent`` is the CPU the decision already used (its belief update): :class:`Budget` bounds the whole
    ``act()``, so the search gets only the rest (at least :data:`MIN_SEARCH_CPU_SECONDS`).
    """
    if decision_cpu_seconds is None:
        return None
    return max(decision_cpu_seconds - spent, MIN_SEARCH_CPU_SECONDS)


def update_cpu_cap(cap: float, decision_cpu_seconds: float | None, share: float = 1.0) -> float:
    """CPU cap of one belief update: min(cap, share · c) under a decision budget of c seconds, else ``cap``.

    ``cap`` is the solver's own cap (a parameter); ``share`` the fraction of a decision's budget the
    update may use, leaving the rest to planning.
    """
    if decision_cpu_seconds is None:
        return cap
    return min(cap, share * float(decision_cpu_seconds))


# ---------------------------------------------------------------------------------------------------------
# the belief-tracking agent


class BeliefTrackingAgent(Agent):
    """An agent with a particle belief b (``self.belief``) maintained by ``updater``, updated lazily.

    Contract, for every decision:

    * ``observe(a, o)`` only records the pair (and whether ``o`` raised :func:`leak_alarm`, in
      ``self.alarm``); it computes nothing, so no CPU is spent outside ``act()``;
    * ``act()`` first absorbs the recorded pair, exactly once, with :meth:`absorb` (by default
      b ← updater.update(b, a, o, rng)), timing it in process CPU seconds (``self.update_seconds``, about 0
      when nothing was pending), then counts the decision (``self.decisions`` = 1 on the first ``act()``)
      and returns the action of :meth:`decide`, whose info dict becomes :attr:`info`;
    * the CPU budget of the decision thereby covers its belief update, as :class:`Budget` requires:
      :meth:`search_cpu_seconds` is what is left of it for the search.

    An exception in :meth:`decide` leaves :attr:`info` at the previous decision's.
    """

    def __init__(self, updater: BeliefUpdater, budget: Budget, rng: np.random.Generator) -> None:
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
        if not isinstance(budget, Budget):
            raise ValueError(f"budget: expected a ccsbench Budget, got {type(budget).__name__}")
        self.updater = updater
        self.budget = budget
        self.rng = rng
        self.belief = updater.initial_belief(rng)
        self.decisions = 0
        self.update_seconds = 0.0
        self.alarm = False
        self._pending: tuple[Hashable, Hashable] | None = None
        self._info: dict[str, Any] = {}

    def act(self) -> Hashable:
        """Absorb the pending (action, observation), timed (:meth:`update_belief`); then the action of
        :meth:`decide`."""
        self.update_belief()
        self.decisions += 1
        action, self._info = self.decide()
        return action

    def update_belief(self) -> None:
        """Absorb the pair recorded by ``observe``, if one is pending, and time it in ``update_seconds``."""
        start = time.process_time()
        if self._pending is not None:
            action, observation = self._pending
            self._pending = None  # cleared first: a failing update is not retried by the next act()
            self.absorb(action, observation)
        self.update_seconds = time.process_time() - start

    def observe(self, action: Hashable, observation: Hashable) -> None:
        """Record (action, observation) for the next ``act()``; note a leak alarm."""
        self._pending = (action, observation)
        self.alarm = self.alarm or leak_alarm(observation)

    def absorb(self, action: Hashable, observation: Hashable) -> None:
        """Take in the pair recorded by ``observe``: b ← updater.update(b, a, o, rng) (override to change)."""
        self.belief = self.updater.update(self.belief, action, observation, self.rng)

    @abstractmethod
    def decide(self) -> tuple[Hashable, dict[str, Any]]:
        """The action of the current decision and its JSON-serialisable diagnostics."""

    def search_cpu_seconds(self) -> float | None:
        """The decision's CPU budget minus its belief update (:func:`search_cpu_seconds`)."""
        return search_cpu_seconds(self.budget.cpu_seconds, self.update_seconds)

    def belief_info(self) -> dict[str, Any]:
        """The belief's health (the filter's ``info`` of the latest update) as JSON types."""
        return to_jsonable(self.belief.info)

    @property
    def info(self) -> dict[str, Any]:
        """The diagnostics :meth:`decide` returned for the last decision."""
        return self._info


# ---------------------------------------------------------------------------------------------------------
# tree search sampling

#: U(0, 1) draws per numpy call of :func:`uniform_stream`
UNIFORM_BLOCK = 4096


class AllSamplesTerminalError(RuntimeError):
    """Every state sampled from the root belief was terminal: there is nothing to plan."""


def max_depth_from_eps(discount: float, eps: float) -> int:
    """Depth after which γ^d < ε: ceil(log ε / log γ) (1000 when γ = 1, which never discounts)."""
    if not 0.0 < eps < 1.0:
        raise ValueError(f"eps: expected a value in (0, 1), got {eps!r}")
    if not 0.0 < discount <= 1.0:
        raise ValueError(f"discount: expected a value in (0, 1], got {discount!r}")
    if discount == 1.0:
        return 1000
    return max(1, math.ceil(math.log(eps) / math.log(discount)))


def uniform_stream(rng: np.random.Generator) -> Callable[[], float]:
    """A function returning U(0, 1) draws from ``rng``, drawn in blocks (one numpy call per
    :data:`UNIFORM_BLOCK`); the compiled search cores draw the same blocks in the same order."""

    def blocks() -> Iterator[float]:
        while True:
            yield from rng.random(UNIFORM_BLOCK).tolist()

    return blocks().__next__


def root_sampler(
    particles: Sequence[Any], weights: Sequence[float] | np.ndarray | None
) -> Callable[[float], Any]:
    """Map u ~ U(0, 1) to a particle drawn by weight: particle i with P(i) = w_i / Σw, by the inverse CDF
    min{i : u·Σw < W_i} on the cumulative weights W (i = floor(u·m) when the weights are absent or equal).

    ValueError unless ``weights`` is None or one finite weight >= 0 per particle with a positive sum.
    """
    items = list(particles)
    m = len(items)
    if weights is None:
        return lambda u: items[int(u * m)]
    w = np.asarray(weights, dtype=float)
    if w.shape != (m,) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
        raise ValueError("weights: expected one finite weight >= 0 per particle with a positive sum")
    if np.all(w == w[0]):
        return lambda u: items[int(u * m)]
    cumulative = list(accumulate(w.tolist()))
    total = cumulative[-1]
    return lambda u: items[min(bisect_right(cumulative, u * total), m - 1)]


# ---------------------------------------------------------------------------------------------------------
# tree search decisions


def best_root_action(
    children: Sequence[int],
    visits: Sequence[int],
    values: Sequence[float],
    labels: Sequence[Hashable],
) -> Hashable:
    """argmax_a Q(root, a) over the visited root action nodes (all of them if none was visited).

    ``children`` are the root's action-node ids, indexing ``visits`` n, ``values`` Q and ``labels`` (the
    actions). Ties go to the first child in ``children`` order (as MCTS.jl). Never-visited actions are
    skipped because their Q is only the initial 0, not an estimate.
    """
    visited = [i for i in children if visits[i] > 0] or children
    best = max(visited, key=values.__getitem__)
    return labels[best]


def root_statistics(
    children: Sequence[int],
    visits: Sequence[int],
    values: Sequence[float],
    labels: Sequence[Hashable],
) -> list[dict[str, Any]]:
    """Per root action node (arguments as :func:`best_root_action`): label (repr), visits n and value Q."""
    return [{"action": repr(labels[i]), "n": visits[i], "q": values[i]} for i in children]


class RootListedTree:
    """A tree that lists its root as (children, visits, values, labels) in ``_root_lists`` (the arguments of
    :func:`best_root_action`) gets ``root_stats`` and ``best_action`` from them: the compiled search
    trees, whose array layouts differ, share these two."""

    def _root_lists(self) -> tuple[list[int], list[int], list[float], list[Hashable]]:
        raise NotImplementedError

    def root_stats(self) -> list[dict[str, Any]]:
        """Per root action: its label (repr), visit count n and value estimate Q."""
        return root_statistics(*self._root_lists())

    def best_action(self) -> Hashable:
        """argmax_a Q(root, a) over visited root actions (all added ones if none was; first on ties)."""
        return best_root_action(*self._root_lists())


# ---------------------------------------------------------------------------------------------------------
# leaf value estimates

#: A leaf value estimate V̂(s) of tree search; only called on non-terminal states.
LeafEstimator = Callable[[Any], float]

#: Leaf estimate kinds of :func:`leaf_estimator`: ``auto`` is ``capacity`` where the POMDP offers it.
LEAF_KINDS = ("auto", "zero", "capacity")


def offers_capacity_bound(pomdp: POMDP) -> bool:
    """Whether ``pomdp`` is a :class:`~ccsbench_core.pomdp.CapacityModel` whose config prices storage
    (``config.lambda_trapped``): what :func:`capacity_estimator` needs. The CCS POMDP is one."""
    return isinstance(pomdp, CapacityModel) and isinstance(pomdp.config, CapacityConfig)


def capacity_estimator(pomdp: POMDP, scale: float = 0.1) -> LeafEstimator:
    """The paper's optimistic leaf value V̂(s) = scale · λ_trapped · remaining_capacity(s).

    remaining_capacity(s) = capacity at the injector − trapped volume (CCS; see
    :class:`~ccsbench_core.pomdp.CapacityModel`); with scale 0.1 this is the leaf estimate of Corso et al.
    (2022). ValueError when ``pomdp`` does not offer the bound.
    """
    if not offers_capacity_bound(pomdp):
        raise ValueError(
            "leaf_estimate: 'capacity' needs a POMDP with remaining_capacity(state) and "
            f"config.lambda_trapped (such as the CCS POMDP); got {type(pomdp).__name__}"
        )
    # factor first, then one product per call: the exact floating-point evaluation of the published runs
    factor = scale * pomdp.config.lambda_trapped  # type: ignore[attr-defined]
    remaining = pomdp.remaining_capacity  # type: ignore[attr-defined]

    def estimate(state: Any) -> float:
        return factor * remaining(state)

    return estimate


def leaf_estimator(kind: str, pomdp: POMDP, scale: float = 0.1) -> LeafEstimator | None:
    """The leaf estimate of ``kind`` (one of :data:`LEAF_KINDS`); ``None`` stands for V̂ = 0.

    ``capacity``: :func:`capacity_estimator` (ValueError where the POMDP does not offer it); ``zero``: None;
    ``auto``: the capacity bound where :func:`offers_capacity_bound`, else zero.
    """
    if kind not in LEAF_KINDS:
        raise ValueError(f"leaf_estimate: expected one of {list(LEAF_KINDS)}, got {kind!r}")
    if kind == "zero" or (kind == "auto" and not offers_capacity_bound(pomdp)):
        return None
    return capacity_estimator(pomdp, scale)


# ---------------------------------------------------------------------------------------------------------
# search trees for inspection

#: The key of a decision's info that holds its search tree, when the solver is asked to record it
#: (:func:`bounded_tree`; ``ccsbench inspect`` shows it). Recording is off by default.
TREE_INFO = "tree"
#: The most nodes a recorded tree may hold.
MAX_TREE_NODES = 2000
#: What the nodes between action nodes stand for: a belief (a history's particles) or a fully observed state
#: (the MDP search of ``best-guess-mdp``).
NODE_KINDS = ("belief", "state")
#: The ``record_tree`` parameter of the shipped tree-search solvers: how many nodes of each decision's tree
#: to keep in its info (0, the default, keeps none).
RECORD_TREE_PARAMETER = Parameter(
    int,
    0,
    "nodes of the search tree kept in each decision's info, for ccsbench inspect (0: none; fewer where the "
    "leaderboard's 64 KB of info per decision would not hold them)",
    low=0,
    high=MAX_TREE_NODES,
)

#: The keys :func:`bounded_tree` writes itself, which extra values may not take.
_ACTION_KEYS = frozenset({"kind", "label", "n", "q", "children"})
_ROOT_KEYS = frozenset({"kind", "n", "children", "nodes", "truncated", "size_capped"})


class LazySequence(Sequence[Any]):
    """A sequence of ``length`` items whose item i is ``item(i)``, computed when indexed: a bounded tree
    reads few of a large tree's nodes, so a tree kept in arrays builds only those."""

    def __init__(self, item: Callable[[int], Any], length: int) -> None:
        self._item, self._length = item, length

    def __len__(self) -> int:
        return self._length

    def __getitem__(self, index: Any) -> Any:
        if isinstance(index, slice):
            return [self._item(i) for i in range(*index.indices(self._length))]
        if not -self._length <= index < self._length:
            raise IndexError(index)
        return self._item(index % self._length)


def _check_extra_names(argument: str, names: Mapping[str, Any], own_keys: frozenset[str]) -> None:
    """ValueError naming ``argument`` when one of ``names`` is a key the tree's shape writes itself."""
    if clash := sorted(own_keys.intersection(names)):
        raise ValueError(f"{argument}: {clash} are keys of the tree's own shape; choose other names")


def tree_bytes(info: Mapping[str, Any], limit: int = MAX_INFO_BYTES) -> int:
    """The most bytes of JSON a tree recorded as ``info[TREE_INFO]`` may take so that the whole ``info``
    (the rest of it as it is; a tree already in it is not counted) stays within ``limit`` bytes, measured
    as the leaderboard measures an info (:data:`~ccsbench_core.agent.MAX_INFO_BYTES`): the
    ``max_bytes`` of :func:`bounded_tree` for a decision's info."""
    rest = {key: value for key, value in info.items() if key != TREE_INFO}
    key = len(json.dumps({TREE_INFO: 0})) - len("{0}")  # '"tree": '
    return limit - _json_bytes(rest) - key - (2 if rest else 0)  # ", " after the rest


def _json_bytes(value: Any) -> int:
    """Bytes of ``value``'s JSON as the leaderboard measures an info: ``json.dumps`` of its JSON types."""
    return len(json.dumps(to_jsonable(value)))


def bounded_tree(
    total_n: Sequence[int],
    tried: Sequence[Sequence[int]],
    n: Sequence[int],
    v: Sequence[float],
    a_labels: Sequence[Hashable],
    generated: Sequence[Sequence[int]],
    max_nodes: int = 200,
    max_depth: int = 3,
    *,
    kind: str = "belief",
    action_values: Mapping[str, Sequence[Any]] | None = None,
    root_values: Mapping[str, Any] | None = None,
    max_bytes: int | None = None,
) -> dict[str, Any]:
    """A tree search's tree as JSON, bounded: at most ``max_nodes`` nodes (``<= MAX_TREE_NODES``) and
    ``max_depth`` action levels, the most visited children first; action nodes never visited (n = 0,
    no estimate yet) are left out; with ``max_bytes``, also at most that many bytes of JSON (as
    ``json.dumps`` writes it; :func:`tree_bytes` gives the bytes that keep a decision's whole info within
    the leaderboard's limit). Node h (a belief or a state, ``kind``
    of :data:`NODE_KINDS`) has ``tried[h]`` (its action nodes) and ``total_n[h]`` visits; action node a
    has visits ``n[a]``, value ``v[a]``, label ``a_labels[a]`` and child nodes ``generated[a]``. The
    shape (documented in docs/solver-api.md)::

        {"kind": "belief", "n": N, "children": [
            {"kind": "action", "label": "Inject(rate=0.07)", "n": N, "q": Q, "children": [
                {"kind": "belief", "n": N, "children": [...]}, ...]}, ...],
         "nodes": kept, "truncated": left_out}

    ``action_values`` adds, per name, the value ``values[a]`` to each action node a as JSON (the
    constrained planners' cost estimates ``"qc"``, one per cost; the root policy's probabilities ``"p"``);
    a value None is left out of that node. ``root_values`` adds its items to the root (the multipliers
    ``"lambda"``). A search whose nodes are shared between paths (keyed by state) is unfolded: a node
    reached along two paths appears under both, and counts once in ``truncated``, the number of the
    search's nodes not shown.

    Both caps trim breadth first: the nodes kept are the first ones of the breadth-first order, so a tree
    cut by ``max_bytes`` is the tree of a smaller ``max_nodes``. When ``max_bytes`` cuts it, the root says
    so with ``"size_capped": {"max_bytes": B, "left_out": m}``, ``m`` the nodes ``max_nodes`` would have
    kept that the bytes left out (counted in ``truncated`` too). The root is always kept: a ``max_bytes``
    below the root's own JSON yields the root alone, over it. ValueError for a ``max_nodes`` or
    ``max_depth`` out of range, an unknown ``kind``, or an extra name that is one of the shape's own keys.
    """
    if not 1 <= max_nodes <= MAX_TREE_NODES:
        raise ValueError(f"max_nodes: expected an integer in [1, {MAX_TREE_NODES}], got {max_nodes!r}")
    if max_depth < 1:
        raise ValueError(f"max_depth: expected an integer >= 1, got {max_depth!r}")
    if kind not in NODE_KINDS:
        raise ValueError(f"kind: expected one of {list(NODE_KINDS)}, got {kind!r}")
    extras = dict(action_values or {})
    _check_extra_names("action_values", extras, _ACTION_KEYS)
    _check_extra_names("root_values", root_values or {}, _ROOT_KEYS)
    root: dict[str, Any] = {"kind": kind, "n": int(total_n[0]), "children": []}
    root |= to_jsonable(dict(root_values or {}))
    searched = len(total_n) + len(n)
    left = None if max_bytes is None else max_bytes - _root_bytes(root, searched, max_nodes, max_bytes)
    growth = _Growth(max_nodes, left)
    level = [(root, 0)]  # breadth first: every node of one depth before any node below it
    for depth in range(max_depth):
        actions: list[tuple[dict[str, Any], int]] = []
        for node, h in level:
            if not growth.room():  # full: nothing more is kept, nothing more to sort
                break
            for a in sorted((a for a in tried[h] if n[a] > 0), key=lambda a: -n[a]):
                action: dict[str, Any] = {
                    "kind": "action", "label": repr(a_labels[a]), "n": int(n[a]), "q": float(v[a]),
                }  # fmt: skip
                for name, values in extras.items():
                    if (value := values[a]) is not None:
                        action[name] = to_jsonable(value)
                action["children"] = []
                if not growth.add(node, action, a, True):
                    break
                actions.append((action, a))
        level = []
        if depth + 1 >= max_depth:
            break
        for action, a in actions:
            if not growth.room():
                break
            for b in sorted(dict.fromkeys(generated[a]), key=lambda b: -total_n[b]):  # each node once
                child: dict[str, Any] = {"kind": kind, "n": int(total_n[b]), "children": []}
                if not growth.add(action, child, b, False):
                    break
                level.append((child, b))
    if not growth.cut:
        return _counted(root, growth.order, searched)
    wanted = _reachable(tried, n, generated, max_depth, max_nodes)
    return _capped(root, growth.order, searched, wanted, int(max_bytes or 0))


@dataclass(frozen=True)
class _Kept:
    """A node of a bounded tree other than its root: its parent's JSON, its own, its index in the search
    (a belief or state node's, or an action node's) and which of the two it is."""

    parent: dict[str, Any]
    node: dict[str, Any]
    index: int
    is_action: bool


class _Growth:
    """The nodes of a bounded tree as it grows breadth first, below its root: at most ``max_nodes`` with
    the root, and, with a byte budget ``left``, at most ``left`` bytes of JSON for them. The first node
    that does not fit the bytes ends the growth (``cut``), so the nodes kept are a breadth-first prefix."""

    def __init__(self, max_nodes: int, left: int | None) -> None:
        self.order: list[_Kept] = []
        self.max_nodes, self.left, self.cut = max_nodes, left, False

    def room(self) -> bool:
        """Whether another node may still be kept."""
        return not self.cut and len(self.order) + 1 < self.max_nodes

    def add(self, parent: dict[str, Any], node: dict[str, Any], index: int, is_action: bool) -> bool:
        """Append ``node`` (its children still empty) to ``parent``'s children if it fits; False if not."""
        if not self.room():
            return False
        if self.left is not None:
            cost = len(json.dumps(node)) + (2 if parent["children"] else 0)  # ", " after a sibling
            if cost > self.left:
                self.cut = True
                return False
            self.left -= cost
        parent["children"].append(node)
        self.order.append(_Kept(parent, node, index, is_action))
        return True


def _root_bytes(root: dict[str, Any], searched: int, max_nodes: int, max_bytes: int) -> int:
    """The most bytes of JSON the root takes without its children: with the widest counts it can carry
    (every node is JSON already, so its bytes are ``json.dumps``'s)."""
    marker = {"max_bytes": int(max_bytes), "left_out": max_nodes}
    return len(json.dumps(root | {"nodes": max_nodes, "truncated": searched, "size_capped": marker}))


def _reachable(
    tried: Sequence[Sequence[int]], n: Sequence[int], generated: Sequence[Sequence[int]], max_depth: int,
    max_nodes: int,
) -> int:  # fmt: skip
    """The nodes a tree bounded by ``max_nodes`` and ``max_depth`` alone keeps: every node it reaches
    breadth first (visited actions, each action's distinct children), at most ``max_nodes``."""
    count, level = 1, [0]
    for depth in range(max_depth):
        actions = [a for h in level for a in tried[h] if n[a] > 0]
        count += len(actions)
        if count >= max_nodes or depth + 1 >= max_depth:
            break
        level = [b for a in actions for b in dict.fromkeys(generated[a])]
        count += len(level)
        if count >= max_nodes:
            break
    return min(count, max_nodes)


def _counted(root: dict[str, Any], order: Sequence[_Kept], searched: int) -> dict[str, Any]:
    """``root`` with ``nodes``, the nodes kept, and ``truncated``, the search's ``searched`` nodes not shown
    (a node shown twice counts once)."""
    shown = {(kept.is_action, kept.index) for kept in order} | {(False, 0)}
    return root | {"nodes": len(order) + 1, "truncated": searched - len(shown)}


def _capped(
    root: dict[str, Any], order: list[_Kept], searched: int, wanted: int, max_bytes: int
) -> dict[str, Any]:
    """The tree of ``root`` and ``order``, cut by ``max_bytes``, marked ``size_capped`` with the nodes of
    the ``wanted`` it left out."""
    while True:
        tree = _counted(root, order, searched)
        tree["size_capped"] = {"max_bytes": max_bytes, "left_out": wanted - len(order) - 1}
        if not order or len(json.dumps(tree)) <= max_bytes:  # the widest root bytes were planned for
            return tree
        order.pop().parent["children"].pop()
