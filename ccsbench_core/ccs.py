"""The CCS POMDP of Corso et al. (2022): safe CO2 injection on a 2D spillpoint model.

State s = (θ, x_inj, V_injected, V_trapped, V_exited, stopped) with θ = (h_lobe, h_center, h_elev, ρ) the
hidden surface parameters and porosity. Actions: before drilling only ``Drill(x)``; afterwards
``Inject(rate)``, ``Observe(configuration)`` and ``Stop()``. The transition is deterministic given θ
(exact spillpoint physics, :mod:`ccsbench_core.spillpoint`); observations are noisy:

* always: the two noiseless leak sensors at the domain ends (1 on a side once any CO2 has exited there);
* after ``Drill(x)``: the top-surface height at the first node with x_node >= x, plus N(0, σ_drill²);
* after ``Observe(locations)``: per location (top height + N(0, σ_height²), thickness + N(0, σ_thickness²))
  where there is CO2, and exactly (0, 0) where there is none.

Reward (equation 1 of the paper):
    R(s, a, s') = λ_leak·1{ΔV_exited > ε_leak} + λ_exited·ΔV_exited + λ_trapped·ΔV_trapped + λ_obs·N_obs,
with N_obs the number of sensor locations of an Observe action and ε_leak = eps(Float32) ≈ 1.19e-7 as in
the paper's code. Stop is absorbing (terminal).

Where the paper's text and its code differ (see docs/ccs-pomdp.md and REFERENCE-NOTES): λ_obs is per
location (-0.1), which equals the code's -0.3 / -0.7 per configuration; the leak indicator uses the code's
threshold; the drill observation is the code's (first node at or after the drill location, σ = 0.001); the
package defaults of the original (λ_leak -10, λ_exited -10000, σ_height 0.1, σ_thickness 0.02) are the
``original-package`` preset, the experiment's numbers the ``paper`` preset. The physics differs from the
original code on purpose: lakes that filled upstream stay full after a merge, and depths are exact.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, NamedTuple

import numpy as np

from ccsbench_core import spillpoint
from ccsbench_core.pomdp import POMDP, Step

#: Float32 machine epsilon: the original code's threshold for the leak indicator.
FLOAT32_EPS = float(np.finfo(np.float32).eps)
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


# ---------------------------------------------------------------------------------------------------------
# actions and observations


@dataclass(frozen=True, slots=True)
class Drill:
    """Drill the injector at x (the only kind of action before drilling)."""

    x: float


@dataclass(frozen=True, slots=True)
class Inject:
    """Inject CO2 at ``rate`` for one step (volume rate·Δt)."""

    rate: float


@dataclass(frozen=True, slots=True)
class Observe:
    """Measure (top height, CO2 thickness) at each of ``locations``."""

    locations: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class Stop:
    """End the operation (terminal)."""


Action = Drill | Inject | Observe | Stop


class CCSObservation(NamedTuple):
    """Leak sensors, the drill reading (Drill only) and the sensor readings (Observe only)."""

    leak_left: bool
    leak_right: bool
    drill_height: float | None = None
    sensors: tuple[tuple[float, float], ...] = ()


# ---------------------------------------------------------------------------------------------------------
# configuration


def _linspace(start: float, stop: float, step: float) -> tuple[float, ...]:
    count = round((stop - start) / step) + 1
    return tuple(round(start + i * step, 12) for i in range(count))


@dataclass(frozen=True)
class CCSConfig:
    """Every number of the CCS POMDP. ``CCSConfig.paper()`` is the paper's experiment."""

    dt: float = 0.1
    drill_locations: tuple[float, ...] = _linspace(0.1, 0.9, 0.1)
    injection_rates: tuple[float, ...] = (0.01, 0.07)
    observation_configurations: tuple[tuple[float, ...], ...] = (
        _linspace(0.25, 0.75, 0.25),
        _linspace(0.125, 0.875, 0.125),
    )
    lambda_obs: float = -0.1
    sigma_height: float = 0.01
    sigma_thickness: float = 0.01
    sigma_drill: float = 0.001
    lambda_leak: float = -1000.0
    lambda_exited: float = -1000.0
    lambda_trapped: float = 100.0
    leak_threshold: float = FLOAT32_EPS
    discount: float = 0.9
    prior_lobe: tuple[float, float] = (0.05, 0.25)
    prior_center: tuple[float, float] = (0.05, 0.5)
    prior_elev: tuple[float, float] = (0.05, 0.5)
    prior_porosity: tuple[float, float] = (0.5, 1.5)
    grid_nodes: int = 51
    max_steps: int = 50

    def __post_init__(self) -> None:
        self._check_positive("dt", "sigma_height", "sigma_thickness", "sigma_drill")
        if not 0 < self.discount <= 1:
            raise ValueError(f"discount: expected a value in (0, 1], got {self.discount}")
        if self.leak_threshold < 0:
            raise ValueError(f"leak_threshold: expected a value >= 0, got {self.leak_threshold}")
        if not isinstance(self.grid_nodes, int) or self.grid_nodes < 3:
            raise ValueError(f"grid_nodes: expected an integer >= 3, got {self.grid_nodes!r}")
        if not isinstance(self.max_steps, int) or self.max_steps < 1:
            raise ValueError(f"max_steps: expected an integer >= 1, got {self.max_steps!r}")
        self._check_locations("drill_locations", self.drill_locations)
        for i, config in enumerate(self.observation_configurations):
            self._check_locations(f"observation_configurations[{i}]", config, closed=True)
        if not self.injection_rates or any(not (r > 0 and math.isfinite(r)) for r in self.injection_rates):
            raise ValueError(f"injection_rates: expected finite rates > 0, got {self.injection_rates}")
        for name in ("prior_lobe", "prior_center", "prior_elev", "prior_porosity"):
            low, high = getattr(self, name)
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise ValueError(
                    f"{name}: expected finite bounds (low, high) with low < high, got {(low, high)}"
                )
        if self.prior_porosity[0] <= 0:
            raise ValueError(f"prior_porosity: expected a lower bound > 0, got {self.prior_porosity[0]}")

    def _check_positive(self, *names: str) -> None:
        for name in names:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: expected a finite value > 0, got {value!r}")

    @staticmethod
    def _check_locations(name: str, locations: Sequence[float], closed: bool = False) -> None:
        ok = len(locations) > 0 and all(
            math.isfinite(v) and ((0.0 <= v <= 1.0) if closed else (0.0 < v < 1.0)) for v in locations
        )
        if not ok:
            interval = "[0, 1]" if closed else "(0, 1)"
            raise ValueError(f"{name}: expected a non-empty list of positions in {interval}, got {locations}")

    @classmethod
    def paper(cls) -> CCSConfig:
        """The paper's experiment (Table 2 and its experiment script)."""
        return cls()

    @classmethod
    def original_package(cls) -> CCSConfig:
        """The defaults of the original SpillpointPOMDP.jl package (not the paper's experiment)."""
        return cls(sigma_height=0.1, sigma_thickness=0.02, lambda_leak=-10.0, lambda_exited=-10000.0)

    @classmethod
    def preset(cls, name: str) -> CCSConfig:
        """A named preset: ``paper`` or ``original-package``."""
        presets = {"paper": cls.paper, "original-package": cls.original_package}
        if name not in presets:
            raise ValueError(f"preset: expected one of {sorted(presets)}, got {name!r}")
        return presets[name]()

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dictionary of every setting."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @property
    def prior_bounds(self) -> np.ndarray:
        """(4, 2) array of the uniform prior's bounds for (lobe, center, elev, porosity)."""
        return np.array([self.prior_lobe, self.prior_center, self.prior_elev, self.prior_porosity])


