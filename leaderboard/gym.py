"""A Gymnasium environment of the CCS POMDP: ``gymnasium.make("ccsbench/Spillpoint-v1")``.

Importing this module registers the id ``ccsbench/Spillpoint-v1`` (``gymnasium`` is the optional extra
``pip install 'ccsbench[gym]'``); ``gymnasium.make("leaderboard.gym:ccsbench/Spillpoint-v1")`` imports
it for you. The environment holds the true state of a :class:`~ccsbench_core.ccs.SpillpointPOMDP` and
shows the agent only what the POMDP observes.

* **Actions**: ``Discrete(n)`` over :attr:`SpillpointEnv.actions`, the POMDP's actions in a fixed order:
  ``Drill(x)`` for every drill location, then ``Stop()``, ``Inject(rate)`` for every rate and
  ``Observe(configuration)`` for every sensor configuration (14 with the paper's settings). Before drilling
  only the drills are legal, afterwards only the others: ``info["action_mask"]`` (int8, 1 = legal) says
  which, e.g. ``env.action_space.sample(mask=info["action_mask"])``. An illegal action changes nothing,
  earns ``illegal_action_reward`` (default 0), costs a step and sets ``info["illegal_action"]``; with
  ``illegal_action="raise"`` it is a ValueError instead.
* **Observations**: a ``Dict`` of
  ``leak`` (MultiBinary(2): left, right leak sensors), ``drill_height`` (Box(1,)) with
  ``drill_height_valid`` (MultiBinary(1): 1 only right after ``Drill``), ``sensors`` (Box(L, 2): measured
  top height and CO2 thickness at each of the L distinct sensor locations, :attr:`SpillpointEnv.
  sensor_locations`) with ``sensors_valid`` (MultiBinary(L): 1 where the last action read a sensor). Invalid
  entries are 0. A dry sensor reads exactly (0, 0) and is valid. Box bounds are the physical range
  (|h| <= Σ of the prior's largest |lobe|, |center|, |elev|) widened by 20 noise standard deviations.
* **Episode**: ``terminated`` after ``Stop``; ``truncated`` at ``config.max_steps`` (50) steps.
  ``reset(seed=..., options=...)`` draws the reservoir θ from the prior with ``self.np_random`` unless
  ``options`` give ``{"realization": {lobe, center, elev, porosity}}`` (a mapping, a 4-sequence or an object
  with those attributes) or ``{"scenario_set": "paper-v1", "scenario": k, "repetition": r}``; the latter
  also sets the observation-noise generator to the public environment stream of that episode
  (``ScenarioSet.public_seeds``, as ``ccsbench render`` without ``--db`` plays it), so the same actions
  reproduce the same observations and rewards.
* **Variants**: ``variant="cpomdp-icaps23"`` (or any preset name, as ``config``) plays a published
  constrained variant (docs/variants.md); its step cost vector c(s, a, s') is ``info["cost"]`` (a list, one
  entry per ``env.pomdp.constraint.cost_names``; zeros after an illegal action) and ``episode_metrics``
  gains ``discounted_cost`` and ``constraint_exceeded``. Unconstrained presets have no ``cost`` entry.
* **Info**: ``action_mask``, ``step``, ``illegal_action``; at the last step also ``episode_metrics``, the
  leaderboard's metrics of the episode (:func:`ccsbench_core.ccs.metrics.episode_metrics`: return,
  observations, leaked, trap efficiency, ...) over its legal actions.
* ``render_mode="rgb_array"``: :meth:`render` returns the reservoir picture of
  :func:`leaderboard.render.frame_rgb` (top surface, CO2 lakes, injector, last sensor readings).

Randomness: everything (prior draws, observation noise) comes from ``self.np_random``, so the same seed and
actions give the same rollout.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping, Sequence
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from ccsbench_core.ccs import (
    CCSConfig,
    CCSObservation,
    CCSState,
    Drill,
    Inject,
    Observe,
    SpillpointPOMDP,
    Stop,
    metrics,
)
from ccsbench_core.pomdp import step_cost

__all__ = ["ENV_ID", "SpillpointEnv", "register"]

#: The registered environment id.
ENV_ID = "ccsbench/Spillpoint-v1"
#: Standard deviations of noise by which the Box bounds exceed the physical range (never reached in practice).
NOISE_MARGIN = 20.0
ILLEGAL_ACTION_MODES = ("ignore", "raise")


def _actions(config: CCSConfig) -> tuple[Hashable, ...]:
    """Every action of the POMDP: drills, Stop, injections, observations (the Discrete index order)."""
    return (
        *(Drill(x) for x in config.drill_locations),
        Stop(),
        *(Inject(r) for r in config.injection_rates),
        *(Observe(tuple(c)) for c in config.observation_configurations),
    )


def _height_bound(config: CCSConfig) -> float:
    """B with |h(x)| <= B for every surface of the prior: |sin| <= 1 and 0 <= x <= 1."""
    return sum(
        max(abs(low), abs(high)) for low, high in (config.prior_lobe, config.prior_center, config.prior_elev)
    )


class SpillpointEnv(gymnasium.Env):
    """The CCS POMDP as a Gymnasium environment (see the module docstring)."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(
        self,
        config: CCSConfig | str | None = None,
        render_mode: str | None = None,
        illegal_action: str = "ignore",
        illegal_action_reward: float = 0.0,
        variant: str | None = None,
    ) -> None:
        if variant is not None:
            if config is not None:
                raise ValueError("variant: give either config or variant (a preset name), not both")
            config = variant
        if isinstance(config, str):
            config = CCSConfig.preset(config)
        if config is not None and not isinstance(config, CCSConfig):
            raise ValueError(f"config: expected a CCSConfig or a preset name, got {type(config).__name__}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode: expected None or one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        if illegal_action not in ILLEGAL_ACTION_MODES:
            raise ValueError(
                f"illegal_action: expected one of {list(ILLEGAL_ACTION_MODES)}, got {illegal_action!r}"
            )
        if not np.isfinite(illegal_action_reward):
            raise ValueError(
                f"illegal_action_reward: expected a finite number, got {illegal_action_reward!r}"
            )
        self.pomdp = SpillpointPOMDP(config)
        self.config = self.pomdp.config
        self.render_mode = render_mode
        self.illegal_action = illegal_action
        self.illegal_action_reward = float(illegal_action_reward)
        #: The POMDP action of each Discrete index.
        self.actions: tuple[Hashable, ...] = _actions(self.config)
        #: Sorted distinct sensor locations; row i of ``sensors`` belongs to location i.
        self.sensor_locations: tuple[float, ...] = tuple(
            sorted({float(v) for c in self.config.observation_configurations for v in c})
        )
        self._sensor_index = {loc: i for i, loc in enumerate(self.sensor_locations)}
        self.action_space = spaces.Discrete(len(self.actions))
        self.observation_space = self._observation_space()
        self._state: CCSState | None = None
        self._initial: CCSState | None = None
        self._last_action: Hashable | None = None
        self._last_observation: CCSObservation | None = None
        self._reset_episode()

    def _observation_space(self) -> spaces.Dict:
        c, bound = self.config, _height_bound(self.config)
        n = len(self.sensor_locations)
        drill = bound + NOISE_MARGIN * c.sigma_drill
        height = bound + NOISE_MARGIN * c.sigma_height
        low = np.tile([-height, -NOISE_MARGIN * c.sigma_thickness], (n, 1))
        high = np.tile([height, 2 * bound + NOISE_MARGIN * c.sigma_thickness], (n, 1))
        return spaces.Dict(
            {
                "leak": spaces.MultiBinary(2),
                "drill_height": spaces.Box(-drill, drill, shape=(1,), dtype=np.float64),
                "drill_height_valid": spaces.MultiBinary(1),
                "sensors": spaces.Box(low, high, dtype=np.float64),
                "sensors_valid": spaces.MultiBinary(n),
            }
        )

    def _reset_episode(self) -> None:
        self._steps = 0
        self._done = False
        self._illegal = 0
        self._actions_taken: list[Hashable] = []
        self._rewards: list[float] = []
        self._records: list[dict[str, float]] = []

    # -- Gymnasium API --------------------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode: θ from ``options`` or the prior (see the module docstring)."""
        super().reset(seed=seed)
        self._state = self._initial_state(dict(options or {}))
        self._initial = self._state
        self._reset_episode()
        self._records.append(self.pomdp.state_record(self._state))
        self._last_action, self._last_observation = None, CCSObservation(False, False)
        return self._encode(self._last_observation, None), self._info(illegal=False)

    def step(self, action: int) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Apply action index ``action``; returns (observation, reward, terminated, truncated, info)."""
        if self._state is None or self._done:
            raise RuntimeError("step: the episode is over (or never started); call reset() first")
        index = self._index(action)
        chosen = self.actions[index]
        self._steps += 1
        cost: tuple[float, ...] = ()
        if self.pomdp.is_legal(self._state, chosen):
            result = self.pomdp.gen(self._state, chosen, self.np_random)
            self._state, observation, reward = result
            cost = step_cost(result)
            self._actions_taken.append(chosen)
            self._rewards.append(float(reward))
            self._records.append(self.pomdp.state_record(self._state))
            shown: Hashable | None = chosen
            illegal = False
        elif self.illegal_action == "raise":
            self._steps -= 1
            legal = [i for i, a in enumerate(self.actions) if self.pomdp.is_legal(self._state, a)]
            raise ValueError(f"action: {index} ({chosen!r}) is not legal now; legal indices: {legal}")
        else:
            observation = CCSObservation(*self.pomdp.leak_sensors(self._state))
            reward, shown, illegal = self.illegal_action_reward, None, True
            self._illegal += 1
        self._last_action, self._last_observation = shown, observation
        terminated = bool(self.pomdp.is_terminal(self._state))
        truncated = bool(not terminated and self._steps >= self.config.max_steps)
        self._done = terminated or truncated
        info = self._info(illegal)
        if self.pomdp.constraint is not None:
            info["cost"] = list(cost) or [0.0] * self.pomdp.constraint.n_costs
        if self._done:
            info["episode_metrics"] = self.episode_metrics()
        return self._encode(observation, shown), float(reward), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """The current reservoir picture as an (H, W, 3) uint8 array (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            gymnasium.logger.warn("render: no render_mode was given (use render_mode='rgb_array')")
            return None
        from leaderboard import render

        if self._state is None:
            raise RuntimeError("render: call reset() first")
        frame = render.Frame(
            step=self._steps,
            params=self._state.params,
            x=self.pomdp.x,
            h=self.pomdp.surface(self._state.params),
            x_inj=self._state.x_inj,
            injected=self._state.injected,
            plume=self._state.curve.plume(self._state.injected, self._state.porosity)
            if self._state.drilled
            else None,
            action=self._last_action,
            reward=self._rewards[-1] if self._rewards and self._last_action is not None else None,
            observation=self._last_observation,
        )
        return render.frame_rgb(frame)

    # -- helpers ----------------------------------------------------------------------------------------

    def action_mask(self) -> np.ndarray:
        """int8 mask over the action indices: 1 where the action is legal in the current state."""
        if self._state is None or self._done:
            return np.zeros(len(self.actions), dtype=np.int8)
        return np.array([self.pomdp.is_legal(self._state, a) for a in self.actions], dtype=np.int8)

    def episode_metrics(self) -> dict[str, float]:
        """The leaderboard's metrics of the episode so far (its legal actions), plus ``illegal_actions``."""
        if self._initial is None:
            raise RuntimeError("episode_metrics: call reset() first")
        out = metrics.episode_metrics(
            self.pomdp, self._initial, self._actions_taken, self._rewards, self._records
        )
        return out | {"illegal_actions": float(self._illegal)}

    def _index(self, action: Any) -> int:
        if isinstance(action, np.ndarray) and action.shape == ():
            action = action[()]  # a 0-d array, as some vectorised agents return
        integral = isinstance(action, int | np.integer) and not isinstance(action, bool | np.bool_)
        if not integral or not 0 <= int(action) < len(self.actions):
            raise ValueError(
                f"action: expected an integer index in [0, {len(self.actions) - 1}], got {action!r}"
            )
        return int(action)

    def _info(self, illegal: bool) -> dict[str, Any]:
        return {"action_mask": self.action_mask(), "step": self._steps, "illegal_action": illegal}

    def _encode(self, observation: CCSObservation, action: Hashable | None) -> dict[str, np.ndarray]:
        n = len(self.sensor_locations)
        sensors = np.zeros((n, 2), dtype=np.float64)
        valid = np.zeros(n, dtype=np.int8)
        if isinstance(action, Observe):
            for loc, reading in zip(action.locations, observation.sensors, strict=True):
                i = self._sensor_index[float(loc)]
                sensors[i] = reading
                valid[i] = 1
        has_drill = observation.drill_height is not None
        return {
            "leak": np.array([observation.leak_left, observation.leak_right], dtype=np.int8),
            "drill_height": np.array([observation.drill_height if has_drill else 0.0], dtype=np.float64),
            "drill_height_valid": np.array([has_drill], dtype=np.int8),
            "sensors": sensors,
            "sensors_valid": valid,
        }

    def _initial_state(self, options: dict[str, Any]) -> CCSState:
        unknown = sorted(set(options) - {"realization", "scenario_set", "scenario", "repetition"})
        if unknown:
            raise ValueError(
                f"options: unknown key(s) {unknown} (accepted: realization, or scenario_set with scenario "
                "and repetition)"
            )
        if "realization" in options and "scenario_set" in options:
            raise ValueError("options: give either 'realization' or 'scenario_set', not both")
        if "scenario_set" in options:
            return self._scenario_state(options)
        if "realization" in options:
            return self.pomdp.state_from_realization(*_realization(options["realization"]))
        return self.pomdp.initial_state(self.np_random)

    def _scenario_state(self, options: dict[str, Any]) -> CCSState:
        from ccsbench_core.scenarios import resolve

        scenario_set = resolve(str(options["scenario_set"]))
        if scenario_set.config != self.config:
            raise ValueError(
                f"options: scenario set {scenario_set.id} uses the {scenario_set.config_name!r} config, "
                "not this environment's; make the env with that config"
            )
        index, repetition = options.get("scenario", 0), options.get("repetition", 0)
        for name, value in (("scenario", index), ("repetition", repetition)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise ValueError(f"options: {name}: expected an integer, got {value!r}")
        # the public environment stream of that episode (a leaderboard store keys its own by its secret)
        self.np_random = scenario_set.public_seeds(int(index), int(repetition)).environment_rng()
        r = scenario_set.realizations[int(index)]
        return self.pomdp.state_from_realization(r.lobe, r.center, r.elev, r.porosity)


def _realization(value: Any) -> tuple[float, ...]:
    names = SpillpointPOMDP.param_names
    if isinstance(value, Mapping):
        missing = [n for n in names if n not in value]
        if missing:
            raise ValueError(f"options['realization']: missing {missing} (expected {list(names)})")
        values = [value[n] for n in names]
    elif all(hasattr(value, n) for n in names):
        values = [getattr(value, n) for n in names]
    elif isinstance(value, Sequence | np.ndarray) and not isinstance(value, str | bytes) and len(value) == 4:
        values = list(value)
    else:
        values = None
    try:
        return tuple(float(v) for v in values)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise ValueError(
            f"options['realization']: expected a mapping or object with {list(names)} or a sequence of 4 "
            f"numbers, got {value!r}"
        ) from None


def register() -> None:
    """Register :data:`ENV_ID` with Gymnasium (idempotent)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="leaderboard.gym:SpillpointEnv")


register()
