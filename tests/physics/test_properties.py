"""Property tests of the exact spillpoint physics over the paper's prior and arbitrary random surfaces.

Tolerances: volumes to 1e-12 relative to the surface's natural area (domain width × largest |h|), levels
and thicknesses to 1e-12 relative to the largest |h|, unless a property is exact by construction (then it
is compared with ``==``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from ccsbench_core.spillpoint import (
    FillCurve,
    Lake,
    Plume,
    capacity,
    inject,
    inject_batch,
    max_capacity,
    observe_batch,
    region_peaks,
)

from . import reference as ref
from .strategies import (
    DISTINCT_FAMILIES,
    FAMILIES,
    Case,
    paper_cases,
    volume_for,
    volume_fractions,
)

REL = 1e-12
over_families = pytest.mark.parametrize("family", list(FAMILIES))
over_distinct_families = pytest.mark.parametrize("family", list(DISTINCT_FAMILIES))


def draw_case_and_volume(data: st.DataObject, family: str) -> tuple[Case, FillCurve, float]:
    case = data.draw(FAMILIES[family], label="case")
    fc = FillCurve(case.x, case.h, case.x_inj)
    fraction = data.draw(volume_fractions, label="fraction of capacity")
    return case, fc, volume_for(case, fc.capacity(case.porosity), fraction)


def probe_points(data: st.DataObject, case: Case, extra: tuple[float, ...] = ()) -> np.ndarray:
    """Nodes, segment midpoints, ``extra`` points and a few arbitrary points of the domain."""
    lo, hi = float(case.x[0]), float(case.x[-1])
    arbitrary = data.draw(st.lists(st.floats(lo, hi), max_size=8), label="probe points")
    points = np.concatenate([case.x, 0.5 * (case.x[:-1] + case.x[1:]), np.array(extra + tuple(arbitrary))])
    return np.clip(points, lo, hi)


def lake_ends(plume: Plume) -> tuple[float, ...]:
    return tuple(
        v for lake in plume.lakes for v in (lake.x_left, lake.x_right, 0.5 * (lake.x_left + lake.x_right))
    )


def close(a: float, b: float, scale: float, rel: float = REL) -> bool:
    return abs(a - b) <= rel * scale


# ---------------------------------------------------------------------------------------------------------
# volumes


@over_families
@given(data=st.data())
def test_conservation(family, data):
    """trapped + exited == injected, both non-negative, and a leak side exactly when CO2 exited."""
    case, _, volume = draw_case_and_volume(data, family)
    plume = inject(case.x, case.h, case.x_inj, volume, case.porosity)
    assert plume.trapped >= 0.0 and plume.exited >= 0.0
    assert abs(plume.trapped + plume.exited - volume) <= REL * volume
    assert (plume.leak_side is None) == (plume.exited == 0.0)


@over_families
@given(data=st.data())
def test_saturation(family, data):
    """trapped == min(V, capacity) and exited == max(V - capacity, 0), exiting on the fill curve's side."""
    case, fc, volume = draw_case_and_volume(data, family)
    cap = capacity(case.x, case.h, case.x_inj, case.porosity)
    plume = inject(case.x, case.h, case.x_inj, volume, case.porosity)
    assert close(plume.trapped, min(volume, cap), max(volume, cap))
    assert close(plume.exited, max(volume - cap, 0.0), max(volume, cap))
    if volume > cap:
        assert plume.leak_side == fc.exit_side


@over_families
@given(data=st.data())
def test_capacity_and_exit_side_match_the_reference_model(family, data):
    """Capacity and exit side equal the path-minimum characterisation (``reference``), ties included."""
    case = data.draw(FAMILIES[family], label="case")
    fc = FillCurve(case.x, case.h, case.x_inj)
    pore, side = ref.capacity_at_exit(case.x, case.h, case.x_inj)
    assert close(fc.pore_capacity, pore, case.area_scale)
    assert fc.exit_side == side
    assert close(capacity(case.x, case.h, case.x_inj, case.porosity), case.porosity * pore, case.area_scale)


@over_families
@given(data=st.data())
def test_thickness_at_capacity_matches_the_reference_model(family, data):
    """At the moment of first exit every thickness equals the reference profile."""
    case = data.draw(FAMILIES[family], label="case")
    fc = FillCurve(case.x, case.h, case.x_inj)
    points = probe_points(data, case)
    got = fc.thickness(fc.pore_capacity, 1.0, points)
    want = ref.thickness_at_exit(case.x, case.h, case.x_inj, points)
    np.testing.assert_allclose(got, want, rtol=0, atol=case.thickness_tol)


