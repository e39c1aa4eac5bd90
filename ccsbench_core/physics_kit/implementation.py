"""What the physics kit tests: a fill-spill-merge implementation given as a few callables.

The kit only calls the functions of :class:`PhysicsImplementation`; the default, :data:`SPILLPOINT`, is
``ccsbench_core.spillpoint``. A variant (another fill model, another grid, another kernel) is tested by
passing its own callables with the same signatures and meanings:

* ``inject(x, h, x_inj, volume, porosity) -> plume``: the CO2 after a *cumulative* injection of ``volume``
  (CO2 volume = pore area × porosity ρ) at ``x_inj`` under the piecewise-linear top surface (x, h);
  the plume has ``trapped``, ``exited`` (CO2 volumes), ``leak_side`` (``"left"``, ``"right"`` or None
  before any CO2 exits), ``lakes`` (sorted left to right, each with ``x_left``, ``x_right``, ``level``,
  ``area`` = pore area ∫(h - level) over the lake, ``full``) and ``observe(x_obs) -> (top, thickness)``
  (exactly ``(0.0, 0.0)`` where dry);
* ``capacity(x, h, x_inj, porosity) -> float``: the CO2 volume injectable before any exits;
* ``observe(x, h, x_inj, volume, porosity, x_obs) -> (top, thickness)`` (optional): arrays at many points
  at once, the fast path a planner uses; without it the kit reads ``plume.observe`` point by point;
* ``inject_batch`` and ``observe_batch`` (optional): the batch functions of ``ccsbench_core.spillpoint``
  (same signatures); properties that compare them with the one-surface functions are skipped without.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ccsbench_core import spillpoint

__all__ = ["SPILLPOINT", "Capacity", "Inject", "LakeLike", "Observe", "PhysicsImplementation", "PlumeLike"]


class LakeLike(Protocol):
    """One connected body of CO2: wetted interval [x_left, x_right], contact level, pore area.

    Read-only members (properties), so that frozen dataclasses such as
    :class:`ccsbench_core.spillpoint.Lake` match.
    """

    @property
    def x_left(self) -> float: ...
    @property
    def x_right(self) -> float: ...
    @property
    def level(self) -> float: ...
    @property
    def area(self) -> float: ...
    @property
    def full(self) -> bool: ...


class PlumeLike(Protocol):
    """The CO2 after a cumulative injection (see :class:`ccsbench_core.spillpoint.Plume`); read-only
    members, like :class:`LakeLike`."""

    @property
    def trapped(self) -> float: ...
    @property
    def exited(self) -> float: ...
    @property
    def leak_side(self) -> str | None: ...
    @property
    def lakes(self) -> Sequence[LakeLike]: ...

    def observe(self, x_obs: float) -> tuple[float, float]:
        """(top height, CO2 thickness) at x_obs; (0.0, 0.0) where dry."""
        ...


Inject = Callable[[np.ndarray, np.ndarray, float, float, float], PlumeLike]
Capacity = Callable[[np.ndarray, np.ndarray, float, float], float]
Observe = Callable[[np.ndarray, np.ndarray, float, float, float, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class PhysicsImplementation:
    """The callables the kit tests (module docstring); ``name`` labels reports."""

    inject: Inject
    capacity: Capacity
    observe: Observe | None = None
    inject_batch: Callable[..., tuple[np.ndarray, np.ndarray]] | None = None
    observe_batch: Callable[..., Any] | None = None
    name: str = "custom"

    def __repr__(self) -> str:  # short: hypothesis prints it in every falsifying example
        return f"PhysicsImplementation({self.name!r})"

    def _repr_pretty_(self, printer: Any, cycle: bool) -> None:
        """Hypothesis prints falsifying examples with this: the short ``repr``."""
        printer.text(repr(self))

    def has(self, capability: str) -> bool:
        """Whether the optional callable ``capability`` (observe, inject_batch, observe_batch) is given."""
        return getattr(self, capability) is not None

    def observe_points(
        self, x: np.ndarray, h: np.ndarray, x_inj: float, volume: float, porosity: float, x_obs: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(top-surface height, CO2 thickness) at every point of ``x_obs``, wet or dry: the ``observe``
        callable; without it the thickness of ``plume.observe`` and h interpolated linearly (a plume
        reports its top only where wet)."""
        x_obs = np.ascontiguousarray(x_obs, dtype=np.float64)
        if self.observe is not None:
            top, thickness = self.observe(x, h, x_inj, volume, porosity, x_obs)
            return np.asarray(top, dtype=np.float64), np.asarray(thickness, dtype=np.float64)
        plume = self.inject(x, h, x_inj, volume, porosity)
        thickness = np.array([plume.observe(float(y))[1] for y in x_obs], dtype=np.float64)
        return np.interp(x_obs, x, h), thickness

    def thickness(
        self, x: np.ndarray, h: np.ndarray, x_inj: float, volume: float, porosity: float, x_obs: np.ndarray
    ) -> np.ndarray:
        """CO2 thickness at every point of ``x_obs`` (see :meth:`observe_points`)."""
        return self.observe_points(x, h, x_inj, volume, porosity, x_obs)[1]

    def exit_side(self, x: np.ndarray, h: np.ndarray, x_inj: float, porosity: float) -> str | None:
        """The side CO2 leaves on: ``leak_side`` after injecting capacity + ρ·(x_end - x_0)·max(|h|, 1)."""
        extra = porosity * float(x[-1] - x[0]) * max(float(np.abs(h).max()), 1.0)
        return self.inject(x, h, x_inj, self.capacity(x, h, x_inj, porosity) + extra, porosity).leak_side


def _spillpoint_observe(
    x: np.ndarray, h: np.ndarray, x_inj: float, volume: float, porosity: float, x_obs: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    return spillpoint.FillCurve(x, h, x_inj).observe(volume, porosity, x_obs)


#: The built-in physics, ``ccsbench_core.spillpoint``: ``inject`` and ``capacity``, the compiled
#: ``FillCurve.observe`` as ``observe``, and the batch functions.
SPILLPOINT = PhysicsImplementation(
    inject=spillpoint.inject,
    capacity=spillpoint.capacity,
    observe=_spillpoint_observe,
    inject_batch=spillpoint.inject_batch,
    observe_batch=spillpoint.observe_batch,
    name="ccsbench_core.spillpoint",
)
