"""The top surfaces of the spillpoint model: the paper's grid and surface family, the peaks of the
interior spill regions, and the checks every function of the physics applies to its arguments."""

from __future__ import annotations

import math

import numpy as np

from ccsbench_core.spillpoint import _kernels as k

__all__ = [
    "DEFAULT_GRID",
    "paper_heights",
    "paper_surface",
    "paper_surfaces",
    "region_peaks",
    "validate_surface",
]

#: The paper's grid: x = 0, 0.02, ..., 1 (51 nodes).
DEFAULT_GRID: np.ndarray = np.linspace(0.0, 1.0, 51)
DEFAULT_GRID.setflags(write=False)


# ---------------------------------------------------------------------------------------------------------
# input validation


def _finite_float(name: str, value: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a finite number, got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    return value


def _grid(x: np.ndarray | None) -> np.ndarray:
    if x is None:
        return DEFAULT_GRID
    x = np.ascontiguousarray(x, dtype=np.float64)
    if x.ndim != 1 or x.shape[0] < 3:
        raise ValueError(f"x: expected a 1-D array of at least 3 nodes, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("x: expected finite values (no NaN or inf)")
    if not np.all(np.diff(x) > 0):
        raise ValueError("x: expected strictly increasing node positions")
    return x


def validate_surface(x: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return (x, h) as contiguous float64 arrays or raise ValueError naming the bad argument.

    Accepted: x 1-D, strictly increasing, finite, >= 3 nodes; h finite with the same length as x
    (or a 2-D array of rows of that length for the batch functions).
    """
    x = _grid(x)
    h = np.ascontiguousarray(h, dtype=np.float64)
    if h.shape[-1:] != x.shape or h.ndim not in (1, 2):
        raise ValueError(f"h: expected {x.shape[0]} heights per surface (like x), got shape {h.shape}")
    if not np.all(np.isfinite(h)):
        raise ValueError("h: expected finite values (no NaN or inf)")
    return x, h


def _injector(x: np.ndarray, x_inj: float) -> float:
    x_inj = _finite_float("x_inj", x_inj)
    if not x[0] < x_inj < x[-1]:
        raise ValueError(f"x_inj: expected a value in the open interval ({x[0]}, {x[-1]}), got {x_inj}")
    return x_inj


def _volume(volume: float) -> float:
    volume = _finite_float("volume", volume)
    if volume < 0:
        raise ValueError(f"volume: expected a value >= 0, got {volume}")
    return volume


def _porosity(porosity: float) -> float:
    porosity = _finite_float("porosity", porosity)
    if porosity <= 0:
        raise ValueError(f"porosity: expected a value > 0, got {porosity}")
    return porosity


# ---------------------------------------------------------------------------------------------------------
# surfaces


def paper_surfaces(params: np.ndarray, x: np.ndarray | None = None) -> np.ndarray:
    """Rows h = lobe·sin(5πx) + center·sin(πx) + elev·x for rows (lobe, center, elev, ...) of ``params``,
    with both end nodes raised to the row's max(h) (the faults on the domain boundary)."""
    x = _grid(x)
    H = _lobes(_surface_params(params), x, np.sin(5 * np.pi * x), np.sin(np.pi * x))
    top = H.max(axis=1)
    H[:, 0] = top
    H[:, -1] = top
    return H


def paper_heights(params: np.ndarray, node: int, x: np.ndarray | None = None) -> np.ndarray:
    """h(θ) at the interior grid node ``node`` per row θ of ``params``: lobe·sin(5πx) + center·sin(πx) +
    elev·x at x = x[node], equal bit for bit to ``paper_surfaces(params, x)[:, node]`` at n-fold less cost
    (what a drill reading at that node sees)."""
    x = _grid(x)
    if isinstance(node, bool) or not isinstance(node, (int, np.integer)) or not 0 < node < x.shape[0] - 1:
        raise ValueError(f"node: expected an interior node index in [1, {x.shape[0] - 2}], got {node!r}")
    k = slice(int(node), int(node) + 1)
    heights = _lobes(_surface_params(params), x[k], np.sin(5 * np.pi * x)[k], np.sin(np.pi * x)[k])
    return heights[:, 0]


def _surface_params(params: np.ndarray) -> np.ndarray:
    params = np.asarray(params, dtype=np.float64)
    if params.ndim != 2 or params.shape[1] < 3:
        raise ValueError(f"params: expected shape (n, >=3) of (lobe, center, elev), got {params.shape}")
    if not np.all(np.isfinite(params[:, :3])):
        raise ValueError("params: expected finite lobe, center and elev")
    return params


def _lobes(params: np.ndarray, x: np.ndarray, sin5: np.ndarray, sin1: np.ndarray) -> np.ndarray:
    """lobe·sin(5πx) + center·sin(πx) + elev·x per row and node, the sines given (computed on the whole
    grid, so that a node's value does not depend on which nodes are evaluated)."""
    lobe, center, elev = params[:, 0:1], params[:, 1:2], params[:, 2:3]
    return lobe * sin5 + center * sin1 + elev * x


def paper_surface(
    lobe: float, center: float, elev: float, x: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's surface family on the grid ``x`` (default: 51 nodes on [0, 1]); returns (x, h)."""
    values = [_finite_float(name, v) for name, v in (("lobe", lobe), ("center", center), ("elev", elev))]
    x = _grid(x)
    return x, paper_surfaces(np.array([values]), x)[0]


def region_peaks(x: np.ndarray, h: np.ndarray) -> np.ndarray:
    """x positions of the peaks of the interior spill regions (regions not touching a domain end)."""
    x, h = validate_surface(x, h)
    n = x.shape[0]
    region_of_node = np.empty(n, np.int64)
    peak = np.empty(n, np.int64)
    left = np.empty(n, np.int64)
    right = np.empty(n, np.int64)
    count = k.spill_regions(h, region_of_node, peak, left, right)
    inner = [p for r, p in enumerate(peak[:count]) if left[r] != 0 and right[r] != n - 1]
    return x[np.array(inner, dtype=np.int64)]
