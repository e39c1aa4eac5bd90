"""Properties of the built-in ``FillCurve``'s own tables and helpers: not part of the physics kit, since a
variant need not compute a fill sequence at all.

Tolerances as in the kit (:mod:`ccsbench_core.physics_kit.properties`).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from ccsbench_core.physics_kit import FAMILIES, paper_cases
from ccsbench_core.physics_kit import reference as ref
from ccsbench_core.physics_kit.properties import close
from ccsbench_core.spillpoint import FillCurve, capacity, capacity_batch, max_capacity, region_peaks

over_families = pytest.mark.parametrize("family", list(FAMILIES))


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


@over_families
@given(data=st.data())
def test_capacity_batch_is_capacity_row_by_row(family, data):
    """capacity_batch (the fill-sequence kernel, one call for all rows) gives bit for bit the capacity of
    the one-surface kernel, for rows that differ in surface, injector and porosity."""
    cases = data.draw(st.lists(FAMILIES[family], min_size=1, max_size=6), label="cases")
    x = cases[0].x
    cases = [c for c in cases if c.x.shape == x.shape and np.array_equal(c.x, x)]
    batch = capacity_batch(
        x,
        np.array([c.h for c in cases]),
        np.array([c.x_inj for c in cases]),
        np.array([c.porosity for c in cases]),
    )
    assert batch.tolist() == [capacity(x, c.h, c.x_inj, c.porosity) for c in cases]
