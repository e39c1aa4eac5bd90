"""UCT on the MDP of one known CCS state, compiled (numba): the search core of ``best-guess-mdp``.

The planner of ``ccsbench-mcts`` (``ccsbench_mcts.uct.UCT``, whose generic pure-Python path stays the
oracle of this one) searches the MDP of a state taken as the truth: θ is fixed, so a state is packed as
(drill-location index j or -1, injected, trapped, exited, stopped), and all the MDP needs of θ is the
capacity ρ · pore capacity at each drill location (:class:`PackedState`; the pore capacities come from the
one-particle :class:`~ccsbench_core._compiled.ccs.PackedBelief` of the state: its own fill curve after
drilling, the kernels' fill curves at every drill location before; the action tables and model scalars
are :class:`~ccsbench_core._compiled.ccs.CCSModel`'s):

* a step (:func:`_mdp_step`) is ``compiled._gen`` without the observation: the same draws and the same
  floating-point expressions as ``SpillpointPOMDP.gen`` and ``reward`` for the next state and the reward,
  but no sensor predictions, as UCT ignores observations (Observe leaves the state unchanged and only
  draws its sensor noise, 2 standard normals per sensor; Drill draws its reading's noise);
* the leaf value factor · remaining_capacity(s) is ``compiled._leaf_value`` on the capacities;
* the tree is in preallocated arrays: state nodes (key columns, visit count N(s), the range of their action
  nodes), action nodes (n, Q, action), and an open-addressing hash table from a state node's key to its id.
  The key is the state's value, (j, injected, trapped, exited, stopped), plus the steps to go when nodes are
  not shared across depths: equal keys by float ``==``, as ``CCSState`` compares (θ is the same for all).

Why not call ``compiled._gen`` and ``compiled._leaf_value`` themselves: each call passes the packed model
and curves (25 arrays, reference-counted per call), about 1 µs, while a whole UCT step here takes about
0.15 µs (measured, 5000 simulations at the paper's settings after drilling: 22.8 ms through those calls,
10.3 ms with them inlined, 4.2 ms with the capacities unpacked once per search).

Random stream: the generic UCT draws only inside ``gen`` (drill noise, sensor noise), and the kernel draws
the same standard normals in the same order from the caller's ``numpy.random.Generator`` (numba's Generator
support advances the same bit generator with NumPy's algorithms). The tree (every node, visit count and Q
value, in creation order), the decision and the generator's state after a search are therefore identical
to the generic path's (tested in ``plugins/ccsbench-mcts/tests/test_ccs_core.py``). With a CPU-seconds
budget the clock is read every :data:`~ccsbench_core._compiled.ccs.CLOCK_CHECK_QUERIES` simulations instead
of before each one, so the number of simulations may differ.

Why in the core and not in the plugin: see :mod:`ccsbench_core._compiled.ccs` (the leaderboard's agent
server compiles the core's kernels once before it forks sandboxed agents; ``leaderboard.warm`` calls
:func:`warm_up`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Hashable, Sequence
from typing import Any

import numpy as np
from numba import njit

from ccsbench_core import kernels
from ccsbench_core._compiled import ccs as compiled
from ccsbench_core._compiled.ccs import (
    DRILL,
    INJECT,
    M_DT,
    M_EXITED,
    M_GAMMA,
    M_LEAK,
    M_OBS,
    M_THRESHOLD,
    M_TRAPPED,
    OBSERVE,
)
from ccsbench_core.ccs.config import Drill
from ccsbench_core.ccs.model import SpillpointPOMDP
from ccsbench_core.planning import LazySequence, RootListedTree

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


@njit(cache=True, inline="always")
def _mdp_step(act_kind, act_drill, act_rate, act_sensors, capacity, mp, rng, j, injected, trapped, exited, a):
    """(j', injected', trapped', exited', stopped', reward) of action a: ``compiled._gen`` without the
    observation (the same draws, and the same floating-point expressions as ``SpillpointPOMDP.gen`` and
    ``reward``; ``capacity[j]`` = ρ · pore capacity of the curve at drill location j)."""
    kind = act_kind[a]
    j2, inj2, trap2, ex2, stop2 = j, injected, trapped, exited, 0
    if kind == INJECT:
        inj2 = injected + act_rate[a] * mp[M_DT]
        trap2 = capacity[j] if capacity[j] < inj2 else inj2  # FillCurve.split: min(volume, capacity)
        ex2 = inj2 - trap2
    elif kind == OBSERVE:
        for _ in range(2 * act_sensors[a]):  # the sensor noise (height, thickness) of each sensor
            rng.standard_normal()
    elif kind == DRILL:
        j2 = act_drill[a]
        rng.standard_normal()  # the drill reading's noise
    else:  # Stop
        stop2 = 1
    d_exited = ex2 - exited
    r = mp[M_EXITED] * d_exited + mp[M_TRAPPED] * (trap2 - trapped)
    if d_exited > mp[M_THRESHOLD]:
        r += mp[M_LEAK]
    if kind == OBSERVE:
        r += mp[M_OBS] * act_sensors[a]
    return j2, inj2, trap2, ex2, stop2, r


@njit(cache=True, inline="always")
def _leaf_value(capacity, factor, j, trapped):
    """factor · remaining_capacity(s), as ``compiled._leaf_value``: ``capacity[j] − trapped`` (at least 0)
    after drilling, the largest capacity over the drill locations before (the first of equal values)."""
    if j < 0:
        best = capacity[0]
        for jj in range(1, capacity.shape[0]):
            if capacity[jj] > best:
                best = capacity[jj]
        return factor * best
    remaining = capacity[j] - trapped
    return factor * (0.0 if remaining < 0.0 else remaining)


@njit(cache=True)
def _scratch():
    """A float64[3] scratch array and its int64 view (the bits of the floats of a key)."""
    floats = np.empty(3)
    return floats, floats.view(np.int64)


#: odd 64-bit multipliers of the key hash
_MIX_1, _MIX_2 = -7046029254386353131, -4658895280553007687


@njit(cache=True, inline="always")
def _slot_of(table, bits, j, stop, dkey, injected, trapped, exited):
    """The first slot of the key's probe sequence: the float bits mixed by multiply-xor (``bits`` is the
    pair of :func:`_scratch`)."""
    floats, ints = bits
    # + 0.0 maps -0.0 to 0.0: keys equal by float == hash equally
    floats[0], floats[1], floats[2] = injected + 0.0, trapped + 0.0, exited + 0.0
    h = ((j + 2) * 64 + (dkey + 2) * 2 + stop) * _MIX_1
    for i in range(3):
        h = (h ^ ints[i]) * _MIX_2
        h ^= h >> 31
    return h & (table.shape[0] - 1)


@njit(cache=True, inline="always")
def _find(table, s_int, s_float, bits, j, stop, dkey, injected, trapped, exited):
    """The node id of the key, or -1 - slot with the empty slot where it would be inserted."""
    mask = table.shape[0] - 1
    slot = _slot_of(table, bits, j, stop, dkey, injected, trapped, exited)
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


@njit(cache=True, inline="always")
def _add_state(s_int, s_float, a_int, a_q, table, counters, slot, j, stop, dkey, inj, trap, ex, pre, post):
    """A new state node at the table's ``slot`` with one action node per legal action (none once stopped)."""
    sid = counters[C_STATES]
    counters[C_STATES] = sid + 1
    table[slot] = sid
    s_int[sid, SN_J], s_int[sid, SN_STOP], s_int[sid, SN_DKEY] = j, stop, dkey
    s_float[sid, SF_INJ], s_float[sid, SF_TRAP], s_float[sid, SF_EXIT] = inj, trap, ex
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
def _add_root(tree, counters, root, pre, post):
    """State node 0 for the key ``root`` = (j, stopped, steps or -1, injected, trapped, exited)."""
    s_int, s_float, a_int, a_q, table = tree
    j, stop, dkey, inj, trap, ex = root
    found = _find(table, s_int, s_float, _scratch(), j, stop, dkey, inj, trap, ex)
    _add_state(
        s_int, s_float, a_int, a_q, table, counters, -1 - found, j, stop, dkey, inj, trap, ex, pre, post
    )