@over_families
@given(data=st.data())
def test_porosity_scaling(family, data):
    """capacity ∝ ρ; trapped(V, ρ) == ρ·trapped(V/ρ, 1); the geometry (levels, thickness) depends on V/ρ."""
    case, fc, volume = draw_case_and_volume(data, family)
    rho = case.porosity
    assert close(fc.capacity(rho), rho * fc.capacity(1.0), rho * case.area_scale)
    wet = inject(case.x, case.h, case.x_inj, volume, rho)
    unit = inject(case.x, case.h, case.x_inj, volume / rho, 1.0)
    assert close(wet.trapped, rho * unit.trapped, rho * case.area_scale)
    assert close(wet.exited, rho * unit.exited, rho * case.area_scale)
    assert len(wet.lakes) == len(unit.lakes)
    for a, b in zip(wet.lakes, unit.lakes, strict=True):
        assert close(a.level, b.level, case.height_scale)
        assert close(a.area, b.area, case.area_scale)
    points = probe_points(data, case)
    np.testing.assert_allclose(
        fc.thickness(volume, rho, points),
        fc.thickness(volume / rho, 1.0, points),
        atol=case.thickness_tol,
    )


@over_families
@given(data=st.data())
def test_capacity_is_a_sum_of_positive_fill_steps(family, data):
    """The fill curve is cumulative: segment volumes are non-negative and add up to the capacity."""
    case = data.draw(FAMILIES[family], label="case")
    fc = FillCurve(case.x, case.h, case.x_inj)
    steps = fc.cum1 - fc.cum0
    assert np.all(steps >= 0.0)
    assert np.all(fc.cum0[1:] == fc.cum1[:-1])
    assert fc.cum0[0] == 0.0 and fc.pore_capacity == fc.cum1[-1]
    assert np.all(fc.end <= fc.top)


# ---------------------------------------------------------------------------------------------------------
# invariances


def at_capacity(volume: float, fc: FillCurve, case: Case) -> bool:
    """Whether ``volume`` is within rounding of the capacity, where a surface perturbed by rounding may
    or may not just leak (compare only continuous quantities there)."""
    return abs(volume - fc.capacity(case.porosity)) <= 1e-9 * case.porosity * case.area_scale


def visible(lakes: tuple[Lake, ...], area_scale: float) -> list[Lake]:
    """Lakes larger than rounding: a lake of area ~1e-38 may vanish when h is perturbed by an ulp."""
    return [lake for lake in lakes if lake.area > REL * area_scale]


def _same_plume(
    a: Plume, b: Plume, area_scale: float, height_scale: float, shift: float = 0.0, boundary: bool = False
) -> None:
    assert close(a.trapped, b.trapped, area_scale) and close(a.exited, b.exited, area_scale)
    if boundary:
        # at a merge instant (here: exactly full) two lakes touching at one level and the merged lake are
        # the same CO2; which of the two a perturbed surface reports is rounding (thicknesses are compared)
        return
    assert a.leak_side == b.leak_side
    lakes_a, lakes_b = visible(a.lakes, area_scale), visible(b.lakes, area_scale)
    assert len(lakes_a) == len(lakes_b)
    for la, lb in zip(lakes_a, lakes_b, strict=True):
        assert close(la.area, lb.area, area_scale)
        assert close(la.level + shift, lb.level, height_scale)
        assert la.full == lb.full


