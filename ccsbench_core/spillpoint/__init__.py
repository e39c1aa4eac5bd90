"""Exact 2D spillpoint physics: fill-spill-merge of buoyant CO2 under a piecewise-linear top surface.

Model (Corso et al. 2022, section 2 and appendix A; Møll Nilsen et al. 2015):

* The top surface h is piecewise linear over strictly increasing nodes x. CO2 is buoyant and pools under
  local maxima. Each node's upslope neighbour is its higher neighbour when strictly higher than itself;
  spill regions are the basins of attraction of the maxima; between two neighbouring regions the saddle is
  the lower node of the edge that connects them (the valley floor); a region spills over its highest saddle.
* The domain ends are faults: a lake that spills over a domain end, and all CO2 after it, exits on that side.
  Paper surfaces raise both end nodes to max(h), so the regions at the ends hold nothing and CO2 that
  reaches them exits at once.
* Fill-spill-merge of a cumulative CO2 volume V with porosity ρ (pore volume V/ρ): the injector's region
  fills down to its spill level, then CO2 spills into the neighbouring region and fills it, and so on along
  the chain. When the active lake spills back into the full lake that spilled into it, the two merge into one
  lake that keeps filling below their shared saddle. Lakes that filled upstream stay full (the original code
  forgot them after a merge and leaked early).
* The area above a level d inside a lake is piecewise quadratic in d with breakpoints at node heights, so
  the contact level of a given volume has a closed form (see ``_kernels``): no optimizer, no tolerance.

Rules for ties and flats (documented choices, tested):

* a node whose two neighbours are equally higher climbs to the left one;
* k equal neighbouring maxima (a flat top) are k regions of zero capacity that spill into each other and
  merge at once into one lake with a flat top;
* a lake whose two saddles are equally high spills to the left;
* injector: of the two nodes bracketing x_inj (the last node with x <= x_inj and the next) the higher
  node's region; equal heights: the left node.

Volumes are CO2 volumes (pore area × ρ); lake areas and levels are geometric.
"""

from __future__ import annotations

from ccsbench_core.spillpoint import _kernels
from ccsbench_core.spillpoint.fill import (
    LEFT,
    RIGHT,
    BatchObservation,
    FillCurve,
    Lake,
    Plume,
    capacity,
    capacity_batch,
    inject,
    inject_batch,
    max_capacity,
    observe_batch,
)
from ccsbench_core.spillpoint.surfaces import (
    DEFAULT_GRID,
    paper_heights,
    paper_surface,
    paper_surfaces,
    region_peaks,
    validate_surface,
)

#: The compiled kernels themselves, for compiled code of other packages (the POMCPOW search core calls
#: ``kernels.build``, ``kernels.tabulate`` and ``kernels.observe_points`` from its own numba functions, so
#: its sensor model is this one bit for bit).
kernels = _kernels

__all__ = [
    "DEFAULT_GRID",
    "LEFT",
    "RIGHT",
    "BatchObservation",
    "FillCurve",
    "Lake",
    "Plume",
    "capacity",
    "capacity_batch",
    "inject",
    "inject_batch",
    "kernels",
    "max_capacity",
    "observe_batch",
    "paper_heights",
    "paper_surface",
    "paper_surfaces",
    "region_peaks",
    "validate_surface",
]
