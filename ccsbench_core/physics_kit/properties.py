"""The physics properties: each one a function ``check(implementation, cases, data)`` that hypothesis runs.

A property draws what it needs (a :class:`Case` from ``cases``, volumes, probe points) from
``data = st.data()`` and raises ``AssertionError`` when the implementation violates it. Every property is
registered in :data:`PROPERTIES` with its kind:

* **API contract**: holds by construction in ``ccsbench_core.spillpoint`` (e.g. exited is computed as
  injected − trapped), so on its own it checks the API a variant exposes, not the physics; its ``twins``
  name the independent checks that cover the same claim;
* **independent**: compares with something that does not share the implementation's bookkeeping: the
  reference model (:mod:`~ccsbench_core.physics_kit.reference`: capacities, exit sides and the profile at
  the first exit), the direct geometry of the lakes (their pore area integrated from h, their ends on h),
  or a metamorphic relation (transform the surface, compare the answers).

Tolerances: volumes to 1e-12 relative to the surface's natural area (domain width × largest |h|, × ρ for
CO2 volumes), levels and thicknesses to 1e-12 relative to the largest |h| plus what an ulp of x moves on
the steepest segment (``Case.thickness_tol``), unless a property is exact by construction (then ``==``).
The reference model encodes the tie rules documented in ``ccsbench_core.spillpoint`` (ties to the left);
the ``random`` and ``dyadic`` families are full of ties.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ccsbench_core.physics_kit import reference as ref
from ccsbench_core.physics_kit._hypothesis import assume, st
from ccsbench_core.physics_kit.implementation import LakeLike, PhysicsImplementation, PlumeLike
from ccsbench_core.physics_kit.strategies import Case, volume_for, volume_fractions

REL = 1e-12
CONTRACT = "API contract"
INDEPENDENT = "independent"

Check = Callable[[PhysicsImplementation, st.SearchStrategy[Case], st.DataObject], None]


@dataclass(frozen=True)
class PhysicsProperty:
    """One property of the kit. ``tie_free``: drawn from the families' tie-free variants; ``requires``:
    optional callables of the implementation it needs (skipped without them)."""

    name: str
    check: Check
    kind: str
    twins: tuple[str, ...] = ()
    tie_free: bool = False
    requires: tuple[str, ...] = ()

    @property
    def summary(self) -> str:
        """The first paragraph of the check's docstring, on one line."""
        return " ".join((self.check.__doc__ or "").strip().split("\n\n")[0].split())


#: Every property of the kit by name, in the order they run.
PROPERTIES: dict[str, PhysicsProperty] = {}


def physics_property(
    kind: str, twins: Sequence[str] = (), tie_free: bool = False, requires: Sequence[str] = ()
) -> Callable[[Check], Check]:
    """Register the decorated check in :data:`PROPERTIES` under its function name."""
    if kind not in (CONTRACT, INDEPENDENT):
        raise ValueError(f"kind: expected {CONTRACT!r} or {INDEPENDENT!r}, got {kind!r}")
    if kind == CONTRACT and not twins:
        raise ValueError("twins: an API contract must name the independent checks that cover it")

    def register(check: Check) -> Check:
        PROPERTIES[check.__name__] = PhysicsProperty(
            check.__name__, check, kind, tuple(twins), tie_free, tuple(requires)
        )
        return check

    return register


# ---------------------------------------------------------------------------------------------------------
# helpers


def close(a: float, b: float, scale: float, rel: float = REL) -> bool:
    """|a - b| <= rel × scale."""
    return abs(a - b) <= rel * scale


def _check(condition: bool, message: str) -> None:
    if not condition:
        raise AssertionError(message)


def _case_and_volume(
    impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject
) -> tuple[Case, float, float]:
    """(case, capacity, a CO2 volume: empty, partial, exactly full or spilling)."""
    case = data.draw(cases, label="case")
    cap = impl.capacity(case.x, case.h, case.x_inj, case.porosity)
    fraction = data.draw(volume_fractions, label="fraction of capacity")
    return case, cap, volume_for(case, cap, fraction)


def _probe_points(data: st.DataObject, case: Case, extra: tuple[float, ...] = ()) -> np.ndarray:
    """Nodes, segment midpoints, ``extra`` points and a few arbitrary points of the domain."""
    lo, hi = float(case.x[0]), float(case.x[-1])
    arbitrary = data.draw(st.lists(st.floats(lo, hi), max_size=8), label="probe points")
    points = np.concatenate([case.x, 0.5 * (case.x[:-1] + case.x[1:]), np.array(extra + tuple(arbitrary))])
    return np.clip(points, lo, hi)


def _lake_ends(plume: PlumeLike) -> tuple[float, ...]:
    return tuple(
        v for lake in plume.lakes for v in (lake.x_left, lake.x_right, 0.5 * (lake.x_left + lake.x_right))
    )


def _lake_tuple(lake: LakeLike) -> tuple[float, float, float, float, bool]:
    return (lake.x_left, lake.x_right, lake.level, lake.area, lake.full)


def _plume_tuple(plume: PlumeLike) -> tuple:
    return (plume.trapped, plume.exited, plume.leak_side, tuple(_lake_tuple(lake) for lake in plume.lakes))


