"""Fill-spill-merge of CO2 under one surface (:class:`FillCurve`, :func:`inject`, :func:`capacity`) and
under many surfaces at once (:func:`inject_batch`, :func:`observe_batch`); the model and its rules are in
:mod:`ccsbench_core.spillpoint`."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NoReturn

import numpy as np

from ccsbench_core import kernels as kernels_registry
from ccsbench_core.spillpoint import _kernels as k
from ccsbench_core.spillpoint.surfaces import (
    DEFAULT_GRID,
    _finite_float,
    _grid,
    _injector,
    _porosity,
    _volume,
    paper_surfaces,
    region_peaks,
    validate_surface,
)

__all__ = [
    "LEFT",
    "RIGHT",
    "BatchObservation",
    "FillCurve",
    "Lake",
    "Plume",
    "capacity",
    "inject",
    "inject_batch",
    "max_capacity",
    "observe_batch",
]


LEFT = "left"
RIGHT = "right"
_INF = math.inf
_SIDE = {k.EXIT_LEFT: LEFT, k.EXIT_RIGHT: RIGHT}


# ---------------------------------------------------------------------------------------------------------
# results


@dataclass(frozen=True)
class Lake:
    """One connected body of CO2: wetted interval [x_left, x_right], contact level, pore area."""

    x_left: float
    x_right: float
    level: float
    area: float
    full: bool


@dataclass(frozen=True)
class Plume:
    """CO2 distribution after a cumulative injection: volumes are CO2 volumes (area × porosity)."""

    trapped: float
    exited: float
    leak_side: str | None
    lakes: tuple[Lake, ...]
    porosity: float
    x: np.ndarray
    h: np.ndarray

    def observe(self, x_obs: float) -> tuple[float, float]:
        """(top-surface height, CO2 column thickness) at x_obs; exactly (0.0, 0.0) where there is no CO2."""
        x_obs = _finite_float("x_obs", x_obs)
        if not self.x[0] <= x_obs <= self.x[-1]:
            raise ValueError(f"x_obs: expected a value in [{self.x[0]}, {self.x[-1]}], got {x_obs}")
        top = float(np.interp(x_obs, self.x, self.h))
        for lake in self.lakes:
            if lake.x_left <= x_obs <= lake.x_right and top > lake.level:
                return top, top - lake.level
        return 0.0, 0.0


# ---------------------------------------------------------------------------------------------------------
# fill curve: the precomputed fill-spill-merge sequence of one surface and injector


def _wetted_interval(x: np.ndarray, h: np.ndarray, a: int, b: int, level: float) -> tuple[float, float]:
    """Exact ends of {h > level} inside nodes a..b (one interval for a lake above its spill level)."""
    seg = np.arange(a, b)
    wet = np.maximum(h[seg], h[seg + 1]) > level
    first, last = seg[wet][0], seg[wet][-1]

    def crossing(i: int) -> float:
        return x[i] + (level - h[i]) / (h[i + 1] - h[i]) * (x[i + 1] - x[i])

    left = x[first] if h[first] >= level else crossing(first)
    right = x[last + 1] if h[last + 1] >= level else crossing(last)
    return float(left), float(right)


class FillCurve:
    """The fill-spill-merge sequence of one surface and injector, computed once.

    Every later query (trapped/exited for a volume, the plume, thicknesses at sensors) is a lookup:
    O(log n) to find the active lake and its contact level, plus O(#lakes) per thickness point.
    """

    __slots__ = (
        "_floats",
        "_ints",
        "_tables",
        "area0",
        "cum0",
        "cum1",
        "end",
        "exit_side",
        "h",
        "head",
        "lake_a",
        "lake_b",
        "lake_level",
        "lake_parent",
        "n_segments",
        "pore_capacity",
        "seg_a",
        "seg_b",
        "top",
        "x",
        "x_inj",
    )

    def __init__(self, x: np.ndarray, h: np.ndarray, x_inj: float):
        x, h = validate_surface(x, h)
        if h.ndim != 1:
            raise ValueError(f"h: expected one surface (1-D), got shape {h.shape}")
        self.x, self.h = x, h
        self.x_inj = _injector(x, x_inj)
        (
            self.seg_a, self.seg_b, self.top, self.end, self.area0, self.cum0, self.cum1, self.head,
            self.lake_a, self.lake_b, self.lake_level, self.lake_parent, side,
        ) = k.build(x, h, self.x_inj)  # fmt: skip
        self.n_segments = int(self.seg_a.shape[0])
        self.exit_side: str = _SIDE[side]
        #: Pore area the injector can fill before any CO2 exits.
        self.pore_capacity = float(self.cum1[-1])
        #: (offsets, levels, areas, widths, curvatures): the breakpoint tables of ``k.tabulate``
        self._tables: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray] = k.tabulate(
            x, h, self.n_segments, self.seg_a, self.seg_b, self.top, self.end
        )
        # the arrays observe() needs, packed into two (layout: ``k.observe_packed``)
        self._ints = np.concatenate(
            (self.seg_a, self.seg_b, self.head, self.lake_a, self.lake_b, self.lake_parent, self._tables[0])
        )
        self._floats = np.concatenate(
            (self.end, self.area0, self.cum0, self.cum1, self.lake_level, *self._tables[1:])
        )

    def capacity(self, porosity: float) -> float:
        """CO2 volume injectable before any exits: ρ × pore capacity."""
        return _porosity(porosity) * self.pore_capacity

    def split(self, volume: float, porosity: float) -> tuple[float, float]:
        """(trapped, exited) CO2 volumes; trapped + exited == volume exactly.

        The planners' hot path: no argument checks (volume >= 0 and porosity > 0 are the caller's to ensure;
        :func:`inject` and :meth:`plume` validate).
        """
        trapped = min(volume, porosity * self.pore_capacity)
        return trapped, volume - trapped

    def level(self, volume: float, porosity: float) -> tuple[int, float]:
        """(segment index, contact level) of the active lake after ``volume`` of CO2."""
        area = _volume(volume) / _porosity(porosity)
        segment, level = k.level_tabulated(
            area, self.n_segments, self.end, self.area0, self.cum0, self.cum1, *self._tables
        )
        return int(segment), float(level)

    def observe(self, volume: float, porosity: float, x_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(top-surface height, CO2 column thickness) at each point of ``x_obs`` after ``volume`` of CO2,
        in one compiled call; the thickness is exactly 0.0 where dry."""
        if (
            type(volume) is float
            and type(porosity) is float
            and 0.0 <= volume < _INF
            and 0.0 < porosity < _INF
        ):
            area = volume / porosity  # the planners' hot path: plain floats in range
        else:
            area = _volume(volume) / _porosity(porosity)
        x_obs = np.ascontiguousarray(x_obs, dtype=np.float64)
        top = np.empty(x_obs.shape[0])
        thickness = np.empty(x_obs.shape[0])
        k.observe_packed(
            self.x, self.h, area, self.n_segments, self.lake_a.shape[0], self._ints, self._floats, x_obs, top,
            thickness,
        )  # fmt: skip
        return top, thickness

    def thickness(self, volume: float, porosity: float, x_obs: np.ndarray) -> np.ndarray:
        """CO2 column thickness at each point of ``x_obs`` (exactly 0.0 where dry)."""
        return self.observe(volume, porosity, x_obs)[1]

    def top_height(self, x_obs: np.ndarray) -> np.ndarray:
        """Top-surface height at each point of ``x_obs``."""
        return np.interp(x_obs, self.x, self.h)

    def plume(self, volume: float, porosity: float) -> Plume:
        """The full plume after a cumulative injection of ``volume`` of CO2."""
        porosity = _porosity(porosity)
        segment, level = self.level(volume, porosity)
        trapped, exited = self.split(volume, porosity)
        full_active = exited > 0 or level <= self.end[segment]
        candidates = [self._lake(self.seg_a[segment], self.seg_b[segment], level, bool(full_active))]
        j = int(self.head[segment])
        while j >= 0:
            candidates.append(self._lake(self.lake_a[j], self.lake_b[j], self.lake_level[j], True))
            j = int(self.lake_parent[j])
        lakes = [lake for lake in candidates if lake is not None]
        lakes.sort(key=lambda lake: lake.x_left)
        return Plume(
            trapped=trapped,
            exited=exited,
            leak_side=self.exit_side if exited > 0 else None,
            lakes=tuple(lakes),
            porosity=porosity,
            x=self.x,
            h=self.h,
        )

    def _lake(self, a: int, b: int, level: float, full: bool) -> Lake | None:
        area = float(k.area_above(self.x, self.h, int(a), int(b), float(level)))
        if area <= 0.0:
            return None
        x_left, x_right = _wetted_interval(self.x, self.h, int(a), int(b), float(level))
        if x_right <= x_left:  # narrower than the resolution of x (e.g. a subnormal volume): nothing to show
            return None
        return Lake(x_left, x_right, float(level), area, full)


