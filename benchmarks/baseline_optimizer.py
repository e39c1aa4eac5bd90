"""The paper's spillpoint method in plain Python and numpy, as a speed baseline (benchmarks only).

Corso et al. 2022 computed the plume with an optimizer, not in closed form. This module reimplements that
method, structure for structure, so the benchmarks can time it next to ``ccsbench_core.spillpoint``:

* segmentation per surface: each node's upslope neighbour is its highest neighbour when strictly higher
  (the right neighbour first on ties, as the original's neighbour order); spill regions are flooded from
  the maxima along those links; a region's spill edge is its inter-region edge with the highest min(h),
  and the region across that edge is the one it spills into; the regions of the two end nodes leak;
* the volume of a region below a level d is the area of the polygon bounded by the surface nodes of that
  region above d, the two crossings of the neighbouring segments with the line y = d, and that line
  (shoelace formula);
* the contact level of a partly full region is the minimiser of (V(d) - v)² over [spill level, top] by
  ``scipy.optimize.minimize_scalar(method="bounded")``. The original called Optim.jl's Brent method with
  rel_tol = 1e-2 and abs_tol = 1e-3, i.e. it stopped once |x - m| <= 2·tol - (b - a)/2 with
  tol = 1e-2·|x| + 1e-3. SciPy's bounded Brent stops on the same test with tol = xatol/3 (+ a negligible
  sqrt(eps)·|x|), so we pass xatol = 3·(1e-2·|d_mid| + 1e-3), d_mid the middle of the bracket;
* fill-spill: fill the injector's region; when full, move to the region it spills into; reaching a leaking
  region, everything else exits. When the next region is already full the two merge into one region
  below their shared saddle and the accounting restarts with the merged region (the original's defect
  that forgets lakes upstream of the merge; kept deliberately, it is what the paper ran).

Deviations from the original, where it would crash or use a wrong value: the merged region's upper bound
is the shared saddle height (the original indexed the height array by a region number); an injector in a
leaking region exits at once (as in ccsbench). ``region_of_injector`` follows the original's bracket rule.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

REL_TOL = 1e-2
ABS_TOL = 1e-3


@dataclass
class Mesh:
    """Segmentation of one surface: region of each node, region tops, spill edges and downstream regions."""

    x: np.ndarray
    h: np.ndarray
    region: np.ndarray
    top: dict[int, float]
    spill_edge: dict[int, tuple[int, int]]
    downstream: dict[int, int]
    leaking: frozenset[int]

    @classmethod
    def build(cls, x: np.ndarray, h: np.ndarray) -> Mesh:
        x, h = np.asarray(x, dtype=float), np.asarray(h, dtype=float)
        n = len(h)
        upslope = [-1] * n
        for i in range(n):
            neighbours = [j for j in (i + 1, i - 1) if 0 <= j < n]
            best = max(neighbours, key=lambda j: h[j])  # first of the highest: right before left
            if h[best] > h[i]:
                upslope[i] = best
        region = np.zeros(n, dtype=int)
        top: dict[int, float] = {}
        for label, peak in enumerate((i for i in range(n) if upslope[i] < 0), start=1):
            region[peak] = label
            top[label] = float(h[peak])
            stack = [peak]
            while stack:
                node = stack.pop()
                for j in (node - 1, node + 1):
                    if 0 <= j < n and upslope[j] == node and region[j] != label:
                        region[j] = label
                        stack.append(j)
        mesh = cls(x, h, region, top, {}, {}, frozenset({int(region[0]), int(region[-1])}))
        mesh.connect()
        return mesh

    def connect(self) -> None:
        """Spill edge (the inter-region edge with the highest min(h)) and downstream region per region."""
        self.spill_edge, self.downstream = {}, {}
        best: dict[int, float] = {}
        for i in range(len(self.h) - 1):
            a, b = int(self.region[i]), int(self.region[i + 1])
            if a == b:
                continue
            floor = min(self.h[i], self.h[i + 1])
            for own, other in ((a, b), (b, a)):
                if own not in best or floor > best[own]:
                    best[own] = floor
                    self.spill_edge[own] = (i, i + 1)
                    self.downstream[own] = other

    def spill_level(self, sr: int) -> float:
        i, j = self.spill_edge[sr]
        return float(min(self.h[i], self.h[j]))

    def merged(self, sr: int) -> Mesh:
        """The mesh with ``sr`` and the full region it spills into joined below their shared saddle."""
        other = self.downstream[sr]
        region = self.region.copy()
        region[region == other] = sr
        top = dict(self.top)
        top[sr] = self.spill_level(sr)
        mesh = Mesh(self.x, self.h, region, top, {}, {}, self.leaking)
        mesh.connect()
        return mesh


def polygon(mesh: Mesh, d: float, sr: int) -> np.ndarray:
    """Vertices of the wetted polygon of region ``sr`` above level d (closed along y = d)."""
    x, h = mesh.x, mesh.h
    inside = np.flatnonzero((h > d) & (mesh.region == sr))
    if inside.size == 0:
        return np.empty((0, 2))
    left, right = max(inside[0] - 1, 0), min(inside[-1] + 1, len(x) - 1)

    def crossing(i: int, j: int) -> tuple[float, float]:
        if h[j] == h[i]:
            return float(x[i]), d
        t = min(max((d - h[i]) / (h[j] - h[i]), 0.0), 1.0)
        return float(x[i] + t * (x[j] - x[i])), d

    first = crossing(left, left + 1) if left < inside[0] else (float(x[left]), d)
    last = crossing(right - 1, right) if right > inside[-1] else (float(x[right]), d)
    return np.array([first, *zip(x[inside], h[inside], strict=True), last])


def polygon_area(points: np.ndarray) -> float:
    """Shoelace area of a closed polygon."""
    if len(points) < 3:
        return 0.0
    px, py = points[:, 0], points[:, 1]
    return 0.5 * abs(float(np.dot(px, np.roll(py, -1)) - np.dot(py, np.roll(px, -1))))


def region_volume(mesh: Mesh, d: float, sr: int) -> float:
    return polygon_area(polygon(mesh, d, sr))


def depth(mesh: Mesh, sr: int, volume: float) -> float:
    """Contact level of region ``sr`` holding ``volume`` (pore area), by bounded scalar minimisation."""
    lo, hi = mesh.spill_level(sr), mesh.top[sr]
    if lo >= hi:
        return lo
    xatol = 3.0 * (REL_TOL * abs(0.5 * (lo + hi)) + ABS_TOL)
    result = minimize_scalar(
        lambda d: (region_volume(mesh, d, sr) - volume) ** 2,
        bounds=(lo, hi),
        method="bounded",
        options={"xatol": xatol},
    )
    return float(result.x)


def region_of_injector(mesh: Mesh, x_inj: float) -> int:
    """Of the nodes bracketing x_inj (first node with x > x_inj, the one before) the higher's region."""
    right = int(np.argmax(mesh.x > x_inj))
    left = right - 1
    return int(mesh.region[right] if mesh.h[right] >= mesh.h[left] else mesh.region[left])