def _geometric_trapped(case: Case, plume: PlumeLike, porosity: float) -> float:
    """ρ·Σ ∫_lake max(h - level, 0) dx over each lake's interval: trapped CO2 from the lake geometry."""
    areas = [ref.wetted_area(case.x, case.h, lake.x_left, lake.x_right, lake.level) for lake in plume.lakes]
    return porosity * math.fsum(areas)


def _at_capacity(volume: float, capacity: float, case: Case) -> bool:
    """Whether ``volume`` is within rounding of the capacity, where a surface perturbed by rounding may
    or may not just leak (compare only continuous quantities there)."""
    return abs(volume - capacity) <= 1e-9 * case.porosity * case.area_scale


def _visible(lakes: Sequence[LakeLike], area_scale: float) -> list[LakeLike]:
    """Lakes larger than rounding: a lake of area ~1e-38 may vanish when h is perturbed by an ulp."""
    return [lake for lake in lakes if lake.area > REL * area_scale]


def _same_plume(
    a: PlumeLike,
    b: PlumeLike,
    area_scale: float,
    height_scale: float,
    shift: float = 0.0,
    boundary: bool = False,
) -> None:
    _check(close(a.trapped, b.trapped, area_scale), f"trapped {a.trapped!r} != {b.trapped!r}")
    _check(close(a.exited, b.exited, area_scale), f"exited {a.exited!r} != {b.exited!r}")
    if boundary:
        # at a merge instant (here: exactly full) two lakes touching at one level and the merged lake are
        # the same CO2; which of the two a perturbed surface reports is rounding (thicknesses are compared)
        return
    _check(a.leak_side == b.leak_side, f"leak side {a.leak_side!r} != {b.leak_side!r}")
    lakes_a, lakes_b = _visible(a.lakes, area_scale), _visible(b.lakes, area_scale)
    _check(len(lakes_a) == len(lakes_b), f"{len(lakes_a)} lakes != {len(lakes_b)} lakes")
    for la, lb in zip(lakes_a, lakes_b, strict=True):
        _check(close(la.area, lb.area, area_scale), f"lake area {la.area!r} != {lb.area!r}")
        _check(
            close(la.level + shift, lb.level, height_scale), f"level {la.level!r} + {shift} != {lb.level!r}"
        )
        _check(la.full == lb.full, f"lake full {la.full} != {lb.full}")


def _assert_thickness(got: np.ndarray, want: np.ndarray, atol: float, what: str) -> None:
    np.testing.assert_allclose(got, want, rtol=0, atol=atol, err_msg=what)


# ---------------------------------------------------------------------------------------------------------
# volumes


@physics_property(CONTRACT, twins=("trapped_and_exited_from_the_lake_geometry",))
def conservation(impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject) -> None:
    """trapped + exited == injected, both non-negative, and a leak side exactly when CO2 exited.

    API contract (``ccsbench_core.spillpoint`` computes exited = injected − trapped); independent twin:
    ``trapped_and_exited_from_the_lake_geometry``."""
    case, _, volume = _case_and_volume(impl, cases, data)
    plume = impl.inject(case.x, case.h, case.x_inj, volume, case.porosity)
    _check(
        plume.trapped >= 0.0 and plume.exited >= 0.0, f"negative volume: {plume.trapped!r}, {plume.exited!r}"
    )
    _check(
        abs(plume.trapped + plume.exited - volume) <= REL * volume,
        f"trapped {plume.trapped!r} + exited {plume.exited!r} != injected {volume!r}",
    )
    _check(
        (plume.leak_side is None) == (plume.exited == 0.0),
        f"leak side {plume.leak_side!r} with exited {plume.exited!r}",
    )


@physics_property(
    CONTRACT,
    twins=("capacity_and_exit_side_match_the_reference_model", "trapped_and_exited_from_the_lake_geometry"),
)
def saturation(impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject) -> None:
    """trapped == min(V, capacity) and exited == max(V − capacity, 0), exiting on the exit side.

    API contract (``inject`` and ``capacity`` come from one fill sequence); independent twins:
    ``capacity_and_exit_side_match_the_reference_model``, ``trapped_and_exited_from_the_lake_geometry``."""
    case, cap, volume = _case_and_volume(impl, cases, data)
    plume = impl.inject(case.x, case.h, case.x_inj, volume, case.porosity)
    scale = max(volume, cap)
    _check(close(plume.trapped, min(volume, cap), scale), f"trapped {plume.trapped!r}, capacity {cap!r}")
    _check(close(plume.exited, max(volume - cap, 0.0), scale), f"exited {plume.exited!r}, capacity {cap!r}")
    if volume > cap:
        side = impl.exit_side(case.x, case.h, case.x_inj, case.porosity)
        _check(plume.leak_side == side, f"leak side {plume.leak_side!r}, exit side {side!r}")


@physics_property(INDEPENDENT)
def capacity_and_exit_side_match_the_reference_model(
    impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject
) -> None:
    """Capacity and exit side equal the path-minimum characterisation of the reference model, ties included.

    Independent check (reference model)."""
    case = data.draw(cases, label="case")
    pore, side = ref.capacity_at_exit(case.x, case.h, case.x_inj)
    unit = impl.capacity(case.x, case.h, case.x_inj, 1.0)
    _check(close(unit, pore, case.area_scale), f"capacity at rho = 1: {unit!r}, reference {pore!r}")
    got_side = impl.exit_side(case.x, case.h, case.x_inj, 1.0)
    _check(got_side == side, f"exit side {got_side!r}, reference {side!r}")
    cap = impl.capacity(case.x, case.h, case.x_inj, case.porosity)
    _check(close(cap, case.porosity * pore, case.area_scale), f"capacity {cap!r}, reference rho*{pore!r}")


