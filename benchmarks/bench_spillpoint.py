"""Speed of the exact spillpoint physics, next to a baseline of the paper's optimizer-based method.

pytest-benchmark numbers, never pass/fail gates; see ``benchmarks/README.md`` for how to run them.

Workload: surfaces from the paper's prior (lobe ~ U(0.05, 0.25), center ~ U(0.05, 0.5), elev ~ U(0.05, 0.5),
ρ ~ U(0.5, 1.5)) on the 51-node grid, injectors at the drill locations 0.1, ..., 0.9, seeded.

* ``inject`` on a new surface: each call takes the next surface of a pool, so nothing is reused
  (target <= 15 µs); next to it the path it replaced (``inject_before``: validation in numpy, a
  ``FillCurve`` with all its lookup tables, then ``plume``), for the before/after ratio of one run;
* ``capacity`` on a new surface (the volumes-only path of the same segmentation and fill sequence;
  target <= 15 µs), next to the path it replaced (``capacity_before``: numpy validation, batch kernel);
* a query on a known surface: ``FillCurve.split`` and ``FillCurve.thickness`` at the 7 sensors, and
  ``FillCurve.observe`` next to its previous form (``observe_before``: the kernel unboxing 19 arrays);
* ``inject_batch`` over 10,000 surfaces (target >= 100,000 surfaces/s on one core);
* the CCS POMDP's ``gen`` on a known drilled state: Inject, and Observe at 7 sensors (target <= 10 µs);
* the paper's method (``baseline_optimizer``) on a new surface (target: ``inject`` >= 500x faster);
* drill-node heights of 200,000 prior draws (a chunk of the chance-constrained planner's
  ``prior_tail_draws``): ``paper_heights`` next to the whole surfaces' column it replaced.

The derived figures (surfaces/s, speed-up over the baseline) are printed at the end of the run and stored in
each benchmark's ``extra_info``.
"""

from __future__ import annotations

import itertools

import baseline_optimizer as baseline
import numpy as np
import pytest

from ccsbench_core.spillpoint import (
    DEFAULT_GRID,
    FillCurve,
    capacity,
    inject,
    inject_batch,
    kernels,
    paper_heights,
    paper_surfaces,
    validate_surface,
)

DRILL_LOCATIONS = np.arange(1, 10) / 10
SENSORS = np.linspace(0.125, 0.875, 7)
VOLUME = 0.05  # a mid-range cumulative volume: most paper surfaces are partly full at it
BATCH = 10_000


