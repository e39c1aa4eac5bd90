"""The lean one-shot ``inject``/``capacity`` (one compiled call: validation, fill sequence, level and lakes)
against the existing path, ``FillCurve(x, h, x_inj).plume(...)`` / ``.capacity(...)``: equal exactly, on
every family of random surfaces of the physics kit and at volumes from empty to beyond the capacity."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ccsbench_core.physics_kit import FAMILIES
from ccsbench_core.spillpoint import FillCurve, Lake, Plume, capacity, inject, kernels

over_families = pytest.mark.parametrize("family", list(FAMILIES))


def _fields(plume: Plume) -> tuple:
    return plume.trapped, plume.exited, plume.leak_side, plume.lakes, plume.porosity


@over_families
@given(data=st.data())
def test_lean_inject_is_the_fill_curve_plume(family, data):
    case = data.draw(FAMILIES[family], label="case")
    porosity = data.draw(st.floats(0.05, 2.0), label="porosity")
    curve = FillCurve(case.x, case.h, case.x_inj)
    fraction = data.draw(st.sampled_from([0.0, 1.0, 1.5]) | st.floats(0.0, 2.0), label="fraction")
    volume = fraction * max(curve.capacity(porosity), 1e-6)
    lean = inject(case.x, case.h, case.x_inj, volume, porosity)
    assert _fields(lean) == _fields(curve.plume(volume, porosity))
    assert all(type(lake) is Lake and type(lake.full) is bool for lake in lean.lakes)
    np.testing.assert_array_equal(lean.h, case.h)
    assert capacity(case.x, case.h, case.x_inj, porosity) == curve.capacity(porosity)


def test_lean_inject_on_a_hand_solved_surface():
    """One peak of height 0.5 between saddles at 0 (slopes ±2): 0.05 of CO2 at porosity 1 fills a
    triangle of area (0.5 - d)² / 2, so d = 0.5 - sqrt(0.1) and the lake spans 0.5 ± sqrt(0.1) / 2."""
    x = np.linspace(0.0, 1.0, 5)
    h = np.array([1.0, 0.0, 0.5, 0.0, 1.0])
    plume = inject(x, h, 0.5, 0.05, 1.0)
    (lake,) = plume.lakes
    root = np.sqrt(0.1)
    assert lake.level == pytest.approx(0.5 - root, abs=1e-12)
    assert (lake.x_left, lake.x_right) == pytest.approx((0.5 - root / 2, 0.5 + root / 2), abs=1e-12)
    assert lake.area == pytest.approx(0.05, abs=1e-12) and lake.full is False
    assert (plume.trapped, plume.exited, plume.leak_side) == (0.05, 0.0, None)
    assert capacity(x, h, 0.5, 2.0) == pytest.approx(2.0 * 0.5**2 / 2, abs=1e-12)
    with pytest.raises(AttributeError):
        lake.level = 0.0  # type: ignore[misc]


@over_families
@given(data=st.data())
def test_packed_observe_is_the_unpacked_kernel(family, data):
    """FillCurve.observe (two packed arrays) reads the same fill curve as observe_points (22 arrays)."""
    case = data.draw(FAMILIES[family], label="case")
    curve = FillCurve(case.x, case.h, case.x_inj)
    area = data.draw(st.floats(0.0, 1.5), label="fraction") * max(curve.pore_capacity, 1e-6)
    points = np.linspace(case.x[0], case.x[-1], 9)
    top, thickness = np.empty(9), np.empty(9)
    kernels.observe_points(
        curve.x, curve.h, area, curve.seg_a, curve.seg_b, curve.end, curve.area0, curve.cum0, curve.cum1,
        curve.head, curve.lake_a, curve.lake_b, curve.lake_level, curve.lake_parent, *curve._tables, points,
        top, thickness,
    )  # fmt: skip
    packed_top, packed_thickness = curve.observe(area, 1.0, points)
    np.testing.assert_array_equal(packed_top, top)
    np.testing.assert_array_equal(packed_thickness, thickness)
