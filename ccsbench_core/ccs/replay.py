"""Replaying a CCS history for all θ at once: what the history implies independently of θ, and the
batched log-likelihood terms of :meth:`~ccsbench_core.ccs.SpillpointPOMDP.history_loglik`."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ccsbench_core import spillpoint
from ccsbench_core.ccs.config import CCSObservation, Drill, Inject, Observe, Stop

__all__ = [
    "LOG_SQRT_2PI",
    "HistoryReplay",
    "drill_loglik",
    "leak_loglik",
    "normal_logpdf",
    "replay_history",
    "sensor_loglik",
]

LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def normal_logpdf(value: float, mean: float, sigma: float) -> float:
    """log N(value; mean, sigma²)."""
    z = (value - mean) / sigma
    return -0.5 * z * z - LOG_SQRT_2PI - math.log(sigma)


@dataclass
class HistoryReplay:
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


def replay_history(dt: float, history: Sequence[tuple[object, CCSObservation]]) -> HistoryReplay:
    """The :class:`HistoryReplay` of ``history`` with time step ``dt``; ValueError for an illegal order."""
    replay = HistoryReplay()
    point_index: dict[float, int] = {}
    for action, observation in history:
        if type(action) is Drill:
            if replay.x_inj is not None:
                raise ValueError("history: a second Drill action is not legal")
            replay.x_inj = action.x
            if observation.drill_height is None:
                raise ValueError("history: a Drill observation needs a drill_height")
            replay.drill_height = observation.drill_height
        elif replay.x_inj is None:
            raise ValueError(f"history: {action!r} before Drill is not legal")
        elif type(action) is Inject:
            replay.injected += action.rate * dt
        elif type(action) is Observe:
            columns = []
            for loc in action.locations:
                if loc not in point_index:
                    point_index[loc] = len(replay._points)
                    replay._points.append(loc)
                columns.append(point_index[loc])
            replay._volumes.append(replay.injected)
            replay.observations.append((np.array(columns), observation.sensors))
        elif type(action) is Stop:
            replay.stopped = True
        replay.leak_checks.append((replay.injected, observation.leak_left, observation.leak_right))
    return replay


def drill_loglik(H: np.ndarray, node: int, replay: HistoryReplay, sigma: float) -> np.ndarray:
    """log N(drill reading; h(θ) at the drill node, σ²) per row of surfaces ``H``."""
    z = (replay.drill_height - H[:, node]) / sigma
    return -0.5 * z * z - LOG_SQRT_2PI - math.log(sigma)


def leak_loglik(capacity: np.ndarray, exit_side: np.ndarray, replay: HistoryReplay) -> np.ndarray:
    """0 where every leak-sensor reading agrees with θ's capacity and exit side, -inf elsewhere."""
    loglik = np.zeros(capacity.shape[0])
    for volume, left, right in replay.leak_checks:
        leaking = volume > capacity
        predicted_left = leaking & (exit_side < 0)
        predicted_right = leaking & (exit_side > 0)
        mismatch = (predicted_left != left) | (predicted_right != right)
        loglik[mismatch] = -np.inf
    return loglik


def sensor_loglik(
    batch: spillpoint.BatchObservation, replay: HistoryReplay, sigma_height: float, sigma_thickness: float
) -> np.ndarray:
    """Σ over the Observe readings of the mixed dry/wet sensor log-density per θ (see ``obs_weight``)."""
    loglik = np.zeros(batch.capacity.shape[0])
    sh, st = sigma_height, sigma_thickness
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
        dens = -0.5 * (z_h**2 + z_t**2) - 2 * LOG_SQRT_2PI - math.log(sh) - math.log(st)
        loglik += np.where(wet_pred, dens, 0.0).sum(axis=1)
        loglik[impossible] = -np.inf
    return loglik