@physics_property(INDEPENDENT)
def thickness_at_capacity_matches_the_reference_model(
    impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject
) -> None:
    """At the moment of first exit (V = capacity) every thickness equals the reference profile.

    Independent check (reference model)."""
    case = data.draw(cases, label="case")
    points = _probe_points(data, case)
    cap = impl.capacity(case.x, case.h, case.x_inj, 1.0)
    got = impl.thickness(case.x, case.h, case.x_inj, cap, 1.0, points)
    want = ref.thickness_at_exit(case.x, case.h, case.x_inj, points)
    _assert_thickness(got, want, case.thickness_tol, "thickness at capacity vs the reference profile")


@physics_property(INDEPENDENT)
def trapped_and_exited_from_the_lake_geometry(
    impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject
) -> None:
    """ρ·Σ_lakes ∫(h − level) dx == min(V, ρ·C) and V − that == exited, with C the reference capacity and
    each lake's integral taken over its own interval and level; CO2 exits on the reference exit side
    once V > ρ·C and not before.

    Independent check (lake geometry and reference model); twin of ``conservation`` and ``saturation``."""
    case = data.draw(cases, label="case")
    rho = case.porosity
    pore, side = ref.capacity_at_exit(case.x, case.h, case.x_inj)
    cap = rho * pore
    volume = volume_for(case, cap, data.draw(volume_fractions, label="fraction of capacity"))
    plume = impl.inject(case.x, case.h, case.x_inj, volume, rho)
    geometric = _geometric_trapped(case, plume, rho)
    scale = rho * case.area_scale + volume
    _check(
        close(geometric, min(volume, cap), scale),
        f"lakes hold {geometric!r}, min(V, rho*C) {min(volume, cap)!r}",
    )
    _check(
        close(plume.exited, volume - geometric, scale),
        f"exited {plume.exited!r}, V - lakes {volume - geometric!r}",
    )
    if not _at_capacity(volume, cap, case):
        want = side if volume > cap else None
        _check(plume.leak_side == want, f"leak side {plume.leak_side!r} at V {volume!r}, rho*C {cap!r}")


@physics_property(CONTRACT, twins=("porosity_scaling_by_the_reference_model",))
def porosity_scaling(
    impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject
) -> None:
    """capacity ∝ ρ; trapped(V, ρ) == ρ·trapped(V/ρ, 1); the geometry (levels, thickness) depends on V/ρ.

    API contract (``ccsbench_core.spillpoint`` fills the pore area V/ρ); independent twin:
    ``porosity_scaling_by_the_reference_model``."""
    case, _, volume = _case_and_volume(impl, cases, data)
    x, h, x_inj, rho = case.x, case.h, case.x_inj, case.porosity
    cap, unit_cap = impl.capacity(x, h, x_inj, rho), impl.capacity(x, h, x_inj, 1.0)
    _check(close(cap, rho * unit_cap, rho * case.area_scale), f"capacity {cap!r} != rho*{unit_cap!r}")
    wet = impl.inject(x, h, x_inj, volume, rho)
    unit = impl.inject(x, h, x_inj, volume / rho, 1.0)
    _check(
        close(wet.trapped, rho * unit.trapped, rho * case.area_scale),
        "trapped(V, rho) != rho*trapped(V/rho, 1)",
    )
    _check(
        close(wet.exited, rho * unit.exited, rho * case.area_scale), "exited(V, rho) != rho*exited(V/rho, 1)"
    )
    _check(len(wet.lakes) == len(unit.lakes), f"{len(wet.lakes)} lakes != {len(unit.lakes)} lakes")
    for a, b in zip(wet.lakes, unit.lakes, strict=True):
        _check(close(a.level, b.level, case.height_scale), f"level {a.level!r} != {b.level!r}")
        _check(close(a.area, b.area, case.area_scale), f"lake area {a.area!r} != {b.area!r}")
    points = _probe_points(data, case)
    _assert_thickness(
        impl.thickness(x, h, x_inj, volume, rho, points),
        impl.thickness(x, h, x_inj, volume / rho, 1.0, points),
        case.thickness_tol,
        "thickness(V, rho) vs thickness(V/rho, 1)",
    )


@physics_property(INDEPENDENT)
def porosity_scaling_by_the_reference_model(
    impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject
) -> None:
    """At two porosities ρ₁, ρ₂ and one CO2 volume V: capacity(ρᵢ) == ρᵢ·C (C the reference capacity) and
    the lakes hold ρᵢ·Σ∫(h − level) dx == min(V, ρᵢ·C) by their own geometry.

    Independent check (reference model and lake geometry); twin of ``porosity_scaling``."""
    case = data.draw(cases, label="case")
    second = data.draw(st.floats(0.05, 4.0), label="second porosity")
    pore, _ = ref.capacity_at_exit(case.x, case.h, case.x_inj)
    volume = volume_for(case, case.porosity * pore, data.draw(volume_fractions, label="fraction of capacity"))
    for rho in (case.porosity, second):
        scale = rho * case.area_scale + volume
        cap = impl.capacity(case.x, case.h, case.x_inj, rho)
        _check(
            close(cap, rho * pore, rho * case.area_scale),
            f"capacity at rho = {rho!r}: {cap!r}, rho*C {rho * pore!r}",
        )
        plume = impl.inject(case.x, case.h, case.x_inj, volume, rho)
        geometric = _geometric_trapped(case, plume, rho)
        _check(
            close(geometric, min(volume, rho * pore), scale),
            f"at rho = {rho!r} the lakes hold {geometric!r}, min(V, rho*C) {min(volume, rho * pore)!r}",
        )


