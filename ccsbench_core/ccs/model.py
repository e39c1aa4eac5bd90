"""The CCS POMDP itself: states and :class:`SpillpointPOMDP` (see the package docstring)."""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from typing import Any, NamedTuple, cast

import numpy as np

from ccsbench_core import kernels, spillpoint
from ccsbench_core.ccs.config import Action, CCSConfig, CCSObservation, Drill, Inject, Observe, Stop
from ccsbench_core.ccs.metrics import episode_metrics
from ccsbench_core.ccs.replay import drill_loglik, leak_loglik, normal_logpdf, replay_history, sensor_loglik
from ccsbench_core.pomdp import POMDP, ConstraintSpec, CostStep, Step

__all__ = ["CCSState", "SpillpointPOMDP", "constraint_spec"]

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
    """The CCS POMDP; also a :class:`~ccsbench_core.pomdp.ReplayModel` over θ for the SIR filter and a
    :class:`~ccsbench_core.pomdp.ConstrainedModel` (``constraint`` None unless the config has a cost model).
    """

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
        self.constraint = constraint_spec(self.config)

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
        return CCSState(params=(values[0], values[1], values[2], values[3]))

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
        if type(action) is Inject:
            assert state.curve is not None  # drilled (checked above), and a drilled state carries its curve
            injected = state.injected + action.rate * self.config.dt
            trapped, exited = state.curve.split(injected, state.params[3])
            next_state = _new_state(
                CCSState, (state[0], state[1], injected, trapped, exited, False, state[6])
            )
            observation = self._leak_observation(next_state)
        elif type(action) is Observe:
            next_state = state
            observation = self._leak_observation(state)._replace(
                sensors=self._sensor_readings(state, action.locations, rng)
            )
        elif type(action) is Drill:
            curve = self.fill_curve(state.params, action.x)
            next_state = state._replace(x_inj=action.x, curve=curve)
            height = curve.h[self._drill_nodes[action.x]] + self.config.sigma_drill * rng.standard_normal()
            observation = CCSObservation(False, False, float(height))
        else:  # Stop
            next_state = state._replace(stopped=True)
            observation = self._leak_observation(state)
        reward = self.reward(state, action, next_state)
        if self.constraint is None:
            return Step(next_state, observation, reward)
        return CostStep(next_state, observation, reward, self.exit_costs(state.exited, next_state.exited))

    def propagate(
        self, states: Sequence[CCSState], action: Action, rng: np.random.Generator
    ) -> list[CCSState]:
        """``[gen(s, action, rng).next_state for s in states]`` without observations, rewards and costs
        (:class:`~ccsbench_core.pomdp.BatchTransitionModel`), with the same random draws: an Observe of k
        sensors draws 2·k normals per state and a Drill one normal per state, as one array in the order of
        the successive calls; Inject and Stop draw nothing. ValueError for an action illegal in a state."""
        drill = type(action) is Drill
        for state in states:
            if state.stopped or drill != (state.x_inj is None) or action not in self._legal_all:
                raise ValueError(
                    f"action: {action!r} is not legal in this state (legal: {self.actions(state)})"
                )
        if type(action) is Inject:
            volume = action.rate * self.config.dt
            out = []
            for state in states:
                assert state.curve is not None  # drilled (checked above), so it carries its curve
                injected = state.injected + volume
                trapped, exited = state.curve.split(injected, state.params[3])
                out.append(
                    _new_state(CCSState, (state[0], state[1], injected, trapped, exited, False, state[6]))
                )
            return out
        if type(action) is Observe:
            rng.standard_normal((len(states), len(action.locations), 2))  # the sensor noise, discarded
            return list(states)
        if type(action) is Drill:
            x = action.x
            out = [state._replace(x_inj=x, curve=self.fill_curve(state.params, x)) for state in states]
            rng.standard_normal(len(states))  # the drill reading's noise, discarded
            return out
        return [state._replace(stopped=True) for state in states]

    def costs(self, state: CCSState, action: Action, next_state: CCSState) -> tuple[float, ...]:
        """c(s, a, s') of the config's cost model (() without one); see :meth:`exit_costs`."""
        if self.constraint is None:
            return ()
        return self.exit_costs(state.exited, next_state.exited)

    def exit_costs(self, exited_before: float, exited_after: float) -> tuple[float, ...]:
        """The cost vector of a step that takes the exited volume from ``exited_before`` to ``exited_after``:
        (ΔV_exited,) for ``exited-volume``; (1{V_exited: 0 -> > 0},) for ``first-exit``; () for ``none``."""
        model = self.config.cost_model
        if model == "exited-volume":
            return (exited_after - exited_before,)
        if model == "first-exit":
            return (1.0 if exited_before <= 0.0 < exited_after else 0.0,)
        return ()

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
        assert state.curve is not None  # CO2 exits after drilling only, and a drilled state carries its curve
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
        assert state.curve is not None  # sensors are read after drilling only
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
        if type(action) is Drill:
            if observation.drill_height is None:
                return -math.inf
            assert next_state.curve is not None  # the state after Drill carries its curve
            mean = next_state.curve.h[self._drill_nodes[action.x]]
            return normal_logpdf(observation.drill_height, mean, self.config.sigma_drill)
        if type(action) is Observe:
            if len(observation.sensors) != len(action.locations):
                return -math.inf
            assert next_state.curve is not None  # Observe is legal after drilling only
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
                    total += normal_logpdf(height, h_pred, self.config.sigma_height)
                    total += normal_logpdf(thick, t_pred, self.config.sigma_thickness)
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
        assert state.curve is not None  # a drilled state carries its curve
        return max(state.curve.capacity(rho) - state.trapped, 0.0)

    def max_capacity(self, state: CCSState) -> float:
        """Largest capacity over injectors at the interior regions' peaks (trap-efficiency denominator)."""
        return spillpoint.max_capacity(self.x, self.surface(state.params), state.params[3])

    def state_record(self, state: CCSState) -> dict[str, float]:
        """Per-step record for trajectories."""
        return {"injected": state.injected, "trapped": state.trapped, "exited": state.exited}

    def episode_metrics(self, initial_state: CCSState, episode: Any) -> dict[str, float]:
        """The paper's Table 1 metrics of one episode (see :mod:`ccsbench_core.ccs.metrics`)."""
        return episode_metrics(self, initial_state, episode.actions, episode.rewards, episode.state_records)

    # -- ReplayModel: θ-level interface for the SIR filter -----------------------------------------------

    def drill_node(self, x: float) -> int:
        """The grid node whose top-surface height a Drill at ``x`` reads (a listed drill location)."""
        if x not in self._drill_nodes:
            raise ValueError(f"x: expected one of the drill locations {tuple(self._drill_nodes)}, got {x!r}")
        return self._drill_nodes[x]

    def capacities(self, params: np.ndarray, x_inj: float) -> np.ndarray:
        """C(θ, x_inj) per row θ: the CO2 volume injectable at ``x_inj`` before any exits (exact physics,
        one batched call over the rows' surfaces)."""
        params = np.atleast_2d(np.asarray(params, dtype=float))
        surfaces = spillpoint.paper_surfaces(params[:, :3], self.x)
        return spillpoint.capacity_batch(self.x, surfaces, x_inj, params[:, 3])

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
        return self._replays_loglik(params, [replay_history(self.config.dt, history)])[0]

    def appended_loglik(
        self,
        params: np.ndarray,
        history: Sequence[tuple[Action, CCSObservation]],
        action: Action,
        observations: Sequence[CCSObservation],
    ) -> np.ndarray:
        """``history_loglik(θ, (*history, (action, o)))`` for every candidate observation o of ``action``
        (rows: the observations, columns: θ). The physics is replayed once for all of them: where the plume
        stands at each reading depends on the actions alone, and each o changes only the readings."""
        replays = [replay_history(self.config.dt, (*history, (action, o))) for o in observations]
        return self._replays_loglik(params, replays)

    def _replays_loglik(self, params: np.ndarray, replays: Sequence[Any]) -> np.ndarray:
        """Log-likelihood per replay (row) and θ (column); replays of the same actions share one batch."""
        params = np.atleast_2d(np.asarray(params, dtype=float))
        n = params.shape[0]
        out = np.zeros((len(replays), n))
        if not replays or replays[0].x_inj is None:
            return out  # nothing injected and nothing measured yet
        H = spillpoint.paper_surfaces(params[:, :3], self.x)
        porosity = params[:, 3]
        valid = porosity > 0
        porosity = np.where(valid, porosity, 1.0)
        batches: dict[tuple[bytes, bytes, float], Any] = {}
        for i, replay in enumerate(replays):
            volumes, points = replay.observe_volumes(), replay.sensor_points()
            key = (volumes.tobytes(), points.tobytes(), replay.x_inj)
            if key not in batches:
                batches[key] = spillpoint.observe_batch(self.x, H, replay.x_inj, volumes, porosity, points)
            batch = batches[key]
            loglik = np.zeros(n)
            loglik[~valid] = -np.inf
            loglik += drill_loglik(H, self._drill_nodes[replay.x_inj], replay, self.config.sigma_drill)
            loglik += leak_loglik(batch.capacity, batch.exit_side, replay)
            loglik += sensor_loglik(batch, replay, self.config.sigma_height, self.config.sigma_thickness)
            out[i] = loglik
        return out

    def states_from_params(
        self, params: np.ndarray, history: Sequence[tuple[Action, CCSObservation]]
    ) -> list[CCSState]:
        """The state reached from each θ by the history's actions (deterministic given θ)."""
        replay = replay_history(self.config.dt, history)
        states = []
        for row in np.atleast_2d(params):
            # a row of params is θ = (lobe, center, elev, porosity) (ReplayModel: shape (n, 4))
            theta = cast("tuple[float, float, float, float]", tuple(float(v) for v in row))
            state = CCSState(params=theta, stopped=replay.stopped)
            if replay.x_inj is not None:
                curve = self.fill_curve(theta, replay.x_inj)
                trapped, exited = curve.split(replay.injected, theta[3])
                state = state._replace(
                    x_inj=replay.x_inj, injected=replay.injected, trapped=trapped, exited=exited, curve=curve
                )
            states.append(state)
        return states