@njit(cache=True)
def _rehash(table, s_int, s_float, n_states):
    """Insert state nodes 0..n_states-1 into the empty ``table``."""
    bits = _scratch()
    for sid in range(n_states):
        found = _find(
            table, s_int, s_float, bits, s_int[sid, SN_J], s_int[sid, SN_STOP], s_int[sid, SN_DKEY],
            s_float[sid, SF_INJ], s_float[sid, SF_TRAP], s_float[sid, SF_EXIT],
        )  # fmt: skip
        table[-1 - found] = sid


# ---------------------------------------------------------------------------------------------------------
# the search


@njit(cache=True)
def grow_uct(mdp, pre, post, scalars, tree, counters, path_s, path_a, path_r, rng, limit):
    """Run UCT simulations from state node 0 until ``counters[C_DONE] == limit``.

    The algorithm of ``ccsbench_mcts.uct.UCT._grow``: per level, return 0 at a stopped state and V̂(s)
    with no step left; else a = argmax Q + c·sqrt(log N / n) (+inf unvisited, Q while N ≤ 1 or c = 0,
    first on ties), one step, and stop at a new node with q = r + γ·V̂(s'); then running-mean backups.
    ``mdp`` = (act_kind, act_drill, act_rate, act_sensors, capacity, model scalars) of :class:`PackedState`.
    Returns DONE_OK, or NEED_ROOM (the driver grows the arrays and calls again; no simulation started).
    """
    # arrays and scalars unpacked once: reading them from the tuples in the loop costs more than the step
    act_kind, act_drill, act_rate, act_sensors, capacity, mp = mdp
    s_int, s_float, a_int, a_q, table = tree
    c, factor = scalars[U_C], scalars[U_LEAF]
    has_leaf, by_state = scalars[U_HAS_LEAF] != 0.0, scalars[U_BY_STATE] != 0.0
    depth = int(scalars[U_DEPTH])
    gamma = mp[M_GAMMA]
    max_actions = max(pre.shape[0], post.shape[0])
    bits = _scratch()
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
                    leaf = _leaf_value(capacity, factor, j, trap)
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
                act_kind, act_drill, act_rate, act_sensors, capacity, mp, rng, j, s_float[sid, SF_INJ], trap,
                s_float[sid, SF_EXIT], a_int[ai, AN_ACT],
            )  # fmt: skip
            path_s[length], path_a[length], path_r[length] = sid, ai, r
            length += 1
            dkey = -1 if by_state else d - 1
            found = _find(table, s_int, s_float, bits, j2, stop2, dkey, inj2, trap2, ex2)
            if found < 0:
                _add_state(
                    s_int, s_float, a_int, a_q, table, counters, -1 - found, j2, stop2, dkey, inj2, trap2,
                    ex2, pre, post,
                )  # fmt: skip
                if has_leaf and stop2 == 0:
                    leaf = _leaf_value(capacity, factor, j2, trap2)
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


