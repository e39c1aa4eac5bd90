"""Finite POMDPs compiled for tree search (numba), and the POMCPOW tree kernel over them.

What this module holds, for a compiled planner such as the one of ``ccsbench-pomcpow``
(``ccsbench_pomcpow.finite_core``, whose generic pure-Python path stays the oracle of this one):

* :class:`FiniteArrays`: a :class:`~ccsbench_core.finite.FiniteModel`'s tables as the kernel reads them,
  after checking that the POMDP's own functions agree with them (``actions``, ``is_terminal``,
  ``obs_weight`` exactly, ``gen`` draw for draw on a fixed set of draws, ``belief_actions`` the default);
* :func:`grow` is POMCPOW's tree query loop (``ccsbench_pomcpow.search.POMCPOW._grow``) with states,
  actions and observations as indices, ``gen`` by the draw table, ``obs_weight`` as ``Z[a, s', o]`` and,
  as leaf value, zero or a random rollout of a fixed number of steps (``RolloutEstimator`` of the plugin:
  a uniformly random legal action per step, stopping at terminal states);
* the tree lives in arrays (:class:`FiniteTree`); a node's particles and an action node's child list are
  contiguous segments of shared pools, moved to the end of the pool with twice the room when full, so
  resampling is a binary search and a child draw one index. Before each query the kernel checks that the
  arrays can take it (:func:`room_needed`) and otherwise returns to :func:`grow_tree`, which grows them.
  Every call of a numba function increments and decrements the reference counts of its array arguments
  (atomic operations, half of the kernel's time in a first version): the helpers never return arrays and
  the search's uniform draws are written out in the loop, which took a 5000-query Tiger search from about
  27 ms to 18 ms.

Random stream: the kernel draws from the caller's ``numpy.random.Generator`` itself (numba's Generator
support advances the same bit generator with NumPy's algorithms): the search's uniforms in blocks of 4096
exactly when the generic path's ``uniform_stream`` draws them, one ``random()`` per ``gen`` as the draw
table's contract says, and a rollout's action picks from the rollout's own block stream, continued from
where the estimator left it. The tree, the decision and the generator's state after a search are
therefore identical to the generic path's for the same seed (tested in
``plugins/ccsbench-pomcpow/tests/test_finite_core.py``). Under a CPU-seconds budget the clock is read
every :data:`CLOCK_CHECK_QUERIES` queries instead of before each one, so the number of queries may differ.

Why in the core: the leaderboard's agent server compiles (or loads) the core's kernels once before it
forks sandboxed agents (``leaderboard.warm`` calls :func:`warm_up`); numba code of a plugin would compile
again in every agent process.
"""

from __future__ import annotations

import math
import time
from collections.abc import Hashable, Sequence
from itertools import accumulate
from typing import Any

import numpy as np
from numba import njit

from ccsbench_core import kernels
from ccsbench_core.finite import FiniteModel, POMDPTables
from ccsbench_core.planning import RootListedTree
from ccsbench_core.pomdp import POMDP

#: uniforms per numpy call, as ``ccsbench_pomcpow.search.uniform_stream``
UNIFORM_BLOCK = 4096
#: queries between two reads of the CPU clock under a CPU-seconds budget
CLOCK_CHECK_QUERIES = 64
#: room of a particle or child segment when first used (doubled whenever full)
INITIAL_SEGMENT = 4
#: ``gen`` calls per (state, action) that :class:`FiniteArrays` checks against the draw table
GEN_CHECK_DRAWS = 32

# counters (one int64 array shared by the driver and the kernel)
N_BELIEF, N_ACTION, P_TOP, K_TOP, UPOS, DONE, TERMINAL, DEEPEST, RPOS, P_MAXCAP, K_MAXCAP = range(11)
# belief-node int columns; b_act holds the tried action nodes, then the untried pool
TOTAL_N, TRIED_N, POOL_N, P_START, P_COUNT, P_CAP, OBS = range(7)
# action-node int columns
AN_N, AN_ACT, AN_NCHILD, K_START, K_COUNT, K_CAP = range(6)
# search scalars
S_C, S_KA, S_ALPHA_A, S_KO, S_ALPHA_O, S_ACTION_PW, S_REPEAT_OBS, S_MAX_DEPTH, S_ROLLOUT_DEPTH = range(9)
# kernel status
DONE_OK, NO_LEGAL_ACTION, NEED_ROOM = 0, 1, 2


