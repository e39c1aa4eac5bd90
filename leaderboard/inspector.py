"""``ccsbench inspect``: look inside one decision of a stored episode.

    ccsbench inspect --db STORE --solver pomcpow-sir --scenario 3 --step 2
    ccsbench inspect --db STORE --solver 'pomcpow-sir[record_tree=200]' --scenario 3 --step 2 --out d.png
    ccsbench inspect --db STORE --solver 'pomcpow-sir[record_tree=200]' --scenario 3 --step 2 --html d.html

prints the decision t = ``--step`` (0: the first action) of one stored episode: the action, what followed
(observation, reward), the agent's search tree when the solver recorded one (``info["tree"]``,
:func:`ccsbench_core.planning.bounded_tree`: the pomcpow, best-guess-mdp and constrained solvers with
``record_tree=N``; belief nodes, or the state nodes of best-guess-mdp's MDP search; the constrained
planners' cost estimates Qc, root policy π and multipliers λ), else the root statistics it reports
(``info["search"]["root"]``), and its belief's health. ``--out FILE.png`` draws the reservoir before that
decision (the true surface, the CO2 so far, the injector and sensors) with the belief particles of an SIR
observer fed the episode's observations up to it (a stand-in for the agent's own belief, which is not
stored), beside the root actions' visit counts and estimates. ``--html FILE.html`` writes the same
decision as one self-contained page (:mod:`leaderboard.report.decision`): the recorded tree with
collapsible nodes, beside the reservoir picture and that belief's particles. Both read the decision with
:mod:`leaderboard.inspection`. The truth is shown: this is an analysis of a finished episode, never
something an agent sees.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from ccsbench_core.planning import TREE_INFO
from leaderboard.inspection import (
    OBSERVER_LABEL,
    decision,
    decision_frame,
    estimates,
    find_row,
    root_rows,
    root_summary,
)
from leaderboard.records import EpisodeRow
from leaderboard.store import DEFAULT_DB, Store

__all__ = [
    "OBSERVER_LABEL",
    "add_arguments",
    "decision",
    "decision_frame",
    "draw_root_actions",
    "estimates",
    "find_row",
    "main",
    "root_rows",
    "root_summary",
    "tree_lines",
]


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
    parser.add_argument(
        "--html",
        type=Path,
        default=None,
        metavar="FILE.html",
        help="write the decision as one self-contained page: the recorded tree (collapsible nodes) beside "
        "the reservoir picture and the belief's particles",
    )


#: How a node other than an action node is marked in the printed tree, by its kind.
_NODE_MARKS = {"belief": "o", "state": "s"}


def tree_lines(tree: Mapping[str, Any], depth: int = 3, width: int = 5) -> Iterator[str]:
    """The recorded tree as indented lines: action nodes with N and their :func:`estimates`, belief (o) and
    state (s) nodes with N."""

    def walk(node: Mapping[str, Any], level: int, indent: str) -> Iterator[str]:
        children = list(node.get("children", []))
        for child in children[:width]:
            if child["kind"] == "action":
                yield f"{indent}{child['label']}  N={child['n']}  {estimates(child)}"
                if level + 1 < depth:
                    yield from walk(child, level + 1, indent + "    ")
            else:
                yield f"{indent}{_NODE_MARKS.get(child['kind'], '?')}  N={child['n']}"
                yield from walk(child, level, indent + "    ")
        if len(children) > width:
            yield f"{indent}... {len(children) - width} more"

    capped = (
        f", {c['left_out']} of them to stay within {c['max_bytes']} bytes"
        if (c := tree.get("size_capped"))
        else ""
    )
    yield f"{root_summary(tree)}  ({tree.get('nodes')} nodes kept, {tree.get('truncated')} left out{capped})"
    yield from walk(tree, 0, "    ")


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
        if policy := [c for c in tree.get("children", []) if c.get("p")]:
            lines.append("root policy: " + ", ".join(f"{c['label']} π={float(c['p']):.2f}" for c in policy))
    elif rows := root_rows(info):
        lines.append("root actions (no tree recorded; solvers with record_tree=N keep one):")
        by_visits = sorted(rows, key=lambda r: -r["n"])[: width * 4]
        lines += [f"    {r['label']}  N={r['n']}  {estimates(r)}" for r in by_visits]
    else:
        lines.append("the solver reported no search statistics for this decision")
    if "remaining_budget" in info:
        lines.append(f"remaining cost budget: {json.dumps(info['remaining_budget'])}")
    if "belief" in info:
        lines.append(f"belief: {json.dumps(info['belief'])}")
    return "\n".join(lines) + "\n"


def draw(row: EpisodeRow, step: int, out: Path) -> Path:
    """The reservoir before decision ``step`` with an SIR observer's belief, beside the root actions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from leaderboard.render.drawing import draw_frame

    frame = decision_frame(row, step)
    fig, (left, right) = plt.subplots(1, 2, figsize=(12.5, 4.0), gridspec_kw={"width_ratios": [3, 2]})
    draw_frame(left, frame)
    draw_root_actions(right, decision(row, step)["info"], step)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def draw_root_actions(axes: Any, info: Mapping[str, Any], step: int) -> None:
    """The root actions of a decision's ``info`` on matplotlib ``axes``: visits N as bars, the 12 most
    visited on top (of equal visits, those the decision's policy may draw first), each with its
    :func:`estimates` as a label on the right; a root action node of that policy (π > 0) in orange;
    repeated actions (the constrained planners widen with repeats) get a bar each. The title has the
    recorded tree's :func:`root_summary`."""
    rows = sorted(root_rows(info), key=lambda r: (-r["n"], -(r.get("p") or 0.0)))[:12][::-1]
    if rows:
        positions = range(len(rows))
        colours = ["#dd8452" if r.get("p") else "#4c72b0" for r in rows]
        axes.barh(positions, [r["n"] for r in rows], color=colours)
        axes.set_yticks(positions, [r["label"] for r in rows])
        notes = axes.twinx()  # tick labels on the right, which the figure's layout makes room for
        notes.set_ylim(axes.get_ylim())
        notes.set_yticks(positions, [estimates(r, digits=2) for r in rows])
        notes.tick_params(labelsize=7, length=0)
        axes.set_xlabel("visits N", fontsize=8)
        axes.tick_params(labelsize=7)
    tree = info.get(TREE_INFO)
    title = f"decision {step}: root actions"
    if isinstance(tree, Mapping):
        title += f"\n{root_summary(tree)}"
    axes.set_title(title, fontsize=9, loc="left")


def main(args: argparse.Namespace) -> int:
    if not args.db.exists():
        raise ValueError(f"--db: {args.db} does not exist")
    for name in ("depth", "width"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name}: expected an integer >= 1, got {getattr(args, name)}")
    if args.out is not None and args.out.suffix.lower() != ".png":
        raise ValueError(f"--out: expected a file name ending in .png, got {args.out}")
    html_out = getattr(args, "html", None)
    if html_out is not None and html_out.suffix.lower() not in (".html", ".htm"):
        raise ValueError(f"--html: expected a file name ending in .html, got {html_out}")
    if html_out is not None and not html_out.resolve().parent.is_dir():
        raise ValueError(f"--html: the directory {html_out.resolve().parent} does not exist")
    with Store(args.db, readonly=True) as store:
        row = find_row(store, args.solver, args.scenario, args.repetition, args.scenarios)
    print(report(row, args.step, args.depth, args.width), end="")
    if args.out is not None:
        print(f"wrote {draw(row, args.step, args.out)}")
    if html_out is not None:
        from leaderboard.report.decision import write_decision_page

        print(f"wrote {write_decision_page(row, args.step, html_out)}")
    return 0