@njit(cache=True)
def action_successors(mdp, tree, n_states, by_state, rng):
    """The state node each visited action node of a grown tree leads to (-1 for an unvisited one).

    A step's next state is deterministic given θ (only Observe's and Drill's noise is drawn, from
    ``rng``, and the next state ignores it), so the step of an action node from its state node's key
    gives the key of the node its first visit created or found: the tree needs no edge arrays during the
    search. With nodes keyed by state and steps to go (``by_state`` false) the successor's steps are its
    parent's minus one.
    """
    act_kind, act_drill, act_rate, act_sensors, capacity, mp = mdp
    s_int, s_float, a_int, table = tree[0], tree[1], tree[2], tree[4]
    successor = np.full(a_int.shape[0], -1, np.int64)
    bits = _scratch()
    for sid in range(n_states):
        dkey = -1 if by_state else s_int[sid, SN_DKEY] - 1
        first = s_int[sid, SN_FIRST]
        for ai in range(first, first + s_int[sid, SN_COUNT]):
            if a_int[ai, AN_N] == 0:
                continue
            j2, inj2, trap2, ex2, stop2, _reward = _mdp_step(
                act_kind, act_drill, act_rate, act_sensors, capacity, mp, rng, s_int[sid, SN_J],
                s_float[sid, SF_INJ], s_float[sid, SF_TRAP], s_float[sid, SF_EXIT], a_int[ai, AN_ACT],
            )  # fmt: skip
            successor[ai] = _find(table, s_int, s_float, bits, j2, stop2, dkey, inj2, trap2, ex2)
    return successor


