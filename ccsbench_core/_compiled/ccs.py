"""The CCS POMDP compiled for tree search (numba), and the POMCPOW tree kernel over it.

What this module holds, for a compiled planner such as the one of ``ccsbench-pomcpow``
(``ccsbench_pomcpow.ccs_core``, whose generic pure-Python path stays the oracle of this one):

* a state is packed as (θ index p, drill-location index j or -1, injected, trapped, exited, stopped);
  θ index p is the root particle whose surface and porosity the state carries (CCS states never change θ);
* the fill curves of the root particles are packed once per decision into flat arrays
  (:class:`PackedBelief`): after drilling the particles' own :class:`FillCurve` objects, each distinct one
  once; before drilling one curve per particle and drill location, built by the physics kernels without
  lookup tables. The sensor model runs on them with the physics' own kernels
  (``spillpoint.kernels.observe_points``, or ``level_direct`` without tables), so the predicted
  thicknesses are bit for bit those of :meth:`FillCurve.observe`;
* ``gen``, ``obs_weight``, the reward and the capacity leaf value are compiled functions that evaluate the
  same floating-point expressions in the same order as :mod:`ccsbench_core.ccs.model`;
* :func:`grow` is POMCPOW's tree query loop (``ccsbench_pomcpow.search.POMCPOW._grow``) on these, with the
  tree in preallocated arrays (:class:`CompiledTree`): a belief node's weighted particles and an action
  node's child list are chains of fixed-size blocks (appending never moves data; indexing walks the
  chain), grown by :func:`grow_tree` between queries when a query could run out of room.

Random stream: the kernel draws from the caller's ``numpy.random.Generator`` itself (numba's Generator
support advances the same bit generator with NumPy's algorithms): uniforms in blocks of 4096 exactly
when the generic path's ``uniform_stream`` draws them, and the sensor and drill noise with
``standard_normal`` in the generic ``gen``'s order. The tree, the decision and the state of the generator
after a search are therefore identical to the generic path's for the same seed (tested in
``plugins/ccsbench-pomcpow/tests/test_ccs_core.py``). With a CPU-seconds budget the clock is read every
:data:`CLOCK_CHECK_QUERIES` queries instead of before each one, so the number of queries may differ.

Why in the core and not in the plugin: the leaderboard runs plugin code only inside its sandbox, where
numba's cache is private to each agent process, so numba code of a plugin compiles again in every episode
(≈ 13 s for this kernel); the core's kernels are compiled (or loaded from the cache) once by the agent
server before it forks agents (``leaderboard.warm`` calls :func:`warm_up`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Hashable, Sequence
from dataclasses import fields
from itertools import accumulate
from types import CodeType
from typing import Any

import numpy as np
from numba import njit

from ccsbench_core import kernels
from ccsbench_core.ccs.config import Drill, Inject, Observe
from ccsbench_core.ccs.model import CCSState, SpillpointPOMDP
from ccsbench_core.ccs.replay import LOG_SQRT_2PI
from ccsbench_core.planning import LazySequence, RootListedTree, capacity_estimator
from ccsbench_core.spillpoint import FillCurve, paper_surfaces
from ccsbench_core.spillpoint import kernels as sk

#: exit side names of FillCurve to the kernels' codes
EXIT_CODE = {"left": sk.EXIT_LEFT, "right": sk.EXIT_RIGHT}

DRILL, STOP, INJECT, OBSERVE = 0, 1, 2, 3

#: uniforms per numpy call, as :func:`ccsbench_pomcpow.search.uniform_stream`
UNIFORM_BLOCK = 4096
#: entries per block of a particle chain or child chain
BLOCK = 16
#: queries between two reads of the CPU clock under a CPU-seconds budget
CLOCK_CHECK_QUERIES = 32

# counters (one int64 array shared by the driver and the kernel)
N_BELIEF, N_ACTION, N_PBLOCK, N_KBLOCK, UPOS, DONE, TERMINAL, DEEPEST = range(8)
# belief-node int columns; tried action nodes and the untried pool follow at BI_TRIED and BI_TRIED + A
TOTAL_N, TRIED_N, POOL_N, SIBLING, P_HEAD, P_TAIL, P_COUNT, BI_TRIED = range(8)
# action-node int columns
AN_N, AN_ACT, AN_NCHILD, AN_FIRST, AN_LAST, K_HEAD, K_TAIL, K_COUNT = range(8)
# particle block fields
PB_P, PB_J, PB_STOP = range(3)
PB_INJ, PB_TRAP, PB_EXIT, PB_REWARD, PB_CUMW = range(5)
# model scalars
(M_DT, M_SIGMA_H, M_SIGMA_T, M_SIGMA_D, M_LEAK, M_EXITED, M_TRAPPED, M_OBS, M_THRESHOLD, M_GAMMA) = range(10)
# search scalars
S_C, S_KA, S_ALPHA_A, S_KO, S_ALPHA_O, S_LEAF, S_ACTION_PW, S_REPEAT_OBS, S_MAX_DEPTH, S_HAS_LEAF = range(10)

# kernel status
DONE_OK, NEED_ROOM, NO_LEGAL_ACTION = 0, 1, 2


# ---------------------------------------------------------------------------------------------------------
# packing the fill curves of a belief


@njit(cache=True)
def _grown(array, size):
    """``array`` (2-D, entries along axis 1) with room for at least ``size`` entries, copied."""
    bigger = np.empty((array.shape[0], max(size, 2 * array.shape[1])), array.dtype)
    bigger[:, : array.shape[1]] = array
    return bigger


@njit(cache=True)
def _pack_untabulated(x, H, rows, x_inj):
    """The packed arrays without tables in one pass (one fill sequence per curve, arrays doubled as
    needed): (seg_lo, lake_lo, seg_ints, seg_floats, lake_ints, lake_level, side)."""
    m = rows.shape[0]
    ints = np.empty((3, 8 * m + 16), np.int64)
    floats = np.empty((5, 8 * m + 16))
    lakes_i = np.empty((3, 4 * m + 16), np.int64)
    levels = np.empty((1, 4 * m + 16))
    seg_lo = np.empty(m + 1, np.int64)
    lake_lo = np.empty(m + 1, np.int64)
    side = np.empty(m, np.int64)
    workspace = sk._workspace(x.shape[0])
    (seg_a, seg_b, seg_top, seg_end, seg_area0, seg_cum0, seg_cum1, seg_head,
     lake_a, lake_b, lake_level, lake_parent) = workspace  # fmt: skip
    s0 = 0
    l0 = 0
    for c in range(m):
        n, side[c] = sk.fill_sequence(x, H[rows[c]], x_inj[c], *workspace)
        n_lakes = 0
        for i in range(n):
            n_lakes = max(n_lakes, seg_head[i] + 1)
        if s0 + n > ints.shape[1]:
            ints = _grown(ints, s0 + n)
            floats = _grown(floats, s0 + n)
        if l0 + n_lakes > lakes_i.shape[1]:
            lakes_i = _grown(lakes_i, l0 + n_lakes)
            levels = _grown(levels, l0 + n_lakes)
        seg_lo[c] = s0
        lake_lo[c] = l0
        for i in range(n):
            ints[0, s0 + i] = seg_a[i]
            ints[1, s0 + i] = seg_b[i]
            ints[2, s0 + i] = seg_head[i]
            floats[0, s0 + i] = seg_end[i]
            floats[1, s0 + i] = seg_area0[i]
            floats[2, s0 + i] = seg_cum0[i]
            floats[3, s0 + i] = seg_cum1[i]
            floats[4, s0 + i] = seg_top[i]
        for i in range(n_lakes):
            lakes_i[0, l0 + i] = lake_a[i]
            lakes_i[1, l0 + i] = lake_b[i]
            lakes_i[2, l0 + i] = lake_parent[i]
            levels[0, l0 + i] = lake_level[i]
        s0 += n
        l0 += n_lakes
    seg_lo[m] = s0
    lake_lo[m] = l0
    return (
        seg_lo, lake_lo, ints[:, :s0].copy(), floats[:, :s0].copy(), lakes_i[:, : max(l0, 1)].copy(),
        levels[0, : max(l0, 1)].copy(), side,
    )  # fmt: skip


class PackedCurves:
    """The fill curves of (surface row, injector) pairs in flat arrays.

    Curve c owns segments ``seg_lo[c] : seg_lo[c+1]`` of ``seg_ints`` (a, b, head) and ``seg_floats``
    (end, area0, cum0, cum1, top), lakes ``lake_lo[c] : lake_lo[c+1]`` of ``lake_ints`` (a, b, parent) and
    ``lake_level``, and when ``tabulated`` breakpoint tables ``tab_lo[c] : tab_lo[c+1]`` of ``tables``
    (levels, areas, widths, curvatures) and table offsets ``seg_lo[c] + c`` onward (n_segments + 1 of
    them, relative to the curve's tables): exactly the arrays a
    :class:`~ccsbench_core.spillpoint.FillCurve` of the same surface and injector holds. ``row[c]`` is the
    surface row, ``side[c]`` the exit side, ``pore[c]`` the pore capacity.

    Without tables the contact level comes from ``kernels.level_direct``, which returns the tabulated
    level bit for bit (same breakpoints, areas and bracket; tested) at a higher cost per query: worth it
    where most curves are never queried (before drilling, 9 curves per particle, one of which is drilled).
    """

    def __init__(self, x: np.ndarray, H: np.ndarray, rows: np.ndarray, x_inj: np.ndarray) -> None:
        """The curves of surface rows ``rows`` of H with injectors ``x_inj``, built by the kernels, without
        tables (see :meth:`from_fill_curves` for curves that have them)."""
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        x_inj = np.ascontiguousarray(x_inj, dtype=np.float64)
        self.tabulated = False
        self.row = rows
        (self.seg_lo, self.lake_lo, self.seg_ints, self.seg_floats, self.lake_ints, self.lake_level,
         self.side) = _pack_untabulated(x, H, rows, x_inj)  # fmt: skip
        self.tab_lo = np.zeros(rows.shape[0] + 1, np.int64)
        self.tables = np.zeros((4, 0))
        self.offsets = np.zeros(self.seg_lo[-1] + rows.shape[0], np.int64)
        self.pore = self.seg_floats[3, self.seg_lo[1:] - 1].copy()

    @classmethod
    def from_fill_curves(cls, curves: Sequence[FillCurve]) -> PackedCurves:
        """The given fill curves packed as they are (tables included); curve c's surface is row c of
        ``np.stack([curve.h for curve in curves])``."""
        packed = cls.__new__(cls)
        packed.tabulated = True
        packed.row = np.arange(len(curves), dtype=np.int64)

        def lows(lengths: list[int]) -> np.ndarray:
            return np.concatenate(([0], np.cumsum(lengths))).astype(np.int64)

        def joined(*fields: str) -> np.ndarray:
            return np.stack([np.concatenate([getattr(c, f) for c in curves]) for f in fields])

        packed.seg_lo = lows([c.n_segments for c in curves])
        packed.lake_lo = lows([c.lake_a.shape[0] for c in curves])
        packed.tab_lo = lows([c._tables[1].shape[0] for c in curves])
        packed.seg_ints = joined("seg_a", "seg_b", "head").astype(np.int64)
        packed.seg_floats = joined("end", "area0", "cum0", "cum1", "top")
        if packed.lake_lo[-1] > 0:
            packed.lake_ints = joined("lake_a", "lake_b", "lake_parent").astype(np.int64)
            packed.lake_level = np.concatenate([c.lake_level for c in curves])
        else:
            packed.lake_ints = np.zeros((3, 1), np.int64)
            packed.lake_level = np.zeros(1)
        packed.tables = np.stack([np.concatenate([c._tables[1 + f] for c in curves]) for f in range(4)])
        packed.offsets = np.concatenate([c._tables[0] for c in curves]).astype(np.int64)
        packed.side = np.array([EXIT_CODE[c.exit_side] for c in curves], np.int64)
        packed.pore = np.array([c.pore_capacity for c in curves])
        return packed

    def as_tuple(self) -> tuple[Any, ...]:
        """The arrays (and the tabulated flag) in the order the kernel unpacks them."""
        return (
            self.seg_lo, self.lake_lo, self.tab_lo, self.seg_ints, self.seg_floats, self.lake_ints,
            self.lake_level, self.tables, self.offsets, self.side, self.row, self.pore, self.tabulated,
        )  # fmt: skip


# ---------------------------------------------------------------------------------------------------------
# the model: gen, obs_weight, reward, leaf value


@njit(cache=True)
def _predict_sensors(x, H, curves, c, area, points, out_top, out_thickness):
    """Top height and CO2 thickness at ``points`` for curve c after the pore volume ``area``."""
    seg_lo, lake_lo, tab_lo, seg_ints, seg_floats, lake_ints, lake_level, tables, offsets = curves[:9]
    row, tabulated = curves[10], curves[12]
    s0, s1 = seg_lo[c], seg_lo[c + 1]
    l0, l1 = lake_lo[c], lake_lo[c + 1]
    if not tabulated:  # observe_points with level_direct in place of the tables (the same level)
        h = H[row[c]]
        seg_a, seg_b, seg_head = seg_ints[0, s0:s1], seg_ints[1, s0:s1], seg_ints[2, s0:s1]
        k, level = sk.level_direct(
            x, h, area, s1 - s0, seg_a, seg_b, seg_floats[4, s0:s1], seg_floats[0, s0:s1],
            seg_floats[1, s0:s1], seg_floats[2, s0:s1], seg_floats[3, s0:s1],
        )  # fmt: skip
        sk.thickness_at(
            x, h, k, level, seg_a, seg_b, seg_head, lake_ints[0, l0:l1], lake_ints[1, l0:l1],
            lake_level[l0:l1], lake_ints[2, l0:l1], points, out_thickness,
        )  # fmt: skip
        for q in range(points.shape[0]):
            out_top[q] = sk.interpolate(x, h, points[q])
        return
    t0, t1 = tab_lo[c], tab_lo[c + 1]
    o0 = s0 + c
    sk.observe_points(
        x, H[row[c]], area, seg_ints[0, s0:s1], seg_ints[1, s0:s1], seg_floats[0, s0:s1],
        seg_floats[1, s0:s1], seg_floats[2, s0:s1], seg_floats[3, s0:s1], seg_ints[2, s0:s1],
        lake_ints[0, l0:l1], lake_ints[1, l0:l1], lake_level[l0:l1], lake_ints[2, l0:l1],
        offsets[o0 : o0 + (s1 - s0) + 1], tables[0, t0:t1], tables[1, t0:t1], tables[2, t0:t1],
        tables[3, t0:t1], points, out_top, out_thickness,
    )  # fmt: skip


@njit(cache=True, inline="always")
def _normal_logpdf(value, mean, sigma):
    """log N(value; mean, sigma²), as ``ccsbench_core.ccs.replay.normal_logpdf``."""
    z = (value - mean) / sigma
    return -0.5 * z * z - LOG_SQRT_2PI - math.log(sigma)


@njit(cache=True, inline="always")
def _leak_flags(curves, c, exited):
    """(left, right) leak sensors of a state with ``exited`` volume on curve c."""
    if exited <= 0.0:
        return 0.0, 0.0
    side = curves[9][c]
    return (1.0 if side == sk.EXIT_LEFT else 0.0), (1.0 if side == sk.EXIT_RIGHT else 0.0)


@njit(cache=True)
def _gen(model, curves, rng, p, j, injected, trapped, exited, a, obs, top, thickness):
    """One step of the CCS POMDP from (p, j, injected, trapped, exited, not stopped) under action a.

    Writes the observation into ``obs`` (leak left, leak right, then the drill height or the sensor
    readings (height, thickness) per point) and returns (j', injected', trapped', exited', stopped',
    reward). Same draws and floating-point expressions as ``SpillpointPOMDP.gen`` and ``reward``.
    """
    x, H, porosity, curve_of, act_kind, act_drill, act_rate, act_cfg, points, n_points, drill_node, mp = model
    kind = act_kind[a]
    j2, inj2, trap2, ex2, stop2 = j, injected, trapped, exited, 0
    if kind == INJECT:
        c = curve_of[p, j]
        inj2 = injected + act_rate[a] * mp[M_DT]
        capacity = porosity[p] * curves[11][c]
        trap2 = capacity if capacity < inj2 else inj2
        ex2 = inj2 - trap2
        obs[0], obs[1] = _leak_flags(curves, c, ex2)
    elif kind == OBSERVE:
        c = curve_of[p, j]
        cfg = act_cfg[a]
        m = n_points[cfg]
        _predict_sensors(x, H, curves, c, injected / porosity[p], points[cfg, :m], top[:m], thickness[:m])
        obs[0], obs[1] = _leak_flags(curves, c, exited)
        for i in range(m):
            n0 = rng.standard_normal()
            n1 = rng.standard_normal()
            if thickness[i] > 0.0:
                obs[2 + 2 * i] = top[i] + mp[M_SIGMA_H] * n0
                obs[3 + 2 * i] = thickness[i] + mp[M_SIGMA_T] * n1
            else:
                obs[2 + 2 * i] = 0.0
                obs[3 + 2 * i] = 0.0
    elif kind == DRILL:
        j2 = act_drill[a]
        height = H[curves[10][curve_of[p, j2]], drill_node[j2]] + mp[M_SIGMA_D] * rng.standard_normal()
        obs[0], obs[1], obs[2] = 0.0, 0.0, height
    else:  # Stop
        stop2 = 1
        obs[0], obs[1] = _leak_flags(curves, curve_of[p, j], exited) if j >= 0 else (0.0, 0.0)
    d_exited = ex2 - exited
    r = mp[M_EXITED] * d_exited + mp[M_TRAPPED] * (trap2 - trapped)
    if d_exited > mp[M_THRESHOLD]:
        r += mp[M_LEAK]
    if kind == OBSERVE:
        r += mp[M_OBS] * n_points[act_cfg[a]]
    return j2, inj2, trap2, ex2, stop2, r


@njit(cache=True)
def _obs_weight(model, curves, a, p, j, injected, exited, obs, top, thickness):
    """Z(o | a, s') of ``obs`` for s' = (p, j, injected, ..., exited): ``SpillpointPOMDP.obs_weight``.

    For Observe, ``top`` and ``thickness`` must hold the sensor predictions of s', as :func:`_gen` of
    the same step leaves them (Observe does not change the state, so s' is the state ``gen`` read).
    """
    _, H, _, curve_of, act_kind, _, _, act_cfg, _, n_points, drill_node, mp = model
    if j >= 0:
        left, right = _leak_flags(curves, curve_of[p, j], exited)
    else:
        left, right = 0.0, 0.0
    if left != obs[0] or right != obs[1]:
        return 0.0
    kind = act_kind[a]
    if kind == DRILL:
        mean = H[curves[10][curve_of[p, j]], drill_node[j]]
        return math.exp(_normal_logpdf(obs[2], mean, mp[M_SIGMA_D]))
    if kind == OBSERVE:
        cfg = act_cfg[a]
        m = n_points[cfg]
        total = 0.0
        for i in range(m):
            height = obs[2 + 2 * i]
            thick = obs[3 + 2 * i]
            dry = height == 0.0 and thick == 0.0
            if thickness[i] <= 0.0:
                if not dry:
                    return 0.0
            elif dry:
                return 0.0
            else:
                total += _normal_logpdf(height, top[i], mp[M_SIGMA_H])
                total += _normal_logpdf(thick, thickness[i], mp[M_SIGMA_T])
        return math.exp(total)
    return 1.0  # exp(0.0)


@njit(cache=True)
def _leaf_value(model, curves, factor, p, j, trapped, n_drill):
    """factor · remaining_capacity(s) as ``capacity_estimator`` and ``SpillpointPOMDP.remaining_capacity``."""
    porosity, curve_of = model[2], model[3]
    rho = porosity[p]
    if j < 0:  # optimistic bound over the drill locations (Python's max: the first of equal values)
        best = rho * curves[11][curve_of[p, 0]]
        for jj in range(1, n_drill):
            value = rho * curves[11][curve_of[p, jj]]
            if value > best:
                best = value
        return factor * best
    remaining = rho * curves[11][curve_of[p, j]] - trapped
    return factor * (0.0 if remaining < 0.0 else remaining)


@njit(cache=True, inline="always")
def _same_observation(bo, node, obs, length):
    # a loop, not all(generator): numba compiles loops
    for i in range(length):  # noqa: SIM110
        if bo[node, i] != obs[i]:
            return False
    return True


# ---------------------------------------------------------------------------------------------------------
# the search


@njit(cache=True, inline="always")
def _uniform(rng, ubuf, counters):
    """The next U(0, 1) draw of the block stream (a new block of 4096 when the last one is spent)."""
    pos = counters[UPOS]
    if pos == UNIFORM_BLOCK:
        ubuf[:] = rng.random(UNIFORM_BLOCK)
        pos = 0
    counters[UPOS] = pos + 1
    return ubuf[pos]


@njit(cache=True)
def _new_block(next_of, counters, which):
    b = counters[which]
    counters[which] = b + 1
    next_of[b] = -1
    return b


@njit(cache=True)
def _append_particle(tree, counters, h, p, j, stop, injected, trapped, exited, reward, weight):
    """Append a weighted particle to belief node h; returns its cumulative weight."""
    bi, pbi, pbf, pbn = tree[0], tree[4], tree[5], tree[6]
    count = bi[h, P_COUNT]
    slot = count % BLOCK
    if slot == 0:
        b = _new_block(pbn, counters, N_PBLOCK)
        if count == 0:
            bi[h, P_HEAD] = b
            cumw = weight
        else:
            last = bi[h, P_TAIL]
            cumw = pbf[last, PB_CUMW, BLOCK - 1] + weight
            pbn[last] = b
        bi[h, P_TAIL] = b
    else:
        b = bi[h, P_TAIL]
        cumw = pbf[b, PB_CUMW, slot - 1] + weight
    pbi[b, PB_P, slot], pbi[b, PB_J, slot], pbi[b, PB_STOP, slot] = p, j, stop
    pbf[b, PB_INJ, slot], pbf[b, PB_TRAP, slot], pbf[b, PB_EXIT, slot] = injected, trapped, exited
    pbf[b, PB_REWARD, slot], pbf[b, PB_CUMW, slot] = reward, cumw
    bi[h, P_COUNT] = count + 1
    return cumw


@njit(cache=True)
def _append_kid(tree, counters, ha, child):
    ai, kb, kbn = tree[2], tree[7], tree[8]
    count = ai[ha, K_COUNT]
    slot = count % BLOCK
    if slot == 0:
        b = _new_block(kbn, counters, N_KBLOCK)
        if count == 0:
            ai[ha, K_HEAD] = b
        else:
            kbn[ai[ha, K_TAIL]] = b
        ai[ha, K_TAIL] = b
    else:
        b = ai[ha, K_TAIL]
    kb[b, slot] = child
    ai[ha, K_COUNT] = count + 1


@njit(cache=True)
def _kid(tree, ha, index):
    ai, kb, kbn = tree[2], tree[7], tree[8]
    b = ai[ha, K_HEAD]
    for _ in range(index // BLOCK):
        b = kbn[b]
    return kb[b, index % BLOCK]


@njit(cache=True)
def _resample(tree, h, target):
    """(block, slot) of the first particle of node h whose cumulative weight exceeds ``target``
    (``bisect_right``), the last particle when none does."""
    bi, pbf, pbn = tree[0], tree[5], tree[6]
    count = bi[h, P_COUNT]
    b = bi[h, P_HEAD]
    start = 0
    while True:
        filled = min(BLOCK, count - start)
        if pbf[b, PB_CUMW, filled - 1] > target:
            lo, hi = 0, filled - 1  # answer in [lo, hi]
            while lo < hi:
                mid = (lo + hi) // 2
                if pbf[b, PB_CUMW, mid] > target:
                    hi = mid
                else:
                    lo = mid + 1
            return b, lo
        start += BLOCK
        if start >= count:
            return b, filled - 1
        b = pbn[b]


@njit(cache=True)
def _particle_at(tree, h, index):
    bi, pbn = tree[0], tree[6]
    b = bi[h, P_HEAD]
    for _ in range(index // BLOCK):
        b = pbn[b]
    return b, index % BLOCK


@njit(cache=True)
def _add_action(tree, counters, h, a, n_actions):
    bi, ai, av = tree[0], tree[2], tree[3]
    ha = counters[N_ACTION]
    counters[N_ACTION] = ha + 1
    ai[ha, AN_N] = 0
    ai[ha, AN_ACT] = a
    ai[ha, AN_NCHILD] = 0
    ai[ha, AN_FIRST] = -1
    ai[ha, AN_LAST] = -1
    ai[ha, K_COUNT] = 0
    av[ha] = 0.0
    bi[h, BI_TRIED + bi[h, TRIED_N]] = ha
    bi[h, TRIED_N] += 1
    return ha


@njit(cache=True)
def _legal_actions(model, tree, h, root_actions, pre_actions, post_actions):
    """``belief_actions`` of node h: the root's, else the actions of its first particle."""
    if h == 0:
        return root_actions
    bi, pbi = tree[0], tree[4]
    b = bi[h, P_HEAD]
    if pbi[b, PB_STOP, 0] != 0:
        return pre_actions[:0]
    return post_actions if pbi[b, PB_J, 0] >= 0 else pre_actions


@njit(cache=True)
def _has_room(tree, counters, max_depth, n_actions):
    """Whether the arrays can take one more query (≤ max_depth steps) without growing."""
    need = max_depth + 2
    return (
        counters[N_BELIEF] + 1 <= tree[0].shape[0]
        and counters[N_ACTION] + need * n_actions <= tree[2].shape[0]
        and counters[N_PBLOCK] + need <= tree[4].shape[0]
        and counters[N_KBLOCK] + need <= tree[7].shape[0]
    )


@njit(cache=True)
def grow(model, curves, root, actions, sp, tree, counters, ubuf, path_h, path_ha, path_r, rng, limit):
    """Run tree queries until ``counters[DONE] == limit``; see ``POMCPOW._grow`` for the algorithm.

    Returns DONE_OK, NEED_ROOM (the driver grows the arrays and calls again; no query was started) or
    NO_LEGAL_ACTION.
    """
    root_p, root_j, root_inj, root_trap, root_exit, root_stop, root_cum, root_weighted = root
    root_actions, pre_actions, post_actions = actions
    bi, bo, ai, av, pbi, pbf = tree[0], tree[1], tree[2], tree[3], tree[4], tree[5]
    n_actions = (bi.shape[1] - BI_TRIED) // 2
    n_drill = model[3].shape[1]
    obs_len = bo.shape[1]
    c, k_a, alpha_a, k_o, alpha_o = sp[S_C], sp[S_KA], sp[S_ALPHA_A], sp[S_KO], sp[S_ALPHA_O]
    factor = sp[S_LEAF]
    action_pw, repeat_obs, has_leaf = sp[S_ACTION_PW] != 0.0, sp[S_REPEAT_OBS] != 0.0, sp[S_HAS_LEAF] != 0.0
    max_depth = int(sp[S_MAX_DEPTH])
    gamma = model[11][M_GAMMA]
    act_kind = model[4]
    n_points = model[9]
    act_cfg = model[7]
    m_root = root_p.shape[0]
    top = np.empty(model[8].shape[1])
    thickness = np.empty(model[8].shape[1])
    obs = np.zeros(obs_len)
    inf = math.inf
    while counters[DONE] < limit:
        if not _has_room(tree, counters, max_depth, n_actions):
            return NEED_ROOM
        counters[DONE] += 1
        u = _uniform(rng, ubuf, counters)
        if root_weighted:
            total_root = root_cum[m_root - 1]
            x = u * total_root
            lo, hi = 0, m_root  # bisect_right over root_cum
            while lo < hi:
                mid = (lo + hi) // 2
                if x < root_cum[mid]:
                    hi = mid
                else:
                    lo = mid + 1
            ri = min(lo, m_root - 1)
        else:
            ri = int(u * m_root)
        if root_stop[ri] != 0:
            counters[TERMINAL] += 1
            continue
        p, j, inj, trap, ex, stop = root_p[ri], root_j[ri], root_inj[ri], root_trap[ri], root_exit[ri], 0
        h = 0
        d = max_depth
        leaf = 0.0
        depth = 0
        while d > 0 and stop == 0:
            # --- action widening / full expansion
            tried_n = bi[h, TRIED_N]
            if action_pw:
                pool_n = bi[h, POOL_N]
                if pool_n != 0 and (tried_n == 0 or tried_n <= k_a * float(bi[h, TOTAL_N]) ** alpha_a):
                    if pool_n < 0:
                        legal = _legal_actions(model, tree, h, root_actions, pre_actions, post_actions)
                        pool_n = legal.shape[0]
                        for i in range(pool_n):
                            bi[h, BI_TRIED + n_actions + i] = legal[i]
                    if pool_n > 0:
                        pick = int(_uniform(rng, ubuf, counters) * pool_n)
                        base = BI_TRIED + n_actions
                        chosen = bi[h, base + pick]
                        bi[h, base + pick] = bi[h, base + pool_n - 1]
                        bi[h, base + pool_n - 1] = chosen
                        pool_n -= 1
                        _add_action(tree, counters, h, chosen, n_actions)
                    bi[h, POOL_N] = pool_n
            elif tried_n == 0:
                legal = _legal_actions(model, tree, h, root_actions, pre_actions, post_actions)
                for i in range(legal.shape[0]):
                    _add_action(tree, counters, h, legal[i], n_actions)
            tried_n = bi[h, TRIED_N]
            if tried_n == 0:
                return NO_LEGAL_ACTION
            # --- UCB selection, +inf for unvisited children, random tie-breaking
            N = bi[h, TOTAL_N]
            ltn = math.log(N) if N > 0 else 0.0
            best = -inf
            ha = 0
            tied = 0
            for i in range(tried_n):
                child = bi[h, BI_TRIED + i]
                nn = ai[child, AN_N]
                score = av[child] + c * math.sqrt(ltn / nn) if nn else inf
                if score > best:
                    best, ha, tied = score, child, 1
                elif score == best:
                    tied += 1
                    if _uniform(rng, ubuf, counters) * tied < 1.0:
                        ha = child
            a = ai[ha, AN_ACT]
            # --- observation widening
            j2, inj2, trap2, ex2, stop2, r = _gen(
                model, curves, rng, p, j, inj, trap, ex, a, obs, top, thickness
            )
            if act_kind[a] == OBSERVE:
                length = 2 + 2 * n_points[act_cfg[a]]
            elif act_kind[a] == DRILL:
                length = 3
            else:
                length = 2
            nch = ai[ha, AN_NCHILD]
            new_node = False
            if nch == 0 or nch <= k_o * float(ai[ha, AN_N]) ** alpha_o:
                child = -1
                if repeat_obs:
                    node = ai[ha, AN_FIRST]
                    while node >= 0:
                        if _same_observation(bo, node, obs, length):
                            child = node
                            break
                        node = bi[node, SIBLING]
                if child < 0:
                    w = _obs_weight(model, curves, a, p, j2, inj2, ex2, obs, top, thickness)
                    child = counters[N_BELIEF]
                    counters[N_BELIEF] = child + 1
                    bi[child, TOTAL_N] = 0
                    bi[child, TRIED_N] = 0
                    bi[child, POOL_N] = -1
                    bi[child, SIBLING] = -1
                    bi[child, P_COUNT] = 0
                    for i in range(length):
                        bo[child, i] = obs[i]
                    _append_particle(tree, counters, child, p, j2, stop2, inj2, trap2, ex2, r, w)
                    if ai[ha, AN_FIRST] < 0:
                        ai[ha, AN_FIRST] = child
                    else:
                        bi[ai[ha, AN_LAST], SIBLING] = child
                    ai[ha, AN_LAST] = child
                    ai[ha, AN_NCHILD] = nch + 1
                    _append_kid(tree, counters, ha, child)
                    path_h[depth], path_ha[depth], path_r[depth] = h, ha, r
                    depth += 1
                    if has_leaf and stop2 == 0:
                        leaf = _leaf_value(model, curves, factor, p, j2, trap2, n_drill)
                    new_node = True
                else:
                    _append_kid(tree, counters, ha, child)
            if new_node:
                break
            # --- no new node: move to a child drawn from the list, resample its belief
            child = _kid(tree, ha, int(_uniform(rng, ubuf, counters) * ai[ha, K_COUNT]))
            w = _obs_weight(model, curves, a, p, j2, inj2, ex2, bo[child], top, thickness)
            total = _append_particle(tree, counters, child, p, j2, stop2, inj2, trap2, ex2, r, w)
            if total > 0.0:
                b, slot = _resample(tree, child, _uniform(rng, ubuf, counters) * total)
            else:  # every weight zero: no evidence either way, draw uniformly
                b, slot = _particle_at(tree, child, int(_uniform(rng, ubuf, counters) * bi[child, P_COUNT]))
            p, j, stop = pbi[b, PB_P, slot], pbi[b, PB_J, slot], pbi[b, PB_STOP, slot]
            inj, trap, ex = pbf[b, PB_INJ, slot], pbf[b, PB_TRAP, slot], pbf[b, PB_EXIT, slot]
            path_h[depth], path_ha[depth], path_r[depth] = h, ha, pbf[b, PB_REWARD, slot]
            depth += 1
            h = child
            d -= 1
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
    return DONE_OK


# ---------------------------------------------------------------------------------------------------------
# the Python side: packing a decision, driving the kernel

#: CCSConfig fields the compiled model implements (the cost model and its budget are reward-neutral: the
#: search reads (s', o, r) of a step and no costs); a configuration with any other field set away from its
#: default (a model extended since) falls back to the generic path until this core implements it too.
KNOWN_CONFIG_FIELDS = frozenset(
    {
        "dt", "drill_locations", "injection_rates", "observation_configurations", "lambda_obs",
        "sigma_height", "sigma_thickness", "sigma_drill", "lambda_leak", "lambda_exited", "lambda_trapped",
        "leak_threshold", "discount", "prior_lobe", "prior_center", "prior_elev", "prior_porosity",
        "grid_nodes", "max_steps", "cost_model", "constraint_budget",
    }
)  # fmt: skip


def unsupported_config_reason(pomdp: Any) -> str | None:
    """Why the compiled model cannot stand for ``pomdp`` (None: it can)."""
    if type(pomdp) is not SpillpointPOMDP:
        return f"not the CCS POMDP ({type(pomdp).__name__})"
    extra = {
        f.name
        for f in fields(pomdp.config)
        if f.name not in KNOWN_CONFIG_FIELDS and getattr(pomdp.config, f.name) != f.default
    }
    if extra:
        return f"CCSConfig fields the compiled model does not implement: {sorted(extra)}"
    return None


def leaf_factor(pomdp: Any, estimate: Any) -> float | None:
    """The factor of ``estimate`` when it is ``capacity_estimator(pomdp, scale)`` of this very POMDP
    (V̂ = factor · remaining_capacity), 0.0 for the zero estimate (None), else None (no compiled leaf)."""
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
    """Why a compiled search (POMCPOW or UCT) cannot run this POMDP with this leaf estimate (None: it can)."""
    reason = unsupported_config_reason(pomdp)
    if reason is None and leaf_factor(pomdp, estimate) is None:
        return "leaf estimate other than zero or the capacity bound"
    return reason


#: the code of the estimator closure that ``capacity_estimator`` returns
_CAPACITY_CODE: CodeType = next(
    c for c in capacity_estimator.__code__.co_consts if isinstance(c, CodeType) and c.co_name == "estimate"
)


class CCSModel:
    """The CCS POMDP's actions and numbers as arrays, built once per planner."""

    def __init__(self, pomdp: SpillpointPOMDP) -> None:
        cfg = pomdp.config
        self.pomdp = pomdp
        self.drill_locations = tuple(cfg.drill_locations)
        undrilled = CCSState(params=(0.0, 0.0, 0.0, 1.0))
        pre = tuple(pomdp.actions(undrilled))
        post = tuple(pomdp.actions(undrilled._replace(x_inj=cfg.drill_locations[0])))
        self.labels: list[Hashable] = [*pre, *post]
        self.index = {a: i for i, a in enumerate(self.labels)}
        n = len(self.labels)
        self.kind = np.zeros(n, np.int64)
        self.drill = np.full(n, -1, np.int64)
        self.rate = np.zeros(n)
        self.cfg = np.full(n, -1, np.int64)
        for i, a in enumerate(self.labels):
            if type(a) is Drill:
                self.kind[i], self.drill[i] = DRILL, self.drill_locations.index(a.x)
            elif type(a) is Inject:
                self.kind[i], self.rate[i] = INJECT, a.rate
            elif type(a) is Observe:
                self.kind[i], self.cfg[i] = OBSERVE, cfg.observation_configurations.index(a.locations)
            else:
                self.kind[i] = STOP
        configs = cfg.observation_configurations
        width = max(len(c) for c in configs)
        self.points = np.zeros((len(configs), width))
        self.n_points = np.array([len(c) for c in configs], np.int64)
        for i, c in enumerate(configs):
            self.points[i, : len(c)] = np.array(c)  # as the POMDP's own sensor arrays
        self.drill_node = np.array(
            [int(np.argmax(pomdp.x >= x - 1e-9)) for x in cfg.drill_locations], np.int64
        )
        self.scalars = np.array(
            [
                cfg.dt, cfg.sigma_height, cfg.sigma_thickness, cfg.sigma_drill, cfg.lambda_leak,
                cfg.lambda_exited, cfg.lambda_trapped, cfg.lambda_obs, cfg.leak_threshold, pomdp.discount,
            ]
        )  # fmt: skip
        self.pre = self.action_indices(pre)
        self.post = self.action_indices(post)
        self.obs_width = 2 + 2 * width

    def action_indices(self, actions: Sequence[Hashable]) -> np.ndarray:
        return np.array([self.index[a] for a in actions], np.int64)


class PackedBelief:
    """The root particles of one decision as packed states, their surfaces and fill curves."""

    def __init__(self, model: CCSModel, particles: Sequence[Any], weights: Any) -> None:
        pomdp = model.pomdp
        m = len(particles)
        n_drill = len(model.drill_locations)
        self.p = np.arange(m, dtype=np.int64)
        self.j = np.full(m, -1, np.int64)
        self.injected = np.zeros(m)
        self.trapped = np.zeros(m)
        self.exited = np.zeros(m)
        self.stopped = np.zeros(m, np.int64)
        porosity = np.empty(m)
        for i, s in enumerate(particles):
            if type(s) is not CCSState:
                raise UnpackableBeliefError(f"particle of type {type(s).__name__}")
            porosity[i] = s.params[3]
            self.injected[i], self.trapped[i], self.exited[i] = s.injected, s.trapped, s.exited
            self.stopped[i] = 1 if s.stopped else 0
            if s.x_inj is not None:
                if s.x_inj not in model.drill_locations or s.curve is None:
                    raise UnpackableBeliefError(f"injector {s.x_inj!r} not at a drill location")
                self.j[i] = model.drill_locations.index(s.x_inj)
        curve_of = np.full((m, n_drill), -1, np.int64)
        if np.all(self.j >= 0):
            # after drilling: the particles' own fill curves (tables included), each distinct one once
            index: dict[int, int] = {}
            unique: list[FillCurve] = []
            for i, s in enumerate(particles):
                c = index.setdefault(id(s.curve), len(unique))
                if c == len(unique):
                    unique.append(s.curve)
                curve_of[i, self.j[i]] = c
            H = np.stack([c.h for c in unique])
            self.curves = PackedCurves.from_fill_curves(unique)
        else:
            # before drilling: one curve per particle and drill location, no tables (most are never
            # queried); surfaces as SpillpointPOMDP.surface computes them (sin of the grid, then scaled)
            H = paper_surfaces(np.array([s.params[:3] for s in particles], dtype=float), pomdp.x)
            rows: list[int] = []
            x_inj: list[float] = []
            for i in range(m):
                locations = range(n_drill) if self.j[i] < 0 else range(self.j[i], self.j[i] + 1)
                for jj in locations:
                    curve_of[i, jj] = len(rows)
                    rows.append(i)
                    x_inj.append(model.drill_locations[jj])
            self.curves = PackedCurves(pomdp.x, H, np.array(rows, np.int64), np.array(x_inj))
        self.model_arrays = (
            pomdp.x, H, porosity, curve_of, model.kind, model.drill, model.rate, model.cfg, model.points,
            model.n_points, model.drill_node, model.scalars,
        )  # fmt: skip
        self.cum, self.weighted = _root_table(m, weights)
        self.root_actions = model.action_indices(pomdp.belief_actions(particles))

    def root(self) -> tuple[Any, ...]:
        return (
            self.p, self.j, self.injected, self.trapped, self.exited, self.stopped, self.cum, self.weighted,
        )  # fmt: skip


class UnpackableBeliefError(ValueError):
    """A root belief the compiled core cannot represent (the search then takes the generic path)."""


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


def _empty_tree(n_belief: int, n_action: int, n_blocks: int, n_actions: int, obs_width: int) -> list[Any]:
    return [
        np.empty((n_belief, BI_TRIED + 2 * n_actions), np.int64),
        np.empty((n_belief, obs_width)),
        np.empty((n_action, 8), np.int64),
        np.empty(n_action),
        np.empty((n_blocks, 3, BLOCK), np.int64),
        np.empty((n_blocks, 5, BLOCK)),
        np.empty(n_blocks, np.int64),
        np.empty((n_blocks, BLOCK), np.int64),
        np.empty(n_blocks, np.int64),
    ]


def _doubled(array: np.ndarray) -> np.ndarray:
    bigger = np.empty((2 * array.shape[0], *array.shape[1:]), array.dtype)
    bigger[: array.shape[0]] = array
    return bigger


class CompiledTree(RootListedTree):
    """The tree of a compiled search: arrays plus the labels of the actions."""

    def __init__(self, arrays: list[np.ndarray], counters: np.ndarray, labels: Sequence[Hashable]) -> None:
        self.arrays = arrays
        self.counters = counters
        self.labels = labels

    @property
    def n_belief_nodes(self) -> int:
        return int(self.counters[N_BELIEF])

    @property
    def n_action_nodes(self) -> int:
        return int(self.counters[N_ACTION])

    def _root_lists(self) -> tuple[list[int], list[int], list[float], list[Hashable]]:
        bi, ai, av = self.arrays[0], self.arrays[2], self.arrays[3]
        n = self.n_action_nodes
        children = bi[0, BI_TRIED : BI_TRIED + bi[0, TRIED_N]].tolist()
        labels = [self.labels[a] for a in ai[:n, AN_ACT].tolist()]
        return children, ai[:n, AN_N].tolist(), av[:n].tolist(), labels

    def structure(self, lazy: bool = False) -> dict[str, Any]:
        """The tree's nodes without their particles: ``total_n``, ``tried``, ``n``, ``v``, ``a_labels``,
        ``generated`` (the arguments of :func:`ccsbench_core.planning.bounded_tree`); ``lazy``: ``tried``
        and ``generated`` read a node's children only when it is indexed (a bounded tree reads few)."""
        bi, ai, av = self.arrays[0], self.arrays[2], self.arrays[3]
        nb, na = self.n_belief_nodes, self.n_action_nodes
        tree = tuple(self.arrays)

        def tried(h: int) -> list[int]:
            return bi[h, BI_TRIED : BI_TRIED + bi[h, TRIED_N]].tolist()

        def generated(ha: int) -> list[int]:
            return [int(_kid(tree, ha, i)) for i in range(ai[ha, K_COUNT])]

        return {
            "total_n": bi[:nb, TOTAL_N].tolist(),
            "tried": LazySequence(tried, nb) if lazy else [tried(h) for h in range(nb)],
            "n": ai[:na, AN_N].tolist(),
            "v": av[:na].tolist(),
            "a_labels": [self.labels[a] for a in ai[:na, AN_ACT].tolist()],
            "generated": LazySequence(generated, na) if lazy else [generated(ha) for ha in range(na)],
        }

    def as_lists(self) -> dict[str, list[Any]]:
        """The tree in the generic :class:`~ccsbench_pomcpow.search.POMCPOWTree`'s list layout (fields
        ``total_n``, ``tried``, ``n``, ``v``, ``a_labels``, ``generated``, ``b_rewards``, ``b_cumw``)."""
        bi, pbf = self.arrays[0], self.arrays[5]
        tree = tuple(self.arrays)
        rewards, cumw = [], []
        for h in range(self.n_belief_nodes):
            slots = [_particle_at(tree, h, i) for i in range(bi[h, P_COUNT])] if h else []
            rewards.append([float(pbf[b, PB_REWARD, s]) for b, s in slots])
            cumw.append([float(pbf[b, PB_CUMW, s]) for b, s in slots])
        return self.structure() | {"b_rewards": rewards, "b_cumw": cumw}


def search_scalars(
    c: float,
    k_action: float,
    alpha_action: float,
    k_observation: float,
    alpha_observation: float,
    leaf_factor: float,
    action_pw: bool,
    repeat_obs: bool,
    max_depth: int,
) -> np.ndarray:
    """POMCPOW's parameters as the kernel reads them (leaf value factor · remaining capacity; 0 = zero)."""
    return np.array(
        [
            c, k_action, alpha_action, k_observation, alpha_observation, leaf_factor, float(action_pw),
            float(repeat_obs), float(max_depth), float(leaf_factor != 0.0),
        ]
    )  # fmt: skip


def grow_tree(
    model: CCSModel,
    belief: PackedBelief,
    scalars: np.ndarray,
    rng: np.random.Generator,
    queries: int | None,
    seconds: float | None,
    start: float,
    initial_nodes: int | None = None,
) -> tuple[CompiledTree, int, int, int]:
    """Grow a POMCPOW tree from ``belief`` until ``queries`` are done or the process CPU clock passes
    ``start + seconds`` (at least one query); returns (tree, queries, terminal root samples, depth).

    The arrays start with room for ``initial_nodes`` belief nodes (default: one per query, 4096 under a
    CPU budget alone) and double whenever a query could run out of room.
    """
    n_actions = len(model.labels)
    max_depth = int(scalars[S_MAX_DEPTH])
    expected = initial_nodes or (queries if queries is not None else 4096)
    arrays = _empty_tree(expected + 2, 4 * expected + 64, expected + 64, n_actions, model.obs_width)
    counters = np.zeros(8, np.int64)
    counters[N_BELIEF] = 1
    counters[UPOS] = UNIFORM_BLOCK  # empty: the first draw fetches a block, as uniform_stream does
    bi = arrays[0]
    bi[0, TOTAL_N], bi[0, TRIED_N], bi[0, POOL_N], bi[0, P_COUNT] = 0, 0, -1, 0
    ubuf = np.empty(UNIFORM_BLOCK)
    path = (np.empty(max_depth, np.int64), np.empty(max_depth, np.int64), np.empty(max_depth))
    actions = (belief.root_actions, model.pre, model.post)
    curves = belief.curves.as_tuple()
    limit = queries if queries is not None else int(np.iinfo(np.int64).max)
    deadline = start + seconds if seconds is not None else math.inf
    while True:
        target = limit if seconds is None else min(limit, int(counters[DONE]) + CLOCK_CHECK_QUERIES)
        status = grow(
            belief.model_arrays, curves, belief.root(), actions, scalars, tuple(arrays), counters, ubuf,
            *path, rng, target,
        )  # fmt: skip
        if status == NEED_ROOM:
            arrays = [_doubled(a) for a in arrays]
            continue
        if status == NO_LEGAL_ACTION:
            raise ValueError("pomdp.belief_actions: no legal action for a non-terminal state")
        if counters[DONE] >= limit or time.process_time() >= deadline:
            break
    tree = CompiledTree(arrays, counters, model.labels)
    return tree, int(counters[DONE]), int(counters[TERMINAL]), int(counters[DEEPEST])


@kernels.warm_up
def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel of this module: two tiny searches, one before
    and one after drilling, with the capacity leaf value."""
    pomdp = SpillpointPOMDP()
    model = CCSModel(pomdp)
    rng = np.random.default_rng(0)
    undrilled = pomdp.state_from_realization(0.1, 0.2, 0.2, 1.0)
    drilled = pomdp.gen(undrilled, Drill(0.5), rng)[0]
    scalars = search_scalars(20.0, 10.0, 0.5, 10.0, 0.3, 10.0, True, True, 5)
    for particles in ([undrilled, undrilled], [drilled, drilled]):
        grow_tree(model, PackedBelief(model, particles, None), scalars, rng, 20, None, 0.0)
