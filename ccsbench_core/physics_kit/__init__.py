"""Physics conformance kit: the hypothesis properties of the spillpoint physics, runnable on any variant.

A modeller who changes the surface family, the grid or the fill model runs the same properties the
ccsbench physics passes, on their own implementation and surfaces::

    from ccsbench_core.physics_kit import FAMILIES, PhysicsImplementation, physics_tests

    mine = PhysicsImplementation(inject=my_inject, capacity=my_capacity, name="my-physics")
    TestPhysics = physics_tests(implementation=mine)  # in a pytest module: one test per property

    report = run_physics_checks(mine, {**FAMILIES, "bumps": my_cases}, examples=200)  # without pytest
    print(report.table())

or from the shell, on the built-in physics: ``ccsbench check-physics --examples 200 --family paper``.

* :class:`PhysicsImplementation`: the callables under test (``inject``, ``capacity``, optional
  ``observe`` and batch functions); :data:`SPILLPOINT` is ``ccsbench_core.spillpoint``;
* :data:`FAMILIES`: name -> hypothesis strategy of :class:`Case` (``paper``, ``random``, ``dyadic``);
  :func:`cases_from_surfaces` turns a strategy of surfaces (x, h) into cases;
* :data:`PROPERTIES`: the properties, each an API contract or an independent check (the reference model
  :mod:`~ccsbench_core.physics_kit.reference`, the lakes' geometry, a metamorphic relation);
* :func:`run_physics_checks` -> :class:`PhysicsReport`; :func:`physics_tests` -> a pytest class.

Only :mod:`implementation` and :mod:`reference` import without hypothesis; everything else needs it
(``pip install 'ccsbench[physics-kit]'``) and is loaded on first use.
"""

from __future__ import annotations

import importlib
from typing import Any

from ccsbench_core.physics_kit.implementation import SPILLPOINT, LakeLike, PhysicsImplementation, PlumeLike

_LAZY = {
    "Case": "strategies",
    "DRILL_LOCATIONS": "strategies",
    "FAMILIES": "strategies",
    "TIE_FREE_FAMILIES": "strategies",
    "cases_from_surfaces": "strategies",
    "injectors": "strategies",
    "is_tie_free": "strategies",
    "paper_cases": "strategies",
    "random_cases": "strategies",
    "tie_free_cases": "strategies",
    "volume_for": "strategies",
    "volume_fractions": "strategies",
    "CONTRACT": "properties",
    "INDEPENDENT": "properties",
    "PROPERTIES": "properties",
    "PhysicsProperty": "properties",
    "physics_property": "properties",
    "PhysicsReport": "runner",
    "PropertyResult": "runner",
    "builtin_families": "runner",
    "physics_tests": "runner",
    "run_physics_checks": "runner",
}


def __getattr__(name: str) -> Any:
    """The hypothesis-based parts of the kit, imported on first use (ImportError says what to install)."""
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


__all__ = ["SPILLPOINT", "LakeLike", "PhysicsImplementation", "PlumeLike", *_LAZY]