class UnsupportedModelError(ValueError):
    """A POMDP the compiled finite core cannot stand for (the search then takes the generic path)."""


# ---------------------------------------------------------------------------------------------------------
# the model


@njit(cache=True)
def _draw(out_next, out_obs, out_cum, reward, s, a, rng):
    """gen(s, a): one u = rng.random(), outcome k the first with u < cum[s, a, k]; (s', o, r)."""
    u = rng.random()
    k = 0
    while u >= out_cum[s, a, k]:
        k += 1
    sp = out_next[s, a, k]
    return sp, out_obs[s, a, k], reward[s, a, sp]


@njit(cache=True)
def _uniform(rng, ubuf, counters, which):
    """The next U(0, 1) draw of a block stream (a new block of 4096 when the last one is spent)."""
    pos = counters[which]
    if pos == UNIFORM_BLOCK:
        ubuf[:] = rng.random(UNIFORM_BLOCK)
        pos = 0
    counters[which] = pos + 1
    return ubuf[pos]


@njit(cache=True)
def _rollout(model, s, depth, rrng, rbuf, counters):
    """Σ_{t<depth} γ^t r_t along uniformly random legal actions from s, stopping at terminal states
    (``RolloutEstimator.__call__``: the action pick from the rollout's block stream, then gen)."""
    terminal, legal_n, legal, gamma = model[0], model[1], model[2], model[8]
    out_next, out_obs, out_cum, reward = model[3], model[4], model[5], model[6]
    total = 0.0
    scale = 1.0
    for _ in range(depth):
        if terminal[s]:
            break
        a = legal[s, int(_uniform(rrng, rbuf, counters, RPOS) * legal_n[s])]
        s, _, r = _draw(out_next, out_obs, out_cum, reward, s, a, rrng)
        total += scale * r
        scale *= gamma
    return total


# ---------------------------------------------------------------------------------------------------------
# the search


@njit(cache=True)
def room_needed(counters, max_depth, n_actions):
    """Rows one more query may need: (belief nodes, action nodes, particle pool, child pool).

    A query adds at most one belief node and, per step, all actions of one node; per step it appends to
    one particle segment and one child segment, each moved to at most twice the largest segment's room.
    """
    p_move = max(INITIAL_SEGMENT, 2 * counters[P_MAXCAP])
    k_move = max(INITIAL_SEGMENT, 2 * counters[K_MAXCAP])
    return (
        counters[N_BELIEF] + 1,
        counters[N_ACTION] + (max_depth + 1) * n_actions,
        counters[P_TOP] + (max_depth + 1) * p_move,
        counters[K_TOP] + (max_depth + 1) * k_move,
    )


@njit(cache=True)
def _append_particle(bi, h, counters, p_state, p_reward, p_cumw, s, r, w):
    """Append (s, r) with weight w to node h's particles (room checked); returns the cumulative weight."""
    count = bi[h, P_COUNT]
    if count == bi[h, P_CAP]:  # full: move the segment to the end of the pools with twice the room
        cap = max(INITIAL_SEGMENT, 2 * count)
        start = counters[P_TOP]
        old = bi[h, P_START]
        for i in range(count):
            p_state[start + i] = p_state[old + i]
            p_reward[start + i] = p_reward[old + i]
            p_cumw[start + i] = p_cumw[old + i]
        bi[h, P_START], bi[h, P_CAP] = start, cap
        counters[P_TOP] = start + cap
        counters[P_MAXCAP] = max(counters[P_MAXCAP], cap)
    i = bi[h, P_START] + count
    cumw = w if count == 0 else p_cumw[i - 1] + w
    p_state[i], p_reward[i], p_cumw[i] = s, r, cumw
    bi[h, P_COUNT] = count + 1
    return cumw


