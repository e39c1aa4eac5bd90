"""Reservoir frames of an episode: the truth, the plume of each step, sensors and belief particles."""

from __future__ import annotations

from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ccsbench_core import spillpoint
from ccsbench_core.ccs import (
    CCSConfig,
    CCSObservation,
    CCSState,
    Drill,
    Observe,
    SpillpointPOMDP,
    decode_action,
    decode_observation,
)

__all__ = [
    "BELIEF_COLOR",
    "CO2_COLOR",
    "DPI",
    "MAX_BELIEF_SURFACES",
    "SENSOR_COLOR",
    "SURFACE_COLOR",
    "TRUTH_COLOR",
    "Frame",
    "episode_frames",
    "trajectory_frames",
]

#: Colours shared by every picture (and the legend).
SURFACE_COLOR = "#3d3d3d"
CO2_COLOR = "#2a9d8f"
BELIEF_COLOR = "#5a6fb0"
SENSOR_COLOR = "#e76f51"
TRUTH_COLOR = "black"
DPI = 100
#: Belief particles drawn per frame at most (the highest-weight distinct ones).
MAX_BELIEF_SURFACES = 120


@dataclass(frozen=True)
class Frame:
    """What one reservoir picture shows: the state after ``step`` actions.

    ``action``, ``reward`` and ``observation`` belong to the step that led here (None for frame 0);
    ``belief`` holds θ rows (lobe, center, elev, porosity) of belief particles, or None.
    """

    step: int
    params: tuple[float, float, float, float]
    x: np.ndarray
    h: np.ndarray
    x_inj: float | None
    injected: float
    plume: spillpoint.Plume | None
    action: Hashable | None = None
    reward: float | None = None
    observation: CCSObservation | None = None
    belief: np.ndarray | None = None
    belief_label: str = ""

    @property
    def trapped(self) -> float:
        return self.plume.trapped if self.plume is not None else 0.0

    @property
    def exited(self) -> float:
        return self.plume.exited if self.plume is not None else 0.0

    @property
    def sensors(self) -> tuple[tuple[float, float, float], ...]:
        """(location, measured top height, measured thickness) of the sensors read at this step."""
        if not isinstance(self.action, Observe) or self.observation is None:
            return ()
        return tuple(
            (loc, height, thick)
            for loc, (height, thick) in zip(self.action.locations, self.observation.sensors, strict=True)
        )


def _frames(
    pomdp: SpillpointPOMDP,
    params: Sequence[float],
    actions: Sequence[Hashable],
    observations: Sequence[Any],
    rewards: Sequence[float],
    injected: Sequence[float],
    beliefs: Sequence[np.ndarray | None] | None,
    belief_label: str,
) -> list[Frame]:
    if len(injected) != len(actions) + 1:
        raise ValueError(
            f"injected: expected {len(actions) + 1} volumes (one per frame), got {len(injected)}"
        )
    if beliefs is not None and len(beliefs) != len(actions) + 1:
        raise ValueError(f"beliefs: expected {len(actions) + 1} entries (one per frame), got {len(beliefs)}")
    theta = tuple(float(v) for v in params)
    h = pomdp.surface(theta)
    frames, x_inj = [], None
    for t in range(len(actions) + 1):
        action = actions[t - 1] if t > 0 else None
        if isinstance(action, Drill):
            x_inj = action.x
        plume = None
        if x_inj is not None:
            plume = pomdp.fill_curve(theta, x_inj).plume(float(injected[t]), theta[3])
        frames.append(
            Frame(
                step=t,
                params=theta,
                x=pomdp.x,
                h=h,
                x_inj=x_inj,
                injected=float(injected[t]),
                plume=plume,
                action=action,
                reward=float(rewards[t - 1]) if t > 0 else None,
                observation=observations[t - 1] if t > 0 else None,
                belief=None if beliefs is None else beliefs[t],
                belief_label=belief_label,
            )
        )
    return frames


def episode_frames(
    pomdp: SpillpointPOMDP,
    initial_state: CCSState,
    episode: Any,
    beliefs: Sequence[np.ndarray | None] | None = None,
    belief_label: str = "belief",
) -> list[Frame]:
    """Frames 0..T of a simulated episode (T = its steps); ``beliefs[t]`` are θ rows for frame t."""
    records = list(episode.state_records)
    if not records:
        raise ValueError("episode: expected state records (simulate records them for the CCS POMDP)")
    injected = [r["injected"] for r in records]
    return _frames(
        pomdp, initial_state.params, episode.actions, episode.observations, episode.rewards, injected,
        beliefs, belief_label,
    )  # fmt: skip


def trajectory_frames(
    scenario: Mapping[str, float],
    trajectory: Mapping[str, Any],
    config: CCSConfig | Mapping[str, Any] | None = None,
) -> list[Frame]:
    """Frames of a stored episode: ``scenario`` = {lobe, center, elev, porosity}, ``trajectory`` = the JSON
    of :meth:`~ccsbench_core.simulate.Episode.to_json_dict` (as a leaderboard row keeps it).

    ``config``: the POMDP configuration (a CCSConfig, or a row's ``pomdp_config`` dict whose ``grid_nodes``
    is used); default the paper's.
    """
    if isinstance(config, Mapping):
        nodes = int(config.get("grid_nodes", spillpoint.DEFAULT_GRID.shape[0]))
        config = CCSConfig(grid_nodes=nodes)
    pomdp = SpillpointPOMDP(config)
    params = [float(scenario[name]) for name in SpillpointPOMDP.param_names]
    actions = [decode_action(a) for a in trajectory.get("actions", ())]
    observations = [decode_observation(o) for o in trajectory.get("observations", ())]
    rewards = [float(r) for r in trajectory.get("rewards", ())]
    records = trajectory.get("state_records") or []
    injected = [float(r["injected"]) for r in records]
    return _frames(pomdp, params, actions, observations, rewards, injected, None, "")