@over_families
@given(data=st.data())
def test_adding_a_constant_to_h(family, data):
    """h + c: the same volumes, lakes and thicknesses; every contact level shifts by c."""
    case, fc, volume = draw_case_and_volume(data, family)
    shift = data.draw(st.sampled_from([-4.0, -0.75, 0.0625, 1.0, 3.0]), label="shift")
    shifted = case.h + shift
    # rounding may merge two heights an ulp apart; keep cases whose order and ties survive the shift
    order = np.argsort(case.h, kind="stable")
    assume(np.array_equal(order, np.argsort(shifted, kind="stable")))
    assume(np.array_equal(np.diff(case.h[order]) == 0, np.diff(shifted[order]) == 0))
    height_scale = case.height_scale + abs(shift)
    area_scale = (case.x[-1] - case.x[0]) * height_scale
    a = fc.plume(volume, case.porosity)
    b = inject(case.x, shifted, case.x_inj, volume, case.porosity)
    boundary = at_capacity(volume, fc, case)
    _same_plume(a, b, case.porosity * area_scale, height_scale, shift, boundary=boundary)
    if not boundary:
        for la, lb in zip(visible(a.lakes, area_scale), visible(b.lakes, area_scale), strict=True):
            assert close(la.x_left, lb.x_left, case.x[-1] - case.x[0], 1e-9)
            assert close(la.x_right, lb.x_right, case.x[-1] - case.x[0], 1e-9)
    points = probe_points(data, case)
    moved = FillCurve(case.x, shifted, case.x_inj)
    np.testing.assert_allclose(
        fc.thickness(volume, case.porosity, points),
        moved.thickness(volume, case.porosity, points),
        atol=case.thickness_tol + REL * abs(shift),
    )


@over_families
@given(data=st.data())
def test_scaling_h_or_x_scales_volumes(family, data):
    """h -> a·h scales volumes, levels and thicknesses by a; x -> b·x scales volumes and lake ends by b."""
    case, fc, volume = draw_case_and_volume(data, family)
    a = data.draw(st.sampled_from([0.125, 0.5, 2.0, 8.0]), label="a")
    b = data.draw(st.sampled_from([0.25, 0.5, 2.0, 16.0]), label="b")
    assume(b * case.x[0] < b * case.x_inj < b * case.x[-1])
    base = fc.plume(volume, case.porosity)
    tall = inject(case.x, a * case.h, case.x_inj, a * volume, case.porosity)
    wide = inject(b * case.x, case.h, b * case.x_inj, b * volume, case.porosity)
    for scaled, fv, fx, fh in ((tall, a, 1.0, a), (wide, b, b, 1.0)):
        assert close(scaled.trapped, fv * base.trapped, fv * case.porosity * case.area_scale)
        assert close(scaled.exited, fv * base.exited, fv * max(volume, case.area_scale))
        assert scaled.leak_side == base.leak_side
        assert len(scaled.lakes) == len(base.lakes)
        for ls, lb in zip(scaled.lakes, base.lakes, strict=True):
            assert close(ls.area, fv * lb.area, fv * case.area_scale)
            assert close(ls.level, fh * lb.level, fh * case.height_scale)
            assert close(ls.x_left, fx * lb.x_left, fx * np.abs(case.x).max())
            assert close(ls.x_right, fx * lb.x_right, fx * np.abs(case.x).max())


@over_distinct_families
@given(data=st.data())
def test_mirror_symmetry(family, data):
    """x -> -x (arrays reversed): same volumes and lakes mirrored; the leak side swaps. No ties (the tie
    rules prefer the left and are not mirror-symmetric), injector never on a node."""
    case = data.draw(DISTINCT_FAMILIES[family], label="case")
    assume(not np.any(case.x == case.x_inj))
    fc = FillCurve(case.x, case.h, case.x_inj)
    volume = volume_for(case, fc.capacity(case.porosity), data.draw(volume_fractions, label="fraction"))
    mx, mh = -case.x[::-1], case.h[::-1]
    mirrored = FillCurve(mx, mh, -case.x_inj)
    assert {fc.exit_side, mirrored.exit_side} == {"left", "right"}
    assert close(mirrored.pore_capacity, fc.pore_capacity, case.area_scale)
    a, b = fc.plume(volume, case.porosity), mirrored.plume(volume, case.porosity)
    assert close(a.trapped, b.trapped, case.area_scale) and close(a.exited, b.exited, case.area_scale)
    if a.leak_side is not None and b.leak_side is not None:
        assert {a.leak_side, b.leak_side} == {"left", "right"}
    if not at_capacity(volume, fc, case):
        assert (a.leak_side is None) == (b.leak_side is None)
        lakes_a, lakes_b = visible(a.lakes, case.area_scale), visible(b.lakes, case.area_scale)
        assert len(lakes_a) == len(lakes_b)
        span = np.abs(case.x).max()
        for la, lb in zip(lakes_a, reversed(lakes_b), strict=True):
            assert close(la.x_left, -lb.x_right, span) and close(la.x_right, -lb.x_left, span)
            assert close(la.level, lb.level, case.height_scale) and close(la.area, lb.area, case.area_scale)
    points = probe_points(data, case)
    np.testing.assert_allclose(
        fc.thickness(volume, case.porosity, points),
        mirrored.thickness(volume, case.porosity, -points),
        atol=case.thickness_tol,
    )


