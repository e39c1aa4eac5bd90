"""The injection LP against brute force, its chance constraint, and its failure handling."""

import itertools
import math

import numpy as np
import pytest

from ccsbench_chance import program as program_module
from ccsbench_chance.program import (
    InjectionProgram,
    ProgramResult,
    cvar_safe_volume,
    discount_weights,
    program_value,
)

LT, LE, GAMMA = 100.0, -1000.0, 0.9
UMAX = 0.007


def brute_value(u, r, w):
    """Σ_t γ^t Σ_i w_i·(reward increment of particle i at step t), written out step by step."""
    total, before = 0.0, 0.0
    for t, volume in enumerate(u):
        after = before + volume
        for ri, wi in zip(r, w, strict=True):
            trapped = min(after, ri) - min(before, ri)
            exited = max(after - ri, 0.0) - max(before - ri, 0.0)
            total += GAMMA**t * wi * (LT * trapped + LE * exited)
        before = after
    return total


def brute_cvar(x, w, eps):
    """CVaR_ε(X) = min_τ τ + E[(X - τ)+]/ε for a discrete X: the minimum is attained at an atom."""
    return min(tau + np.dot(w, np.maximum(x - tau, 0.0)) / eps for tau in x)


def brute_optimum(r, w, eps, horizon, grid_step, form="cvar"):
    """Best feasible schedule on the grid u_t ∈ {0, step, ..., UMAX}."""
    levels = np.arange(0.0, UMAX + grid_step / 2, grid_step)
    best, best_u = -math.inf, None
    for u in itertools.product(levels, repeat=horizon):
        U = np.cumsum(u)
        if form == "cvar":
            feasible = all(brute_cvar(Ut - r, w, eps) <= 1e-12 for Ut in U)
        else:
            feasible = all(Ut <= r[w > 0].min() + 1e-12 for Ut in U)
        if feasible:
            value = brute_value(u, r, w)
            if value > best:
                best, best_u = value, np.array(u)
    return best, best_u


def make(n, horizon, eps=0.05, **kw):
    return InjectionProgram(n, horizon, eps, LT, LE, GAMMA, **kw)


# Capacities on a 0.001 lattice and ε = k/N: the CVaR-safe volume is the mean of the k lowest capacities,
# a multiple of 0.0005, so the grid below contains the exact optimum.
LATTICE_CASES = [
    ([0.004, 0.009, 0.011, 0.020], 0.5, 3),
    ([0.004, 0.009, 0.011, 0.020], 0.25, 3),
    ([0.013, 0.002, 0.017, 0.008, 0.030], 0.4, 2),
    ([0.012, 0.015, 0.016, 0.019, 0.021], 0.2, 3),
    ([0.001, 0.001, 0.0, 0.003], 0.5, 2),
]


@pytest.mark.parametrize("capacities, eps, horizon", LATTICE_CASES)
def test_lp_optimum_matches_brute_force(capacities, eps, horizon):
    r = np.array(capacities)
    w = np.full(r.size, 1.0 / r.size)
    result = make(r.size, horizon, eps).solve(r, w, np.full(horizon, UMAX))
    best, _ = brute_optimum(r, w, eps, horizon, grid_step=0.0005)
    assert result.ok and result.status == "optimal"
    assert result.value == pytest.approx(best, abs=1e-7)
    assert result.value == pytest.approx(brute_value(result.u, r, w), abs=1e-9)


@pytest.mark.parametrize("capacities, eps, horizon", LATTICE_CASES)
def test_scenario_form_matches_brute_force(capacities, eps, horizon):
    r = np.array(capacities)
    w = np.full(r.size, 1.0 / r.size)
    result = make(r.size, horizon, eps, form="scenario").solve(r, w, np.full(horizon, UMAX))
    best, _ = brute_optimum(r, w, eps, horizon, grid_step=0.0005, form="scenario")
    assert result.ok
    assert result.value == pytest.approx(best, abs=1e-7)
    assert result.u.sum() <= r.min() + 1e-9