# ---------------------------------------------------------------------------------------------------------
# one-shot and batch functions


def _one_surface(x: np.ndarray | None, h: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(x, h) as contiguous float64 arrays when their shapes are those of one surface, else None (the
    values are checked inside the kernels)."""
    x = DEFAULT_GRID if x is None else np.ascontiguousarray(x, dtype=np.float64)
    h = np.ascontiguousarray(h, dtype=np.float64)
    if x.ndim != 1 or x.shape[0] < 3 or h.shape != x.shape:
        return None
    return x, h


def _raise_surface_error(x: np.ndarray | None, h: np.ndarray, x_inj: float) -> NoReturn:
    """Raise the ValueError of the first bad argument among (x, h, x_inj), in the checks' usual order."""
    FillCurve(x, h, x_inj)  # type: ignore[arg-type]  # the full validation raises (x None: the grid)
    raise AssertionError("unreachable: the kernel rejected a surface the validation accepts")


def inject(x: np.ndarray, h: np.ndarray, x_inj: float, volume: float, porosity: float) -> Plume:
    """Plume after injecting a cumulative CO2 ``volume`` at ``x_inj`` into a surface of ``porosity``.

    One compiled call validates the surface, builds its fill sequence and the lakes (no lookup tables);
    the result equals ``FillCurve(x, h, x_inj).plume(volume, porosity)`` exactly.
    """
    volume, porosity = _volume(volume), _porosity(porosity)
    arrays = _one_surface(x, h)
    x_inj = _finite_float("x_inj", x_inj)
    if arrays is None:
        _raise_surface_error(x, h, x_inj)
    x, h = arrays
    lakes = np.empty((x.shape[0] + 1, 5))
    code, trapped, exited, side, count = k.plume_one(x, h, x_inj, volume, porosity, lakes)
    if code:
        _raise_surface_error(x, h, x_inj)
    plume = _new(Plume)
    plume.__dict__.update(
        trapped=trapped,
        exited=exited,
        leak_side=_SIDE[side] if exited > 0 else None,
        lakes=tuple(map(_lake_from_row, lakes[:count].tolist())),
        porosity=porosity,
        x=x,
        h=h,
    )
    return plume


_new = object.__new__


def _lake_from_row(row: list[float]) -> Lake:
    """The Lake of a kernel row (x_left, x_right, level, area, full): the frozen dataclass filled directly,
    a third of the cost of its __init__ (which sets each field through object.__setattr__)."""
    x_left, x_right, level, area, full = row
    lake = _new(Lake)
    lake.__dict__.update(x_left=x_left, x_right=x_right, level=level, area=area, full=full == 1.0)
    return lake


def capacity(x: np.ndarray, h: np.ndarray, x_inj: float, porosity: float) -> float:
    """CO2 volume injectable at ``x_inj`` before any CO2 exits (one compiled call, no tables)."""
    porosity = _porosity(porosity)
    arrays = _one_surface(x, h)
    x_inj = _finite_float("x_inj", x_inj)
    if arrays is None:
        _raise_surface_error(x, h, x_inj)
    code, pore_capacity = k.capacity_one(arrays[0], arrays[1], x_inj)
    if code:
        _raise_surface_error(x, h, x_inj)
    return porosity * pore_capacity


def max_capacity(x: np.ndarray, h: np.ndarray, porosity: float) -> float:
    """Largest capacity over injectors at the peaks of the interior spill regions (0 if there are none).

    The denominator of the paper's trap efficiency.
    """
    peaks = region_peaks(x, h)
    if peaks.shape[0] == 0:
        return 0.0
    return max(capacity(x, h, float(p), porosity) for p in peaks)


def _batch_args(
    x: np.ndarray, H: np.ndarray, x_inj: float | np.ndarray, porosities: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(x, H as 2-D, x_inj and porosities as one float64 value per row), checked."""
    x, H = validate_surface(x, H)
    H = np.atleast_2d(H)
    n = H.shape[0]
    x_inj = np.broadcast_to(np.asarray(x_inj, dtype=np.float64), (n,)).copy()
    if not np.all(np.isfinite(x_inj)) or not np.all((x_inj > x[0]) & (x_inj < x[-1])):
        raise ValueError(f"x_inj: expected values in the open interval ({x[0]}, {x[-1]})")
    porosities = np.broadcast_to(np.asarray(porosities, dtype=np.float64), (n,)).copy()
    if not np.all(np.isfinite(porosities)) or not np.all(porosities > 0):
        raise ValueError("porosities: expected finite values > 0")
    return x, H, x_inj, porosities


def inject_batch(
    x: np.ndarray,
    H: np.ndarray,
    x_inj: float | np.ndarray,
    volumes: float | np.ndarray,
    porosities: float | np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(trapped, exited) CO2 volumes for many surfaces (rows of H) at once.

    ``x_inj``, ``volumes`` and ``porosities`` are scalars or one value per row.
    """
    capacity = capacity_batch(x, H, x_inj, porosities)
    volumes = np.broadcast_to(np.asarray(volumes, dtype=np.float64), capacity.shape)
    if not np.all(np.isfinite(volumes)) or not np.all(volumes >= 0):
        raise ValueError("volumes: expected finite values >= 0")
    trapped = np.minimum(volumes, capacity)
    return trapped, volumes - trapped


def capacity_batch(
    x: np.ndarray, H: np.ndarray, x_inj: float | np.ndarray, porosities: float | np.ndarray
) -> np.ndarray:
    """CO2 volume injectable before any CO2 exits, for many surfaces (rows of H) at once: the batched
    :func:`capacity`. ``x_inj`` and ``porosities`` are scalars or one value per row."""
    x, H, x_inj, porosities = _batch_args(x, H, x_inj, porosities)
    n = H.shape[0]
    cap = np.empty(n)
    side = np.empty(n, np.int64)
    k.capacity_batch(x, H, x_inj, cap, side)
    return porosities * cap


@dataclass(frozen=True)
class BatchObservation:
    """Result of :func:`observe_batch`: per surface capacity (CO2), exit side (-1 left, +1 right),
    top heights at the points (n, q) and thicknesses (n, t, q) for each volume."""

    capacity: np.ndarray
    exit_side: np.ndarray
    top: np.ndarray
    thickness: np.ndarray


def observe_batch(
    x: np.ndarray,
    H: np.ndarray,
    x_inj: float | np.ndarray,
    volumes: np.ndarray,
    porosities: float | np.ndarray,
    x_obs: np.ndarray,
) -> BatchObservation:
    """Thickness at the points ``x_obs`` for every surface (rows of H) and every CO2 volume in
    ``volumes`` (shape (n, t) or (t,) shared), building each surface's fill sequence once."""
    x, H, x_inj, porosities = _batch_args(x, H, x_inj, porosities)
    n = H.shape[0]
    volumes = np.atleast_1d(np.asarray(volumes, dtype=np.float64))
    if volumes.ndim > 2 or (volumes.ndim == 2 and volumes.shape[0] != n):
        raise ValueError(
            f"volumes: expected a scalar, shape (t,) or shape ({n}, t), got shape {volumes.shape}"
        )
    volumes = np.broadcast_to(volumes if volumes.ndim == 2 else volumes[None, :], (n, volumes.shape[-1]))
    if not np.all(np.isfinite(volumes)) or not np.all(volumes >= 0):
        raise ValueError("volumes: expected finite values >= 0")
    x_obs = np.ascontiguousarray(x_obs, dtype=np.float64)
    if x_obs.ndim != 1 or not np.all((x_obs >= x[0]) & (x_obs <= x[-1])):
        raise ValueError(f"x_obs: expected a 1-D array of points in [{x[0]}, {x[-1]}]")
    areas = np.ascontiguousarray(volumes / porosities[:, None])
    cap = np.empty(n)
    side = np.empty(n, np.int64)
    top = np.empty((n, x_obs.shape[0]))
    thickness = np.empty((n, areas.shape[1], x_obs.shape[0]))
    k.observe_batch(x, H, x_inj, areas, x_obs, cap, side, top, thickness)
    return BatchObservation(porosities * cap, side, top, thickness)


@kernels_registry.warm_up(covers=["ccsbench_core.spillpoint._kernels"])
def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel of ``_kernels`` through the public functions,
    which pass them the argument types every caller does, on the default grid (a read-only array) and on
    a writable copy (such as a POMDP's grid): numba compiles the two separately."""
    for x in (_grid(None), _grid(None).copy()):
        _warm_up_on(x)


def _warm_up_on(x: np.ndarray) -> None:
    params = np.array([[0.3, 0.5, 0.2], [0.1, 0.3, 0.4]])
    H = paper_surfaces(params, x)
    h = H[0]
    points = np.array([0.2, 0.5, 0.8])
    region_peaks(x, h)
    curve = FillCurve(x, h, 0.5)
    capacity_co2 = curve.capacity(0.2)
    for volume in (0.0, 0.5 * capacity_co2, 2.0 * capacity_co2 + 1.0):
        curve.split(volume, 0.2)
        curve.level(volume, 0.2)
        curve.observe(volume, 0.2, points)
        curve.plume(volume, 0.2)
    curve.top_height(points)
    inject(x, h, 0.5, 1.0, 0.2)
    capacity(x, h, 0.5, 0.2)
    max_capacity(x, h, 0.2)
    inject_batch(x, H, 0.5, 1.0, 0.2)
    capacity_batch(x, H, 0.5, 0.2)
    observe_batch(x, H, 0.5, np.array([0.5, 2.0]), 0.2, points)