@njit(cache=True)
def _append_kid(ai, ha, counters, kids, child):
    """Append ``child`` to action node ha's child list (repeats included; room checked)."""
    count = ai[ha, K_COUNT]
    if count == ai[ha, K_CAP]:
        cap = max(INITIAL_SEGMENT, 2 * count)
        start = counters[K_TOP]
        old = ai[ha, K_START]
        for i in range(count):
            kids[start + i] = kids[old + i]
        ai[ha, K_START], ai[ha, K_CAP] = start, cap
        counters[K_TOP] = start + cap
        counters[K_MAXCAP] = max(counters[K_MAXCAP], cap)
    kids[ai[ha, K_START] + count] = child
    ai[ha, K_COUNT] = count + 1


@njit(cache=True)
def _bisect_right(values, lo, hi, target):
    """The first index in [lo, hi) whose value exceeds ``target`` (hi when none does)."""
    while lo < hi:
        mid = (lo + hi) // 2
        if values[mid] > target:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True)
def grow(model, root, sp, tree, counters, ubuf, rrng, rbuf, path_h, path_ha, path_r, rng, limit):
    """Run tree queries until ``counters[DONE] == limit``; see ``POMCPOW._grow`` for the algorithm.

    Returns DONE_OK, NO_LEGAL_ACTION or NEED_ROOM (no query was started: the driver grows the arrays to
    :func:`room_needed` and calls again).
    """
    root_state, root_cum, root_weighted, root_actions = root
    bi, b_act, ai, av, lookup, p_state, p_reward, p_cumw, kids = tree
    terminal, legal_n, legal, z, gamma = model[0], model[1], model[2], model[7], model[8]
    out_next, out_obs, out_cum, reward = model[3], model[4], model[5], model[6]
    n_actions = legal.shape[1]
    c, k_a, alpha_a, k_o, alpha_o = sp[S_C], sp[S_KA], sp[S_ALPHA_A], sp[S_KO], sp[S_ALPHA_O]
    action_pw, repeat_obs = sp[S_ACTION_PW] != 0.0, sp[S_REPEAT_OBS] != 0.0
    max_depth, rollout_depth = int(sp[S_MAX_DEPTH]), int(sp[S_ROLLOUT_DEPTH])
    m_root = root_state.shape[0]
    inf = math.inf
    status = DONE_OK
    # the search's block stream (as uniform_stream), drawn in place at each use: u = ubuf[upos]
    upos = counters[UPOS]
    while counters[DONE] < limit:
        need_b, need_a, need_p, need_k = room_needed(counters, max_depth, n_actions)
        if (
            need_b > bi.shape[0]
            or need_a > ai.shape[0]
            or need_p > p_state.shape[0]
            or need_k > kids.shape[0]
        ):
            counters[UPOS] = upos
            return NEED_ROOM
        counters[DONE] += 1
        if upos == UNIFORM_BLOCK:  # the next block of the search's stream
            ubuf[:] = rng.random(UNIFORM_BLOCK)
            upos = 0
        u = ubuf[upos]
        upos += 1
        if root_weighted:
            ri = min(_bisect_right(root_cum, 0, m_root, u * root_cum[m_root - 1]), m_root - 1)
        else:
            ri = int(u * m_root)
        s = root_state[ri]
        if terminal[s]:
            counters[TERMINAL] += 1
            continue
        h = 0
        d = max_depth
        leaf = 0.0
        depth = 0
        while d > 0 and not terminal[s]:
            # --- action widening / full expansion
            tried_n = bi[h, TRIED_N]
            expand = False
            if action_pw:
                pool_n = bi[h, POOL_N]
                if pool_n != 0 and (tried_n == 0 or tried_n <= k_a * float(bi[h, TOTAL_N]) ** alpha_a):
                    if pool_n < 0:  # first widening: the legal actions of the node's belief
                        first = root_actions if h == 0 else legal[p_state[bi[h, P_START]]]
                        pool_n = root_actions.shape[0] if h == 0 else legal_n[p_state[bi[h, P_START]]]
                        for i in range(pool_n):
                            b_act[h, n_actions + i] = first[i]
                    if pool_n > 0:
                        if upos == UNIFORM_BLOCK:  # the next block of the search's stream
                            ubuf[:] = rng.random(UNIFORM_BLOCK)
                            upos = 0
                        u = ubuf[upos]
                        upos += 1
                        pick = int(u * pool_n)
                        chosen = b_act[h, n_actions + pick]
                        b_act[h, n_actions + pick] = b_act[h, n_actions + pool_n - 1]
                        b_act[h, n_actions + pool_n - 1] = chosen
                        pool_n -= 1
                        expand = True
                    bi[h, POOL_N] = pool_n
            elif tried_n == 0:
                expand = True
            if expand:
                if action_pw:
                    new = b_act[h, n_actions + bi[h, POOL_N] : n_actions + bi[h, POOL_N] + 1]
                elif h == 0:
                    new = root_actions
                else:
                    new = legal[p_state[bi[h, P_START]], : legal_n[p_state[bi[h, P_START]]]]
                for a in new:
                    ha = counters[N_ACTION]
                    counters[N_ACTION] = ha + 1
                    ai[ha, AN_N], ai[ha, AN_ACT], ai[ha, AN_NCHILD] = 0, a, 0
                    ai[ha, K_START], ai[ha, K_COUNT], ai[ha, K_CAP] = 0, 0, 0
                    av[ha] = 0.0
                    lookup[ha, :] = -1
                    b_act[h, bi[h, TRIED_N]] = ha
                    bi[h, TRIED_N] += 1
                tried_n = bi[h, TRIED_N]
            if tried_n == 0:
                status = NO_LEGAL_ACTION
                break
            # --- UCB selection, +inf for unvisited children, random tie-breaking
            N = bi[h, TOTAL_N]
            ltn = math.log(N) if N > 0 else 0.0
            best = -inf
            ha = 0
            tied = 0
            for i in range(tried_n):
                child = b_act[h, i]
                nn = ai[child, AN_N]
                score = av[child] + c * math.sqrt(ltn / nn) if nn else inf
                if score > best:
                    best, ha, tied = score, child, 1
                elif score == best:
                    tied += 1  # reservoir sampling: the k-th tied child replaces the pick w.p. 1/k
                    if upos == UNIFORM_BLOCK:  # the next block of the search's stream
                        ubuf[:] = rng.random(UNIFORM_BLOCK)
                        upos = 0
                    u = ubuf[upos]
                    upos += 1
                    if u * tied < 1.0:
                        ha = child
            a = ai[ha, AN_ACT]
            # --- observation widening
            s2, o, r = _draw(out_next, out_obs, out_cum, reward, s, a, rng)
            nch = ai[ha, AN_NCHILD]
            if nch == 0 or nch <= k_o * float(ai[ha, AN_N]) ** alpha_o:
                child = lookup[ha, o] if repeat_obs else -1
                if child < 0:
                    child = counters[N_BELIEF]
                    counters[N_BELIEF] = child + 1
                    bi[child, TOTAL_N], bi[child, TRIED_N], bi[child, POOL_N] = 0, 0, -1
                    bi[child, P_START], bi[child, P_COUNT], bi[child, P_CAP], bi[child, OBS] = 0, 0, 0, o
                    _append_particle(bi, child, counters, p_state, p_reward, p_cumw, s2, r, z[a, s2, o])
                    if repeat_obs:
                        lookup[ha, o] = child
                    ai[ha, AN_NCHILD] = nch + 1
                    _append_kid(ai, ha, counters, kids, child)
                    path_h[depth], path_ha[depth], path_r[depth] = h, ha, r
                    depth += 1
                    if rollout_depth > 0 and not terminal[s2]:
                        leaf = _rollout(model, s2, rollout_depth, rrng, rbuf, counters)
                    break
                _append_kid(ai, ha, counters, kids, child)
            # --- no new node: move to a child drawn from the list, resample its belief
            if upos == UNIFORM_BLOCK:  # the next block of the search's stream
                ubuf[:] = rng.random(UNIFORM_BLOCK)
                upos = 0
            u = ubuf[upos]
            upos += 1
            child = kids[ai[ha, K_START] + int(u * ai[ha, K_COUNT])]
            total = _append_particle(
                bi, child, counters, p_state, p_reward, p_cumw, s2, r, z[a, s2, bi[child, OBS]]
            )
            lo, count = bi[child, P_START], bi[child, P_COUNT]
            if upos == UNIFORM_BLOCK:  # the next block of the search's stream
                ubuf[:] = rng.random(UNIFORM_BLOCK)
                upos = 0
            u = ubuf[upos]
            upos += 1
            if total > 0.0:
                k = _bisect_right(p_cumw, lo, lo + count, u * total)
                if k == lo + count:  # u · total rounded up to total
                    k -= 1
            else:  # every weight zero: no evidence either way, draw uniformly
                k = lo + int(u * count)
            s = p_state[k]
            path_h[depth], path_ha[depth], path_r[depth] = h, ha, p_reward[k]
            depth += 1
            h = child
            d -= 1
        if status != DONE_OK:
            break
        if depth > counters[DEEPEST]:
            counters[DEEPEST] = depth
        # --- back up running means along the path
        R = leaf
        for i in range(depth - 1, -1, -1):
            R = path_r[i] + gamma * R
            bi[path_h[i], TOTAL_N] += 1
            ha = path_ha[i]
            nn = ai[ha, AN_N] + 1
            ai[ha, AN_N] = nn
            av[ha] += (R - av[ha]) / nn
    counters[UPOS] = upos
    return status


