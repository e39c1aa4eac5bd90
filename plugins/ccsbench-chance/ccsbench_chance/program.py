"""The chance-constrained injection program: an LP over weighted belief particles, built once, re-solved.

Data: particles i = 1..N with weights w_i >= 0 (Σ w_i = 1) and remaining capacities r_i >= 0 (CO2 volume
injectable before particle i leaks); per-step injection bounds ū_t >= 0 for t = 0..T-1 (max rate · Δt, and 0
for steps past the end of the episode); λ_T = λ_trapped > 0 >= λ_E = λ_exited; discount γ; risk level ε.

Decision: volumes u_t with 0 <= u_t <= ū_t, cumulative U_t = Σ_{k<=t} u_k (U_{-1} = 0). With
f_i(U) = λ_T·min(U, r_i) + λ_E·max(U - r_i, 0), the particle-average discounted reward is

    J(u) = Σ_t γ^t Σ_i w_i [f_i(U_t) - f_i(U_{t-1})] = Σ_t c_t F(U_t),
    c_t = γ^t - γ^{t+1} (t < T-1),  c_{T-1} = γ^{T-1},  F(U) = Σ_i w_i f_i(U)

(summation by parts; every c_t >= 0). F is concave and piecewise linear with breakpoints at the sorted
capacities r_(1) <= ... <= r_(N): on (r_(k), r_(k+1)) its slope is a_k = λ_T·(1 - W_k) + λ_E·W_k, with
W_k = Σ_{j<=k} w_(j), decreasing in k. The LP writes F with segment variables (the δ-form of a concave
piecewise-linear function): segment k has length ℓ_k = r_(k+1) - r_(k) (r_(0) = 0), U_t = Σ_k ℓ_k·x_{k,t}
with 0 <= x_{k,t} <= 1, and F(U_t) = Σ_k a_k ℓ_k x_{k,t}. Because the slopes decrease, a maximiser fills the
segments in order, so for every U_t the LP's value of the segments equals F(U_t) exactly.

Chance constraint P_w(U_t > r) <= ε for every t, in its convex CVaR form (Rockafellar–Uryasev):

    τ + (1/ε)·Σ_i w_i·z_i <= 0,   z_i >= U_{T-1} - r_i - τ,   z_i >= 0.

CVaR_ε(U - r) = U + CVaR_ε(-r) is increasing in U and U_t <= U_{T-1}, so the constraint at t = T-1 implies it
at every t: imposing it once is exact (it is the same feasible set as one constraint per t). Its feasible set
is U_{T-1} <= L_ε, L_ε = the weighted mean of the lowest ε-fraction of r (:func:`cvar_safe_volume`); CVaR
bounds the probability (VaR_ε(U - r) <= CVaR_ε(U - r) <= 0), so the chance constraint holds on the particles.
The robust scenario form (``form="scenario"``) replaces it by U_{T-1} <= r_i for every particle of positive
weight.

Size: only the first P - 1 segments are kept (``segments=P``); the last kept segment runs to infinity with
slope a_{P-1}. The compressed F̃ >= F (slopes only decrease) and F̃ = F on [0, r_(P)], so a solution with
U_{T-1} <= r_(P) is optimal for the full program; otherwise the full program (N + 1 segments) is solved. Both
programs are built once per (N, T, ε, form) with cvxpy Parameters (DPP): a re-solve only refills the data.

Volumes are scaled by the largest ū (the LP works in units of one full-rate step) for conditioning.
Solvers: HiGHS, then Clarabel when HiGHS fails or does not report an optimum; any other outcome is a
:class:`ProgramResult` with ``ok=False`` and the reason, never an exception.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "FORMS",
    "SOLVERS",
    "InjectionProgram",
    "ProgramResult",
    "check_fraction",
    "check_weights",
    "cvar_safe_volume",
    "discount_weights",
    "program_value",
]

#: Solvers tried in order.
SOLVERS: tuple[str, ...] = ("HIGHS", "CLARABEL")
#: Chance-constraint forms.
FORMS: tuple[str, ...] = ("cvar", "scenario")


def check_fraction(name: str, value: float) -> float:
    """``value`` as a float in the open interval (0, 1), else ValueError naming ``name``."""
    value = float(value)
    if not (math.isfinite(value) and 0.0 < value < 1.0):
        raise ValueError(f"{name}: expected a value in (0, 1), got {value!r}")
    return value


def check_weights(r: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(r, w) as float arrays: r finite and clipped at 0, w finite >= 0 and normalised."""
    r = np.asarray(r, dtype=float)
    w = np.asarray(w, dtype=float)
    if r.ndim != 1 or r.size == 0:
        raise ValueError(f"capacities: expected a non-empty 1-d array, got shape {r.shape}")
    if w.shape != r.shape:
        raise ValueError(f"weights: expected shape {r.shape} like the capacities, got {w.shape}")
    if not np.all(np.isfinite(r)):
        raise ValueError("capacities: expected finite values")
    if not np.all(np.isfinite(w)) or np.any(w < 0) or not w.sum() > 0:
        raise ValueError("weights: expected finite values >= 0 with a positive sum")
    return np.maximum(r, 0.0), w / w.sum()