# ---------------------------------------------------------------------------------------------------------
# invariances


@physics_property(INDEPENDENT)
def adding_a_constant_to_h(
    impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject
) -> None:
    """h + c: the same volumes, lakes and thicknesses; every contact level shifts by c.

    Independent check (metamorphic)."""
    case, cap, volume = _case_and_volume(impl, cases, data)
    shift = data.draw(st.sampled_from([-4.0, -0.75, 0.0625, 1.0, 3.0]), label="shift")
    shifted = case.h + shift
    # rounding may merge two heights an ulp apart; keep cases whose order and ties survive the shift
    order = np.argsort(case.h, kind="stable")
    assume(np.array_equal(order, np.argsort(shifted, kind="stable")))
    assume(np.array_equal(np.diff(case.h[order]) == 0, np.diff(shifted[order]) == 0))
    height_scale = case.height_scale + abs(shift)
    area_scale = (case.x[-1] - case.x[0]) * height_scale
    a = impl.inject(case.x, case.h, case.x_inj, volume, case.porosity)
    b = impl.inject(case.x, shifted, case.x_inj, volume, case.porosity)
    boundary = _at_capacity(volume, cap, case)
    _same_plume(a, b, case.porosity * area_scale, height_scale, shift, boundary=boundary)
    if not boundary:
        span = case.x[-1] - case.x[0]
        for la, lb in zip(_visible(a.lakes, area_scale), _visible(b.lakes, area_scale), strict=True):
            _check(close(la.x_left, lb.x_left, span, 1e-9), f"x_left {la.x_left!r} != {lb.x_left!r}")
            _check(close(la.x_right, lb.x_right, span, 1e-9), f"x_right {la.x_right!r} != {lb.x_right!r}")
    points = _probe_points(data, case)
    _assert_thickness(
        impl.thickness(case.x, case.h, case.x_inj, volume, case.porosity, points),
        impl.thickness(case.x, shifted, case.x_inj, volume, case.porosity, points),
        case.thickness_tol + REL * abs(shift),
        "thickness under h + c",
    )


@physics_property(INDEPENDENT)
def scaling_h_or_x_scales_volumes(
    impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject
) -> None:
    """h → a·h scales volumes, levels and thicknesses by a; x → b·x scales volumes and lake ends by b.

    Independent check (metamorphic)."""
    case, _, volume = _case_and_volume(impl, cases, data)
    a = data.draw(st.sampled_from([0.125, 0.5, 2.0, 8.0]), label="a")
    b = data.draw(st.sampled_from([0.25, 0.5, 2.0, 16.0]), label="b")
    assume(b * case.x[0] < b * case.x_inj < b * case.x[-1])
    # power-of-two scalings are exact only above the subnormal range (5e-324 * 0.125 underflows to 0)
    assume(volume == 0.0 or min(a, b) * volume >= np.finfo(float).tiny)
    base = impl.inject(case.x, case.h, case.x_inj, volume, case.porosity)
    tall = impl.inject(case.x, a * case.h, case.x_inj, a * volume, case.porosity)
    wide = impl.inject(b * case.x, case.h, b * case.x_inj, b * volume, case.porosity)
    span = np.abs(case.x).max()
    for what, scaled, fv, fx, fh in (("h -> a*h", tall, a, 1.0, a), ("x -> b*x", wide, b, b, 1.0)):
        _check(
            close(scaled.trapped, fv * base.trapped, fv * case.porosity * case.area_scale),
            f"{what}: trapped {scaled.trapped!r}, expected {fv} * {base.trapped!r}",
        )
        _check(
            close(scaled.exited, fv * base.exited, fv * max(volume, case.area_scale)),
            f"{what}: exited {scaled.exited!r}, expected {fv} * {base.exited!r}",
        )
        _check(
            scaled.leak_side == base.leak_side,
            f"{what}: leak side {scaled.leak_side!r} != {base.leak_side!r}",
        )
        _check(
            len(scaled.lakes) == len(base.lakes), f"{what}: {len(scaled.lakes)} lakes != {len(base.lakes)}"
        )
        for ls, lb in zip(scaled.lakes, base.lakes, strict=True):
            _check(close(ls.area, fv * lb.area, fv * case.area_scale), f"{what}: lake area {ls.area!r}")
            _check(close(ls.level, fh * lb.level, fh * case.height_scale), f"{what}: level {ls.level!r}")
            _check(close(ls.x_left, fx * lb.x_left, fx * span), f"{what}: x_left {ls.x_left!r}")
            _check(close(ls.x_right, fx * lb.x_right, fx * span), f"{what}: x_right {ls.x_right!r}")