# ---------------------------------------------------------------------------------------------------------
# the Python side: the model's arrays, a decision's root, driving the kernel


class FiniteArrays:
    """A finite POMDP's tables as the kernel reads them, checked against the POMDP's own functions.

    Raises :class:`UnsupportedModelError` (with the reason) when the POMDP is not a
    :class:`~ccsbench_core.finite.FiniteModel`, overrides ``belief_actions``, or its ``tables()`` disagree
    with ``actions``, ``is_terminal``, ``discount``, ``obs_weight`` (compared exactly) or ``gen`` (compared
    on :data:`GEN_CHECK_DRAWS` fixed draws per state and legal action, one ``random()`` per call).
    """

    def __init__(self, pomdp: POMDP) -> None:
        if not isinstance(pomdp, FiniteModel):
            raise UnsupportedModelError(f"{type(pomdp).__name__} has no tables() (not a FiniteModel)")
        if type(pomdp).belief_actions is not POMDP.belief_actions:
            raise UnsupportedModelError("belief_actions is overridden (the kernel uses the first particle's)")
        try:
            tables = pomdp.tables()
        except ValueError as error:
            raise UnsupportedModelError(f"tables(): {error}") from error
        _check_against_pomdp(pomdp, tables)
        self.pomdp = pomdp
        self.tables = tables
        legal_n = tables.legal.sum(axis=1).astype(np.int64)
        legal = np.zeros(tables.legal.shape, np.int64)
        for s in range(len(tables.states)):
            legal[s, : legal_n[s]] = tables.legal_actions(s)
        ints, floats = np.int64, np.float64
        self.arrays = (
            tables.terminal.astype(ints), legal_n, legal, np.ascontiguousarray(tables.outcome_next, ints),
            np.ascontiguousarray(tables.outcome_obs, ints), np.ascontiguousarray(tables.outcome_cum, floats),
            np.ascontiguousarray(tables.reward, floats), np.ascontiguousarray(tables.observation, floats),
            float(tables.discount),
        )  # fmt: skip
        self.action_index = {a: i for i, a in enumerate(tables.actions)}

    def root(
        self, particles: Sequence[Any], weights: Any, root_actions: Sequence[Hashable]
    ) -> tuple[Any, ...]:
        """The kernel's root: particle state indices, the root sampler's table and the root's actions.

        Raises KeyError for a particle or action that is not in the tables."""
        index = self.tables.state_index
        states = np.array([index[s] for s in particles], np.int64)
        cum, weighted = _root_table(len(particles), weights)
        actions = np.array([self.action_index[a] for a in root_actions], np.int64)
        return states, cum, weighted, actions