def cvar_safe_volume(r: np.ndarray, w: np.ndarray, eps: float) -> float:
    """L_ε = max{U : CVaR_ε(U - r) <= 0} = weighted mean of the lowest ε-fraction of the capacities.

    With r sorted ascending and cumulative weights W_k, L_ε = (1/ε)·∫_0^ε q(s) ds, q the quantile function
    of the weighted empirical distribution of r.
    """
    eps = check_fraction("eps", eps)
    r, w = check_weights(r, w)
    order = np.argsort(r, kind="stable")
    rs, ws = r[order], w[order]
    before = np.concatenate([[0.0], np.cumsum(ws)[:-1]])
    mass = np.clip(eps - before, 0.0, ws)  # each atom's share of the lowest ε of probability
    return float(np.dot(mass, rs) / eps)


def discount_weights(discount: float, horizon: int) -> np.ndarray:
    """c_t = γ^t - γ^{t+1} for t < T-1 and c_{T-1} = γ^{T-1} (the summation-by-parts weights)."""
    powers = discount ** np.arange(horizon + 1, dtype=float)
    c = powers[:-1] - powers[1:]
    c[-1] = powers[horizon - 1]
    return c


def program_value(
    u: np.ndarray, r: np.ndarray, w: np.ndarray, lambda_trapped: float, lambda_exited: float, discount: float
) -> float:
    """J(u) = Σ_t γ^t Σ_i w_i [f_i(U_t) - f_i(U_{t-1})], evaluated directly (no LP): the reference value."""
    U = np.cumsum(np.asarray(u, dtype=float))
    r = np.asarray(r, dtype=float)[:, None]
    f = lambda_trapped * np.minimum(U, r) + lambda_exited * np.maximum(U - r, 0.0)
    increments = np.diff(np.concatenate([np.zeros((r.shape[0], 1)), f], axis=1), axis=1)
    return float(np.asarray(w) @ increments @ (discount ** np.arange(U.size)))


@dataclass(frozen=True)
class ProgramResult:
    """Outcome of one solve. ``ok`` is True only for a solver-certified optimum.

    ``u`` (volumes per step), ``value`` (J of ``u``) and ``cumulative`` are in CO2 volume units;
    ``leak_probability`` is Σ_i w_i·1{U_{T-1} > r_i} at the solution.
    """

    ok: bool
    status: str
    value: float = 0.0
    u: np.ndarray = field(default_factory=lambda: np.zeros(0))
    solver: str | None = None
    reason: str = ""
    exact_segments: bool = True
    leak_probability: float = 0.0
    safe_volume: float = 0.0
    errors: tuple[str, ...] = ()
    eps: float | None = None

    @property
    def first(self) -> float:
        """u_0, the volume of the next step (0 when the solve failed)."""
        return float(self.u[0]) if self.ok and self.u.size else 0.0

    def summary(self) -> dict[str, Any]:
        """JSON-serialisable digest for an agent's info."""
        return {
            "ok": self.ok,
            "status": self.status,
            "value": self.value,
            "u0": self.first,
            "planned_volume": float(self.u.sum()) if self.ok else 0.0,
            "solver": self.solver,
            "reason": self.reason,
            "leak_probability": self.leak_probability,
            "safe_volume": self.safe_volume,
            "eps": self.eps,
            "errors": list(self.errors),
        }


# Compiled programs are shared by every InjectionProgram of the process with the same structure: an agent
# per episode then compiles once per process, not once per episode. Agents run one decision at a time.
_COMPILED: dict[tuple, _LP] = {}
_MAX_COMPILED = 16


