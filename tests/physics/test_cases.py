"""Regression and hand-computed cases of the spillpoint physics, including the documented tie rules.

Small surfaces use integer x and binary-exact heights so the expected numbers are exact fractions.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ccsbench_core.physics_kit import reference as ref
from ccsbench_core.spillpoint import (
    DEFAULT_GRID,
    FillCurve,
    capacity,
    inject,
    max_capacity,
    paper_heights,
    paper_surface,
    paper_surfaces,
    region_peaks,
)

X7 = np.arange(7.0)


def _lake_summary(plume):
    return [(lake.x_left, lake.x_right, lake.level, lake.full) for lake in plume.lakes]


# ---------------------------------------------------------------------------------------------------------
# the chain Z -> A <-> B: the upstream lake Z must stay full after A and B merge


CHAIN = dict(lobe=0.11, center=0.24, elev=0.063)


@pytest.fixture(scope="module")
def chain():
    x, h = paper_surface(**CHAIN)
    return x, h, FillCurve(x, h, 0.1)


def test_chain_capacity_keeps_the_upstream_lake(chain):
    x, h, fc = chain
    cap = capacity(x, h, 0.1, 1.0)
    assert cap == pytest.approx(0.093589, abs=5e-7)
    assert cap == pytest.approx(ref.capacity_at_exit(x, h, 0.1)[0], rel=1e-12)
    # the original code forgot Z after the merge and leaked at ≈ 0.0798 (the merged lake alone)
    assert cap - 0.0798 > 0.013
    assert fc.exit_side == "right"


def test_chain_fill_sequence(chain):
    """Z (nodes 1..14) fills and spills right over node 14 into A (14..36), A over node 36 into B
    (36..49), B spills back over node 36: A and B merge and fill down to node 49, then CO2 exits right."""
    _, h, fc = chain
    assert fc.seg_a.tolist() == [1, 14, 36, 14, 49]
    assert fc.seg_b.tolist() == [14, 36, 49, 49, 50]
    assert fc.end.tolist() == [h[14], h[36], h[36], h[49], h[50]]
    assert h[14] > h[1] and h[36] > h[49] > h[14]


@pytest.mark.parametrize("volume", [0.07, 0.09, 0.093589, 0.2])
def test_chain_upstream_lake_stays_full(chain, volume):
    x, h, fc = chain
    plume = fc.plume(volume, 1.0)
    z = plume.lakes[0]
    assert (z.x_right, z.level, z.full) == (x[14], h[14], True)
    assert z.x_left == pytest.approx(0.0403411500659, abs=1e-12)
    assert z.area == pytest.approx(fc.cum1[0], rel=1e-14)
    assert plume.trapped == pytest.approx(min(volume, fc.pore_capacity), rel=1e-14)


def test_chain_lakes_before_and_after_the_merge(chain):
    x, h, fc = chain
    before = fc.plume(0.07, 1.0)  # Z and A full, B filling
    assert [(lake.level, lake.full) for lake in before.lakes] == [
        (h[14], True),
        (h[36], True),
        (before.lakes[2].level, False),
    ]
    assert h[36] < before.lakes[2].level < h[np.argmax(h[36:50]) + 36]
    after = fc.plume(0.09, 1.0)  # A and B merged into one lake below node 36, not yet full
    assert len(after.lakes) == 2 and not after.lakes[1].full
    assert h[49] < after.lakes[1].level < h[36]
    full = fc.plume(0.2, 1.0)
    assert full.leak_side == "right" and full.exited == pytest.approx(0.2 - fc.pore_capacity, rel=1e-14)
    merged = full.lakes[1]
    assert (merged.level, merged.x_right, merged.full) == (h[49], x[49], True)
    assert merged.area == pytest.approx(0.0798, abs=5e-5)  # what the original booked as the capacity


# ---------------------------------------------------------------------------------------------------------
# hand-computable surfaces


TENT_X = np.arange(5.0)
TENT_H = np.array([2.0, 0.0, 1.0, 0.25, 2.0])


def test_tent_capacity_and_exit_are_exact():
    """Peak 1 at x=2 between valleys 0 (x=1) and 0.25 (x=3): the lake spills right at 0.25.
    Area above 0.25: left flank 0.75²/2 = 0.28125, right flank 1·(0.625 - 0.25) = 0.375."""
    assert capacity(TENT_X, TENT_H, 2.0, 1.0) == 0.65625
    assert capacity(TENT_X, TENT_H, 2.0, 0.5) == 0.328125
    plume = inject(TENT_X, TENT_H, 2.0, 1.0, 0.5)
    assert (plume.trapped, plume.exited, plume.leak_side) == (0.328125, 0.671875, "right")
    assert _lake_summary(plume) == [(1.25, 3.0, 0.25, True)]


def test_tent_level_in_closed_form():
    """Above 0.25, A(d) = (1 - d)²/2 + (1 - d)²/(2·0.75) = (7/6)(1 - d)²: A = 7/24 gives d = 1/2."""
    plume = inject(TENT_X, TENT_H, 2.5, 7 / 24, 1.0)
    (lake,) = plume.lakes
    assert lake.level == pytest.approx(0.5, abs=1e-15) and not lake.full
    assert lake.x_left == pytest.approx(1.5, abs=1e-15) and lake.x_right == pytest.approx(
        2 + 2 / 3, abs=1e-15
    )
    assert plume.observe(2.0) == pytest.approx((1.0, 0.5), abs=1e-15)
    assert plume.observe(1.75) == pytest.approx((0.75, 0.25), abs=1e-15)
    assert plume.observe(2.5) == pytest.approx((0.625, 0.125), abs=1e-15)
    assert plume.observe(1.25) == (0.0, 0.0)
    assert plume.observe(3.5) == (0.0, 0.0)


def test_volume_zero_gives_no_lakes():
    x, h = paper_surface(0.15, 0.3, 0.25)
    plume = inject(x, h, 0.5, 0.0, 1.0)
    assert (plume.trapped, plume.exited, plume.leak_side, plume.lakes) == (0.0, 0.0, None, ())
    assert all(plume.observe(float(v)) == (0.0, 0.0) for v in np.linspace(0, 1, 101))
    assert np.array_equal(FillCurve(x, h, 0.5).thickness(0.0, 1.0, x), np.zeros_like(x))


# ---------------------------------------------------------------------------------------------------------
# ties and flats (the rules documented in ccsbench_core.spillpoint)


PLATEAU_H = np.array([3.0, 0.0, 2.0, 2.0, 2.0, 1.0, 3.0])


@pytest.mark.parametrize("x_inj", [2.0, 2.5, 3.0, 3.5, 3.999])
def test_flat_top_of_three_nodes(x_inj):
    """Three equal maxima are three regions of zero capacity that merge at once into one flat-topped lake,
    whatever plateau node the injector picks. It spills right at 1 (the right valley is higher)."""
    fc = FillCurve(X7, PLATEAU_H, x_inj)
    assert fc.pore_capacity == 2.75  # above 1: left flank 0.25, plateau 2, right flank 0.5
    assert fc.exit_side == "right"
    # A(d) = 2(2 - d) + (3/4)(2 - d)² between 1 and 2: A = 1.1875 gives d = 1.5 exactly
    plume = fc.plume(1.1875, 1.0)
    assert _lake_summary(plume) == [(1.75, 4.5, 1.5, False)]
    assert plume.observe(3.0) == (2.0, 0.5) and plume.observe(4.25) == (1.75, 0.25)
    assert plume.observe(1.75) == (0.0, 0.0) and plume.observe(4.5) == (0.0, 0.0)
    thin = fc.plume(1e-9, 1.0)
    (lake,) = thin.lakes
    assert 2.0 - 1e-9 < lake.level < 2.0 and lake.x_left < 2.0 and lake.x_right > 4.0


def test_two_equal_neighbouring_maxima():
    """A flat top of two nodes (the original code crashed on it) holds nothing on its own and the lake
    below it fills like any other."""
    h = np.array([3.0, 0.0, 2.0, 2.0, 0.5, 3.0])
    x = np.arange(6.0)
    for x_inj in (2.0, 2.5, 3.0):
        fc = FillCurve(x, h, x_inj)
        # spills right at 0.5: left flank 1.5²/4, top 1.5, right flank 1.5²/3
        assert fc.pore_capacity == pytest.approx(0.5625 + 1.5 + 0.75, rel=1e-15)
        assert fc.exit_side == "right"


@pytest.mark.parametrize("x_inj", [2.0, 2.5, 3.5, 4.0, 4.5])
def test_tie_of_two_maxima_separated_by_a_valley(x_inj):
    """Equal peaks at x=2 and x=4 with a valley of 1 between: whichever the injector picks, the first
    lake spills over the valley into the other, they merge at 1 and spill right at 0.5."""
    h = np.array([3.0, 0.0, 2.0, 1.0, 2.0, 0.5, 3.0])
    fc = FillCurve(X7, h, x_inj)
    assert fc.pore_capacity == 3.3125 and fc.exit_side == "right"
    # the first peak's lake just before it is full at the valley floor 1
    first = fc.plume((0.75 if x_inj < 3 else 0.5 + 1 / 3) - 1e-12, 1.0)
    assert len(first.lakes) == 1 and first.lakes[0].level == pytest.approx(1.0, abs=1e-9)
    assert (first.lakes[0].x_left < 2.5) == (x_inj < 3)
    merged = fc.plume(3.0, 1.0)
    assert len(merged.lakes) == 1 and 0.5 < merged.lakes[0].level < 1.0
    assert merged.lakes[0].x_left < 2.0 < 4.0 < merged.lakes[0].x_right


def test_equal_neighbouring_heights_on_a_slope():
    """A flat step (nodes 2 and 3 at 1) on the flank of the peak at x=4 is just part of the slope."""
    h = np.array([3.0, 0.0, 1.0, 1.0, 2.0, 0.5, 3.0])
    fc = FillCurve(X7, h, 4.0)
    assert fc.pore_capacity == 0.125 + 0.5 + 1.0 + 0.75
    assert fc.exit_side == "right"
    assert _lake_summary(fc.plume(10.0, 1.0)) == [(1.5, 5.0, 0.5, True)]


def test_equal_saddles_spill_left():
    """A lake whose two valley floors are equally high spills to the left (documented rule)."""
    h = np.array([2.0, 0.0, 1.0, 0.0, 2.0])
    fc = FillCurve(np.arange(5.0), h, 2.0)
    assert fc.exit_side == "left" and fc.pore_capacity == 1.0  # the triangle above 0: base 2, height 1
    assert inject(np.arange(5.0), h, 2.0, 3.0, 1.0).leak_side == "left"


def test_injector_exactly_on_a_node_takes_the_higher_of_it_and_the_next():
    """x_inj on node i brackets nodes (i, i+1): on the valley node x=3 of the tent that is the end node
    x=4, so everything exits right, while just left of it the tent's own region is used."""
    assert capacity(TENT_X, TENT_H, 3.0, 1.0) == 0.0
    assert FillCurve(TENT_X, TENT_H, 3.0).exit_side == "right"
    assert capacity(TENT_X, TENT_H, np.nextafter(3.0, 0.0), 1.0) == 0.65625
    # on the valley node x=1 the bracket (1, 2) picks the peak node 2
    assert capacity(TENT_X, TENT_H, 1.0, 1.0) == 0.65625
    # an injector on a node equals one just to its right (same bracket)
    x, h = paper_surface(0.15, 0.3, 0.25)
    for i in range(1, 50):
        assert capacity(x, h, x[i], 1.0) == capacity(x, h, np.nextafter(x[i], 2.0), 1.0)