# ---------------------------------------------------------------------------------------------------------
# the Python side: when it applies, packing a state, driving the kernel


def uct_scalars(c: float, factor: float | None, depth: int, share_across_depths: bool) -> np.ndarray:
    """UCT's parameters as the kernel reads them; ``factor`` None is the zero leaf value."""
    has_leaf = factor is not None
    return np.array([c, factor or 0.0, float(has_leaf), float(depth), float(share_across_depths)])


class CompiledUCTTree(RootListedTree):
    """The tree of a compiled UCT search: its arrays, counters and the action labels, and what
    :meth:`structure` needs to step its nodes again: the ``mdp`` of :class:`PackedState` and whether
    nodes are keyed by state alone (``by_state``)."""

    def __init__(
        self,
        arrays: Sequence[np.ndarray],
        counters: np.ndarray,
        labels: Sequence[Hashable],
        mdp: tuple[np.ndarray, ...],
        by_state: bool,
    ) -> None:
        self.s_int, self.s_float, self.a_int, self.a_q, self.table = arrays
        self.counters = counters
        self.labels = labels
        self.mdp = mdp
        self.by_state = by_state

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

    def structure(self) -> dict[str, Any]:
        """The tree as the arguments of :func:`ccsbench_core.planning.bounded_tree` (``kind`` "state"),
        read lazily: a node's action nodes and labels are built when indexed; each visited action node's
        successor comes from :func:`action_successors` (one kernel call, no random draw of the search's
        stream)."""
        ns, na = self.n_state_nodes, self.n_action_nodes
        s_int, a_int, labels = self.s_int, self.a_int, self.labels
        arrays = (self.s_int, self.s_float, self.a_int, self.a_q, self.table)
        successor = action_successors(self.mdp, arrays, ns, self.by_state, np.random.default_rng(0))[:na]
        if (successor[a_int[:na, AN_N] > 0] < 0).any():
            raise RuntimeError("action_successors: a visited action node's successor is not in the tree")

        def tried(sid: int) -> list[int]:
            first = int(s_int[sid, SN_FIRST])
            return list(range(first, first + int(s_int[sid, SN_COUNT])))

        return {
            "total_n": s_int[:ns, SN_TOTAL].tolist(),
            "tried": LazySequence(tried, ns),
            "n": a_int[:na, AN_N].tolist(),
            "v": self.a_q[:na].tolist(),
            "a_labels": LazySequence(lambda a: labels[a_int[a, AN_ACT]], na),
            "generated": LazySequence(lambda a: [int(successor[a])] if successor[a] >= 0 else [], na),
            "kind": "state",
        }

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