@over_families
@given(data=st.data())
def test_refinement_invariance(family, data):
    """Inserting collinear nodes (segment midpoints, heights interpolated) changes nothing."""
    case, fc, volume = draw_case_and_volume(data, family)
    split = np.array(data.draw(st.lists(st.booleans(), min_size=len(case.x) - 1, max_size=len(case.x) - 1)))
    x_mid = 0.5 * (case.x[:-1] + case.x[1:])[split]
    h_mid = 0.5 * (case.h[:-1] + case.h[1:])[split]
    order = np.argsort(np.concatenate([case.x, x_mid]), kind="stable")
    fine_x = np.concatenate([case.x, x_mid])[order]
    fine_h = np.concatenate([case.h, h_mid])[order]
    fine = FillCurve(fine_x, fine_h, case.x_inj)
    assert fine.exit_side == fc.exit_side
    assert close(fine.pore_capacity, fc.pore_capacity, case.area_scale)
    a, b = fc.plume(volume, case.porosity), fine.plume(volume, case.porosity)
    _same_plume(
        a, b, case.porosity * case.area_scale, case.height_scale, boundary=at_capacity(volume, fc, case)
    )
    points = probe_points(data, case, lake_ends(a))
    np.testing.assert_allclose(
        fc.thickness(volume, case.porosity, points),
        fine.thickness(volume, case.porosity, points),
        atol=case.thickness_tol,
    )


# ---------------------------------------------------------------------------------------------------------
# lakes and observations


@over_families
@given(data=st.data())
def test_lake_areas_and_thickness_integral_equal_trapped(family, data):
    """Σ lake.area·ρ == trapped == ρ·∫ thickness dx; lakes are disjoint intervals sorted left to right.

    The thickness is linear between the nodes and the lake ends, so the trapezoid rule on those
    breakpoints integrates it exactly."""
    case, fc, volume = draw_case_and_volume(data, family)
    plume = fc.plume(volume, case.porosity)
    tol = case.porosity * case.area_scale
    assert close(math.fsum(lake.area for lake in plume.lakes) * case.porosity, plume.trapped, tol)
    breaks = np.unique(
        np.concatenate([case.x, [v for lake in plume.lakes for v in (lake.x_left, lake.x_right)]])
    )
    observed = np.array([plume.observe(float(v))[1] for v in breaks])
    assert close(case.porosity * ref.integrate_piecewise_linear(breaks, observed), plume.trapped, tol)
    kernel = fc.thickness(volume, case.porosity, breaks)
    assert close(case.porosity * ref.integrate_piecewise_linear(breaks, kernel), plume.trapped, tol)
    for left, right in zip(plume.lakes, plume.lakes[1:], strict=False):
        assert left.x_right <= right.x_left
    for lake in plume.lakes:
        assert case.x[0] <= lake.x_left < lake.x_right <= case.x[-1] and lake.area > 0
        assert close(lake.area, _wetted_area(case, lake), case.area_scale)


def _wetted_area(case: Case, lake: Lake) -> float:
    """∫ over the lake's wetted interval of (h - level), from the reference integrals."""
    x, h = case.x, case.h
    inner = (x > lake.x_left) & (x < lake.x_right)
    px = np.concatenate([[lake.x_left], x[inner], [lake.x_right]])
    ph = np.concatenate([[ref.interp(x, h, lake.x_left)], h[inner], [ref.interp(x, h, lake.x_right)]])
    return math.fsum(
        ref.segment_area(px[i], px[i + 1], ph[i], ph[i + 1], lake.level) for i in range(len(px) - 1)
    )