@pytest.mark.parametrize(
    ("x_inj", "side"), [(0.001, "left"), (0.019, "left"), (0.981, "right"), (0.999, "right")]
)
def test_injector_in_an_end_region_exits_at_once(x_inj, side):
    """Paper surfaces raise the end nodes to max(h): their regions hold nothing, CO2 exits on that side."""
    x, h = paper_surface(0.15, 0.3, 0.25)
    assert capacity(x, h, x_inj, 1.0) == 0.0
    plume = inject(x, h, x_inj, 0.05, 1.0)
    assert (plume.trapped, plume.exited, plume.leak_side, plume.lakes) == (0.0, 0.05, side, ())
    assert all(plume.observe(float(v)) == (0.0, 0.0) for v in x)


# ---------------------------------------------------------------------------------------------------------
# the paper's surface family


def test_paper_surface_formula_and_raised_ends():
    x, h = paper_surface(0.2, 0.3, 0.1)
    assert np.array_equal(x, DEFAULT_GRID) and len(x) == 51 and x[0] == 0.0 and x[-1] == 1.0
    raw = 0.2 * np.sin(5 * np.pi * x) + 0.3 * np.sin(np.pi * x) + 0.1 * x
    assert np.array_equal(h[1:-1], raw[1:-1])
    assert h[0] == h[-1] == raw.max()