@pytest.mark.parametrize("seed", range(4))
def test_weighted_lp_is_at_least_every_feasible_grid_schedule(seed):
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.0, 0.02, 4)
    w = rng.dirichlet(np.ones(4))
    result = make(4, 2, 0.3).solve(r, w, np.full(2, UMAX))
    best, _ = brute_optimum(r, w, 0.3, 2, grid_step=UMAX / 40)
    assert result.ok
    assert result.value >= best - 1e-9
    for Ut in np.cumsum(result.u):
        assert brute_cvar(Ut - r, w, 0.3) <= 1e-7


@pytest.mark.parametrize("form", ["cvar", "scenario"])
@pytest.mark.parametrize("seed", range(3))
def test_chance_constraint_holds_on_the_particles(form, seed):
    rng = np.random.default_rng(seed)
    n, horizon, eps = 200, 20, 0.05
    r = rng.gamma(2.0, 0.04, n)
    w = rng.dirichlet(np.ones(n)) if seed == 2 else np.full(n, 1.0 / n)
    result = make(n, horizon, eps, form=form).solve(r, w, np.full(horizon, UMAX))
    assert result.ok
    for Ut in np.cumsum(result.u):
        assert w[Ut > r + 1e-9].sum() <= eps + 1e-12  # P(U_t > r) <= ε
        if form == "cvar":
            assert brute_cvar(Ut - r, w, eps) <= 1e-7
        else:
            assert Ut <= r.min() + 1e-9
    assert result.leak_probability <= eps


def test_optimum_is_the_closed_form_schedule():
    """All c_t >= 0 and F concave: U_t = min(U*, Σ_{k<=t} ū_k) with U* = argmax F on [0, L_ε]."""
    rng = np.random.default_rng(5)
    n, horizon, eps = 100, 15, 0.1
    r = rng.uniform(0.01, 0.3, n)
    w = np.full(n, 1.0 / n)
    result = make(n, horizon, eps).solve(r, w, np.full(horizon, UMAX))
    safe = cvar_safe_volume(r, w, eps)
    expected = np.minimum(safe, UMAX * np.arange(1, horizon + 1))
    np.testing.assert_allclose(np.cumsum(result.u), expected, atol=1e-8)
    assert result.safe_volume == pytest.approx(safe)


def test_compressed_program_falls_back_to_the_full_one():
    rng = np.random.default_rng(3)
    r = rng.uniform(0.0, 0.05, 30)
    w = np.full(30, 1.0 / 30)
    full = make(30, 10, 0.5, segments=31).solve(r, w, np.full(10, UMAX))
    tiny = make(30, 10, 0.5, segments=2).solve(r, w, np.full(10, UMAX))
    assert not tiny.exact_segments  # the 2-segment F̃ was not certified: the full program decided
    assert tiny.value == pytest.approx(full.value, abs=1e-9)
    np.testing.assert_allclose(tiny.u, full.u, atol=1e-9)


def test_zero_weight_particles_do_not_constrain():
    r = np.array([0.0, 0.02, 0.03, 0.04])
    w = np.array([0.0, 1 / 3, 1 / 3, 1 / 3])
    for form in ("cvar", "scenario"):
        result = make(4, 5, 0.1, form=form).solve(r, w, np.full(5, UMAX))
        assert result.ok and result.u.sum() == pytest.approx(0.02, abs=1e-9)


def test_cvar_safe_volume_is_the_lower_tail_mean():
    r = np.array([5.0, 1.0, 3.0, 2.0, 4.0])
    w = np.full(5, 0.2)
    assert cvar_safe_volume(r, w, 0.4) == pytest.approx(1.5)
    assert cvar_safe_volume(r, w, 0.3) == pytest.approx((0.2 * 1.0 + 0.1 * 2.0) / 0.3)
    assert cvar_safe_volume(r, np.array([0, 0, 0, 0, 1.0]), 0.05) == pytest.approx(4.0)