@physics_property(INDEPENDENT, tie_free=True)
def mirror_symmetry(impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject) -> None:
    """x → −x (arrays reversed): same volumes and lakes mirrored; the exit side swaps. No ties (the tie
    rules prefer the left and are not mirror-symmetric), injector never on a node.

    Independent check (metamorphic)."""
    case = data.draw(cases, label="case")
    assume(not np.any(case.x == case.x_inj))
    x, h, rho = case.x, case.h, case.porosity
    cap = impl.capacity(x, h, case.x_inj, rho)
    volume = volume_for(case, cap, data.draw(volume_fractions, label="fraction"))
    mx, mh, m_inj = -x[::-1], h[::-1], -case.x_inj
    sides = {impl.exit_side(x, h, case.x_inj, 1.0), impl.exit_side(mx, mh, m_inj, 1.0)}
    _check(sides == {"left", "right"}, f"exit sides {sides!r} of the surface and its mirror image")
    pore, mirrored_pore = impl.capacity(x, h, case.x_inj, 1.0), impl.capacity(mx, mh, m_inj, 1.0)
    _check(close(mirrored_pore, pore, case.area_scale), f"capacity {pore!r}, mirrored {mirrored_pore!r}")
    a, b = impl.inject(x, h, case.x_inj, volume, rho), impl.inject(mx, mh, m_inj, volume, rho)
    _check(close(a.trapped, b.trapped, case.area_scale), f"trapped {a.trapped!r}, mirrored {b.trapped!r}")
    _check(close(a.exited, b.exited, case.area_scale), f"exited {a.exited!r}, mirrored {b.exited!r}")
    if a.leak_side is not None and b.leak_side is not None:
        _check({a.leak_side, b.leak_side} == {"left", "right"}, "the mirrored plume leaks on the same side")
    if not _at_capacity(volume, cap, case):
        _check((a.leak_side is None) == (b.leak_side is None), "only one of the two plumes leaks")
        lakes_a, lakes_b = _visible(a.lakes, case.area_scale), _visible(b.lakes, case.area_scale)
        _check(len(lakes_a) == len(lakes_b), f"{len(lakes_a)} lakes, mirrored {len(lakes_b)}")
        span = np.abs(x).max()
        for la, lb in zip(lakes_a, reversed(lakes_b), strict=True):
            _check(
                close(la.x_left, -lb.x_right, span) and close(la.x_right, -lb.x_left, span),
                f"lake [{la.x_left!r}, {la.x_right!r}], mirrored [{lb.x_left!r}, {lb.x_right!r}]",
            )
            _check(close(la.level, lb.level, case.height_scale), f"level {la.level!r}, mirrored {lb.level!r}")
            _check(close(la.area, lb.area, case.area_scale), f"lake area {la.area!r}, mirrored {lb.area!r}")
    points = _probe_points(data, case)
    _assert_thickness(
        impl.thickness(x, h, case.x_inj, volume, rho, points),
        impl.thickness(mx, mh, m_inj, volume, rho, -points),
        case.thickness_tol,
        "thickness at y vs the mirror image's at -y",
    )


@physics_property(INDEPENDENT)
def refinement_invariance(
    impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject
) -> None:
    """Inserting collinear nodes (segment midpoints, heights interpolated) changes nothing.

    Independent check (metamorphic)."""
    case, cap, volume = _case_and_volume(impl, cases, data)
    split = np.array(data.draw(st.lists(st.booleans(), min_size=len(case.x) - 1, max_size=len(case.x) - 1)))
    x_mid = 0.5 * (case.x[:-1] + case.x[1:])[split]
    h_mid = 0.5 * (case.h[:-1] + case.h[1:])[split]
    order = np.argsort(np.concatenate([case.x, x_mid]), kind="stable")
    fine_x = np.concatenate([case.x, x_mid])[order]
    fine_h = np.concatenate([case.h, h_mid])[order]
    coarse_side = impl.exit_side(case.x, case.h, case.x_inj, 1.0)
    fine_side = impl.exit_side(fine_x, fine_h, case.x_inj, 1.0)
    _check(fine_side == coarse_side, f"exit side {coarse_side!r}, refined {fine_side!r}")
    coarse_pore = impl.capacity(case.x, case.h, case.x_inj, 1.0)
    fine_pore = impl.capacity(fine_x, fine_h, case.x_inj, 1.0)
    _check(close(fine_pore, coarse_pore, case.area_scale), f"capacity {coarse_pore!r}, refined {fine_pore!r}")
    a = impl.inject(case.x, case.h, case.x_inj, volume, case.porosity)
    b = impl.inject(fine_x, fine_h, case.x_inj, volume, case.porosity)
    _same_plume(
        a, b, case.porosity * case.area_scale, case.height_scale, boundary=_at_capacity(volume, cap, case)
    )
    points = _probe_points(data, case, _lake_ends(a))
    _assert_thickness(
        impl.thickness(case.x, case.h, case.x_inj, volume, case.porosity, points),
        impl.thickness(fine_x, fine_h, case.x_inj, volume, case.porosity, points),
        case.thickness_tol,
        "thickness on the refined grid",
    )


# ---------------------------------------------------------------------------------------------------------
# lakes and observations