@over_families
@given(data=st.data())
def test_observe_is_consistent_with_lakes(family, data):
    """thickness == top - level inside a lake where top > level, exactly (0.0, 0.0) elsewhere; the kernel
    path (FillCurve.thickness) agrees."""
    case, fc, volume = draw_case_and_volume(data, family)
    plume = fc.plume(volume, case.porosity)
    points = probe_points(data, case, lake_ends(plume))
    kernel = fc.thickness(volume, case.porosity, points)
    for y, t_kernel in zip(points, kernel, strict=True):
        top, thickness = plume.observe(float(y))
        surface = float(np.interp(y, case.x, case.h))
        wet = [lake for lake in plume.lakes if lake.x_left <= y <= lake.x_right and surface > lake.level]
        if wet:
            assert len(wet) == 1
            assert close(top, surface, case.height_scale)
            assert close(thickness, top - wet[0].level, case.thickness_tol, 1.0) and thickness > 0
        else:
            assert (top, thickness) == (0.0, 0.0)
            assert type(top) is float and type(thickness) is float
        assert close(float(t_kernel), thickness, case.thickness_tol, 1.0)


@over_families
@given(data=st.data())
def test_every_lake_but_the_active_one_is_full_at_a_saddle(family, data):
    """At most one lake is partly full (none once CO2 exits), and every full lake stands at the height of
    a saddle at one of its ends: a domain end or a local minimum node of h (derived from h alone)."""
    case, fc, volume = draw_case_and_volume(data, family)
    plume = fc.plume(volume, case.porosity)
    partly = [lake for lake in plume.lakes if not lake.full]
    assert len(partly) <= (0 if plume.exited > 0 else 1)
    for lake in plume.lakes:
        if not lake.full:
            continue
        ends = [j for j in range(len(case.x)) if case.x[j] in (lake.x_left, lake.x_right)]
        saddles = [j for j in ends if case.h[j] == lake.level and ref.is_saddle_node(case.h, j)]
        assert saddles, f"full lake {lake} does not stand at a saddle"


@over_families
@given(data=st.data())
def test_monotone_in_volume(family, data):
    """trapped and the thickness at every point are non-decreasing in the injected volume."""
    case = data.draw(FAMILIES[family], label="case")
    fc = FillCurve(case.x, case.h, case.x_inj)
    fractions = sorted(data.draw(st.lists(volume_fractions, min_size=2, max_size=6), label="fractions"))
    volumes = [volume_for(case, fc.capacity(case.porosity), f) for f in fractions]
    points = probe_points(data, case)
    previous_trapped, previous = -1.0, np.zeros(len(points))
    for volume in volumes:
        trapped, _ = fc.split(volume, case.porosity)
        thickness = fc.thickness(volume, case.porosity, points)
        assert trapped >= previous_trapped
        assert np.all(thickness >= previous - case.thickness_tol)
        previous_trapped, previous = trapped, thickness


@over_families
@given(data=st.data())
def test_only_the_cumulative_volume_matters(family, data):
    """Queries are pure functions of the cumulative volume: many small injections == one large one, in
    any query order, and the per-step trapped increments add up to the final trapped volume."""
    case = data.draw(FAMILIES[family], label="case")
    fc = FillCurve(case.x, case.h, case.x_inj)
    cap = fc.capacity(case.porosity)
    steps = data.draw(st.lists(st.floats(0.0, 0.5), min_size=1, max_size=12), label="steps")
    cumulative, total = [], 0.0
    for step in steps:
        total += volume_for(case, cap, step)
        cumulative.append(total)
    points = probe_points(data, case)
    in_order = [(fc.split(v, case.porosity), fc.thickness(v, case.porosity, points)) for v in cumulative]
    shuffled = data.draw(st.permutations(range(len(cumulative))), label="query order")
    for i in shuffled:
        split, thickness = (
            fc.split(cumulative[i], case.porosity),
            fc.thickness(cumulative[i], case.porosity, points),
        )
        assert split == in_order[i][0] and np.array_equal(thickness, in_order[i][1])
    one = inject(case.x, case.h, case.x_inj, total, case.porosity)
    many = fc.plume(total, case.porosity)
    assert (one.trapped, one.exited, one.leak_side, one.lakes) == (
        many.trapped,
        many.exited,
        many.leak_side,
        many.lakes,
    )
    increments = np.diff([0.0] + [s[0] for s, _ in in_order])
    assert np.all(increments >= 0.0)
    assert close(math.fsum(increments), one.trapped, case.porosity * case.area_scale)


# ---------------------------------------------------------------------------------------------------------
# batch functions and the closed form


