"""An independent reference model of the spillpoint physics, written without the kernels' fill sequence.

It answers a few questions in closed form, from definitions only, so the physics kit can check an
implementation against something that does not share its bookkeeping (plain Python, no numba, no hypothesis):

* the area above a level over a piecewise-linear surface (exact per-segment integrals);
* the capacity, the exit side and the CO2 thickness profile *at the moment CO2 first exits*, from the
  path-minimum characterisation below;
* the saddles a full lake can stand at;
* a brute-force bisection of A(d) = target;
* the exact integral of a piecewise-linear function given at its breakpoints;
* the pore area of a lake from its geometry alone (interval and level).

Path-minimum characterisation (1D fill-spill-merge, one injector). Let p be the local maximum the CO2 rises
to: the injector node (of the two nodes bracketing x_inj the higher, ties to the left) followed upslope,
each node climbing to its strictly higher neighbour (the higher one, ties to the left). To leave the domain
on the left the CO2 must get below every node between p and x_0, i.e. down to m_L = min_{j <= p} h_j; on the
right down to m_R = min_{j >= p} h_j. Contact levels only go down while CO2 is added, so the first end
reached is the one with the higher path minimum: the exit side is right if m_R > m_L, else left (a tie
spills left, the documented rule). At the moment of first exit, say on the right:

* every point y >= x_p lies in a lake that has filled and spilled toward the exit, and that lake's contact
  level is the deepest point it must cross on the way out: l(y) = min_{z in [y, x_end]} h(z); on the
  segment [x_j, x_j+1] this is min(h(y), M_j+1) with M_j+1 = min_{i > j} h_i, so the thickness there is
  max(h(y) - M_j+1, 0);
* points y < x_p are wet only if they belong to the injector's own lake, at level L = m_R: the connected
  set of {h > L} around x_p; walking left from p through nodes with h >= L (a saddle exactly at L is
  crossed, because a lake with two equal saddles spills left); on the left-exit side the mirror image,
  walking right through nodes with h > L.

The capacity (pore area) is the integral of that thickness profile.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "area_above",
    "bisect_level",
    "capacity_at_exit",
    "exit_side",
    "injector_peak",
    "integrate_piecewise_linear",
    "interp",
    "is_saddle_node",
    "segment_area",
    "thickness_at_exit",
    "wetted_area",
]


def segment_area(x0: float, x1: float, h0: float, h1: float, d: float) -> float:
    """∫_{x0}^{x1} max(h(x) - d, 0) dx for the linear h from (x0, h0) to (x1, h1), exactly."""
    dx = x1 - x0
    lo, hi = min(h0, h1), max(h0, h1)
    if lo >= d:
        return dx * (0.5 * (h0 + h1) - d)
    if hi <= d:
        return 0.0
    # only a triangle of height hi - d and base dx·(hi - d)/(hi - lo) is above d
    return dx * (hi - d) ** 2 / (2.0 * (hi - lo))


def area_above(x: np.ndarray, h: np.ndarray, a: int, b: int, d: float) -> float:
    """A(d) = ∫_{x_a}^{x_b} max(h - d, 0) dx, summed with math.fsum."""
    return math.fsum(segment_area(x[i], x[i + 1], h[i], h[i + 1], d) for i in range(a, b))


def interp(x: np.ndarray, h: np.ndarray, y: float) -> float:
    """h at y by linear interpolation on the segment containing y."""
    i = min(max(int(np.searchsorted(x, y, side="right")) - 1, 0), len(x) - 2)
    w = (y - x[i]) / (x[i + 1] - x[i])
    return float(h[i] + w * (h[i + 1] - h[i]))


def injector_peak(x: np.ndarray, h: np.ndarray, x_inj: float) -> int:
    """The local maximum the injected CO2 rises to (bracket rule, then upslope with left ties)."""
    n = len(x)
    i = min(max(int(np.searchsorted(x, x_inj, side="right")) - 1, 0), n - 2)
    p = i if h[i] >= h[i + 1] else i + 1
    while True:
        best = p
        if p > 0 and h[p - 1] > h[best]:
            best = p - 1
        if p < n - 1 and h[p + 1] > h[best]:
            best = p + 1
        if best == p:
            return p
        p = best


def exit_side(x: np.ndarray, h: np.ndarray, x_inj: float) -> str:
    """'left' or 'right': the side with the higher path minimum from the injector's peak (tie: left)."""
    p = injector_peak(x, h, x_inj)
    return "right" if h[p:].min() > h[: p + 1].min() else "left"