@physics_property(INDEPENDENT)
def lake_areas_and_thickness_integral_equal_trapped(
    impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject
) -> None:
    """Σ lake.area·ρ == trapped == ρ·∫ thickness dx; each lake's area equals ∫(h − level) over its interval;
    lakes are disjoint intervals sorted left to right.

    The thickness is linear between the nodes and the lake ends, so the trapezoid rule on those
    breakpoints integrates it exactly. Independent check (lake geometry)."""
    case, _, volume = _case_and_volume(impl, cases, data)
    rho = case.porosity
    plume = impl.inject(case.x, case.h, case.x_inj, volume, rho)
    tol = rho * case.area_scale
    areas = math.fsum(lake.area for lake in plume.lakes) * rho
    _check(close(areas, plume.trapped, tol), f"rho*Σ lake areas {areas!r}, trapped {plume.trapped!r}")
    breaks = np.unique(
        np.concatenate([case.x, [v for lake in plume.lakes for v in (lake.x_left, lake.x_right)]])
    )
    observed = np.array([plume.observe(float(v))[1] for v in breaks])
    integral = rho * ref.integrate_piecewise_linear(breaks, observed)
    _check(
        close(integral, plume.trapped, tol),
        f"rho*∫ plume.observe thickness {integral!r}, trapped {plume.trapped!r}",
    )
    if impl.has("observe"):
        kernel = impl.thickness(case.x, case.h, case.x_inj, volume, rho, breaks)
        integral = rho * ref.integrate_piecewise_linear(breaks, kernel)
        _check(
            close(integral, plume.trapped, tol),
            f"rho*∫ observe thickness {integral!r}, trapped {plume.trapped!r}",
        )
    for left, right in zip(plume.lakes, plume.lakes[1:], strict=False):
        _check(left.x_right <= right.x_left, f"lakes {_lake_tuple(left)} and {_lake_tuple(right)} overlap")
    for lake in plume.lakes:
        _check(
            case.x[0] <= lake.x_left < lake.x_right <= case.x[-1] and lake.area > 0,
            f"lake {_lake_tuple(lake)} is empty or outside the domain",
        )
        wetted = ref.wetted_area(case.x, case.h, lake.x_left, lake.x_right, lake.level)
        _check(
            close(lake.area, wetted, case.area_scale), f"lake {_lake_tuple(lake)}: ∫(h - level) = {wetted!r}"
        )


@physics_property(INDEPENDENT)
def observe_is_consistent_with_lakes(
    impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject
) -> None:
    """plume.observe(y) == (h(y), h(y) − level) inside a lake where h(y) > level, exactly (0.0, 0.0)
    elsewhere; the ``observe`` callable gives the same thickness and h(y) as the top everywhere.

    Independent check of the ``observe`` callable (the compiled kernel path of ``ccsbench_core.spillpoint``)
    against the lakes' direct geometry; for ``Plume.observe``, which computes exactly that geometry from
    the lakes, an API contract."""
    case, _, volume = _case_and_volume(impl, cases, data)
    plume = impl.inject(case.x, case.h, case.x_inj, volume, case.porosity)
    points = _probe_points(data, case, _lake_ends(plume))
    kernel_top, kernel = impl.observe_points(case.x, case.h, case.x_inj, volume, case.porosity, points)
    surfaces = np.interp(points, case.x, case.h)
    np.testing.assert_allclose(kernel_top, surfaces, rtol=0, atol=4 * np.finfo(float).eps * case.height_scale)
    for y, surface, t_kernel in zip(points, surfaces, kernel, strict=True):
        top, thickness = plume.observe(float(y))
        wet = [lake for lake in plume.lakes if lake.x_left <= y <= lake.x_right and surface > lake.level]
        if wet:
            _check(len(wet) == 1, f"at {y!r} {len(wet)} lakes overlap")
            _check(close(top, surface, case.height_scale), f"top at {y!r}: {top!r}, h = {surface!r}")
            _check(
                close(thickness, top - wet[0].level, case.thickness_tol, 1.0) and thickness > 0,
                f"thickness at {y!r}: {thickness!r}, h - level = {top - wet[0].level!r}",
            )
        else:
            _check((top, thickness) == (0.0, 0.0), f"dry point {y!r} observed as {(top, thickness)!r}")
            _check(type(top) is float and type(thickness) is float, f"dry point {y!r}: not plain floats")
        _check(
            close(float(t_kernel), thickness, case.thickness_tol, 1.0),
            f"thickness at {y!r}: observe {float(t_kernel)!r}, plume.observe {thickness!r}",
        )


@physics_property(INDEPENDENT)
def every_lake_but_the_active_one_is_full_at_a_saddle(
    impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject
) -> None:
    """At most one lake is partly full (none once CO2 exits), and every full lake stands at the height of
    a saddle at one of its ends: a domain end or a local minimum node of h.

    Independent check (saddles derived from h alone)."""
    case, _, volume = _case_and_volume(impl, cases, data)
    plume = impl.inject(case.x, case.h, case.x_inj, volume, case.porosity)
    partly = [lake for lake in plume.lakes if not lake.full]
    _check(len(partly) <= (0 if plume.exited > 0 else 1), f"{len(partly)} partly full lakes")
    for lake in plume.lakes:
        if not lake.full:
            continue
        ends = [j for j in range(len(case.x)) if case.x[j] in (lake.x_left, lake.x_right)]
        saddles = [j for j in ends if case.h[j] == lake.level and ref.is_saddle_node(case.h, j)]
        _check(bool(saddles), f"full lake {_lake_tuple(lake)} does not stand at a saddle")