class PackedState:
    """A CCS state and the MDP of its θ as the kernel reads them.

    ``root``: the key (j, stopped, -1, injected, trapped, exited) of the state; ``mdp``: per action label
    of :class:`~ccsbench_core._compiled.ccs.CCSModel` its kind, drill-location index, rate and number of
    sensors, ``capacity[j]`` = ρ · pore capacity at drill location j (NaN where the state cannot inject:
    drilled elsewhere), and the model scalars. The pore capacities are those of the one-particle
    :class:`~ccsbench_core._compiled.ccs.PackedBelief` of the state: its own fill curve after drilling, the
    fill curves of the kernels at every drill location before.
    """

    def __init__(self, model: compiled.CCSModel, state: Any) -> None:
        packed = compiled.PackedBelief(model, [state], None)  # UnpackableBeliefError for other states
        porosity = float(packed.model_arrays[2][0])
        curve_of = packed.model_arrays[3][0]
        pore = packed.curves.pore
        # the product of FillCurve.capacity, ρ · pore capacity, one float at a time
        capacity = np.array([porosity * float(pore[c]) if c >= 0 else math.nan for c in curve_of.tolist()])
        sensors = np.where(model.kind == compiled.OBSERVE, model.n_points[np.maximum(model.cfg, 0)], 0)
        self.mdp = (model.kind, model.drill, model.rate, sensors.astype(np.int64), capacity, model.scalars)
        self.j = int(packed.j[0])
        self.stopped = int(packed.stopped[0])
        self.volumes = (float(packed.injected[0]), float(packed.trapped[0]), float(packed.exited[0]))

    def root(self, steps: int) -> tuple[int, int, int, float, float, float]:
        """The key of the root node; ``steps`` is the steps to go, or -1 for nodes keyed by state alone."""
        return (self.j, self.stopped, steps, *self.volumes)


def pack_state(model: compiled.CCSModel, state: Any) -> PackedState:
    """The packed ``state`` (UnpackableBeliefError when the compiled model does not represent it)."""
    return PackedState(model, state)


def grow_tree(
    model: compiled.CCSModel,
    packed: PackedState,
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
    expected = initial_nodes or ((iterations + 1) if iterations is not None else 4096)
    arrays = _empty_tree(expected, max(pre.shape[0], post.shape[0]))
    counters = np.zeros(4, np.int64)
    depth = int(scalars[U_DEPTH])
    _add_root(tuple(arrays), counters, packed.root(-1 if scalars[U_BY_STATE] != 0.0 else depth), pre, post)
    path = (np.empty(depth, np.int64), np.empty(depth, np.int64), np.empty(depth))
    limit = iterations if iterations is not None else int(np.iinfo(np.int64).max)
    deadline = start + seconds if seconds is not None else math.inf
    chunk = compiled.CLOCK_CHECK_QUERIES
    while True:
        target = limit if seconds is None else min(limit, int(counters[C_DONE]) + chunk)
        status = grow_uct(packed.mdp, pre, post, scalars, tuple(arrays), counters, *path, rng, target)
        if status == NEED_ROOM:
            arrays = _grown(arrays, int(counters[C_STATES]))
            continue
        if counters[C_DONE] >= limit or time.process_time() >= deadline:
            break
    tree = CompiledUCTTree(arrays, counters, model.labels, packed.mdp, bool(scalars[U_BY_STATE] != 0.0))
    return tree, int(counters[C_DONE]), int(counters[C_DEEPEST])


@kernels.warm_up
def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel of this module: tiny searches before and after
    drilling, with the capacity leaf value and without, nodes shared across depths and not, with a
    growing table, and the successors of their action nodes (:meth:`CompiledUCTTree.structure`)."""
    pomdp = SpillpointPOMDP()
    model = compiled.CCSModel(pomdp)
    rng = np.random.default_rng(0)
    undrilled = pomdp.state_from_realization(0.1, 0.2, 0.2, 1.0)
    drilled = pomdp.gen(undrilled, Drill(0.5), rng)[0]
    for state, factor, share in ((undrilled, 10.0, True), (drilled, None, False)):
        scalars = uct_scalars(20.0, factor, 5, share)
        tree, _, _ = grow_tree(model, pack_state(model, state), scalars, rng, 40, None, 0.0, initial_nodes=4)
        tree.structure()
