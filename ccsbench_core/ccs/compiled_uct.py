"""UCT on the MDP of one known CCS state, compiled (numba): the search core of ``best-guess-mdp``.

The planner of ``ccsbench-mcts`` (``ccsbench_mcts.uct.UCT``, whose generic pure-Python path stays the
oracle of this one) searches the MDP of a state taken as the truth: θ is fixed, so a state is packed as
(drill-location index j or -1, injected, trapped, exited, stopped) and the model is that of
:mod:`ccsbench_core.ccs.compiled` for a belief of one particle (:class:`~ccsbench_core.ccs.compiled.
PackedBelief`: the state's own fill curve after drilling, one curve per drill location before):

* a step is :func:`ccsbench_core.ccs.compiled._gen` (the same draws and floating-point expressions as
  ``SpillpointPOMDP.gen`` and ``reward``), except Observe: UCT ignores observations and Observe leaves the
  state unchanged, so :func:`_mdp_step` only draws the sensor noise (2 standard normals per sensor, the
  generic ``gen``'s draws) and evaluates the reward's expression, without the sensor predictions;
* the leaf value factor · remaining_capacity(s) is :func:`ccsbench_core.ccs.compiled._leaf_value`;
* the tree is in preallocated arrays: state nodes (key columns, visit count N(s), the range of their action
  nodes), action nodes (n, Q, action), and an open-addressing hash table from a state node's key to its id.
  The key is the state's value, (j, injected, trapped, exited, stopped), plus the steps to go when nodes are
  not shared across depths: equal keys by float ``==``, as ``CCSState`` compares (θ is the same for all).

Random stream: the generic UCT draws only inside ``gen`` (drill noise, sensor noise), and the kernel draws
the same standard normals in the same order from the caller's ``numpy.random.Generator`` (numba's Generator
support advances the same bit generator with NumPy's algorithms). The tree (every node, visit count and Q
value, in creation order), the decision and the generator's state after a search are therefore identical
to the generic path's (tested in ``plugins/ccsbench-mcts/tests/test_ccs_core.py``). With a CPU-seconds
budget the clock is read every :data:`~ccsbench_core.ccs.compiled.CLOCK_CHECK_QUERIES` simulations instead
of before each one, so the number of simulations may differ.

Why in the core and not in the plugin: see :mod:`ccsbench_core.ccs.compiled` (the leaderboard's agent
server compiles the core's kernels once before it forks sandboxed agents; ``leaderboard.warm`` calls
:func:`warm_up`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Hashable, Sequence
from types import CodeType
from typing import Any

import numpy as np
from numba import njit

from ccsbench_core.ccs import compiled
from ccsbench_core.ccs.compiled import M_EXITED, M_GAMMA, M_LEAK, M_OBS, M_THRESHOLD, M_TRAPPED, OBSERVE
from ccsbench_core.ccs.config import Drill
from ccsbench_core.ccs.model import SpillpointPOMDP
from ccsbench_core.planning import best_root_action, capacity_estimator, root_statistics

# state-node int columns: key (j, stopped, steps to go or -1), N(s), first action node, number of actions
SN_J, SN_STOP, SN_DKEY, SN_TOTAL, SN_FIRST, SN_COUNT = range(6)
# state-node float columns (the rest of the key)
SF_INJ, SF_TRAP, SF_EXIT = range(3)
# action-node int columns
AN_N, AN_ACT = range(2)
# counters
C_STATES, C_ACTIONS, C_DONE, C_DEEPEST = range(4)
# search scalars
U_C, U_LEAF, U_HAS_LEAF, U_DEPTH, U_BY_STATE = range(5)

#: an empty slot of the hash table
EMPTY = -1
#: kernel status
DONE_OK, NEED_ROOM = 0, 1


# ---------------------------------------------------------------------------------------------------------
# the MDP step and the state table


@njit(cache=True)
def _mdp_step(model, curves, rng, j, injected, trapped, exited, a, obs, top, thickness):
    """(j', injected', trapped', exited', stopped', reward) of action a from the state of particle 0.

    ``compiled._gen`` for Drill, Inject and Stop; for Observe (state unchanged, observation unused) only
    its draws and its reward expression.
    """
    if model[4][a] != OBSERVE:
        return compiled._gen(model, curves, rng, 0, j, injected, trapped, exited, a, obs, top, thickness)
    m = model[9][model[7][a]]
    for _ in range(2 * m):
        rng.standard_normal()
    mp = model[11]
    d_exited = exited - exited
    r = mp[M_EXITED] * d_exited + mp[M_TRAPPED] * (trapped - trapped)
    if d_exited > mp[M_THRESHOLD]:
        r += mp[M_LEAK]
    r += mp[M_OBS] * m
    return j, injected, trapped, exited, 0, r


@njit(cache=True, inline="always")
def _slot_of(table, j, stop, dkey, injected, trapped, exited):
    """The first slot of the key's probe sequence (the hash of equal floats is equal, -0.0 and 0.0 too)."""
    return hash((j, stop, dkey, injected, trapped, exited)) & (table.shape[0] - 1)


@njit(cache=True)
def _find(table, s_int, s_float, j, stop, dkey, injected, trapped, exited):
    """The node id of the key, or -1 - slot with the empty slot where it would be inserted."""
    mask = table.shape[0] - 1
    slot = _slot_of(table, j, stop, dkey, injected, trapped, exited)
    while True:
        node = table[slot]
        if node == EMPTY:
            return -1 - slot
        if (
            s_int[node, SN_J] == j
            and s_int[node, SN_STOP] == stop
            and s_int[node, SN_DKEY] == dkey
            and s_float[node, SF_INJ] == injected
            and s_float[node, SF_TRAP] == trapped
            and s_float[node, SF_EXIT] == exited
        ):
            return node
        slot = (slot + 1) & mask


@njit(cache=True)
def _add_state(tree, counters, slot, j, stop, dkey, injected, trapped, exited, pre, post):
    """A new state node at the table's ``slot`` with one action node per legal action (none once stopped)."""
    s_int, s_float, a_int, a_q, table = tree
    sid = counters[C_STATES]
    counters[C_STATES] = sid + 1
    table[slot] = sid
    s_int[sid, SN_J], s_int[sid, SN_STOP], s_int[sid, SN_DKEY] = j, stop, dkey
    s_float[sid, SF_INJ], s_float[sid, SF_TRAP], s_float[sid, SF_EXIT] = injected, trapped, exited
    legal = pre[:0] if stop != 0 else (post if j >= 0 else pre)
    first = counters[C_ACTIONS]
    for i in range(legal.shape[0]):
        a_int[first + i, AN_N] = 0
        a_int[first + i, AN_ACT] = legal[i]
        a_q[first + i] = 0.0
    counters[C_ACTIONS] = first + legal.shape[0]
    s_int[sid, SN_TOTAL], s_int[sid, SN_FIRST], s_int[sid, SN_COUNT] = 0, first, legal.shape[0]
    return sid


@njit(cache=True)
def _rehash(table, s_int, s_float, n_states):
    """Insert state nodes 0..n_states-1 into the empty ``table``."""
    for sid in range(n_states):
        found = _find(
            table, s_int, s_float, s_int[sid, SN_J], s_int[sid, SN_STOP], s_int[sid, SN_DKEY],
            s_float[sid, SF_INJ], s_float[sid, SF_TRAP], s_float[sid, SF_EXIT],
        )  # fmt: skip
        table[-1 - found] = sid


# ---------------------------------------------------------------------------------------------------------
# the search


@njit(cache=True)
def grow_uct(model, curves, pre, post, scalars, tree, counters, path_s, path_a, path_r, rng, limit):
    """Run UCT simulations from state node 0 until ``counters[C_DONE] == limit``.

    The algorithm of ``ccsbench_mcts.uct.UCT._grow``: per level, return 0 at a stopped state and V̂(s)
    with no step left; else a = argmax Q + c·sqrt(log N / n) (+inf unvisited, Q while N ≤ 1 or c = 0,
    first on ties), one step, and stop at a new node with q = r + γ·V̂(s'); then running-mean backups.
    Returns DONE_OK, or NEED_ROOM (the driver grows the arrays and calls again; no simulation started).
    """
    s_int, s_float, a_int, a_q, table = tree
    c, factor = scalars[U_C], scalars[U_LEAF]
    has_leaf, by_state = scalars[U_HAS_LEAF] != 0.0, scalars[U_BY_STATE] != 0.0
    depth = int(scalars[U_DEPTH])
    gamma = model[11][M_GAMMA]
    n_drill = model[3].shape[1]
    max_actions = max(pre.shape[0], post.shape[0])
    width = model[8].shape[1]
    obs, top, thickness = np.zeros(2 + 2 * width), np.empty(width), np.empty(width)
    inf = math.inf
    while counters[C_DONE] < limit:
        if (
            counters[C_STATES] + 1 > s_int.shape[0]
            or counters[C_ACTIONS] + max_actions > a_int.shape[0]
            or 2 * (counters[C_STATES] + 1) > table.shape[0]
        ):
            return NEED_ROOM
        counters[C_DONE] += 1
        sid, d, leaf, length = 0, depth, 0.0, 0
        while s_int[sid, SN_STOP] == 0:
            j, trap = s_int[sid, SN_J], s_float[sid, SF_TRAP]
            if d == 0:
                if has_leaf:
                    leaf = compiled._leaf_value(model, curves, factor, 0, j, trap, n_drill)
                break
            sn = s_int[sid, SN_TOTAL]
            ltn = math.log(sn) if sn > 1 else 0.0
            best, ai = -inf, -1
            first = s_int[sid, SN_FIRST]
            for child in range(first, first + s_int[sid, SN_COUNT]):
                nn = a_int[child, AN_N]
                if nn:
                    score = a_q[child] + c * math.sqrt(ltn / nn)
                elif sn <= 1 or c == 0:  # MCTS.jl: an unvisited action scores Q here
                    score = a_q[child]
                else:
                    score = inf
                if score > best:
                    best, ai = score, child
            j2, inj2, trap2, ex2, stop2, r = _mdp_step(
                model, curves, rng, j, s_float[sid, SF_INJ], trap, s_float[sid, SF_EXIT], a_int[ai, AN_ACT],
                obs, top, thickness,
            )  # fmt: skip
            path_s[length], path_a[length], path_r[length] = sid, ai, r
            length += 1
            dkey = -1 if by_state else d - 1
            found = _find(table, s_int, s_float, j2, stop2, dkey, inj2, trap2, ex2)
            if found < 0:
                _add_state(tree, counters, -1 - found, j2, stop2, dkey, inj2, trap2, ex2, pre, post)
                if has_leaf and stop2 == 0:
                    leaf = compiled._leaf_value(model, curves, factor, 0, j2, trap2, n_drill)
                break
            sid, d = found, d - 1
        if length > counters[C_DEEPEST]:
            counters[C_DEEPEST] = length
        R = leaf
        for i in range(length - 1, -1, -1):
            R = path_r[i] + gamma * R
            s_int[path_s[i], SN_TOTAL] += 1
            ai = path_a[i]
            nn = a_int[ai, AN_N] + 1
            a_int[ai, AN_N] = nn
            a_q[ai] += (R - a_q[ai]) / nn
    return DONE_OK


# ---------------------------------------------------------------------------------------------------------
# the Python side: when it applies, packing a state, driving the kernel


def leaf_factor(pomdp: Any, estimate: Any) -> float | None:
    """The factor of ``estimate`` when it is ``capacity_estimator(pomdp, scale)`` of this very POMDP
    (V̂ = factor · remaining_capacity), 0.0 for the zero estimate (None), else None (not compiled)."""
    if estimate is None:
        return 0.0
    code = getattr(estimate, "__code__", None)
    if code is not _CAPACITY_CODE or estimate.__closure__ is None:
        return None
    cells = dict(zip(code.co_freevars, (cell.cell_contents for cell in estimate.__closure__), strict=True))
    remaining = cells.get("remaining")
    if getattr(remaining, "__self__", None) is not pomdp or getattr(remaining, "__func__", None) is not (
        SpillpointPOMDP.remaining_capacity
    ):
        return None
    return float(cells["factor"])


def unsupported_reason(pomdp: Any, estimate: Any) -> str | None:
    """Why the compiled UCT cannot search this POMDP with this leaf estimate (None: it can)."""
    reason = compiled.unsupported_config_reason(pomdp)
    if reason is None and leaf_factor(pomdp, estimate) is None:
        return "leaf estimate other than zero or the capacity bound"
    return reason


def uct_scalars(c: float, factor: float | None, depth: int, share_across_depths: bool) -> np.ndarray:
    """UCT's parameters as the kernel reads them; ``factor`` None is the zero leaf value."""
    has_leaf = factor is not None
    return np.array([c, factor or 0.0, float(has_leaf), float(depth), float(share_across_depths)])


class CompiledUCTTree:
    """The tree of a compiled UCT search: its arrays, counters and the action labels."""

    def __init__(
        self, arrays: Sequence[np.ndarray], counters: np.ndarray, labels: Sequence[Hashable]
    ) -> None:
        self.s_int, self.s_float, self.a_int, self.a_q, self.table = arrays
        self.counters = counters
        self.labels = labels

    @property
    def n_state_nodes(self) -> int:
        return int(self.counters[C_STATES])

    @property
    def n_action_nodes(self) -> int:
        return int(self.counters[C_ACTIONS])

    def _root_lists(self) -> tuple[list[int], list[int], list[float], list[Hashable]]:
        n = self.n_action_nodes
        first, count = int(self.s_int[0, SN_FIRST]), int(self.s_int[0, SN_COUNT])
        labels = [self.labels[a] for a in self.a_int[:n, AN_ACT].tolist()]
        return list(range(first, first + count)), self.a_int[:n, AN_N].tolist(), self.a_q[:n].tolist(), labels

    def root_stats(self) -> list[dict[str, Any]]:
        """Per root action: its label (repr), visit count n and value estimate Q."""
        return root_statistics(*self._root_lists())

    def best_action(self) -> Hashable:
        """argmax_a Q(root, a) among visited root actions (first on ties)."""
        return best_root_action(*self._root_lists())

    def as_lists(self) -> dict[str, list[Any]]:
        """The tree in the generic ``UCTTree``'s layout: ``total_n``, ``children``, ``n``, ``q``,
        ``a_labels``, and per state node its key ``(j, injected, trapped, exited, stopped, steps or -1)``."""
        ns, na = self.n_state_nodes, self.n_action_nodes
        s_int = self.s_int[:ns].tolist()
        s_float = self.s_float[:ns].tolist()
        return {
            "total_n": [row[SN_TOTAL] for row in s_int],
            "children": [list(range(row[SN_FIRST], row[SN_FIRST] + row[SN_COUNT])) for row in s_int],
            "n": self.a_int[:na, AN_N].tolist(),
            "q": self.a_q[:na].tolist(),
            "a_labels": [self.labels[a] for a in self.a_int[:na, AN_ACT].tolist()],
            "states": [
                (i[SN_J], f[SF_INJ], f[SF_TRAP], f[SF_EXIT], bool(i[SN_STOP]), i[SN_DKEY])
                for i, f in zip(s_int, s_float, strict=True)
            ],
        }


def _empty_tree(n_states: int, max_actions: int) -> list[np.ndarray]:
    table_size = 1 << max(4, (2 * n_states - 1).bit_length())
    return [
        np.empty((n_states, 6), np.int64),
        np.empty((n_states, 3)),
        np.empty((n_states * max_actions, 2), np.int64),
        np.empty(n_states * max_actions),
        np.full(table_size, EMPTY, np.int64),
    ]


def _grown(arrays: list[np.ndarray], n_states: int) -> list[np.ndarray]:
    """The arrays with twice the room, the hash table rebuilt for its new size."""
    bigger = []
    for array in arrays[:4]:
        copy = np.empty((2 * array.shape[0], *array.shape[1:]), array.dtype)
        copy[: array.shape[0]] = array
        bigger.append(copy)
    table = np.full(2 * arrays[4].shape[0], EMPTY, np.int64)
    _rehash(table, bigger[0], bigger[1], n_states)
    return [*bigger, table]


def pack_state(model: compiled.CCSModel, state: Any) -> compiled.PackedBelief:
    """The model of ``state``'s θ (a one-particle :class:`~ccsbench_core.ccs.compiled.PackedBelief`);
    UnpackableBeliefError when the state is not one the compiled model represents."""
    return compiled.PackedBelief(model, [state], None)


def grow_tree(
    model: compiled.CCSModel,
    packed: compiled.PackedBelief,
    scalars: np.ndarray,
    rng: np.random.Generator,
    iterations: int | None,
    seconds: float | None,
    start: float,
    initial_nodes: int | None = None,
) -> tuple[CompiledUCTTree, int, int]:
    """Grow a UCT tree from the packed state until ``iterations`` are done or the process CPU clock
    passes ``start + seconds`` (at least one simulation); returns (tree, simulations, deepest path).

    The arrays start with room for ``initial_nodes`` state nodes (default: one per simulation plus the
    root, 4096 under a CPU budget alone) and double whenever a simulation could run out of room.
    """
    pre, post = model.pre, model.post
    max_actions = max(pre.shape[0], post.shape[0])
    expected = initial_nodes or ((iterations + 1) if iterations is not None else 4096)
    arrays = _empty_tree(expected, max_actions)
    counters = np.zeros(4, np.int64)
    depth = int(scalars[U_DEPTH])
    root_dkey = -1 if scalars[U_BY_STATE] != 0.0 else depth
    root_slot = -1 - _find(
        arrays[4], arrays[0], arrays[1], int(packed.j[0]), int(packed.stopped[0]), root_dkey,
        float(packed.injected[0]), float(packed.trapped[0]), float(packed.exited[0]),
    )  # fmt: skip
    _add_state(
        tuple(arrays), counters, root_slot, int(packed.j[0]), int(packed.stopped[0]), root_dkey,
        float(packed.injected[0]), float(packed.trapped[0]), float(packed.exited[0]), pre, post,
    )  # fmt: skip
    path = (np.empty(depth, np.int64), np.empty(depth, np.int64), np.empty(depth))
    curves = packed.curves.as_tuple()
    limit = iterations if iterations is not None else int(np.iinfo(np.int64).max)
    deadline = start + seconds if seconds is not None else math.inf
    while True:
        target = (
            limit if seconds is None else min(limit, int(counters[C_DONE]) + compiled.CLOCK_CHECK_QUERIES)
        )
        status = grow_uct(
            packed.model_arrays, curves, pre, post, scalars, tuple(arrays), counters, *path, rng, target
        )
        if status == NEED_ROOM:
            arrays = _grown(arrays, int(counters[C_STATES]))
            continue
        if counters[C_DONE] >= limit or time.process_time() >= deadline:
            break
    return CompiledUCTTree(arrays, counters, model.labels), int(counters[C_DONE]), int(counters[C_DEEPEST])


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel of this module: tiny searches before and after
    drilling, with the capacity leaf value and without, nodes shared across depths and not, with a
    growing table."""
    pomdp = SpillpointPOMDP()
    model = compiled.CCSModel(pomdp)
    rng = np.random.default_rng(0)
    undrilled = pomdp.state_from_realization(0.1, 0.2, 0.2, 1.0)
    drilled = pomdp.gen(undrilled, Drill(0.5), rng)[0]
    for state, factor, share in ((undrilled, 10.0, True), (drilled, None, False)):
        scalars = uct_scalars(20.0, factor, 5, share)
        grow_tree(model, pack_state(model, state), scalars, rng, 40, None, 0.0, initial_nodes=4)


#: the code of the estimator closure that ``capacity_estimator`` returns
_CAPACITY_CODE: CodeType = next(
    c for c in capacity_estimator.__code__.co_consts if isinstance(c, CodeType) and c.co_name == "estimate"
)