# ---------------------------------------------------------------------------------------------------------
# state


class _StateFields(NamedTuple):
    params: tuple[float, float, float, float]
    x_inj: float | None = None
    injected: float = 0.0
    trapped: float = 0.0
    exited: float = 0.0
    stopped: bool = False
    curve: spillpoint.FillCurve | None = None


class CCSState(_StateFields):
    """Hidden parameters θ = (lobe, center, elev, porosity), injector, cumulative volumes, stopped flag.

    Immutable and equal/hashable by value; ``curve`` (the precomputed fill sequence of the surface and
    injector, a function of the other fields) rides along without taking part in equality or hashing.
    A tuple underneath, because a CCS planner creates millions of states.
    """

    __slots__ = ()

    def __eq__(self, other: object) -> bool:
        return type(other) is CCSState and self[:6] == other[:6]

    def __ne__(self, other: object) -> bool:
        return not self == other

    def __hash__(self) -> int:
        return hash(self[:6])

    def __repr__(self) -> str:
        return (
            f"CCSState(params={self.params}, x_inj={self.x_inj}, injected={self.injected}, "
            f"trapped={self.trapped}, exited={self.exited}, stopped={self.stopped})"
        )

    @property
    def porosity(self) -> float:
        return self.params[3]

    @property
    def drilled(self) -> bool:
        return self.x_inj is not None


