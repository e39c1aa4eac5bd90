"""Episode metrics of the CCS POMDP: the paper's Table 1 and the extra ones.

Per episode (following the paper's experiment script where it differs from the text, see the docs):

* ``return``: undiscounted sum of rewards (what Table 1 reports);
* ``discounted_return``: Σ_t γ^t r_t (what the paper's text calls the return);
* ``observations``: number of sensor locations used (3 or 7 per Observe action);
* ``observe_actions``: number of Observe actions;
* ``leaked``: 1.0 if any CO2 exited during the episode, else 0.0;
* ``trap_efficiency``: final trapped volume / the largest capacity over injectors at the peaks of the
  interior spill regions (0 when the surface has no interior region);
* ``trapped``, ``exited``: final volumes; ``steps``: number of actions taken.

With a constrained preset (a ``cost_model``, docs/variants.md) also the constraint metrics of
:func:`ccsbench_core.metrics.constraint_metrics`: ``discounted_cost`` (Σ_t γ_c^t c_t, the costs computed
from the recorded exited volumes) and ``constraint_exceeded``. The failure probability of a chance
constraint is the mean of ``constraint_exceeded`` (= ``leaked``: exited volume never decreases).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from itertools import pairwise
from typing import TYPE_CHECKING, Any

from ccsbench_core.ccs.config import Observe
from ccsbench_core.metrics import constraint_metrics, discounted_return

if TYPE_CHECKING:
    from ccsbench_core.ccs.model import CCSState, SpillpointPOMDP

__all__ = ["TABLE1_METRICS", "episode_metrics"]

#: Metric names in the order of the paper's Table 1 (then the extra ones).
TABLE1_METRICS = ("return", "observations", "leaked", "trap_efficiency")


def episode_metrics(
    pomdp: SpillpointPOMDP,
    initial_state: CCSState,
    actions: Sequence[Any],
    rewards: Sequence[float],
    records: Sequence[Mapping[str, float]],
) -> dict[str, float]:
    """Metrics of one CCS episode from its actions, rewards and per-step state records
    (``records[0]`` for the initial state, then one per step, each with trapped/exited/injected)."""
    if len(records) != len(actions) + 1:
        raise ValueError(
            f"records: expected one record per step plus the initial one ({len(actions) + 1}), "
            f"got {len(records)}"
        )
    final = records[-1]
    best = pomdp.max_capacity(initial_state)
    observe_actions = [a for a in actions if isinstance(a, Observe)]
    metrics = {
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
    if pomdp.constraint is not None:
        costs = [pomdp.exit_costs(before["exited"], after["exited"]) for before, after in pairwise(records)]
        metrics |= constraint_metrics(pomdp.constraint, costs)
    return metrics