class _LP:
    """One compiled cvxpy problem with P segments (see the module docstring)."""

    def __init__(self, n: int, horizon: int, segments: int, form: str, c: np.ndarray) -> None:
        import cvxpy as cp

        self.cp = cp
        T, P = horizon, segments
        self.slope_len = cp.Parameter(P, name="slope_times_length")
        self.length = cp.Parameter(P, nonneg=True, name="segment_length")
        self.ubar = cp.Parameter(T, nonneg=True, name="step_bound")
        self.u = cp.Variable(T, nonneg=True, name="u")
        self.U = cp.Variable(T, name="U")
        x = cp.Variable((P, T), bounds=[0, 1], name="segment_fill")
        constraints = [
            self.u <= self.ubar,
            self.U[0] == self.u[0],
            self.length @ x == self.U,
        ]
        if T > 1:
            constraints.append(self.U[1:] == self.U[:-1] + self.u[1:])
        if form == "cvar":
            self.r = cp.Parameter(n, name="capacity")
            self.w = cp.Parameter(n, nonneg=True, name="weight_over_eps")  # w_i / ε: ε is data, not structure
            z = cp.Variable(n, nonneg=True, name="shortfall")
            tau = cp.Variable(name="tau")
            constraints += [z >= self.U[T - 1] - self.r - tau, tau + self.w @ z <= 0]
        else:
            self.r = cp.Parameter(n, name="capacity_of_possible_particles")
            self.w = None
            constraints.append(self.U[T - 1] <= self.r)
        self.problem = cp.Problem(cp.Maximize(self.slope_len @ x @ c), constraints)

    def set(self, slope_len, length, ubar, r, w, eps: float) -> None:
        self.slope_len.value = slope_len
        self.length.value = length
        self.ubar.value = ubar
        if self.w is not None:
            self.r.value = r
            self.w.value = w / eps
        else:  # scenario form: only particles of positive weight constrain
            self.r.value = np.where(w > 0, r, r.max() + ubar.sum() + 1.0)

    def solve(self, solver: str) -> tuple[str, np.ndarray | None]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # cvxpy warns about inaccurate solutions; the status says it
            self.problem.solve(solver=solver)
        return self.problem.status, None if self.u.value is None else np.array(self.u.value, dtype=float)