def _check_against_pomdp(pomdp: Any, tables: POMDPTables) -> None:
    """Raise UnsupportedModelError where ``tables`` disagree with ``pomdp``'s own functions."""
    if tables.discount != pomdp.discount:
        raise UnsupportedModelError(
            f"tables() discount {tables.discount} is not the POMDP's {pomdp.discount}"
        )
    for s, state in enumerate(tables.states):
        if bool(tables.terminal[s]) != bool(pomdp.is_terminal(state)):
            raise UnsupportedModelError(f"tables() terminal flag of {state!r} disagrees with is_terminal")
        if tables.terminal[s]:
            continue
        if tuple(pomdp.actions(state)) != tuple(tables.actions[a] for a in tables.legal_actions(s)):
            raise UnsupportedModelError(f"tables() legal actions of {state!r} are not actions(s) in order")
        for a in tables.legal_actions(s):
            action = tables.actions[a]
            for sp, next_state in enumerate(tables.states):
                for o, observation in enumerate(tables.observations):
                    if (
                        pomdp.obs_weight(state, action, next_state, observation)
                        != tables.observation[a, sp, o]
                    ):
                        raise UnsupportedModelError(
                            f"tables() observation Z[{action!r}, {next_state!r}, {observation!r}] "
                            "is not obs_weight"
                        )
            for seed in range(GEN_CHECK_DRAWS):
                stepped, drawn = np.random.default_rng(seed), np.random.default_rng(seed)
                step = pomdp.gen(state, action, stepped)
                nxt, obs, r = tables.draw(s, a, float(drawn.random()))
                expected = (tables.states[nxt], tables.observations[obs], r)
                if tuple(step) != expected or stepped.random() != drawn.random():
                    raise UnsupportedModelError(
                        f"gen({state!r}, {action!r}) does not draw by the tables' draw table"
                    )