def test_paper_heights_are_the_surfaces_at_a_node():
    rng = np.random.default_rng(7)
    params = rng.uniform([0.0, 0.0, 0.0, 0.5], [0.3, 0.4, 0.3, 1.5], size=(257, 4))
    surfaces = paper_surfaces(params)
    for node in (1, 5, 25, 49):
        heights = paper_heights(params, node)
        assert np.array_equal(
            heights, surfaces[:, node]
        )  # bit for bit: a drill reading's loglik is unchanged
        x = float(DEFAULT_GRID[node])  # an independent evaluation of the formula, row by row
        scalar = [a * math.sin(5 * math.pi * x) + b * math.sin(math.pi * x) + c * x for a, b, c, _ in params]
        assert heights == pytest.approx(scalar, rel=1e-14, abs=1e-15)
    for node in (0, 50, 51, -1, 2.0, True):
        with pytest.raises(ValueError, match=r"^node: expected an interior node index in \[1, 49\]"):
            paper_heights(params, node)
    with pytest.raises(ValueError, match=r"^params: expected"):
        paper_heights(np.zeros((3, 2)), 5)


def test_region_peaks_and_max_capacity():
    x, h = paper_surface(*CHAIN.values())
    peaks = region_peaks(x, h)
    assert peaks.tolist() == [x[6], x[25], x[44]]
    assert max_capacity(x, h, 1.0) == max(capacity(x, h, float(p), 1.0) for p in peaks)
    assert max_capacity(x, h, 0.5) == pytest.approx(0.5 * max_capacity(x, h, 1.0), rel=1e-15)