@dataclass(frozen=True)
class BaselinePlume:
    trapped: float
    exited: float
    polygons: tuple[np.ndarray, ...]

    def polygon_volume(self, porosity: float) -> float:
        """CO2 volume of the plume's polygons (differs from ``trapped`` by the optimizer's tolerance)."""
        return porosity * sum(polygon_area(p) for p in self.polygons)


def inject(x: np.ndarray, h: np.ndarray, x_inj: float, volume: float, porosity: float) -> BaselinePlume:
    """Trapped and exited CO2 after injecting ``volume`` at ``x_inj``, by the paper's method."""
    mesh = Mesh.build(x, h)
    sr = region_of_injector(mesh, x_inj)
    if sr in mesh.leaking:
        return BaselinePlume(0.0, volume, ())
    v = volume / porosity
    trapped, filled, polygons = 0.0, [], []
    while trapped < v:
        remaining = v - trapped
        full_polygon = polygon(mesh, mesh.spill_level(sr), sr)
        full = polygon_area(full_polygon)
        if full > remaining:
            polygons.append(polygon(mesh, depth(mesh, sr, remaining), sr))
            return BaselinePlume(porosity * v, 0.0, tuple(polygons))
        trapped += full
        polygons.append(full_polygon)
        filled.append(sr)
        nxt = mesh.downstream[sr]
        if nxt in mesh.leaking:
            return BaselinePlume(porosity * trapped, porosity * (v - trapped), tuple(polygons))
        if nxt in filled:
            mesh = mesh.merged(sr)
            trapped, filled, polygons = 0.0, [], []
        else:
            sr = nxt
    return BaselinePlume(porosity * trapped, 0.0, tuple(polygons))


def capacity(x: np.ndarray, h: np.ndarray, x_inj: float, porosity: float) -> float:
    """The volume the paper's method traps before the first exit (inject far more than fits)."""
    x = np.asarray(x, dtype=float)
    h = np.asarray(h, dtype=float)
    big = 10.0 * porosity * (x[-1] - x[0]) * (h.max() - h.min()) + 1.0
    return inject(x, h, x_inj, big, porosity).trapped
