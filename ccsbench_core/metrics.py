"""Episode metrics of the paper's Table 1, and their aggregation.

Per episode (following the paper's experiment script where it differs from the text, see the docs):

* ``return``: undiscounted sum of rewards (what Table 1 reports);
* ``discounted_return``: Σ_t γ^t r_t (what the paper's text calls the return);
* ``observations``: number of sensor locations used (3 or 7 per Observe action);
* ``observe_actions``: number of Observe actions;
* ``leaked``: 1.0 if any CO2 exited during the episode, else 0.0;
* ``trap_efficiency``: final trapped volume / the largest capacity over injectors at the peaks of the
  interior spill regions (0 when the surface has no interior region);
* ``trapped``, ``exited``: final volumes; ``steps``: number of actions taken.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ccsbench_core.ccs import CCSState, SpillpointPOMDP

#: Metric names in the order of the paper's Table 1 (then the extra ones).
TABLE1_METRICS = ("return", "observations", "leaked", "trap_efficiency")


def discounted_return(rewards: Sequence[float], discount: float) -> float:
    """Σ_t γ^t r_t."""
    total = 0.0
    for reward in reversed(rewards):
        total = reward + discount * total
    return total


def episode_metrics(
    pomdp: SpillpointPOMDP,
    initial_state: CCSState,
    actions: Sequence[Any],
    rewards: Sequence[float],
    records: Sequence[Mapping[str, float]],
) -> dict[str, float]:
    """Metrics of one CCS episode from its actions, rewards and per-step state records
    (``records[0]`` for the initial state, then one per step, each with trapped/exited/injected)."""
    from ccsbench_core.ccs import Observe

    if len(records) != len(actions) + 1:
        raise ValueError(
            f"records: expected one record per step plus the initial one ({len(actions) + 1}), "
            f"got {len(records)}"
        )
    final = records[-1]
    best = pomdp.max_capacity(initial_state)
    observe_actions = [a for a in actions if isinstance(a, Observe)]
    return {
        "return": float(sum(rewards)),
        "discounted_return": discounted_return(list(rewards), pomdp.discount),
        "observations": float(sum(len(a.locations) for a in observe_actions)),
        "observe_actions": float(len(observe_actions)),
        "leaked": float(any(r["exited"] > 0.0 for r in records)),
        "trap_efficiency": final["trapped"] / best if best > 0 else 0.0,
        "trapped": float(final["trapped"]),
        "exited": float(final["exited"]),
        "steps": float(len(actions)),
    }


def aggregate(per_episode: Iterable[Mapping[str, float]]) -> dict[str, tuple[float, float]]:
    """Mean ± standard deviation (sample std, ddof = 1 as in Julia's ``std``) of every metric.

    ``leaked`` averages to the leak fraction. One episode gives a std of NaN.
    """
    rows = list(per_episode)
    if not rows:
        raise ValueError("per_episode: expected at least one episode's metrics")
    out = {}
    for name in rows[0]:
        values = np.array([row[name] for row in rows], dtype=float)
        std = float(np.std(values, ddof=1)) if len(values) > 1 else math.nan
        out[name] = (float(np.mean(values)), std)
    return out
