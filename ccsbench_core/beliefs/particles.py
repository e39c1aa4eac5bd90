"""Weighted particle beliefs and low-variance resampling."""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "ParticleBelief",
    "effective_sample_size",
    "low_variance_resample",
    "normalised_log_weights",
    "prior_belief",
]


def _check_rng(rng: Any) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    return rng


def _check_count(name: str, n: Any, low: int = 1) -> int:
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < low:
        raise ValueError(f"{name}: expected an integer >= {low}, got {n!r}")
    return int(n)


def low_variance_resample(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``n`` particles drawn by low-variance (systematic) resampling.

    With W = Σ w_i and cumulative sums c_i = w_1 + ... + w_i, one offset U ~ Uniform[0, W/n) is drawn and
    the m-th pointer u_m = U + m·W/n (m = 0..n-1) selects the first i with c_i > u_m (as
    ParticleFilters.jl's ``LowVarianceResampler``). Particle i is selected floor(n·w_i/W) or
    ceil(n·w_i/W) times, a particle of zero weight never. ``weights`` need not be normalised; they must
    be finite, >= 0 and not all 0.
    """
    w = np.asarray(weights, dtype=float)
    n = _check_count("n", n)
    rng = _check_rng(rng)
    if w.ndim != 1 or w.size == 0:
        raise ValueError(f"weights: expected a non-empty 1-d array, got shape {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0.0):
        raise ValueError("weights: expected finite values >= 0")
    peak = w.max()
    if not peak > 0.0:
        raise ValueError("weights: expected at least one weight > 0")
    # Scaling by the largest weight keeps subnormal weights resolvable and huge ones from overflowing.
    cumulative = np.cumsum(w / peak)
    total = cumulative[-1]
    step = total / n
    pointers = rng.uniform(0.0, step) + step * np.arange(n)
    indices = np.searchsorted(cumulative, pointers, side="right")
    # Rounding can push the last pointer onto c_n; it belongs to the last particle of positive weight.
    last_positive = int(np.flatnonzero(w > 0.0)[-1])
    return np.minimum(indices, last_positive)


def effective_sample_size(weights: np.ndarray) -> float:
    """ESS = (Σ w_i)² / Σ w_i² (Kish); 0 when every weight is 0."""
    w = np.asarray(weights, dtype=float)
    largest = float(w.max()) if w.size else 0.0
    if largest <= 0.0:
        return 0.0
    w = w / largest  # scale-free: tiny weights (1e-170) must not underflow in the squares
    total = float(w.sum())
    # an elementwise sum, not BLAS ddot: large BLAS calls spawn threads that contend on a busy machine
    return total * total / float(np.square(w).sum())


def normalised_log_weights(log_weights: np.ndarray) -> np.ndarray:
    """w_i = exp(l_i - max l) / Σ_j exp(l_j - max l); all zeros when no l_i is finite."""
    logw = np.asarray(log_weights, dtype=float)
    finite = np.isfinite(logw)
    out = np.zeros(logw.shape)
    if not finite.any():
        return out
    shifted = np.exp(logw[finite] - logw[finite].max())
    out[finite] = shifted / shifted.sum()
    return out


@dataclass(frozen=True, eq=False)
class ParticleBelief:
    """A belief b(s) = Σ_i w_i δ(s - s_i) over states, with the history that produced it.

    ``particles`` may repeat a state (resampled beliefs do); ``weights`` is a read-only array, w_i >= 0,
    Σ w_i = 1; ``history`` holds every (action, observation) pair since the initial belief, which the SIR
    filter and depletion recovery replay; ``info`` holds JSON-serialisable diagnostics of the update
    that produced the belief (filter, effective sample size, depletion and its recovery, ...).
    """

    particles: tuple[Hashable, ...]
    weights: np.ndarray
    history: tuple[tuple[Hashable, Hashable], ...] = ()
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        particles = tuple(self.particles)
        if not particles:
            raise ValueError("particles: expected at least one particle")
        weights = np.array(self.weights, dtype=float)
        if weights.shape != (len(particles),):
            raise ValueError(
                f"weights: expected shape ({len(particles)},) to match particles, got {weights.shape}"
            )
        if not np.all(np.isfinite(weights)) or np.any(weights < 0.0):
            raise ValueError("weights: expected finite values >= 0")
        if abs(weights.sum() - 1.0) > 1e-9:
            raise ValueError(f"weights: expected normalised weights (sum 1), got sum {weights.sum()!r}")
        weights.setflags(write=False)
        object.__setattr__(self, "particles", particles)
        object.__setattr__(self, "weights", weights)
        object.__setattr__(self, "history", tuple(tuple(pair) for pair in self.history))

    @classmethod
    def uniform(
        cls,
        particles: tuple[Hashable, ...] | list[Hashable],
        history: tuple[tuple[Hashable, Hashable], ...] = (),
        info: dict[str, Any] | None = None,
    ) -> ParticleBelief:
        """Equally weighted belief over ``particles``."""
        n = len(particles)
        if n == 0:
            raise ValueError("particles: expected at least one particle")
        return cls(tuple(particles), np.full(n, 1.0 / n), history, dict(info or {}))

    def __len__(self) -> int:
        return len(self.particles)

    def sample(self, rng: np.random.Generator) -> Hashable:
        """One state s_i drawn with probability w_i."""
        return self.particles[self._draw(_check_rng(rng), 1)[0]]

    def sample_many(self, rng: np.random.Generator, n: int) -> list[Hashable]:
        """``n`` independent draws s_i with probability w_i (with replacement)."""
        return [self.particles[i] for i in self._draw(_check_rng(rng), _check_count("n", n, 0))]

    def _draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        # Inverse-CDF draws; the clip guards u ≈ 1 against a cumulative sum that rounds below 1.
        cumulative = np.cumsum(self.weights)
        idx = np.searchsorted(cumulative, rng.uniform(0.0, cumulative[-1], size=n), side="right")
        return np.minimum(idx, int(np.flatnonzero(self.weights > 0.0)[-1]))

    @property
    def n_unique(self) -> int:
        """Number of distinct states among the particles of positive weight."""
        return len({p for p, w in zip(self.particles, self.weights, strict=True) if w > 0.0})

    @property
    def ess(self) -> float:
        """Effective sample size 1 / Σ w_i²."""
        return effective_sample_size(self.weights)


def prior_belief(pomdp: Any, n_particles: int, rng: np.random.Generator, filter_name: str) -> ParticleBelief:
    """``n_particles`` states of a ReplayModel from θ ~ p0 (one batched draw), equally weighted, empty
    history: the initial belief of the filters over θ."""
    theta = pomdp.sample_prior_params(_check_rng(rng), n_particles)
    particles = pomdp.states_from_params(theta, ())
    return ParticleBelief.uniform(particles, (), {"filter": filter_name, "initial": True})