def test_discount_weights_sum_by_parts():
    c = discount_weights(0.9, 4)
    np.testing.assert_allclose(c, [0.1, 0.09, 0.081, 0.729])
    u = np.array([0.003, 0.002, 0.0, 0.004])
    r = np.array([0.004, 0.1])
    w = np.array([0.5, 0.5])
    f = lambda U: np.dot(w, LT * np.minimum(U, r) + LE * np.maximum(U - r, 0.0))  # noqa: E731
    by_parts = sum(ct * f(Ut) for ct, Ut in zip(c, np.cumsum(u), strict=True))
    assert program_value(u, r, w, LT, LE, 0.9) == pytest.approx(by_parts)
    assert program_value(u, r, w, LT, LE, 0.9) == pytest.approx(brute_value(u, r, w))


def test_no_step_left_plans_nothing():
    result = make(3, 4).solve(np.array([0.1, 0.2, 0.3]), np.full(3, 1 / 3), np.zeros(4))
    assert result.ok and result.value == 0.0 and result.first == 0.0


def test_steps_past_the_end_are_not_used():
    bounds = np.array([UMAX, UMAX, 0.0, 0.0])
    result = make(3, 4).solve(np.array([1.0, 1.0, 1.0]), np.full(3, 1 / 3), bounds)
    np.testing.assert_allclose(result.u, bounds, atol=1e-10)


def _broken_solve(statuses):
    calls = []

    def solve(self, solver):
        calls.append(solver)
        outcome = statuses[solver]
        if isinstance(outcome, Exception):
            raise outcome
        return outcome, None

    return solve, calls


def test_solver_errors_fall_back_and_are_reported(monkeypatch):
    program = make(3, 2)
    real = program_module._LP.solve

    def flaky(self, solver):
        if solver == "HIGHS":
            raise RuntimeError("HiGHS crashed")
        return real(self, solver)

    monkeypatch.setattr(program_module._LP, "solve", flaky)
    result = program.solve(np.array([0.01, 0.02, 0.03]), np.full(3, 1 / 3), np.full(2, UMAX))
    assert result.ok and result.solver == "CLARABEL"
    assert any("HiGHS crashed" in e for e in result.errors)


def test_every_solver_failing_is_a_result_not_an_exception(monkeypatch):
    solve, calls = _broken_solve({"HIGHS": "infeasible", "CLARABEL": RuntimeError("boom")})
    monkeypatch.setattr(program_module._LP, "solve", solve)
    result = make(3, 2).solve(np.array([0.01, 0.02, 0.03]), np.full(3, 1 / 3), np.full(2, UMAX))
    assert isinstance(result, ProgramResult)
    assert not result.ok and result.first == 0.0
    assert calls == ["HIGHS", "CLARABEL"]
    assert "status infeasible" in result.reason and "boom" in result.reason


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"n": 0}, "n: expected an integer >= 1"),
        ({"horizon": 0}, "horizon: expected an integer >= 1"),
        ({"eps": 1.0}, r"eps: expected a value in \(0, 1\)"),
        ({"form": "chance"}, "form: expected one of"),
        ({"segments": 1}, "segments: expected an integer >= 2"),
        ({"lambda_trapped": -1.0}, "lambda_trapped"),
        ({"lambda_exited": 1.0}, "lambda_exited"),
        ({"discount": 0.0}, "discount"),
        ({"solvers": ("GUROBI",)}, "solvers: expected"),
    ],
)
def test_bad_construction_is_a_value_error(kwargs, match):
    args = {"n": 3, "horizon": 2} | kwargs
    with pytest.raises(ValueError, match=match):
        InjectionProgram(**args)


def test_bad_data_is_a_value_error():
    program = make(3, 2)
    with pytest.raises(ValueError, match="capacities: expected 3 particles"):
        program.solve(np.ones(4), np.full(4, 0.25), np.full(2, UMAX))
    with pytest.raises(ValueError, match="weights: expected finite values >= 0"):
        program.solve(np.ones(3), np.zeros(3), np.full(2, UMAX))
    with pytest.raises(ValueError, match="step_bounds: expected 2 finite values >= 0"):
        program.solve(np.ones(3), np.full(3, 1 / 3), np.array([UMAX, -1.0]))
    with pytest.raises(ValueError, match="capacities: expected finite values"):
        program.solve(np.array([1.0, np.nan, 1.0]), np.full(3, 1 / 3), np.full(2, UMAX))
