"""``ccsbench inspect``: look inside one decision of a stored episode.

    ccsbench inspect --db STORE --solver pomcpow-sir --scenario 3 --step 2
    ccsbench inspect --db STORE --solver 'pomcpow-sir[record_tree=200]' --scenario 3 --step 2 --out d.png

prints the decision t = ``--step`` (0: the first action) of one stored episode: the action, what followed
(observation, reward), the agent's search tree when the solver recorded one (``info["tree"]``,
:func:`ccsbench_core.planning.bounded_tree`: the pomcpow solvers with ``record_tree=N``), else the root
statistics it reports (``info["search"]["root"]``), and its belief's health. ``--out FILE.png`` draws the
reservoir before that decision (the true surface, the CO2 so far, the injector and sensors) with the belief
particles of an SIR observer fed the episode's observations up to it (a stand-in for the agent's own
belief, which is not stored), beside the root actions' visit counts and values. The truth is shown: this
is an analysis of a finished episode, never something an agent sees.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Iterator, Mapping
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from ccsbench_core.planning import TREE_INFO
from leaderboard.records import EpisodeRow
from leaderboard.store import DEFAULT_DB, Store

__all__ = ["add_arguments", "decision", "main", "tree_lines"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--db", type=Path, default=DEFAULT_DB, help="the results store")
    parser.add_argument("--solver", required=True, help="the solver string of the episode")
    parser.add_argument("--scenario", type=int, required=True, help="the scenario index")
    parser.add_argument("--repetition", type=int, default=0, help="the repetition (default 0)")
    parser.add_argument(
        "--scenarios", default=None, help="the scenario set id (when the store holds several)"
    )
    parser.add_argument("--step", type=int, default=0, help="the decision to inspect (0: the first action)")
    parser.add_argument("--depth", type=int, default=3, help="action levels of the tree to print")
    parser.add_argument("--width", type=int, default=5, help="children per node to print, most visited first")
    parser.add_argument("--out", type=Path, default=None, metavar="FILE.png", help="draw the decision")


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


def tree_lines(tree: Mapping[str, Any], depth: int = 3, width: int = 5) -> Iterator[str]:
    """The recorded tree as indented lines: action nodes with N and Q, belief nodes with N."""

    def walk(node: Mapping[str, Any], level: int, indent: str) -> Iterator[str]:
        children = list(node.get("children", []))
        for child in children[:width]:
            if child["kind"] == "action":
                yield f"{indent}{child['label']}  N={child['n']}  Q={child['q']:.3f}"
                if level + 1 < depth:
                    yield from walk(child, level + 1, indent + "    ")
            else:
                yield f"{indent}o  N={child['n']}"
                yield from walk(child, level, indent + "    ")
        if len(children) > width:
            yield f"{indent}... {len(children) - width} more"

    yield f"root  N={tree['n']}  ({tree.get('nodes')} nodes kept, {tree.get('truncated')} left out)"
    yield from walk(tree, 0, "    ")


def _root_rows(info: Mapping[str, Any]) -> list[tuple[str, int, float]]:
    """(action, N, Q) of the root's actions, from the recorded tree or the reported root statistics."""
    tree = info.get(TREE_INFO)
    if isinstance(tree, Mapping):
        return [(c["label"], int(c["n"]), float(c["q"])) for c in tree.get("children", [])]
    search = info.get("search")
    root = (search.get("root") or []) if isinstance(search, Mapping) else []
    # the shape of ccsbench_core.planning.root_statistics, which every shipped tree search reports
    return [(str(item.get("action")), int(item.get("n", 0)), float(item.get("q", np.nan))) for item in root]


def report(row: EpisodeRow, step: int, depth: int, width: int) -> str:
    d = decision(row, step)
    info = d["info"]
    lines = [
        f"{row.key.solver} on {row.key.scenario_set}, scenario {row.key.scenario_index}, repetition "
        f"{row.key.repetition}: return {row.metrics.get('return', float('nan')):.2f}, leaked "
        f"{bool(row.metrics.get('leaked'))}" + (f", fault {row.fault}" if row.fault else ""),
        f"decision {step}: {json.dumps(d['action'])} -> observation {json.dumps(d['observation'])}, "
        f"reward {d['reward']}",
    ]
    tree = info.get(TREE_INFO)
    if isinstance(tree, Mapping):
        lines += ["search tree:", *tree_lines(tree, depth, width)]
    elif rows := _root_rows(info):
        lines.append("root actions (no tree recorded; solvers with record_tree=N keep one):")
        lines += [f"    {a}  N={n}  Q={q:.3f}" for a, n, q in sorted(rows, key=lambda r: -r[1])[: width * 4]]
    else:
        lines.append("the solver reported no search statistics for this decision")
    if "belief" in info:
        lines.append(f"belief: {json.dumps(info['belief'])}")
    return "\n".join(lines) + "\n"


def draw(row: EpisodeRow, step: int, out: Path) -> Path:
    """The reservoir before decision ``step`` with an SIR observer's belief, beside the root actions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ccsbench_core import spillpoint
    from ccsbench_core.ccs import CCSConfig, SpillpointPOMDP
    from leaderboard.render.drawing import draw_frame
    from leaderboard.render.frames import trajectory_frames

    frame = trajectory_frames(row.scenario, row.trajectory, row.pomdp_config)[step]
    nodes = int(row.pomdp_config.get("grid_nodes", spillpoint.DEFAULT_GRID.shape[0]))
    frame = dataclasses.replace(
        frame, belief=_observer_belief(SpillpointPOMDP(CCSConfig(grid_nodes=nodes)), row, step),
        belief_label="SIR observer",
    )  # fmt: skip
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 3.8), gridspec_kw={"width_ratios": [3, 2]})
    draw_frame(left, frame)
    rows = sorted(_root_rows(decision(row, step)["info"]), key=lambda r: -r[1])[:12]
    if rows:
        labels = [r[0] for r in rows][::-1]
        right.barh(labels, [r[1] for r in rows][::-1], color="#4c72b0")
        for y, (_, n, q) in enumerate(rows[::-1]):
            right.text(n, y, f" Q={q:.2f}", va="center", fontsize=7)
        right.set_xlabel("visits N", fontsize=8)
        right.tick_params(labelsize=7)
    right.set_title(f"decision {step}: root actions", fontsize=9, loc="left")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _observer_belief(pomdp: Any, row: EpisodeRow, step: int) -> np.ndarray:
    """θ rows of the SIR observer of ``ccsbench render`` fed the episode's first ``step`` pairs."""
    from ccsbench_core.ccs.codec import decode_action, decode_observation
    from leaderboard.render.command import observer_beliefs

    played = SimpleNamespace(
        actions=[decode_action(a) for a in row.trajectory.get("actions", [])[:step]],
        observations=[decode_observation(o) for o in row.trajectory.get("observations", [])[:step]],
    )
    return observer_beliefs(pomdp, played, np.random.default_rng(0), 200, 10.0)[-1]


def main(args: argparse.Namespace) -> int:
    if not args.db.exists():
        raise ValueError(f"--db: {args.db} does not exist")
    for name in ("depth", "width"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name}: expected an integer >= 1, got {getattr(args, name)}")
    if args.out is not None and args.out.suffix.lower() != ".png":
        raise ValueError(f"--out: expected a file name ending in .png, got {args.out}")
    with Store(args.db, readonly=True) as store:
        row = find_row(store, args.solver, args.scenario, args.repetition, args.scenarios)
    print(report(row, args.step, args.depth, args.width), end="")
    if args.out is not None:
        print(f"wrote {draw(row, args.step, args.out)}")
    return 0