def _root_table(m: int, weights: Any) -> tuple[np.ndarray, bool]:
    """(cumulative weights, weighted?) of the root sampler, as ``search._root_sampler`` draws."""
    if weights is None:
        return np.zeros(1), False
    w = np.asarray(weights, dtype=float)
    if w.shape != (m,) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
        raise ValueError("weights: expected one finite weight >= 0 per particle with a positive sum")
    if np.all(w == w[0]):
        return np.zeros(1), False
    return np.array(list(accumulate(w.tolist()))), True


def search_scalars(
    c: float,
    k_action: float,
    alpha_action: float,
    k_observation: float,
    alpha_observation: float,
    action_pw: bool,
    repeat_obs: bool,
    max_depth: int,
    rollout_depth: int,
) -> np.ndarray:
    """POMCPOW's parameters as the kernel reads them (``rollout_depth`` 0: the zero leaf value)."""
    return np.array(
        [
            c, k_action, alpha_action, k_observation, alpha_observation, float(action_pw), float(repeat_obs),
            float(max_depth), float(rollout_depth),
        ]
    )  # fmt: skip


class RolloutStream:
    """The block stream of a rollout leaf value: its generator, the current block and the position in it
    (``position == UNIFORM_BLOCK``: spent, the next draw fetches a new block)."""

    def __init__(self, rng: np.random.Generator, block: np.ndarray, position: int) -> None:
        if block.shape != (UNIFORM_BLOCK,) or not 0 <= position <= UNIFORM_BLOCK:
            raise ValueError(f"block, position: expected {UNIFORM_BLOCK} uniforms and a position in 0..4096")
        self.rng = rng
        self.block = np.array(block, dtype=float)
        self.position = position