def constraint_spec(config: CCSConfig) -> ConstraintSpec | None:
    """The constraint of a configuration: E[Σ γ^t ΔV_exited] <= budget for ``exited-volume``,
    P(V_exited > 0 at the end) <= budget for ``first-exit``, None for ``none``."""
    if config.cost_model == "exited-volume":
        return ConstraintSpec(
            kind="expected-cost",
            cost_names=("exited_volume",),
            budgets=(config.constraint_budget,),
            cost_discount=config.discount,
            description=f"E[sum_t gamma^t dV_exited] <= {config.constraint_budget:g}",
        )
    if config.cost_model == "first-exit":
        return ConstraintSpec(
            kind="chance",
            cost_names=("failure",),
            budgets=(config.constraint_budget,),
            cost_discount=1.0,
            description=f"P(any CO2 exited at the end) <= {config.constraint_budget:g}",
        )
    return None


_NO_LEAK = CCSObservation(False, False)
_new_state = tuple.__new__  # the fastest constructor of a CCSState from its seven fields


@kernels.warm_up
def warm_up() -> None:
    """Run the POMDP's generative model, sensor likelihood and capacity once at the paper's settings, so
    that the physics kernels compile for the arrays the POMDP passes them."""
    from ccsbench_core.ccs.config import CCSConfig

    pomdp = SpillpointPOMDP(CCSConfig.paper())
    rng = np.random.default_rng(0)
    params = np.array([[0.1, 0.2, 0.2, 1.0]])
    state = pomdp.gen(pomdp.state_from_realization(*params[0]), Drill(0.5), rng).next_state
    state = pomdp.gen(state, Inject(0.07), rng).next_state
    observe = Observe(pomdp.config.observation_configurations[0])
    observation = cast(CCSObservation, pomdp.gen(state, observe, rng).observation)
    history: list[tuple[Action, CCSObservation]] = [
        (Drill(0.5), CCSObservation(False, False, float(state.curve.h[25]))),
        (observe, observation),
    ]
    pomdp.history_loglik(params, history)
    pomdp.max_capacity(state)