@physics_property(INDEPENDENT)
def monotone_in_volume(
    impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject
) -> None:
    """trapped and the thickness at every point are non-decreasing in the injected volume.

    Independent check (for the thickness; trapped = min(V, capacity) is monotone by construction)."""
    case = data.draw(cases, label="case")
    cap = impl.capacity(case.x, case.h, case.x_inj, case.porosity)
    fractions = sorted(data.draw(st.lists(volume_fractions, min_size=2, max_size=6), label="fractions"))
    points = _probe_points(data, case)
    previous_trapped, previous = -1.0, np.zeros(len(points))
    for volume in (volume_for(case, cap, f) for f in fractions):
        trapped = impl.inject(case.x, case.h, case.x_inj, volume, case.porosity).trapped
        thickness = impl.thickness(case.x, case.h, case.x_inj, volume, case.porosity, points)
        _check(trapped >= previous_trapped, f"trapped fell to {trapped!r} at V {volume!r}")
        worst = int(np.argmin(thickness - previous))
        _check(
            bool(np.all(thickness >= previous - case.thickness_tol)),
            f"thickness at {points[worst]!r} fell from {previous[worst]!r} to {thickness[worst]!r} "
            f"at V {volume!r}",
        )
        previous_trapped, previous = trapped, thickness


def _cumulative_volumes(data: st.DataObject, case: Case, cap: float) -> list[float]:
    """1 to 12 injections of up to half the capacity each, as cumulative volumes."""
    steps = data.draw(st.lists(st.floats(0.0, 0.5), min_size=1, max_size=12), label="steps")
    cumulative, total = [], 0.0
    for step in steps:
        total += volume_for(case, cap, step)
        cumulative.append(total)
    return cumulative


@physics_property(CONTRACT, twins=("cumulative_injection_matches_the_reference_model",))
def only_the_cumulative_volume_matters(
    impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject
) -> None:
    """Queries are pure functions of the cumulative volume: plumes and thicknesses of a sequence of
    injections queried in any order are identical (==), and the per-step trapped increments are >= 0 and
    add up to the final trapped volume.

    API contract (``inject`` takes the cumulative volume and is ``FillCurve(...).plume``); independent
    twin: ``cumulative_injection_matches_the_reference_model``."""
    case = data.draw(cases, label="case")
    cap = impl.capacity(case.x, case.h, case.x_inj, case.porosity)
    cumulative = _cumulative_volumes(data, case, cap)
    points = _probe_points(data, case)

    def query(volume: float) -> tuple[tuple, np.ndarray]:
        plume = impl.inject(case.x, case.h, case.x_inj, volume, case.porosity)
        return _plume_tuple(plume), impl.thickness(case.x, case.h, case.x_inj, volume, case.porosity, points)

    in_order = [query(v) for v in cumulative]
    for i in data.draw(st.permutations(range(len(cumulative))), label="query order"):
        plume, thickness = query(cumulative[i])
        _check(plume == in_order[i][0], f"V {cumulative[i]!r}: the plume differs when queried again")
        _check(
            np.array_equal(thickness, in_order[i][1]),
            f"V {cumulative[i]!r}: thickness differs when queried again",
        )
    increments = np.diff([0.0] + [plume[0] for plume, _ in in_order])
    _check(bool(np.all(increments >= 0.0)), f"a trapped increment is negative: {increments.tolist()!r}")
    final = in_order[-1][0][0]
    _check(
        close(math.fsum(increments), final, case.porosity * case.area_scale),
        f"increments add up to {math.fsum(increments)!r}, trapped {final!r}",
    )


@physics_property(INDEPENDENT)
def cumulative_injection_matches_the_reference_model(
    impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject
) -> None:
    """After every step of a sequence of injections: each lake is a connected piece of {h >= level}
    (h == level at both ends, h >= level at the nodes inside), the lakes hold ρ·Σ∫(h − level) dx ==
    min(V, ρ·C) by their geometry, and 0 <= thickness <= the reference profile at the first exit, equal to
    it once V >= ρ·C (C the reference capacity).

    Independent check (reference model and lake geometry); twin of ``only_the_cumulative_volume_matters``."""
    case = data.draw(cases, label="case")
    rho = case.porosity
    pore, _ = ref.capacity_at_exit(case.x, case.h, case.x_inj)
    cap = rho * pore
    cumulative = _cumulative_volumes(data, case, cap)
    points = _probe_points(data, case)
    at_exit = ref.thickness_at_exit(case.x, case.h, case.x_inj, points)
    tol = case.thickness_tol
    for volume in cumulative:
        plume = impl.inject(case.x, case.h, case.x_inj, volume, rho)
        for lake in plume.lakes:
            ends = (ref.interp(case.x, case.h, lake.x_left), ref.interp(case.x, case.h, lake.x_right))
            _check(
                all(abs(end - lake.level) <= tol for end in ends),
                f"V {volume!r}: lake {_lake_tuple(lake)} ends at heights {ends!r}, not at its level",
            )
            inside = case.h[(case.x > lake.x_left) & (case.x < lake.x_right)]
            _check(
                bool(np.all(inside >= lake.level - tol)),
                f"V {volume!r}: lake {_lake_tuple(lake)} spans a node below its level",
            )
        geometric = _geometric_trapped(case, plume, rho)
        _check(
            close(geometric, min(volume, cap), rho * case.area_scale + volume),
            f"V {volume!r}: the lakes hold {geometric!r}, min(V, rho*C) {min(volume, cap)!r}",
        )
        thickness = impl.thickness(case.x, case.h, case.x_inj, volume, rho, points)
        _check(bool(np.all(thickness >= 0.0)), f"V {volume!r}: negative thickness")
        worst = int(np.argmax(thickness - at_exit))
        _check(
            bool(np.all(thickness <= at_exit + tol)),
            f"V {volume!r}: thickness {thickness[worst]!r} at {points[worst]!r} exceeds the reference "
            f"profile at the first exit {at_exit[worst]!r}",
        )
        if volume >= cap:
            _assert_thickness(
                thickness, at_exit, tol, f"V {volume!r} >= rho*C: thickness vs the reference profile"
            )