class FiniteTree(RootListedTree):
    """The tree of a compiled finite search: its arrays, the counters and the model's labels."""

    def __init__(self, arrays: tuple[np.ndarray, ...], counters: np.ndarray, tables: POMDPTables) -> None:
        self.arrays = arrays
        self.counters = counters
        self.tables = tables

    @property
    def n_belief_nodes(self) -> int:
        return int(self.counters[N_BELIEF])

    @property
    def n_action_nodes(self) -> int:
        return int(self.counters[N_ACTION])

    def _root_lists(self) -> tuple[list[int], list[int], list[float], list[Hashable]]:
        bi, b_act, ai, av = self.arrays[:4]
        n = self.n_action_nodes
        labels = [self.tables.actions[a] for a in ai[:n, AN_ACT].tolist()]
        return b_act[0, : bi[0, TRIED_N]].tolist(), ai[:n, AN_N].tolist(), av[:n].tolist(), labels

    def structure(self, lazy: bool = False) -> dict[str, list[Any]]:
        """The tree's nodes without their particles: ``total_n``, ``tried``, ``n``, ``v``, ``a_labels``,
        ``generated`` (the arguments of :func:`ccsbench_core.planning.bounded_tree`; ``lazy`` changes
        nothing here: finite trees are small)."""
        bi, b_act, ai, av, kids = (
            self.arrays[0],
            self.arrays[1],
            self.arrays[2],
            self.arrays[3],
            self.arrays[8],
        )
        nb, na = self.n_belief_nodes, self.n_action_nodes
        return {
            "total_n": bi[:nb, TOTAL_N].tolist(),
            "tried": [b_act[h, : bi[h, TRIED_N]].tolist() for h in range(nb)],
            "n": ai[:na, AN_N].tolist(),
            "v": av[:na].tolist(),
            "a_labels": [self.tables.actions[a] for a in ai[:na, AN_ACT].tolist()],
            "generated": [
                kids[ai[ha, K_START] : ai[ha, K_START] + ai[ha, K_COUNT]].tolist() for ha in range(na)
            ],
        }

    def as_lists(self) -> dict[str, list[Any]]:
        """The tree in the generic ``POMCPOWTree``'s list layout (fields ``total_n``, ``tried``, ``n``,
        ``v``, ``a_labels``, ``generated``, ``o_labels``, ``b_states``, ``b_rewards``, ``b_cumw``)."""
        bi, p_state, p_reward, p_cumw = self.arrays[0], self.arrays[5], self.arrays[6], self.arrays[7]
        t = self.tables
        nb = self.n_belief_nodes

        def particles(h: int) -> slice:
            return slice(bi[h, P_START], bi[h, P_START] + bi[h, P_COUNT])

        return self.structure() | {
            "o_labels": [None] + [t.observations[o] for o in bi[1:nb, OBS].tolist()],
            "b_states": [[t.states[s] for s in p_state[particles(h)].tolist()] for h in range(nb)],
            "b_rewards": [p_reward[particles(h)].tolist() for h in range(nb)],
            "b_cumw": [p_cumw[particles(h)].tolist() for h in range(nb)],
        }


def _empty_tree(n_belief: int, n_actions: int, n_observations: int) -> tuple[np.ndarray, ...]:
    n_action = n_actions * n_belief
    return (
        np.zeros((n_belief, 7), np.int64), np.zeros((n_belief, 2 * n_actions), np.int64),
        np.zeros((n_action, 6), np.int64), np.zeros(n_action),
        np.full((n_action, n_observations), -1, np.int64),
        np.zeros(4 * n_belief, np.int64), np.zeros(4 * n_belief), np.zeros(4 * n_belief),
        np.zeros(4 * n_belief, np.int64),
    )  # fmt: skip