def _wet_segments_at_exit(x: np.ndarray, h: np.ndarray, x_inj: float) -> list[tuple[int, float | None]]:
    """Segments [j, j+1] wet at the first exit, each with its constant clip level, or None where the
    clip level is min(h(y), M_j+1) (the exit-side rule)."""
    n = len(x)
    p = injector_peak(x, h, x_inj)
    side = exit_side(x, h, x_inj)
    h_work = h if side == "right" else h[::-1]
    q = p if side == "right" else n - 1 - p
    level = float(h_work[q:].min())
    segments: list[tuple[int, float | None]] = [(j, None) for j in range(q, n - 1)]
    j = q
    crosses = (lambda v: v >= level) if side == "right" else (lambda v: v > level)
    while j > 0 and crosses(h_work[j]):
        segments.append((j - 1, level))
        j -= 1
    if side == "right":
        return segments
    return [(n - 2 - j, clip) for j, clip in segments]


def capacity_at_exit(x: np.ndarray, h: np.ndarray, x_inj: float) -> tuple[float, str]:
    """(pore capacity, exit side) from the path-minimum characterisation."""
    side = exit_side(x, h, x_inj)
    total = []
    for j, clip in _wet_segments_at_exit(x, h, x_inj):
        if clip is None:
            beyond = h[j + 1 :] if side == "right" else h[: j + 1]
            clip = float(beyond.min())
        total.append(segment_area(x[j], x[j + 1], h[j], h[j + 1], clip))
    return math.fsum(total), side


def thickness_at_exit(x: np.ndarray, h: np.ndarray, x_inj: float, points: np.ndarray) -> np.ndarray:
    """CO2 thickness at ``points`` at the moment of first exit (0 where dry)."""
    side = exit_side(x, h, x_inj)
    clips = dict(_wet_segments_at_exit(x, h, x_inj))
    out = np.zeros(len(points))
    for q, y in enumerate(points):
        top = interp(x, h, y)
        i = min(max(int(np.searchsorted(x, y, side="right")) - 1, 0), len(x) - 2)
        # a point on a node belongs to both neighbouring segments: take the wetter one
        candidates = [i] + ([i - 1] if y == x[i] and i > 0 else [])
        best = 0.0
        for j in candidates:
            if j not in clips:
                continue
            clip = clips[j]
            if clip is None:
                beyond = h[j + 1 :] if side == "right" else h[: j + 1]
                clip = float(beyond.min())
            best = max(best, top - clip)
        out[q] = best
    return out


def is_saddle_node(h: np.ndarray, j: int) -> bool:
    """A node a full lake can stand at: a domain end or a (non-strict) local minimum of h."""
    if j in (0, len(h) - 1):
        return True
    return bool(h[j] <= h[j - 1] and h[j] <= h[j + 1])


def bisect_level(x: np.ndarray, h: np.ndarray, a: int, b: int, lo: float, hi: float, target: float) -> float:
    """The level d in [lo, hi] with A(d) = target by bisection (A is non-increasing in d), to the last bit."""
    for _ in range(2000):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        if area_above(x, h, a, b, mid) >= target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def integrate_piecewise_linear(points: np.ndarray, values: np.ndarray) -> float:
    """∫ f for f linear between consecutive sorted ``points`` (trapezoid rule, exact for such f)."""
    return math.fsum(
        0.5 * (values[i] + values[i + 1]) * (points[i + 1] - points[i]) for i in range(len(points) - 1)
    )


def wetted_area(x: np.ndarray, h: np.ndarray, x_left: float, x_right: float, level: float) -> float:
    """∫_{x_left}^{x_right} max(h - level, 0) dx: a lake's pore area from its interval and level alone."""
    inner = (x > x_left) & (x < x_right)
    px = np.concatenate([[x_left], x[inner], [x_right]])
    ph = np.concatenate([[interp(x, h, x_left)], h[inner], [interp(x, h, x_right)]])
    return math.fsum(segment_area(px[i], px[i + 1], ph[i], ph[i + 1], level) for i in range(len(px) - 1))