# ---------------------------------------------------------------------------------------------------------
# batch functions


def _batch_rows(data: st.DataObject, cases: st.SearchStrategy[Case]) -> tuple[np.ndarray, list[Case]]:
    """Several cases on one grid: further draws of the family where they share the first grid (the paper
    family), else permutations of the first surface with other injectors and porosities."""
    first = data.draw(cases, label="case")
    rows = [first]
    for _ in range(data.draw(st.integers(1, 6), label="rows") - 1):
        other = data.draw(cases, label="another case")
        if other.x.shape == first.x.shape and np.array_equal(other.x, first.x):
            rows.append(other)
            continue
        h = np.array(data.draw(st.permutations(first.h.tolist()), label="permuted heights"))
        x_inj = data.draw(
            st.floats(float(first.x[0]), float(first.x[-1]), exclude_min=True, exclude_max=True),
            label="injector",
        )
        rows.append(Case(first.x, h, x_inj, data.draw(st.floats(0.1, 2.0), label="porosity"), first.family))
    return first.x, rows


@physics_property(
    CONTRACT,
    twins=("capacity_and_exit_side_match_the_reference_model", "trapped_and_exited_from_the_lake_geometry"),
    requires=("inject_batch",),
)
def inject_batch_agrees_exactly_with_inject(
    impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject
) -> None:
    """inject_batch gives bit for bit the (trapped, exited) of inject, row by row.

    API contract (both read one fill sequence); independent twins:
    ``capacity_and_exit_side_match_the_reference_model``, ``trapped_and_exited_from_the_lake_geometry``."""
    assert impl.inject_batch is not None
    x, rows = _batch_rows(data, cases)
    fractions = [data.draw(volume_fractions, label="fraction of capacity") for _ in rows]
    caps = [impl.capacity(x, c.h, c.x_inj, c.porosity) for c in rows]
    volumes = np.array([volume_for(c, cap, f) for c, cap, f in zip(rows, caps, fractions, strict=True)])
    trapped, exited = impl.inject_batch(
        x,
        np.array([c.h for c in rows]),
        np.array([c.x_inj for c in rows]),
        volumes,
        np.array([c.porosity for c in rows]),
    )
    for i, (c, v) in enumerate(zip(rows, volumes, strict=True)):
        plume = impl.inject(x, c.h, c.x_inj, v, c.porosity)
        _check(
            (trapped[i], exited[i]) == (plume.trapped, plume.exited),
            f"row {i}: batch ({trapped[i]!r}, {exited[i]!r}), inject ({plume.trapped!r}, {plume.exited!r})",
        )


@physics_property(
    CONTRACT,
    twins=("capacity_and_exit_side_match_the_reference_model", "observe_is_consistent_with_lakes"),
    requires=("observe_batch", "observe"),
)
def observe_batch_agrees_exactly_with_observe(
    impl: PhysicsImplementation, cases: st.SearchStrategy[Case], data: st.DataObject
) -> None:
    """observe_batch gives bit for bit the capacity, exit side (−1 left, +1 right) and thicknesses of the
    one-surface functions, and the top heights to 4 ulps.

    API contract (both run the same compiled fill sequence); independent twins:
    ``capacity_and_exit_side_match_the_reference_model``, ``observe_is_consistent_with_lakes``."""
    assert impl.observe_batch is not None
    x, rows = _batch_rows(data, cases)
    fractions = data.draw(st.lists(volume_fractions, min_size=1, max_size=4), label="fractions")
    caps = [impl.capacity(x, c.h, c.x_inj, c.porosity) for c in rows]
    volumes = np.array(
        [[volume_for(c, cap, f) for f in fractions] for c, cap in zip(rows, caps, strict=True)]
    )
    points = _probe_points(data, rows[0])
    result = impl.observe_batch(
        x,
        np.array([c.h for c in rows]),
        np.array([c.x_inj for c in rows]),
        volumes,
        np.array([c.porosity for c in rows]),
        points,
    )
    for i, (c, cap) in enumerate(zip(rows, caps, strict=True)):
        _check(result.capacity[i] == cap, f"row {i}: batch capacity {result.capacity[i]!r}, capacity {cap!r}")
        side = impl.exit_side(x, c.h, c.x_inj, c.porosity)
        _check(result.exit_side[i] == (-1 if side == "left" else 1), f"row {i}: batch exit side vs {side!r}")
        np.testing.assert_allclose(
            result.top[i],
            np.interp(points, x, c.h),
            rtol=0,
            atol=4 * np.finfo(float).eps * rows[0].height_scale,
        )
        for t, v in enumerate(volumes[i]):
            thickness = impl.thickness(x, c.h, c.x_inj, v, c.porosity, points)
            _check(
                np.array_equal(result.thickness[i, t], thickness), f"row {i}, volume {v!r}: thickness differs"
            )


__all__ = [
    "CONTRACT",
    "INDEPENDENT",
    "PROPERTIES",
    "REL",
    "PhysicsProperty",
    "close",
    "physics_property",
]
