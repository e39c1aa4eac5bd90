"""Compiled kernels of the exact spillpoint model (numba).

Conventions (see ``ccsbench_core.spillpoint`` for the model):

* h is the top surface, CO2 is buoyant and pools *under* local maxima of h;
* a lake is described by its bounding nodes ``a < b`` (the floor nodes of its outer saddles, or the domain
  ends) and its CO2-water contact level ``d``; it holds the area A(d) = ∫_{x_a}^{x_b} max(h - d, 0) dx;
* for d above the lake's spill level, {h > d} inside [x_a, x_b] is one interval, so A is the lake's area.

On each linear segment A is quadratic in d, so A is piecewise quadratic with breakpoints at node heights;
inside a bracket (d_j, d_{j+1}) free of node heights, with t = d_{j+1} - d,
    A(d) = A(d_{j+1}) + W·t + C·t²/2,
where W is the width of {h > d} just below d_{j+1} and C = Σ dx/|dh| over the segments crossing the bracket.
Inverting a target area is then a quadratic with the numerically stable root t = 2ΔA / (W + sqrt(W² + 2CΔA)).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

EXIT_LEFT = -1
EXIT_RIGHT = 1


@njit(cache=True, inline="always")
def _segment_area(x0, x1, h0, h1, d):
    """∫ max(h - d, 0) dx over one linear segment."""
    dx = x1 - x0
    lo = min(h0, h1)
    hi = max(h0, h1)
    if lo >= d:
        return dx * (0.5 * (h0 + h1) - d)
    if hi <= d:
        return 0.0
    return dx * (hi - d) * (hi - d) / (2.0 * (hi - lo))


@njit(cache=True)
def area_above(x, h, a, b, d):
    """A(d) = ∫_{x_a}^{x_b} max(h - d, 0) dx."""
    total = 0.0
    for i in range(a, b):
        total += _segment_area(x[i], x[i + 1], h[i], h[i + 1], d)
    return total


@njit(cache=True)
def _bracket_width_and_curvature(x, h, a, b, d_low, d_high):
    """W = |{h > d}| just below d_high and C = -dW/dd, in a bracket (d_low, d_high) free of node heights."""
    width = 0.0
    curvature = 0.0
    for i in range(a, b):
        lo = min(h[i], h[i + 1])
        hi = max(h[i], h[i + 1])
        dx = x[i + 1] - x[i]
        if lo >= d_high:
            width += dx
        elif lo <= d_low and hi >= d_high:
            width += dx * (hi - d_high) / (hi - lo)
            curvature += dx / (hi - lo)
    return width, curvature


@njit(cache=True, inline="always")
def _solve_in_bracket(area_high, width, curvature, d_low, d_high, target):
    """The level d in [d_low, d_high] with A(d) = target, given A(d_high), W and C of the bracket."""
    delta = target - area_high
    if delta <= 0.0:
        return d_high
    denominator = width + math.sqrt(width * width + 2.0 * curvature * delta)
    if denominator <= 0.0:
        return d_high
    level = d_high - 2.0 * delta / denominator
    return max(level, d_low)


@njit(cache=True)
def _breakpoints(h, a, b, d_low, d_high):
    """Sorted distinct levels {d_low, d_high} ∪ {h_i in (d_low, d_high) : a <= i <= b}."""
    inner = np.empty(b - a + 1)
    count = 0
    for i in range(a, b + 1):
        if d_low < h[i] < d_high:
            inner[count] = h[i]
            count += 1
    inner = np.sort(inner[:count])
    levels = np.empty(count + 2)
    levels[0] = d_low
    m = 1
    for k in range(count):
        if inner[k] > levels[m - 1]:
            levels[m] = inner[k]
            m += 1
    if d_high > levels[m - 1]:
        levels[m] = d_high
        m += 1
    return levels[:m]


@njit(cache=True)
def invert_area(x, h, a, b, d_low, d_high, target):
    """Level d in [d_low, d_high] with A(d) = target, for A(d_high) <= target <= A(d_low).

    O(m log m) for a lake of m nodes: bisect the breakpoints, then one closed-form quadratic root.
    """
    levels = _breakpoints(h, a, b, d_low, d_high)
    lo = 0
    hi = levels.shape[0] - 1
    if hi == 0:
        return d_high
    # invariant: A(levels[lo]) >= target >= A(levels[hi])
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if area_above(x, h, a, b, levels[mid]) >= target:
            lo = mid
        else:
            hi = mid
    area_high = area_above(x, h, a, b, levels[hi])
    width, curvature = _bracket_width_and_curvature(x, h, a, b, levels[lo], levels[hi])
    return _solve_in_bracket(area_high, width, curvature, levels[lo], levels[hi], target)


@njit(cache=True)
def spill_regions(h, region_of_node, peak, left_node, right_node):
    """Segment the surface into spill regions; returns their number R.

    Each node's upslope neighbour is its higher neighbour when strictly higher than itself (equal higher
    neighbours: the left one); nodes with no strictly higher neighbour are local maxima (a flat top of k
    nodes gives k regions of zero capacity that merge at once). A region is the basin of attraction of one
    maximum, a run of consecutive nodes. Between regions r and r+1 the floor node is the lower of the two
    nodes of the connecting edge (equal: the left one). ``left_node``/``right_node`` are a region's bounding
    floor nodes, the domain ends for the outermost regions.
    """
    n = h.shape[0]
    up = np.empty(n, np.int64)
    for i in range(n):
        best = i
        best_h = h[i]
        if i > 0 and h[i - 1] > best_h:
            best = i - 1
            best_h = h[i - 1]
        if i < n - 1 and h[i + 1] > best_h:
            best = i + 1
        up[i] = best
    first_node = np.empty(n, np.int64)
    count = 0
    previous_root = -1
    for i in range(n):
        j = i
        while up[j] != j:
            j = up[j]
        if j != previous_root:
            peak[count] = j
            first_node[count] = i
            count += 1
            previous_root = j
        region_of_node[i] = count - 1
    left_node[0] = 0
    right_node[count - 1] = n - 1
    for r in range(count - 1):
        first = first_node[r + 1]
        floor = first - 1 if h[first - 1] <= h[first] else first
        right_node[r] = floor
        left_node[r + 1] = floor
    return count


@njit(cache=True)
def injector_node(x, h, x_inj):
    """Of the two nodes bracketing x_inj (last node with x <= x_inj, next node) the higher; tie: the left."""
    i = np.searchsorted(x, x_inj, side="right") - 1
    i = min(max(i, 0), x.shape[0] - 2)
    return i if h[i] >= h[i + 1] else i + 1


@njit(cache=True)
def fill_sequence(
    x,
    h,
    x_inj,
    seg_a,
    seg_b,
    seg_top,
    seg_end,
    seg_area0,
    seg_cum0,
    seg_cum1,
    seg_head,
    lake_a,
    lake_b,
    lake_level,
    lake_parent,
):
    """Exact fill-spill-merge sequence of a surface and injector; returns (segments, exit side).

    Segment k: the active lake with bounding nodes (seg_a, seg_b) fills from level seg_top (holding area
    seg_area0) down to its spill level seg_end, while the cumulative injected area (pore volume) goes from
    seg_cum0 to seg_cum1; seg_head is the top of the linked list (lake_* arrays, lake_parent links) of the
    full lakes upstream, each at its spill level. Lakes that filled upstream stay full: a merge joins the
    active lake only with the lake it spills back into. After the last segment all further CO2 exits on
    ``exit side`` (EXIT_LEFT or EXIT_RIGHT). Output arrays need room for 2·n entries.
    """
    n = h.shape[0]
    region_of_node = np.empty(n, np.int64)
    peak = np.empty(n, np.int64)
    left_node = np.empty(n, np.int64)
    right_node = np.empty(n, np.int64)
    n_regions = spill_regions(h, region_of_node, peak, left_node, right_node)
    r_inj = region_of_node[injector_node(x, h, x_inj)]

    # chain of full lakes as a stack of region ranges (parallel to the linked list of lake records)
    stack_lo = np.empty(n_regions, np.int64)
    stack_hi = np.empty(n_regions, np.int64)
    depth = 0
    head = -1
    n_lakes = 0

    r_lo = r_inj
    r_hi = r_inj
    level = h[peak[r_inj]]
    area0 = 0.0
    cumulative = 0.0
    k = 0
    while True:
        a = left_node[r_lo]
        b = right_node[r_hi]
        floor_left = h[a]
        floor_right = h[b]
        spill_left = floor_left >= floor_right
        spill = floor_left if spill_left else floor_right
        spill = min(spill, level)
        area1 = area_above(x, h, a, b, spill)
        seg_a[k] = a
        seg_b[k] = b
        seg_top[k] = level
        seg_end[k] = spill
        seg_area0[k] = area0
        seg_cum0[k] = cumulative
        cumulative += max(area1 - area0, 0.0)
        seg_cum1[k] = cumulative
        seg_head[k] = head
        k += 1
        if spill_left:
            if r_lo == 0:
                return k, EXIT_LEFT
            target = r_lo - 1
        else:
            if r_hi == n_regions - 1:
                return k, EXIT_RIGHT
            target = r_hi + 1
        if depth > 0 and stack_lo[depth - 1] <= target <= stack_hi[depth - 1]:
            # the lake we spill into is the full lake that spilled into us: merge below the saddle
            depth -= 1
            r_lo = min(r_lo, stack_lo[depth])
            r_hi = max(r_hi, stack_hi[depth])
            head = lake_parent[head]
            level = spill
            area0 = area_above(x, h, left_node[r_lo], right_node[r_hi], spill)
        else:
            stack_lo[depth] = r_lo
            stack_hi[depth] = r_hi
            depth += 1
            lake_a[n_lakes] = a
            lake_b[n_lakes] = b
            lake_level[n_lakes] = spill
            lake_parent[n_lakes] = head
            head = n_lakes
            n_lakes += 1
            r_lo = target
            r_hi = target
            level = h[peak[target]]
            area0 = 0.0


@njit(cache=True)
def interpolate(x, h, xq):
    """Piecewise-linear h at xq (xq inside [x_0, x_{n-1}])."""
    i = np.searchsorted(x, xq, side="right") - 1
    i = min(max(i, 0), x.shape[0] - 2)
    w = (xq - x[i]) / (x[i + 1] - x[i])
    return h[i] + w * (h[i + 1] - h[i])


@njit(cache=True)
def _thickness(x, h, top_q, xq, a, b, level):
    if x[a] <= xq <= x[b] and top_q > level:
        return top_q - level
    return 0.0


@njit(cache=True)
def thickness_at(x, h, k, level, seg_a, seg_b, seg_head, lake_a, lake_b, lake_level, lake_parent, xq, out):
    """CO2 column thickness at the points xq: the active lake of segment k at ``level`` plus the full
    lakes upstream of it."""
    for q in range(xq.shape[0]):
        top_q = interpolate(x, h, xq[q])
        t = _thickness(x, h, top_q, xq[q], seg_a[k], seg_b[k], level)
        j = seg_head[k]
        while j >= 0:
            t = max(t, _thickness(x, h, top_q, xq[q], lake_a[j], lake_b[j], lake_level[j]))
            j = lake_parent[j]
        out[q] = t


@njit(cache=True)
def active_segment(area, nseg, seg_cum1):
    """Index of the segment that receives the cumulative pore volume ``area`` (nseg when it exceeds
    the capacity)."""
    return np.searchsorted(seg_cum1[:nseg], area, side="left")


@njit(cache=True)
def level_direct(x, h, area, nseg, seg_a, seg_b, seg_top, seg_end, seg_area0, seg_cum0, seg_cum1):
    """(segment, contact level) of the active lake after a cumulative pore volume ``area``."""
    k = active_segment(area, nseg, seg_cum1)
    if k >= nseg:
        return nseg - 1, seg_end[nseg - 1]
    if area >= seg_cum1[k]:  # exactly full: the spill level itself, not a rounding of it
        return k, seg_end[k]
    target = seg_area0[k] + (area - seg_cum0[k])
    return k, invert_area(x, h, seg_a[k], seg_b[k], seg_end[k], seg_top[k], target)


@njit(cache=True)
def tabulate(x, h, nseg, seg_a, seg_b, seg_top, seg_end):
    """Breakpoint tables of every segment for O(log n) inversion.

    Segment k owns entries offsets[k] .. offsets[k+1]-1: ascending levels from seg_end to seg_top, the
    area A at each level, and for entry j > offsets[k] the W and C of the bracket (levels[j-1], levels[j]).
    """
    offsets = np.empty(nseg + 1, np.int64)
    total = 0
    for k in range(nseg):
        offsets[k] = total
        total += _breakpoints(h, seg_a[k], seg_b[k], seg_end[k], seg_top[k]).shape[0]
    offsets[nseg] = total
    levels = np.empty(total)
    areas = np.empty(total)
    widths = np.zeros(total)
    curvatures = np.zeros(total)
    for k in range(nseg):
        a = seg_a[k]
        b = seg_b[k]
        lv = _breakpoints(h, a, b, seg_end[k], seg_top[k])
        base = offsets[k]
        for j in range(lv.shape[0]):
            levels[base + j] = lv[j]
            areas[base + j] = area_above(x, h, a, b, lv[j])
            if j > 0:
                w, c = _bracket_width_and_curvature(x, h, a, b, lv[j - 1], lv[j])
                widths[base + j] = w
                curvatures[base + j] = c
    return offsets, levels, areas, widths, curvatures


@njit(cache=True)
def level_tabulated(
    area, nseg, seg_end, seg_area0, seg_cum0, seg_cum1, offsets, levels, areas, widths, curvatures
):
    """(segment, contact level) after a cumulative pore volume ``area``, in O(log n) from the tables."""
    k = active_segment(area, nseg, seg_cum1)
    if k >= nseg:
        return nseg - 1, seg_end[nseg - 1]
    if area >= seg_cum1[k]:  # exactly full: the spill level itself, not a rounding of it
        return k, seg_end[k]
    target = seg_area0[k] + (area - seg_cum0[k])
    lo = offsets[k]
    hi = offsets[k + 1] - 1
    if hi == lo:
        return k, levels[hi]
    # areas decrease with the level: find the bracket with areas[lo] >= target >= areas[hi]
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if areas[mid] >= target:
            lo = mid
        else:
            hi = mid
    level = _solve_in_bracket(areas[hi], widths[hi], curvatures[hi], levels[lo], levels[hi], target)
    return k, level


@njit(cache=True)
def _workspace(n):
    """Output arrays of :func:`fill_sequence` for a surface of n nodes (room for 2·n segments and lakes)."""
    m = 2 * n
    ints, floats = np.int64, np.float64
    return (
        np.empty(m, ints), np.empty(m, ints), np.empty(m, floats), np.empty(m, floats), np.empty(m, floats),
        np.empty(m, floats), np.empty(m, floats), np.empty(m, ints), np.empty(m, ints), np.empty(m, ints),
        np.empty(m, floats), np.empty(m, ints),
    )  # fmt: skip


@njit(cache=True)
def capacity_batch(x, H, x_inj, out_capacity, out_side):
    """Pore capacity (area before any exit) and exit side of each surface (rows of H)."""
    workspace = _workspace(x.shape[0])
    seg_cum1 = workspace[6]
    for row in range(H.shape[0]):
        nseg, side = fill_sequence(x, H[row], x_inj[row], *workspace)
        out_capacity[row] = seg_cum1[nseg - 1]
        out_side[row] = side


@njit(cache=True)
def observe_batch(x, H, x_inj, areas, xq, out_capacity, out_side, out_top, out_thickness):
    """For each surface (row of H) and each cumulative pore volume areas[row, t]: the thickness at xq.

    Fills out_capacity[row], out_side[row], out_top[row, q] (h at xq) and out_thickness[row, t, q].
    """
    workspace = _workspace(x.shape[0])
    (seg_a, seg_b, seg_top, seg_end, seg_area0, seg_cum0, seg_cum1, seg_head,
     lake_a, lake_b, lake_level, lake_parent) = workspace  # fmt: skip
    for row in range(H.shape[0]):
        h = H[row]
        nseg, side = fill_sequence(x, h, x_inj[row], *workspace)
        out_capacity[row] = seg_cum1[nseg - 1]
        out_side[row] = side
        for q in range(xq.shape[0]):
            out_top[row, q] = interpolate(x, h, xq[q])
        for t in range(areas.shape[1]):
            k, level = level_direct(
                x, h, areas[row, t], nseg, seg_a, seg_b, seg_top, seg_end, seg_area0, seg_cum0, seg_cum1
            )
            thickness_at(
                x,
                h,
                k,
                level,
                seg_a,
                seg_b,
                seg_head,
                lake_a,
                lake_b,
                lake_level,
                lake_parent,
                xq,
                out_thickness[row, t],
            )


@njit(cache=True)
def build(x, h, x_inj):
    """Fill sequence of one surface and injector, trimmed: (segment arrays..., lake arrays..., side)."""
    workspace = _workspace(x.shape[0])
    (seg_a, seg_b, seg_top, seg_end, seg_area0, seg_cum0, seg_cum1, seg_head,
     lake_a, lake_b, lake_level, lake_parent) = workspace  # fmt: skip
    nseg, side = fill_sequence(x, h, x_inj, *workspace)
    n_lakes = 0
    for k in range(nseg):
        n_lakes = max(n_lakes, seg_head[k] + 1)
    return (
        seg_a[:nseg].copy(),
        seg_b[:nseg].copy(),
        seg_top[:nseg].copy(),
        seg_end[:nseg].copy(),
        seg_area0[:nseg].copy(),
        seg_cum0[:nseg].copy(),
        seg_cum1[:nseg].copy(),
        seg_head[:nseg].copy(),
        lake_a[:n_lakes].copy(),
        lake_b[:n_lakes].copy(),
        lake_level[:n_lakes].copy(),
        lake_parent[:n_lakes].copy(),
        side,
    )


@njit(cache=True)
def observe_points(
    x, h, area, seg_a, seg_b, seg_end, seg_area0, seg_cum0, seg_cum1, seg_head, lake_a, lake_b, lake_level,
    lake_parent, offsets, levels, areas, widths, curvatures, xq, out_top, out_thickness,
):  # fmt: skip
    """Top height and CO2 thickness at the points xq after a cumulative pore volume ``area``, in one call
    (the sensor model of the CCS POMDP: O(log n) for the level, O(#lakes) per point)."""
    nseg = seg_a.shape[0]
    k, level = level_tabulated(
        area, nseg, seg_end, seg_area0, seg_cum0, seg_cum1, offsets, levels, areas, widths, curvatures
    )
    thickness_at(
        x, h, k, level, seg_a, seg_b, seg_head, lake_a, lake_b, lake_level, lake_parent, xq, out_thickness
    )
    for q in range(xq.shape[0]):
        out_top[q] = interpolate(x, h, xq[q])


# ---------------------------------------------------------------------------------------------------------
# lean one-shot queries: validation, fill sequence, level and lakes in one call, no tables

SURFACE_OK = 0
X_NOT_FINITE = 1
X_NOT_INCREASING = 2
H_NOT_FINITE = 3
INJECTOR_OUTSIDE = 4


@njit(cache=True)
def check_surface(x, h, x_inj):
    """0 when x is finite and strictly increasing, h finite and x_0 < x_inj < x_{n-1}; else the code of
    the first violated condition (checked in that order)."""
    n = x.shape[0]
    for i in range(n):
        if not math.isfinite(x[i]):
            return X_NOT_FINITE
    for i in range(n - 1):
        if not x[i + 1] > x[i]:
            return X_NOT_INCREASING
    for i in range(n):
        if not math.isfinite(h[i]):
            return H_NOT_FINITE
    if not x[0] < x_inj < x[n - 1]:
        return INJECTOR_OUTSIDE
    return SURFACE_OK


@njit(cache=True)
def _add_lake(x, h, a, b, level, full, out, count):
    """Append the lake (x_left, x_right, level, area, full) of nodes a..b at ``level`` to out[count]
    unless it holds no area or is narrower than the resolution of x; returns the new count."""
    area = area_above(x, h, a, b, level)
    if area <= 0.0:
        return count
    first = -1
    last = -1
    for i in range(a, b):
        if max(h[i], h[i + 1]) > level:
            if first < 0:
                first = i
            last = i
    if h[first] >= level:
        left = x[first]
    else:
        left = x[first] + (level - h[first]) / (h[first + 1] - h[first]) * (x[first + 1] - x[first])
    if h[last + 1] >= level:
        right = x[last + 1]
    else:
        right = x[last] + (level - h[last]) / (h[last + 1] - h[last]) * (x[last + 1] - x[last])
    if right <= left:
        return count
    out[count, 0] = left
    out[count, 1] = right
    out[count, 2] = level
    out[count, 3] = area
    out[count, 4] = 1.0 if full else 0.0
    return count + 1


@njit(cache=True)
def plume_one(x, h, x_inj, volume, porosity, lakes):
    """The plume of one surface after a cumulative CO2 ``volume`` (the lean ``inject``).

    Returns (code, trapped, exited, exit side, number of lakes); code is :func:`check_surface`'s and
    nothing else is computed unless it is 0. The lakes, sorted by x_left (stably), go to the rows of
    ``lakes`` (x_left, x_right, level, area, full), which needs n + 1 rows. The same arithmetic as
    ``FillCurve(x, h, x_inj).plume(volume, porosity)``: the level by :func:`level_direct`, which equals
    the tabulated one (same breakpoints, areas and bracket).
    """
    code = check_surface(x, h, x_inj)
    if code != SURFACE_OK:
        return code, 0.0, 0.0, 0, 0
    (seg_a, seg_b, seg_top, seg_end, seg_area0, seg_cum0, seg_cum1, seg_head,
     lake_a, lake_b, lake_level, lake_parent) = workspace = _workspace(x.shape[0])  # fmt: skip
    nseg, side = fill_sequence(x, h, x_inj, *workspace)
    k, level = level_direct(
        x, h, volume / porosity, nseg, seg_a, seg_b, seg_top, seg_end, seg_area0, seg_cum0, seg_cum1
    )
    capacity = porosity * seg_cum1[nseg - 1]
    trapped = capacity if capacity < volume else volume  # Python's min(volume, capacity)
    exited = volume - trapped
    full_active = exited > 0 or level <= seg_end[k]
    count = _add_lake(x, h, seg_a[k], seg_b[k], level, full_active, lakes, 0)
    j = seg_head[k]
    while j >= 0:
        count = _add_lake(x, h, lake_a[j], lake_b[j], lake_level[j], True, lakes, count)
        j = lake_parent[j]
    for i in range(1, count):  # stable insertion sort by x_left
        m = i
        while m > 0 and lakes[m - 1, 0] > lakes[m, 0]:
            for f in range(5):
                lakes[m - 1, f], lakes[m, f] = lakes[m, f], lakes[m - 1, f]
            m -= 1
    return code, trapped, exited, side, count


@njit(cache=True)
def capacity_one(x, h, x_inj):
    """(code, pore capacity) of one surface and injector (the lean ``capacity``); see :func:`plume_one`."""
    code = check_surface(x, h, x_inj)
    if code != SURFACE_OK:
        return code, 0.0
    workspace = _workspace(x.shape[0])
    nseg, _ = fill_sequence(x, h, x_inj, *workspace)
    return code, workspace[6][nseg - 1]


@njit(cache=True)
def observe_packed(x, h, area, nseg, nlake, ints, floats, xq, out_top, out_thickness):
    """:func:`observe_points` on a fill curve packed into one int and one float array (fewer arguments
    to unbox per call: the sensor model is called millions of times by planners).

    ``ints`` = seg_a, seg_b, seg_head (nseg each), lake_a, lake_b, lake_parent (nlake each), offsets
    (nseg + 1); ``floats`` = seg_end, seg_area0, seg_cum0, seg_cum1 (nseg each), lake_level (nlake), then
    the table columns levels, areas, widths, curvatures (equal lengths).
    """
    s, m = nseg, nlake
    lk = 3 * s
    ntab = (floats.shape[0] - 4 * s - m) // 4
    t = 4 * s + m
    observe_points(
        x, h, area, ints[0:s], ints[s : 2 * s], floats[0:s], floats[s : 2 * s], floats[2 * s : 3 * s],
        floats[3 * s : 4 * s], ints[2 * s : 3 * s], ints[lk : lk + m], ints[lk + m : lk + 2 * m],
        floats[4 * s : 4 * s + m], ints[lk + 2 * m : lk + 3 * m], ints[lk + 3 * m : lk + 3 * m + s + 1],
        floats[t : t + ntab], floats[t + ntab : t + 2 * ntab], floats[t + 2 * ntab : t + 3 * ntab],
        floats[t + 3 * ntab : t + 4 * ntab], xq, out_top, out_thickness,
    )  # fmt: skip