def _grown(arrays: tuple[np.ndarray, ...], needed: tuple[int, int, int, int]) -> tuple[np.ndarray, ...]:
    """The tree's arrays with at least the rows ``needed`` (belief, action, particle, child; doubled)."""
    rows = (needed[0],) * 2 + (needed[1],) * 3 + (needed[2],) * 3 + (needed[3],)

    def grown(array: np.ndarray, need: int) -> np.ndarray:
        if need <= array.shape[0]:
            return array
        bigger = np.zeros((max(need, 2 * array.shape[0]), *array.shape[1:]), array.dtype)
        bigger[: array.shape[0]] = array
        return bigger

    return tuple(grown(a, n) for a, n in zip(arrays, rows, strict=True))


def grow_tree(
    model: FiniteArrays,
    root: tuple[Any, ...],
    scalars: np.ndarray,
    rng: np.random.Generator,
    queries: int | None,
    seconds: float | None,
    start: float,
    rollout: RolloutStream | None = None,
    initial_nodes: int | None = None,
) -> tuple[FiniteTree, int, int, int]:
    """Grow a POMCPOW tree from ``root`` (:meth:`FiniteArrays.root`) until ``queries`` are done or the
    process CPU clock passes ``start + seconds`` (at least one query); returns (tree, queries, terminal
    root samples, depth reached). ``rollout`` is the rollout leaf value's stream (advanced in place);
    the arrays start with room for ``initial_nodes`` belief nodes (default: one per query) and grow as
    needed."""
    tables = model.tables
    max_depth = int(scalars[S_MAX_DEPTH])
    if rollout is None and scalars[S_ROLLOUT_DEPTH] > 0:
        raise ValueError("rollout: a rollout leaf value needs its stream")
    expected = initial_nodes or (queries if queries is not None else 4096)
    arrays = _empty_tree(expected + 2, len(tables.actions), len(tables.observations))
    arrays[0][0, POOL_N] = -1
    counters = np.zeros(11, np.int64)
    counters[N_BELIEF] = 1
    counters[UPOS] = UNIFORM_BLOCK  # empty: the first draw fetches a block, as uniform_stream does
    stream = rollout or RolloutStream(rng, np.zeros(UNIFORM_BLOCK), UNIFORM_BLOCK)
    counters[RPOS] = stream.position
    ubuf = np.empty(UNIFORM_BLOCK)
    path = (np.empty(max_depth, np.int64), np.empty(max_depth, np.int64), np.empty(max_depth))
    limit = queries if queries is not None else int(np.iinfo(np.int64).max)
    deadline = start + seconds if seconds is not None else math.inf
    while True:
        target = limit if seconds is None else min(limit, int(counters[DONE]) + CLOCK_CHECK_QUERIES)
        status = grow(
            model.arrays, root, scalars, arrays, counters, ubuf, stream.rng, stream.block, *path, rng, target
        )
        if status == NEED_ROOM:
            arrays = _grown(arrays, room_needed(counters, max_depth, len(tables.actions)))
            continue
        if status == NO_LEGAL_ACTION:
            raise ValueError("pomdp.belief_actions: no legal action for a non-terminal state")
        if counters[DONE] >= limit or time.process_time() >= deadline:
            break
    stream.position = int(counters[RPOS])
    tree = FiniteTree(arrays, counters, tables)
    return tree, int(counters[DONE]), int(counters[TERMINAL]), int(counters[DEEPEST])


@kernels.warm_up
def warm_up() -> None:
    """Compile (or load from numba's cache) the kernel: two tiny Tiger searches, with the zero leaf
    value and with random rollouts (the same compiled signature)."""
    from ccsbench_core.models.tiger import STATES, Tiger

    model = FiniteArrays(Tiger())
    rng = np.random.default_rng(0)
    root = model.root(list(STATES), None, model.tables.actions)
    for rollout_depth in (0, 3):
        scalars = search_scalars(10.0, 10.0, 0.5, 10.0, 0.5, True, True, 5, rollout_depth)
        stream = RolloutStream(rng, np.zeros(UNIFORM_BLOCK), UNIFORM_BLOCK)
        grow_tree(model, root, scalars, rng, 20, None, 0.0, stream)