def prior_draws(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(H, x_inj, porosity) for n surfaces of the paper's prior."""
    rng = np.random.default_rng(seed)
    params = np.column_stack(
        [rng.uniform(0.05, 0.25, n), rng.uniform(0.05, 0.5, n), rng.uniform(0.05, 0.5, n)]
    )
    return paper_surfaces(params), rng.choice(DRILL_LOCATIONS, n), rng.uniform(0.5, 1.5, n)


@pytest.fixture(scope="module")
def pool():
    """An endless supply of new (h, x_inj, porosity) triples, cycling over 2,000 distinct surfaces."""
    H, x_inj, porosity = prior_draws(2_000, seed=1)
    return itertools.cycle(list(zip(H, x_inj.tolist(), porosity.tolist(), strict=True)))


def test_inject_new_surface(benchmark, pool, derived):
    inject(DEFAULT_GRID, *next(pool)[:2], VOLUME, 1.0)  # warm up the compiled kernels

    def new_surface():
        h, x_inj, rho = next(pool)
        return inject(DEFAULT_GRID, h, x_inj, VOLUME, rho)

    benchmark(new_surface)
    derived.record("inject", benchmark)


def _inject_before(x, h, x_inj, volume, porosity):
    """The previous ``inject``: scalar checks, then a FillCurve (numpy validation, 13 arrays, tables)."""
    volume, porosity = float(volume), float(porosity)
    if not (np.isfinite(volume) and volume >= 0 and np.isfinite(porosity) and porosity > 0):
        raise ValueError("volume, porosity: out of range")
    return FillCurve(x, h, x_inj).plume(volume, porosity)


def _capacity_before(x, h, x_inj, porosity):
    """The previous ``capacity``: numpy validation, then the batch kernel on a batch of one."""
    porosity = float(porosity)
    x, h = validate_surface(x, h)
    if not x[0] < float(x_inj) < x[-1]:
        raise ValueError("x_inj: outside the domain")
    cap = np.empty(1)
    side = np.empty(1, np.int64)
    kernels.capacity_batch(x, h[None, :], np.array([float(x_inj)]), cap, side)
    return porosity * float(cap[0])


def test_inject_before_new_surface(benchmark, pool, derived):
    h, x_inj, rho = next(pool)
    first = _inject_before(DEFAULT_GRID, h, x_inj, VOLUME, rho)
    lean = inject(DEFAULT_GRID, h, x_inj, VOLUME, rho)
    assert (first.trapped, first.exited, first.lakes) == (lean.trapped, lean.exited, lean.lakes)

    def new_surface():
        h, x_inj, rho = next(pool)
        return _inject_before(DEFAULT_GRID, h, x_inj, VOLUME, rho)

    benchmark(new_surface)
    derived.record("inject_before", benchmark)


def test_capacity_before_new_surface(benchmark, pool, derived):
    args = next(pool)
    assert _capacity_before(DEFAULT_GRID, *args) == capacity(DEFAULT_GRID, *args)

    def new_surface():
        return _capacity_before(DEFAULT_GRID, *next(pool))

    benchmark(new_surface)
    derived.record("capacity_before", benchmark)


def test_capacity_new_surface(benchmark, pool, derived):
    capacity(DEFAULT_GRID, *next(pool))

    def new_surface():
        return capacity(DEFAULT_GRID, *next(pool))

    benchmark(new_surface)
    derived.record("capacity", benchmark)


def test_fill_curve_query_known_surface(benchmark, derived):
    H, x_inj, porosity = prior_draws(1, seed=2)
    fc = FillCurve(DEFAULT_GRID, H[0], float(x_inj[0]))
    rho = float(porosity[0])

    def query():
        return fc.split(VOLUME, rho), fc.thickness(VOLUME, rho, SENSORS)

    query()
    benchmark(query)
    derived.record("query", benchmark)


def _observe_before(fc, volume, porosity, x_obs):
    """The previous ``FillCurve.observe``: the same kernel fed the fill curve as 19 separate arrays."""
    if not (np.isfinite(volume) and volume >= 0 and np.isfinite(porosity) and porosity > 0):
        raise ValueError("volume, porosity: out of range")
    x_obs = np.ascontiguousarray(x_obs, dtype=np.float64)
    top = np.empty(x_obs.shape[0])
    thickness = np.empty(x_obs.shape[0])
    kernels.observe_points(
        fc.x, fc.h, volume / porosity, fc.seg_a, fc.seg_b, fc.end, fc.area0, fc.cum0, fc.cum1, fc.head,
        fc.lake_a, fc.lake_b, fc.lake_level, fc.lake_parent, *fc._tables, x_obs, top, thickness,
    )  # fmt: skip
    return top, thickness


@pytest.mark.parametrize("version", ["observe", "observe_before"])
def test_fill_curve_observe_known_surface(benchmark, derived, version):
    H, x_inj, porosity = prior_draws(1, seed=2)
    fc = FillCurve(DEFAULT_GRID, H[0], float(x_inj[0]))
    rho = float(porosity[0])
    np.testing.assert_array_equal(
        fc.observe(VOLUME, rho, SENSORS)[1], _observe_before(fc, VOLUME, rho, SENSORS)[1]
    )
    query = fc.observe if version == "observe" else lambda v, r, q: _observe_before(fc, v, r, q)
    benchmark(query, VOLUME, rho, SENSORS)
    derived.record(version, benchmark)


def test_inject_batch_10000_surfaces(benchmark, derived):
    H, x_inj, porosity = prior_draws(BATCH, seed=3)
    inject_batch(DEFAULT_GRID, H[:2], x_inj[:2], VOLUME, porosity[:2])
    benchmark(inject_batch, DEFAULT_GRID, H, x_inj, VOLUME, porosity)
    derived.record("inject_batch", benchmark, items=BATCH)


def test_baseline_inject_new_surface(benchmark, pool, derived):
    """The paper's method; before timing, check that it is the method we mean to compare against."""
    derived.note(benchmark, _baseline_accuracy())

    def new_surface():
        h, x_inj, rho = next(pool)
        return baseline.inject(DEFAULT_GRID, h, x_inj, VOLUME, rho)

    new_surface()
    benchmark(new_surface)
    derived.record("baseline_inject", benchmark)


def _baseline_accuracy(n: int = 60) -> dict[str, float]:
    """How the paper's method differs from the exact physics on n surfaces × 9 drill locations: the
    fraction of wrong capacities (its merge forgets upstream lakes) and the median relative error of its
    polygon volume at half the capacity (its optimizer tolerance)."""
    H, _, _ = prior_draws(n, seed=4)
    wrong, errors = 0, []
    for h in H:
        for x_inj in DRILL_LOCATIONS:
            exact = capacity(DEFAULT_GRID, h, x_inj, 1.0)
            if abs(baseline.capacity(DEFAULT_GRID, h, x_inj, 1.0) - exact) > 1e-9 * max(exact, 1e-12):
                wrong += 1
            if exact > 0:
                plume = baseline.inject(DEFAULT_GRID, h, x_inj, 0.5 * exact, 1.0)
                errors.append(abs(plume.polygon_volume(1.0) - 0.5 * exact) / (0.5 * exact))
    chain = paper_surfaces(np.array([[0.11, 0.24, 0.063]]))[0]
    return {
        "baseline_wrong_capacity_fraction": wrong / (n * len(DRILL_LOCATIONS)),
        "baseline_median_polygon_volume_error": float(np.median(errors)),
        "baseline_chain_capacity": baseline.capacity(DEFAULT_GRID, chain, 0.1, 1.0),
        "exact_chain_capacity": capacity(DEFAULT_GRID, chain, 0.1, 1.0),
    }


@pytest.mark.parametrize("action", ["inject", "observe"])
def test_ccs_gen_known_state(benchmark, derived, action):
    """The CCS POMDP's ``gen`` on a drilled state with CO2 in place: Inject(0.07), or Observe at the
    7 sensors (the sensor model is ``FillCurve.observe``; target <= 10 µs)."""
    from ccsbench_core.ccs import Drill, Inject, Observe, SpillpointPOMDP

    pomdp = SpillpointPOMDP()
    rng = np.random.default_rng(5)
    state = pomdp.gen(pomdp.state_from_realization(0.15, 0.3, 0.25, 1.0), Drill(0.5), rng)[0]
    state = pomdp.gen(state, Inject(0.07), rng)[0]
    chosen = Inject(0.07) if action == "inject" else Observe(pomdp.config.observation_configurations[1])
    pomdp.gen(state, chosen, rng)
    benchmark(pomdp.gen, state, chosen, rng)
    derived.record(f"gen_{action}", benchmark)


@pytest.mark.parametrize("path", ["paper_heights", "surfaces_column"])
def test_drill_heights(benchmark, path, derived):
    """h(θ) at the drill node 0.3 (node 15) of 200,000 prior draws: what one chunk of the planner's prior
    tail reads its drill term from."""
    rng = np.random.default_rng(3)
    params = np.column_stack(
        [rng.uniform(0.05, 0.25, 200_000), rng.uniform(0.05, 0.5, 200_000), rng.uniform(0.05, 0.5, 200_000)]
    )
    if path == "paper_heights":
        benchmark(paper_heights, params, 15)
    else:
        benchmark(lambda: paper_surfaces(params)[:, 15])
    derived.record(f"drill heights ({path})", benchmark, items=200_000)