class InjectionProgram:
    """The chance-constrained injection LP for N particles and horizon T, compiled once and re-solved.

    >>> program = InjectionProgram(n=4, horizon=3, eps=0.25, lambda_trapped=100.0, lambda_exited=-1000.0,
    ...                            discount=0.9)
    >>> result = program.solve(np.array([0.01, 0.02, 0.03, 0.04]), np.full(4, 0.25), np.full(3, 0.007))
    >>> result.ok, round(result.first, 6)
    (True, 0.007)
    """

    def __init__(
        self,
        n: int,
        horizon: int,
        eps: float = 0.05,
        lambda_trapped: float = 100.0,
        lambda_exited: float = -1000.0,
        discount: float = 0.9,
        form: str = "cvar",
        segments: int = 48,
        solvers: tuple[str, ...] = SOLVERS,
    ) -> None:
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ValueError(f"n: expected an integer >= 1, got {n!r}")
        if isinstance(horizon, bool) or not isinstance(horizon, int | np.integer) or horizon < 1:
            raise ValueError(f"horizon: expected an integer >= 1, got {horizon!r}")
        if isinstance(segments, bool) or not isinstance(segments, int | np.integer) or segments < 2:
            raise ValueError(f"segments: expected an integer >= 2, got {segments!r}")
        if form not in FORMS:
            raise ValueError(f"form: expected one of {list(FORMS)}, got {form!r}")
        if not (math.isfinite(lambda_trapped) and lambda_trapped > 0):
            raise ValueError(f"lambda_trapped: expected a finite value > 0, got {lambda_trapped!r}")
        if not (math.isfinite(lambda_exited) and lambda_exited <= 0):
            raise ValueError(f"lambda_exited: expected a finite value <= 0, got {lambda_exited!r}")
        if not (math.isfinite(discount) and 0 < discount <= 1):
            raise ValueError(f"discount: expected a value in (0, 1], got {discount!r}")
        unknown = [s for s in solvers if s not in SOLVERS]
        if not solvers or unknown:
            raise ValueError(f"solvers: expected a non-empty subset of {list(SOLVERS)}, got {list(solvers)}")
        self.n, self.horizon = int(n), int(horizon)
        self.eps = check_fraction("eps", eps)
        self.lambda_trapped, self.lambda_exited = float(lambda_trapped), float(lambda_exited)
        self.discount, self.form, self.solvers = float(discount), form, tuple(solvers)
        self.segments = min(int(segments), self.n + 1)
        self.c = discount_weights(self.discount, self.horizon)

    def _lp(self, segments: int) -> _LP:
        key = (self.n, self.horizon, segments, self.form, tuple(self.c))
        lp = _COMPILED.get(key)
        if lp is None:
            if len(_COMPILED) >= _MAX_COMPILED:
                _COMPILED.pop(next(iter(_COMPILED)))
            lp = _LP(self.n, self.horizon, segments, self.form, self.c)
            _COMPILED[key] = lp
        return lp

    def warm_up(self) -> None:
        """Compile the compressed and the full program (cvxpy's first solve of each) with dummy data, so
        that no decision pays for a compilation."""
        r = np.linspace(1.0, 2.0, self.n)
        w = np.full(self.n, 1.0 / self.n)
        ubar = np.ones(self.horizon)
        for segments in sorted({self.segments, self.n + 1}):
            lp = self._lp(segments)
            lp.set(*self.segment_data(r, w, segments, float(ubar.sum()) + 1.0)[:2], ubar, r, w, self.eps)
            self._run(lp)

    def segment_data(self, r: np.ndarray, w: np.ndarray, segments: int, total: float):
        """(a_k·ℓ_k, ℓ_k) of the first ``segments`` segments of F (last one of length ``total``) and r_(P)."""
        order = np.argsort(r, kind="stable")
        rs, cum = r[order], np.cumsum(w[order])
        P = segments
        starts = np.concatenate([[0.0], rs[: P - 1]])  # r_(0) = 0, r_(1), ..., r_(P-1)
        W = np.concatenate([[0.0], cum[: P - 1]])
        slope = self.lambda_trapped * (1.0 - W) + self.lambda_exited * W
        ends = np.append(rs[: P - 1], np.inf)
        length = ends - starts
        length[-1] = total
        horizon_end = float(rs[P - 1]) if rs.size > P - 1 else math.inf
        return slope * length, length, horizon_end

    def solve(
        self, capacities: np.ndarray, weights: np.ndarray, step_bounds: np.ndarray, eps: float | None = None
    ) -> ProgramResult:
        """Solve for particles (r_i, w_i) and per-step bounds ū_t; never raises for solver trouble.

        ``eps`` overrides the program's risk level for this solve (it is data of the compiled program).
        """
        eps = self.eps if eps is None else check_fraction("eps", eps)
        r, w = check_weights(capacities, weights)
        if r.size != self.n:
            raise ValueError(f"capacities: expected {self.n} particles (the program's N), got {r.size}")
        ubar = np.asarray(step_bounds, dtype=float)
        if ubar.shape != (self.horizon,) or not np.all(np.isfinite(ubar)) or np.any(ubar < 0):
            raise ValueError(f"step_bounds: expected {self.horizon} finite values >= 0, got {ubar!r}")
        safe = cvar_safe_volume(r, w, eps) if self.form == "cvar" else float(r[w > 0].min())
        scale = float(ubar.max())
        if scale <= 0.0:
            return ProgramResult(
                True, "optimal", 0.0, np.zeros(self.horizon), None, "no step left", True, 0.0, safe, (), eps
            )
        rs, us = r / scale, ubar / scale
        segments = self.segments
        while True:
            slope_len, length, exact_up_to = self.segment_data(rs, w, segments, float(us.sum()) + 1.0)
            lp = self._lp(segments)
            lp.set(slope_len, length, us, rs, w, eps)
            status, u, solver, errors = self._run(lp)
            if u is None:
                reason = "; ".join(errors) or f"no solution (status {status})"
                return ProgramResult(
                    False, status, solver=solver, reason=reason, safe_volume=safe, errors=errors, eps=eps
                )
            if u.sum() <= exact_up_to + 1e-9 or segments == self.n + 1:
                break
            segments = self.n + 1  # the compressed F̃ was active beyond r_(P): solve the full program
        u = np.clip(u, 0.0, us) * scale
        value = program_value(u, r, w, self.lambda_trapped, self.lambda_exited, self.discount)
        leak = float(w[u.sum() > r + 1e-9 * max(1.0, scale)].sum())
        return ProgramResult(
            True, status, value, u, solver, "", segments < self.n + 1, leak, safe, tuple(errors), eps
        )

    def _run(self, lp: _LP) -> tuple[str, np.ndarray | None, str | None, tuple[str, ...]]:
        """Try the solvers in order; return (status, u or None, solver, errors of the failed attempts)."""
        errors: list[str] = []
        status = "not solved"
        for solver in self.solvers:
            try:
                status, u = lp.solve(solver)
            except Exception as exc:  # a solver crash costs this attempt, never the agent
                errors.append(f"{solver}: {type(exc).__name__}: {exc}")
                continue
            if status == "optimal" and u is not None and np.all(np.isfinite(u)):
                return status, u, solver, tuple(errors)
            errors.append(f"{solver}: status {status}")
        return status, None, None, tuple(errors)
