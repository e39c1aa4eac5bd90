"""What one decision of a stored episode holds, as ``ccsbench inspect`` shows it (:mod:`leaderboard.inspector`
in the terminal and as a picture, :mod:`leaderboard.report.decision` as a page): the stored row, the
decision's action, observation, reward and agent info, the root actions of its recorded tree or reported
search statistics, the text of their estimates, and the reservoir before it with an SIR observer's belief.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from types import SimpleNamespace
from typing import Any

import numpy as np

from ccsbench_core.planning import TREE_INFO
from leaderboard.records import EpisodeRow
from leaderboard.store import Store

__all__ = [
    "OBSERVER_LABEL",
    "decision",
    "decision_frame",
    "estimates",
    "find_row",
    "root_rows",
    "root_summary",
]

#: The name of the belief drawn with a decision: an SIR observer's, not the agent's own (not stored).
OBSERVER_LABEL = "SIR observer"


def find_row(store: Store, solver: str, scenario: int, repetition: int, scenarios: str | None) -> EpisodeRow:
    """The stored episode, or a ValueError naming what is stored instead."""
    rows = [
        r
        for r in store.rows(scenarios)
        if r.key.solver == solver and r.key.scenario_index == scenario and r.key.repetition == repetition
    ]
    if not rows:
        solvers = sorted({r.key.solver for r in store.rows(scenarios)})
        raise ValueError(
            f"--solver/--scenario: no stored episode of {solver!r}, scenario {scenario}, repetition "
            f"{repetition} (stored solvers: {', '.join(solvers) or 'none'})"
        )
    sets = sorted({r.key.scenario_set for r in rows})
    if len(sets) > 1:
        raise ValueError(f"--scenarios: the episode is stored for several sets {sets}; name one")
    return rows[0]


def decision(row: EpisodeRow, step: int) -> dict[str, Any]:
    """Decision ``step`` of ``row``: action, observation, reward and the agent's info."""
    trajectory = row.trajectory
    actions = trajectory.get("actions") or []
    if not 0 <= step < len(actions):
        raise ValueError(f"--step: expected a decision in [0, {len(actions) - 1}], got {step}")
    infos = trajectory.get("agent_info") or []
    return {
        "action": actions[step],
        "observation": (trajectory.get("observations") or [None] * len(actions))[step],
        "reward": (trajectory.get("rewards") or [None] * len(actions))[step],
        "info": infos[step] if step < len(infos) else {},
    }


def estimates(node: Mapping[str, Any], digits: int = 3) -> str:
    """An action node's value estimate Q, with its cost estimates Qc and root policy probability π where
    the node has them (``qc``, ``p``: the constrained planners)."""
    text = f"Q={float(node['q']):.{digits}f}"
    if node.get("qc") is not None:
        text += "  Qc=[" + ", ".join(f"{float(c):.{digits}f}" for c in node["qc"]) + "]"
    if node.get("p") is not None:
        text += f"  π={float(node['p']):.2f}"
    return text


def root_summary(tree: Mapping[str, Any]) -> str:
    """The root's kind and visits N, with the multipliers λ where the tree has them."""
    text = f"root {tree.get('kind', 'belief')}  N={tree['n']}"
    if tree.get("lambda") is not None:
        text += "  λ=[" + ", ".join(f"{float(x):.4g}" for x in tree["lambda"]) + "]"
    return text


def root_rows(info: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The root's action nodes (label, n, q, and qc and p where known), from the recorded tree or the
    reported root statistics."""
    tree = info.get(TREE_INFO)
    if isinstance(tree, Mapping):
        return [dict(c) for c in tree.get("children", [])]
    search = info.get("search")
    root = (search.get("root") or []) if isinstance(search, Mapping) else []
    # the shape of ccsbench_core.planning.root_statistics, which every shipped tree search reports (the
    # constrained planners add their cost estimates qc)
    return [
        {"label": str(item.get("action")), "n": int(item.get("n", 0)), "q": item.get("q", np.nan),
         "qc": item.get("qc")}
        for item in root
    ]  # fmt: skip


def decision_frame(row: EpisodeRow, step: int) -> Any:
    """The reservoir before decision ``step`` (a :class:`leaderboard.render.frames.Frame`) with the
    particles of an SIR observer fed the episode's observations up to it as its belief."""
    from ccsbench_core import spillpoint
    from ccsbench_core.ccs import CCSConfig, SpillpointPOMDP
    from leaderboard.render.frames import trajectory_frames

    decision(row, step)  # a step outside the episode is refused first
    frame = trajectory_frames(row.scenario, row.trajectory, row.pomdp_config)[step]
    nodes = int(row.pomdp_config.get("grid_nodes", spillpoint.DEFAULT_GRID.shape[0]))
    belief = _observer_belief(SpillpointPOMDP(CCSConfig(grid_nodes=nodes)), row, step)
    return dataclasses.replace(frame, belief=belief, belief_label=OBSERVER_LABEL)


def _observer_belief(pomdp: Any, row: EpisodeRow, step: int) -> np.ndarray:
    """θ rows of the SIR observer of ``ccsbench render`` fed the episode's first ``step`` pairs."""
    from ccsbench_core.ccs.codec import decode_action, decode_observation
    from leaderboard.render.command import observer_beliefs

    played = SimpleNamespace(
        actions=[decode_action(a) for a in row.trajectory.get("actions", [])[:step]],
        observations=[decode_observation(o) for o in row.trajectory.get("observations", [])[:step]],
    )
    return observer_beliefs(pomdp, played, np.random.default_rng(0), 200, 10.0)[-1]