def _batch_rows(data: st.DataObject, family: str) -> tuple[np.ndarray, list[Case]]:
    """Several cases on one grid: more paper surfaces, or permutations of one random surface."""
    first = data.draw(FAMILIES[family], label="case")
    count = data.draw(st.integers(1, 6), label="rows")
    if family == "paper":
        rows = [first] + [data.draw(paper_cases()) for _ in range(count - 1)]
    else:
        rows = [first]
        for _ in range(count - 1):
            h = np.array(data.draw(st.permutations(first.h.tolist())))
            x_inj = data.draw(
                st.floats(float(first.x[0]), float(first.x[-1]), exclude_min=True, exclude_max=True)
            )
            rows.append(Case(first.x, h, x_inj, data.draw(st.floats(0.1, 2.0)), family))
    return first.x, rows


@over_families
@given(data=st.data())
def test_inject_batch_agrees_exactly_with_inject(family, data):
    x, rows = _batch_rows(data, family)
    fractions = [data.draw(volume_fractions) for _ in rows]
    fcs = [FillCurve(x, c.h, c.x_inj) for c in rows]
    volumes = np.array(
        [volume_for(c, fc.capacity(c.porosity), f) for c, fc, f in zip(rows, fcs, fractions, strict=True)]
    )
    trapped, exited = inject_batch(
        x,
        np.array([c.h for c in rows]),
        np.array([c.x_inj for c in rows]),
        volumes,
        np.array([c.porosity for c in rows]),
    )
    for i, (c, v) in enumerate(zip(rows, volumes, strict=True)):
        plume = inject(x, c.h, c.x_inj, v, c.porosity)
        assert (trapped[i], exited[i]) == (plume.trapped, plume.exited)


@over_families
@given(data=st.data())
def test_observe_batch_agrees_exactly_with_fill_curves(family, data):
    x, rows = _batch_rows(data, family)
    fractions = data.draw(st.lists(volume_fractions, min_size=1, max_size=4), label="fractions")
    fcs = [FillCurve(x, c.h, c.x_inj) for c in rows]
    volumes = np.array(
        [
            [volume_for(c, fc.capacity(c.porosity), f) for f in fractions]
            for c, fc in zip(rows, fcs, strict=True)
        ]
    )
    points = probe_points(data, rows[0])
    porosities = np.array([c.porosity for c in rows])
    result = observe_batch(
        x, np.array([c.h for c in rows]), np.array([c.x_inj for c in rows]), volumes, porosities, points
    )
    for i, (c, fc) in enumerate(zip(rows, fcs, strict=True)):
        assert result.capacity[i] == fc.capacity(c.porosity)
        assert result.exit_side[i] == (-1 if fc.exit_side == "left" else 1)
        np.testing.assert_allclose(
            result.top[i], fc.top_height(points), rtol=0, atol=4 * np.finfo(float).eps * rows[0].height_scale
        )
        for t, v in enumerate(volumes[i]):
            assert np.array_equal(result.thickness[i, t], fc.thickness(v, c.porosity, points))


@over_families
@given(data=st.data())
def test_closed_form_level_matches_bisection(family, data):
    """The closed-form contact level equals a brute-force bisection of A(d) = target on the active lake."""
    case = data.draw(FAMILIES[family], label="case")
    fc = FillCurve(case.x, case.h, case.x_inj)
    assume(fc.pore_capacity > 0)
    area = data.draw(st.floats(0.0, 1.0), label="fraction") * fc.pore_capacity
    k, level = fc.level(area, 1.0)
    a, b, lo, hi = int(fc.seg_a[k]), int(fc.seg_b[k]), float(fc.end[k]), float(fc.top[k])
    assert lo <= level <= hi
    target = fc.area0[k] + (area - fc.cum0[k])
    assert close(ref.area_above(case.x, case.h, a, b, level), target, case.area_scale)
    assert close(level, ref.bisect_level(case.x, case.h, a, b, lo, hi, target), case.height_scale)


@given(case=paper_cases())
def test_paper_capacity_is_at_most_the_best_interior_peak(case):
    """On paper surfaces the end regions hold nothing, so no injector beats the best interior peak (the
    trap-efficiency denominator), and injecting at that peak reaches it."""
    best = max_capacity(case.x, case.h, case.porosity)
    assert capacity(case.x, case.h, case.x_inj, case.porosity) <= best
    peaks = region_peaks(case.x, case.h)
    assert best == max((capacity(case.x, case.h, float(p), case.porosity) for p in peaks), default=0.0)
    for p in peaks:
        assert 0.0 < p < 1.0
