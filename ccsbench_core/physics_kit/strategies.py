"""Hypothesis strategies of spillpoint test cases: the paper's prior and arbitrary random surfaces.

A :class:`Case` is a surface (x, h), an injector x_inj in the open interval (x_0, x_end) and a porosity ρ.

Families (``FAMILIES``, a mapping name -> strategy of ``Case``; extend it with your own generator, e.g.
``{**FAMILIES, "mine": cases_from_surfaces(my_surfaces(), "mine")}``):

* ``paper``: h = lobe·sin(5πx) + center·sin(πx) + elev·x on the 51-node grid with the end nodes raised to
  max(h), lobe ~ U(0.05, 0.25), center ~ U(0.05, 0.5), elev ~ U(0.05, 0.5), ρ ~ U(0.5, 1.5), injector at
  one of the drill locations 0.1, ..., 0.9 or anywhere in (0, 1);
* ``random``: 3..60 nodes, strictly increasing x from random positive steps, heights drawn partly from a
  small pool of repeated values (flat segments, flat tops, tied maxima and saddles), injector anywhere in the
  open interval, on a node or at a segment midpoint;
* ``dyadic``: like ``random`` but x and h on coarse binary grids, so that translations, power-of-two
  scalings, mirroring and segment midpoints are exact in floating point (and ties are frequent).

``TIE_FREE_FAMILIES`` are the same families without tied interior heights and with the injector off the
nodes (the tie rules prefer the left, so only such cases are mirror-symmetric); :func:`tie_free_cases`
gives that variant of any family.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ccsbench_core.physics_kit._hypothesis import st
from ccsbench_core.spillpoint import paper_surface

__all__ = [
    "DRILL_LOCATIONS",
    "FAMILIES",
    "TIE_FREE_FAMILIES",
    "Case",
    "cases_from_surfaces",
    "injectors",
    "is_tie_free",
    "paper_cases",
    "random_cases",
    "tie_free_cases",
    "volume_for",
    "volume_fractions",
]

DRILL_LOCATIONS = tuple(k / 10 for k in range(1, 10))


@dataclass(frozen=True)
class Case:
    """One surface, injector and porosity; ``repr`` is plain Python so a failing case can be pasted."""

    x: np.ndarray = field(repr=False)
    h: np.ndarray = field(repr=False)
    x_inj: float
    porosity: float
    family: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "x", np.ascontiguousarray(self.x, dtype=np.float64))
        object.__setattr__(self, "h", np.ascontiguousarray(self.h, dtype=np.float64))
        object.__setattr__(self, "x_inj", float(self.x_inj))
        object.__setattr__(self, "porosity", float(self.porosity))

    def __repr__(self) -> str:
        return (
            f"Case(family={self.family!r}, x=np.array({self.x.tolist()!r}), h=np.array({self.h.tolist()!r}), "
            f"x_inj={self.x_inj!r}, porosity={self.porosity!r})"
        )

    def _repr_pretty_(self, printer: Any, cycle: bool) -> None:
        """Hypothesis prints falsifying examples with this: the paste-able ``repr``."""
        printer.text(repr(self))

    @property
    def area_scale(self) -> float:
        """Natural size of areas on this surface: domain width × largest |h| (relative tolerances use it)."""
        return float((self.x[-1] - self.x[0]) * max(np.abs(self.h).max(), 1e-300))

    @property
    def height_scale(self) -> float:
        """Natural size of heights and levels: the largest |h|."""
        return float(max(np.abs(self.h).max(), 1e-300))

    @property
    def thickness_tol(self) -> float:
        """Tolerance of a thickness at a point: 1e-12 of the heights plus what an ulp of x shifts on the
        steepest segment (a point or lake end rounded by one ulp moves h by slope × ulp)."""
        slope = float(np.max(np.abs(np.diff(self.h) / np.diff(self.x))))
        return 1e-12 * self.height_scale + 8 * np.finfo(float).eps * float(np.abs(self.x).max()) * slope


def _uniform(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def _height() -> st.SearchStrategy[float]:
    """A height in [-1, 1]; magnitudes below 1e-9 become 0 (near-underflow heights test nothing physical)."""
    return _uniform(-1.0, 1.0).map(lambda v: v if abs(v) >= 1e-9 else 0.0)


@st.composite
def paper_cases(draw: st.DrawFn, drill_only: bool = False) -> Case:
    lobe, center, elev = draw(_uniform(0.05, 0.25)), draw(_uniform(0.05, 0.5)), draw(_uniform(0.05, 0.5))
    porosity = draw(_uniform(0.5, 1.5))
    x, h = paper_surface(lobe, center, elev)
    anywhere = st.floats(0.0, 1.0, exclude_min=True, exclude_max=True, allow_subnormal=False)
    x_inj = draw(
        st.sampled_from(DRILL_LOCATIONS) if drill_only else st.sampled_from(DRILL_LOCATIONS) | anywhere
    )
    return Case(np.array(x), np.array(h), float(x_inj), float(porosity), "paper")


@st.composite
def _float_surface(draw: st.DrawFn, distinct: bool) -> tuple[np.ndarray, np.ndarray]:
    n = draw(st.integers(3, 60))
    steps = draw(st.lists(_uniform(1e-3, 1.0), min_size=n - 1, max_size=n - 1))
    x = draw(_uniform(-10.0, 10.0)) + np.concatenate([[0.0], np.cumsum(steps)])
    if distinct:
        h = draw(st.lists(_height(), min_size=n, max_size=n, unique=True))
    else:
        pool = draw(st.lists(_height(), min_size=1, max_size=4))
        h = draw(st.lists(_height() | st.sampled_from(pool), min_size=n, max_size=n))
    return x, np.array(h, dtype=np.float64)


@st.composite
def _dyadic_surface(draw: st.DrawFn, distinct: bool) -> tuple[np.ndarray, np.ndarray]:
    n = draw(st.integers(3, 60))
    steps = draw(st.lists(st.integers(1, 16), min_size=n - 1, max_size=n - 1))
    x = (draw(st.integers(-64, 64)) + np.concatenate([[0], np.cumsum(steps)])) / 8.0
    levels = st.integers(-256, 256) if distinct else st.integers(-8, 8)
    h = np.array(draw(st.lists(levels, min_size=n, max_size=n, unique=distinct)), dtype=np.float64) / 16.0
    return x, h


def injectors(x: np.ndarray, on_nodes: bool = True) -> st.SearchStrategy[float]:
    """Injector positions in the open interval (x_0, x_end): anywhere, at a segment midpoint, or (with
    ``on_nodes``) exactly on an interior node."""
    inside = st.floats(float(x[0]), float(x[-1]), exclude_min=True, exclude_max=True, allow_subnormal=False)
    choices = inside | st.sampled_from([float(v) for v in 0.5 * (x[:-1] + x[1:])])
    if on_nodes and len(x) > 2:
        choices = choices | st.sampled_from([float(v) for v in x[1:-1]])
    return choices


@st.composite
def random_cases(
    draw: st.DrawFn, distinct: bool = False, dyadic: bool = False, on_nodes: bool = True
) -> Case:
    x, h = draw(_dyadic_surface(distinct) if dyadic else _float_surface(distinct))
    x_inj = draw(injectors(x, on_nodes))
    porosity = draw(st.sampled_from([0.5, 1.0, 2.0]) if dyadic else _uniform(0.05, 2.0))
    return Case(x, h, x_inj, float(porosity), "dyadic" if dyadic else "random")


@st.composite
def cases_from_surfaces(
    draw: st.DrawFn,
    surfaces: st.SearchStrategy[tuple[np.ndarray, np.ndarray]],
    family: str,
    porosities: st.SearchStrategy[float] | None = None,
    on_nodes: bool = True,
) -> Case:
    """Cases on a custom surface generator: (x, h) from ``surfaces`` (x strictly increasing, >= 3 nodes),
    an injector from :func:`injectors` and a porosity from ``porosities`` (default U(0.05, 2))."""
    x, h = draw(surfaces)
    x = np.ascontiguousarray(x, dtype=np.float64)
    porosity = draw(_uniform(0.05, 2.0) if porosities is None else porosities)
    return Case(x, h, draw(injectors(x, on_nodes)), float(porosity), family)


def is_tie_free(case: Case) -> bool:
    """No two interior nodes at the same height and the injector off the nodes (mirror symmetry needs it:
    the tie rules prefer the left)."""
    interior = case.h[1:-1]
    return bool(np.unique(interior).shape[0] == interior.shape[0] and not np.any(case.x == case.x_inj))


#: Every built-in family; tests parametrize over these names.
FAMILIES: dict[str, st.SearchStrategy[Case]] = {
    "paper": paper_cases(),
    "random": random_cases(),
    "dyadic": random_cases(dyadic=True),
}

#: The built-in families without ties, injector never on a node (drawn so, not filtered, where possible).
TIE_FREE_FAMILIES: dict[str, st.SearchStrategy[Case]] = {
    "paper": paper_cases().filter(is_tie_free),
    "random": random_cases(distinct=True, on_nodes=False),
    "dyadic": random_cases(distinct=True, dyadic=True, on_nodes=False),
}


def tie_free_cases(
    name: str,
    cases: st.SearchStrategy[Case],
    tie_free_families: Mapping[str, st.SearchStrategy[Case]] | None = None,
) -> st.SearchStrategy[Case]:
    """The tie-free variant of family ``name``: given in ``tie_free_families``, the built-in one when
    ``cases`` is the built-in family, else ``cases`` filtered by :func:`is_tie_free`."""
    if tie_free_families is not None and name in tie_free_families:
        return tie_free_families[name]
    if FAMILIES.get(name) is cases:
        return TIE_FREE_FAMILIES[name]
    return cases.filter(is_tie_free)


#: Volume as a fraction of the capacity: empty, partial, exactly full, and spilling.
volume_fractions = st.sampled_from([0.0, 1.0, 1.5]) | st.floats(0.0, 2.0)


def volume_for(case: Case, capacity: float, fraction: float) -> float:
    """A CO2 volume ``fraction`` × capacity (× ρ × the area scale on surfaces that hold nothing)."""
    if capacity > 0:
        return fraction * capacity
    return fraction * case.porosity * case.area_scale