# ---------------------------------------------------------------------------------------------------------
# the POMDP


class SpillpointPOMDP(POMDP[CCSState, Action, CCSObservation]):
    """The CCS POMDP; also a :class:`~ccsbench_core.pomdp.ReplayModel` over θ for the SIR filter."""

    param_names = ("lobe", "center", "elev", "porosity")

    def __init__(self, config: CCSConfig | None = None, max_cached_curves: int = 50_000):
        self.config = config if config is not None else CCSConfig.paper()
        self.discount = self.config.discount
        self.x = np.linspace(0.0, 1.0, self.config.grid_nodes)
        self._drill_nodes = {
            x: int(np.argmax(self.x >= x - 1e-9)) for x in self.config.drill_locations
        }  # first node with x_node >= x (tolerant to the rounding of the grid)
        self._predrill_actions: tuple[Action, ...] = tuple(Drill(x) for x in self.config.drill_locations)
        self._postdrill_actions: tuple[Action, ...] = (
            Stop(),
            *(Inject(r) for r in self.config.injection_rates),
            *(Observe(c) for c in self.config.observation_configurations),
        )
        self._legal = {
            False: frozenset(self._predrill_actions),
            True: frozenset(self._postdrill_actions),
        }
        self._legal_all = self._legal[False] | self._legal[True]
        self._points = {c: np.array(c) for c in self.config.observation_configurations}
        self._curves: dict[tuple[float, float, float, float], spillpoint.FillCurve] = {}
        self._max_cached_curves = max_cached_curves
        self._log_prior_density = -float(np.sum(np.log(np.diff(self.config.prior_bounds, axis=1))))

    # -- construction of states -------------------------------------------------------------------------

    def surface(self, params: Sequence[float]) -> np.ndarray:
        """Top surface h of θ on the grid (end nodes raised to max h)."""
        return spillpoint.paper_surfaces(np.asarray([params[:3]], dtype=float), self.x)[0]

    def fill_curve(self, params: Sequence[float], x_inj: float) -> spillpoint.FillCurve:
        """The (cached) fill sequence of θ's surface with the injector at x_inj (porosity-independent)."""
        key = (params[0], params[1], params[2], x_inj)
        curve = self._curves.get(key)
        if curve is None:
            if len(self._curves) >= self._max_cached_curves:
                self._curves.clear()  # amortised bound on memory; curves are rebuilt on demand
            curve = spillpoint.FillCurve(self.x, self.surface(params), x_inj)
            self._curves[key] = curve
        return curve

    def state_from_realization(self, lobe: float, center: float, elev: float, porosity: float) -> CCSState:
        """The initial state (not drilled, nothing injected) of an explicit realization."""
        values = []
        for name, value in (("lobe", lobe), ("center", center), ("elev", elev), ("porosity", porosity)):
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"{name}: expected a finite number, got {value!r}") from None
            if not math.isfinite(value):
                raise ValueError(f"{name}: expected a finite number, got {value!r}")
            values.append(value)
        if values[3] <= 0:
            raise ValueError(f"porosity: expected a value > 0, got {values[3]}")
        return CCSState(params=tuple(values))

    def initial_state(self, rng: np.random.Generator) -> CCSState:
        """s0: θ from the uniform prior, not drilled."""
        return self.state_from_realization(*self.sample_prior_params(rng, 1)[0])

    # -- POMDP interface --------------------------------------------------------------------------------

    def actions(self, state: CCSState) -> tuple[Action, ...]:
        """Drill actions before drilling; Stop, Inject and Observe afterwards; none once stopped."""
        if state.stopped:
            return ()
        return self._postdrill_actions if state.x_inj is not None else self._predrill_actions

    def is_legal(self, state: CCSState, action: Hashable) -> bool:
        """Whether ``action`` is one of ``actions(state)`` (O(1))."""
        return not state.stopped and action in self._legal[state.x_inj is not None]

    def is_terminal(self, state: CCSState) -> bool:
        return state.stopped

    def gen(self, state: CCSState, action: Action, rng: np.random.Generator) -> Step:
        """(s', o, r) for one step; raises ValueError for an action that is illegal in ``state``."""
        cls = type(action)
        if state.stopped or (cls is Drill) != (state.x_inj is None) or action not in self._legal_all:
            raise ValueError(f"action: {action!r} is not legal in this state (legal: {self.actions(state)})")
        if cls is Inject:
            injected = state.injected + action.rate * self.config.dt
            trapped, exited = state.curve.split(injected, state.params[3])
            next_state = _new_state(
                CCSState, (state[0], state[1], injected, trapped, exited, False, state[6])
            )
            observation = self._leak_observation(next_state)
        elif cls is Observe:
            next_state = state
            observation = self._leak_observation(state)._replace(
                sensors=self._sensor_readings(state, action.locations, rng)
            )
        elif cls is Drill:
            curve = self.fill_curve(state.params, action.x)
            next_state = state._replace(x_inj=action.x, curve=curve)
            height = curve.h[self._drill_nodes[action.x]] + self.config.sigma_drill * rng.standard_normal()
            observation = CCSObservation(False, False, float(height))
        else:  # Stop
            next_state = state._replace(stopped=True)
            observation = self._leak_observation(state)
        return Step(next_state, observation, self.reward(state, action, next_state))

    def reward(self, state: CCSState, action: Action, next_state: CCSState) -> float:
        """Equation (1): leak indicator, exited and trapped volume changes, observation cost."""
        c = self.config
        d_exited = next_state.exited - state.exited
        r = c.lambda_exited * d_exited + c.lambda_trapped * (next_state.trapped - state.trapped)
        if d_exited > c.leak_threshold:
            r += c.lambda_leak
        if type(action) is Observe:
            r += c.lambda_obs * len(action.locations)
        return r

    def leak_sensors(self, state: CCSState) -> tuple[bool, bool]:
        """(left, right): 1 on a side once any CO2 has exited there."""
        if state.exited <= 0.0:
            return False, False
        side = state.curve.exit_side
        return side == spillpoint.LEFT, side == spillpoint.RIGHT

    def _leak_observation(self, state: CCSState) -> CCSObservation:
        if state.exited <= 0.0:
            return _NO_LEAK
        left, right = self.leak_sensors(state)
        return CCSObservation(left, right)

    def _sensor_readings(
        self, state: CCSState, locations: tuple[float, ...], rng: np.random.Generator
    ) -> tuple[tuple[float, float], ...]:
        top, thickness = state.curve.observe(state.injected, state.params[3], self._points[locations])
        noise = rng.standard_normal((len(locations), 2)).tolist()
        sh, st = self.config.sigma_height, self.config.sigma_thickness
        return tuple(
            (t + sh * n[0], d + st * n[1]) if d > 0.0 else (0.0, 0.0)
            for t, d, n in zip(top.tolist(), thickness.tolist(), noise, strict=True)
        )

    def obs_weight(
        self, state: CCSState, action: Action, next_state: CCSState, observation: CCSObservation
    ) -> float:
        """Z(o | s, a, s'): product of the leak sensors' indicator (1 or 0), the drill reading's normal
        density, and per sensor either 1{reading == (0, 0)} (predicted dry) or a product of two normal
        densities (predicted wet; a (0, 0) reading then has probability zero)."""
        return math.exp(self.obs_logweight(action, next_state, observation))

    def obs_logweight(self, action: Action, next_state: CCSState, observation: CCSObservation) -> float:
        """log Z(o | a, s') (see :meth:`obs_weight`); -inf for an impossible observation."""
        if (observation.leak_left, observation.leak_right) != self.leak_sensors(next_state):
            return -math.inf
        cls = type(action)
        if cls is Drill:
            if observation.drill_height is None:
                return -math.inf
            mean = next_state.curve.h[self._drill_nodes[action.x]]
            return _normal_logpdf(observation.drill_height, mean, self.config.sigma_drill)
        if cls is Observe:
            if len(observation.sensors) != len(action.locations):
                return -math.inf
            top, thickness = next_state.curve.observe(
                next_state.injected, next_state.params[3], self._points[action.locations]
            )
            total = 0.0
            for (height, thick), t_pred, h_pred in zip(
                observation.sensors, thickness.tolist(), top.tolist(), strict=True
            ):
                dry = height == 0.0 and thick == 0.0
                if t_pred <= 0.0:
                    if not dry:
                        return -math.inf
                elif dry:
                    return -math.inf
                else:
                    total += _normal_logpdf(height, h_pred, self.config.sigma_height)
                    total += _normal_logpdf(thick, t_pred, self.config.sigma_thickness)
            return total
        return 0.0

    # -- helpers for solvers ----------------------------------------------------------------------------

    def remaining_capacity(self, state: CCSState) -> float:
        """CO2 volume still injectable before any leak: capacity at the injector minus trapped.

        Before drilling, the largest capacity over the drill locations (an optimistic bound).
        """
        rho = state.params[3]
        if state.x_inj is None:
            return max(self.fill_curve(state.params, x).capacity(rho) for x in self.config.drill_locations)
        return max(state.curve.capacity(rho) - state.trapped, 0.0)

    def max_capacity(self, state: CCSState) -> float:
        """Largest capacity over injectors at the interior regions' peaks (trap-efficiency denominator)."""
        return spillpoint.max_capacity(self.x, self.surface(state.params), state.params[3])

    def state_record(self, state: CCSState) -> dict[str, float]:
        """Per-step record for trajectories."""
        return {"injected": state.injected, "trapped": state.trapped, "exited": state.exited}

    def episode_metrics(self, initial_state: CCSState, episode: Any) -> dict[str, float]:
        """The paper's Table 1 metrics of one episode (see :mod:`ccsbench_core.metrics`)."""
        from ccsbench_core.metrics import episode_metrics

        return episode_metrics(self, initial_state, episode.actions, episode.rewards, episode.state_records)

    # -- ReplayModel: θ-level interface for the SIR filter -----------------------------------------------

    def sample_prior_params(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """n draws of θ from the uniform prior, shape (n, 4)."""
        bounds = self.config.prior_bounds
        return rng.uniform(bounds[:, 0], bounds[:, 1], size=(n, 4))

    def prior_logpdf(self, params: np.ndarray) -> np.ndarray:
        """log p0(θ) per row: constant inside the prior box, -inf outside."""
        params = np.atleast_2d(params)
        bounds = self.config.prior_bounds
        inside = np.all((params >= bounds[:, 0]) & (params <= bounds[:, 1]), axis=1)
        return np.where(inside, self._log_prior_density, -np.inf)

    def state_params(self, state: CCSState) -> np.ndarray:
        return np.asarray(state.params, dtype=float)

    def history_loglik(
        self, params: np.ndarray, history: Sequence[tuple[Action, CCSObservation]]
    ) -> np.ndarray:
        """Σ_k log Z(o_k | a_k, s_k(θ)) per row θ, replaying the history in one batch over the rows."""
        params = np.atleast_2d(np.asarray(params, dtype=float))
        replay = _replay(self, history)
        n = params.shape[0]
        loglik = np.zeros(n)
        if replay.x_inj is None:
            return loglik  # nothing injected and nothing measured yet
        H = spillpoint.paper_surfaces(params[:, :3], self.x)
        porosity = params[:, 3]
        valid = porosity > 0
        loglik[~valid] = -np.inf
        porosity = np.where(valid, porosity, 1.0)
        loglik += self._drill_loglik(H, replay)
        batch = spillpoint.observe_batch(
            self.x, H, replay.x_inj, replay.observe_volumes(), porosity, replay.sensor_points()
        )
        loglik += self._leak_loglik(batch.capacity, batch.exit_side, replay)
        loglik += self._sensor_loglik(batch, replay)
        return loglik

    def _drill_loglik(self, H: np.ndarray, replay: _Replay) -> np.ndarray:
        mean = H[:, self._drill_nodes[replay.x_inj]]
        z = (replay.drill_height - mean) / self.config.sigma_drill
        return -0.5 * z * z - _LOG_SQRT_2PI - math.log(self.config.sigma_drill)

    @staticmethod
    def _leak_loglik(capacity: np.ndarray, exit_side: np.ndarray, replay: _Replay) -> np.ndarray:
        loglik = np.zeros(capacity.shape[0])
        for volume, left, right in replay.leak_checks:
            leaking = volume > capacity
            predicted_left = leaking & (exit_side < 0)
            predicted_right = leaking & (exit_side > 0)
            mismatch = (predicted_left != left) | (predicted_right != right)
            loglik[mismatch] = -np.inf
        return loglik

    def _sensor_loglik(self, batch: spillpoint.BatchObservation, replay: _Replay) -> np.ndarray:
        loglik = np.zeros(batch.capacity.shape[0])
        sh, st = self.config.sigma_height, self.config.sigma_thickness
        for t, (columns, readings) in enumerate(replay.observations):
            predicted = batch.thickness[:, t, columns]  # (n, q)
            top = batch.top[:, columns]
            heights = np.array([r[0] for r in readings])
            thick = np.array([r[1] for r in readings])
            dry_obs = (heights == 0.0) & (thick == 0.0)
            wet_pred = predicted > 0.0
            impossible = np.any(wet_pred == dry_obs[None, :], axis=1)
            z_h = (heights[None, :] - top) / sh
            z_t = (thick[None, :] - predicted) / st
            dens = -0.5 * (z_h**2 + z_t**2) - 2 * _LOG_SQRT_2PI - math.log(sh) - math.log(st)
            loglik += np.where(wet_pred, dens, 0.0).sum(axis=1)
            loglik[impossible] = -np.inf
        return loglik

    def states_from_params(
        self, params: np.ndarray, history: Sequence[tuple[Action, CCSObservation]]
    ) -> list[CCSState]:
        """The state reached from each θ by the history's actions (deterministic given θ)."""
        replay = _replay(self, history)
        states = []
        for row in np.atleast_2d(params):
            theta = tuple(float(v) for v in row)
            state = CCSState(params=theta, stopped=replay.stopped)
            if replay.x_inj is not None:
                curve = self.fill_curve(theta, replay.x_inj)
                trapped, exited = curve.split(replay.injected, theta[3])
                state = state._replace(
                    x_inj=replay.x_inj, injected=replay.injected, trapped=trapped, exited=exited, curve=curve
                )
            states.append(state)
        return states


_NO_LEAK = CCSObservation(False, False)
_new_state = tuple.__new__  # the fastest constructor of a CCSState from its seven fields


def _normal_logpdf(value: float, mean: float, sigma: float) -> float:
    z = (value - mean) / sigma
    return -0.5 * z * z - _LOG_SQRT_2PI - math.log(sigma)


@dataclass
class _Replay:
    """What a history implies independently of θ: injector, volumes at each check, readings."""

    x_inj: float | None = None
    drill_height: float = 0.0
    injected: float = 0.0
    stopped: bool = False
    leak_checks: list[tuple[float, bool, bool]] = field(default_factory=list)
    observations: list[tuple[np.ndarray, tuple[tuple[float, float], ...]]] = field(default_factory=list)
    _volumes: list[float] = field(default_factory=list)
    _points: list[float] = field(default_factory=list)

    def observe_volumes(self) -> np.ndarray:
        return np.array(self._volumes if self._volumes else [0.0])

    def sensor_points(self) -> np.ndarray:
        return np.array(self._points if self._points else [0.5])


def _replay(pomdp: SpillpointPOMDP, history: Sequence[tuple[Action, CCSObservation]]) -> _Replay:
    replay = _Replay()
    point_index: dict[float, int] = {}
    for action, observation in history:
        cls = type(action)
        if cls is Drill:
            if replay.x_inj is not None:
                raise ValueError("history: a second Drill action is not legal")
            replay.x_inj = action.x
            if observation.drill_height is None:
                raise ValueError("history: a Drill observation needs a drill_height")
            replay.drill_height = observation.drill_height
        elif replay.x_inj is None:
            raise ValueError(f"history: {action!r} before Drill is not legal")
        elif cls is Inject:
            replay.injected += action.rate * pomdp.config.dt
        elif cls is Observe:
            columns = []
            for loc in action.locations:
                if loc not in point_index:
                    point_index[loc] = len(replay._points)
                    replay._points.append(loc)
                columns.append(point_index[loc])
            replay._volumes.append(replay.injected)
            replay.observations.append((np.array(columns), observation.sensors))
        elif cls is Stop:
            replay.stopped = True
        replay.leak_checks.append((replay.injected, observation.leak_left, observation.leak_right))
    return replay
