"""The decision inspector's page: one decision of a stored episode as a self-contained HTML file.

``ccsbench inspect ... --html FILE.html`` writes it (:func:`write_decision_page`). It shows, from the
data :mod:`leaderboard.inspector` extracts, the decision (action, observation, reward) and, side by side:

* the search tree the solver recorded (``info["tree"]``, ``record_tree=N``) as nested collapsible nodes
  (``<details>``: no script needed to open one): each action node with its visits N, value estimate Q, and
  the constrained planners' cost estimates Qc and root policy π where the record has them; each belief
  (o) or state (s) node with its visits, a bar showing each child's share of its parent's visits; the
  root's visits and multipliers λ above it. Without a recorded tree, the root actions the solver reports
  (``info["search"]["root"]``) as a table;
* the reservoir before the decision (the true surface, the CO2 so far, injector and sensors) with the
  particles of an SIR observer fed the episode's observations (a stand-in for the agent's own belief,
  which is not stored), a table of those particles per parameter and, with vl-convert installed, a
  scatter plot of them (values on hover) and the root actions' visits as bars.

Structure (stable, for tools and browser tests): ``#tree`` holds one ``.node`` element per recorded node
below the root (``details.node`` with children, ``div.node`` without), each with ``data-kind``
("action", "belief" or "state") and ``data-n``; ``#root-actions`` is the table of root actions;
``#particles`` the particle table; the reservoir picture an ``<img>``.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ccsbench_core.planning import TREE_INFO
from leaderboard import inspection as inspector
from leaderboard.records import EpisodeRow
from leaderboard.report import charts

__all__ = ["decision_page", "particle_rows", "tree_html", "write_decision_page"]

_PARAMETERS = ("lobe", "center", "elev", "porosity")
_MARKS = {"belief": "o", "state": "s"}

_CSS = """
:root { color-scheme: light; --line: #d0d4da; --muted: #5b6470; --accent: #1d4e89; --bar: #4c72b0; }
* { box-sizing: border-box; }
body { margin: 0; font: 15px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; color: #1b1f24; }
main { max-width: 1400px; margin: 0 auto; padding: 1rem; }
h1 { font-size: 1.4rem; margin: 0.2rem 0 0.6rem; color: var(--accent); }
h2 { font-size: 1.1rem; margin: 1.2rem 0 0.5rem; border-bottom: 1px solid var(--line); }
p.meta, p.note { color: var(--muted); font-size: 0.9rem; }
code, pre { font: 0.85em ui-monospace, SFMono-Regular, Menlo, monospace; }
pre { overflow-x: auto; background: #f1f3f5; border: 1px solid var(--line); padding: 0.5rem; }
.columns { display: grid; grid-template-columns: minmax(0, 1fr) minmax(0, 1fr); gap: 1.2rem; }
@media (max-width: 900px) { .columns { grid-template-columns: minmax(0, 1fr); } }
#tree { font-size: 0.88rem; overflow-x: auto; }
#tree .children { margin-left: 1.1rem; border-left: 1px dotted var(--line); padding-left: 0.4rem; }
#tree summary, #tree div.node > .line { cursor: pointer; padding: 0.1rem 0; white-space: nowrap; }
#tree div.node > .line { cursor: default; padding-left: 1.05rem; }
#tree .label { font-weight: 600; }
#tree .kind { color: var(--muted); }
#tree .n, #tree .q { font-variant-numeric: tabular-nums; margin-left: 0.5rem; }
#tree .extra { color: #8a4b08; margin-left: 0.5rem; }
#tree .share { display: inline-block; height: 0.55rem; background: var(--bar); margin-left: 0.5rem;
  vertical-align: middle; opacity: 0.7; }
#tree .policy > summary .label, #tree .policy > .line .label { color: #c25a1c; }
.tools button { font: inherit; font-size: 0.85rem; margin-right: 0.4rem; }
table { border-collapse: collapse; font-size: 0.85rem; white-space: nowrap; }
th, td { padding: 0.25rem 0.5rem; border-bottom: 1px solid var(--line); text-align: right; }
th { background: #eef1f5; }
td:first-child, th:first-child { text-align: left; }
.scroll { overflow-x: auto; }
figure { margin: 0.8rem 0; }
figure img { display: block; max-width: 100%; height: auto; border: 1px solid var(--line); }
figcaption { color: var(--muted); font-size: 0.85rem; }
.chart { width: 100%; }
"""

_TREE_SCRIPT = """
(() => {
  const nodes = () => document.querySelectorAll('#tree details.node');
  const setAll = (open) => () => nodes().forEach((d) => { d.open = open; });
  document.getElementById('expand-all').addEventListener('click', setAll(true));
  document.getElementById('collapse-all').addEventListener('click', setAll(false));
})();
"""

# ---------------------------------------------------------------------------------------------------------
# the tree


def _number(value: Any, digits: int = 3) -> str:
    return f"{float(value):.{digits}f}" if value is not None and math.isfinite(float(value)) else "—"


def _node_line(node: Mapping[str, Any], parent_n: int) -> str:
    """The summary line of one node: label or kind mark, visits, estimates and the share bar."""
    n = int(node.get("n", 0))
    share = n / parent_n if parent_n > 0 else 0.0
    title = f"{share:.0%} of the parent's visits"
    bar = f'<span class="share" style="width:{4 * min(share, 1.0):.2f}rem" title="{title}"></span>'
    if node["kind"] != "action":
        mark = _MARKS.get(node["kind"], "?")
        return (
            f'<span class="kind">{mark} {html.escape(node["kind"])}</span><span class="n">N={n}</span>{bar}'
        )
    extra = ""
    if node.get("qc") is not None:
        extra += "Qc=[" + ", ".join(_number(c) for c in node["qc"]) + "]"
    if node.get("p") is not None:
        extra += f" π={_number(node['p'], 2)}"
    return (
        f'<span class="label">{html.escape(str(node["label"]))}</span><span class="n">N={n}</span>'
        f'<span class="q">Q={_number(node.get("q"))}</span>'
        + (f'<span class="extra">{html.escape(extra.strip())}</span>' if extra else "")
        + bar
    )


def _node_html(node: Mapping[str, Any], parent_n: int, open_levels: int) -> str:
    children = list(node.get("children", []))
    kind = html.escape(str(node["kind"]))
    cls = "node policy" if node.get("p") else "node"
    attrs = f'class="{cls}" data-kind="{kind}" data-n="{int(node.get("n", 0))}"'
    if node["kind"] == "action":
        attrs += f' data-label="{html.escape(str(node["label"]), quote=True)}"'
    line = _node_line(node, parent_n)
    if not children:
        return f'<div {attrs}><div class="line">{line}</div></div>'
    opened = " open" if open_levels > 0 else ""
    inner = "".join(_node_html(c, int(node.get("n", 0)), open_levels - 1) for c in children)
    return f'<details {attrs}{opened}><summary>{line}</summary><div class="children">{inner}</div></details>'


def tree_html(tree: Mapping[str, Any], open_levels: int = 1) -> str:
    """The recorded tree (:func:`ccsbench_core.planning.bounded_tree`) as nested collapsible nodes below
    a line with the root's :func:`~leaderboard.inspector.root_summary`; the first ``open_levels`` levels
    of nodes below the root start open."""
    if open_levels < 0:
        raise ValueError(f"open_levels: expected an integer >= 0, got {open_levels}")
    root_n = int(tree.get("n", 0))
    nodes = "".join(_node_html(c, root_n, open_levels) for c in tree.get("children", []))
    summary = html.escape(inspector.root_summary(tree))
    kept = f"{tree.get('nodes')} nodes kept, {tree.get('truncated')} left out"
    if capped := tree.get("size_capped"):
        kept += f", {capped.get('left_out')} of them to stay within {capped.get('max_bytes')} bytes"
    return (
        f'<p class="meta" id="tree-root">{summary} ({html.escape(kept)})</p>'
        '<p class="tools"><button type="button" id="expand-all">expand all</button>'
        '<button type="button" id="collapse-all">collapse all</button></p>'
        f'<div id="tree" role="tree">{nodes}</div>'
    )


def _root_table(info: Mapping[str, Any]) -> str:
    rows = sorted(inspector.root_rows(info), key=lambda r: (-r["n"], -(r.get("p") or 0.0)))
    if not rows:
        return '<p class="note">The solver reported no search statistics for this decision.</p>'
    body = "".join(
        f"<tr><td>{html.escape(str(r['label']))}</td><td>{r['n']}</td><td>{_number(r.get('q'))}</td>"
        f"<td>{html.escape(', '.join(_number(c) for c in r.get('qc') or []) or '—')}</td>"
        f"<td>{_number(r.get('p'), 2)}</td></tr>"
        for r in rows
    )
    return (
        '<div class="scroll"><table id="root-actions"><thead><tr><th>root action</th><th>N</th><th>Q</th>'
        f"<th>Qc</th><th>π</th></tr></thead><tbody>{body}</tbody></table></div>"
    )


# ---------------------------------------------------------------------------------------------------------
# the belief and the reservoir


def particle_rows(belief: np.ndarray | None, truth: Mapping[str, float]) -> list[list[str]]:
    """Per parameter: its name, the particles' mean, std, min and max, and the true value."""
    if belief is None or len(belief) == 0:
        return []
    values = np.asarray(belief, dtype=float)
    return [
        [name, *(f"{f(values[:, i]):.4g}" for f in (np.mean, np.std, np.min, np.max)), _truth(truth, name)]
        for i, name in enumerate(_PARAMETERS)
    ]


def _truth(truth: Mapping[str, float], name: str) -> str:
    return f"{float(truth[name]):.4g}" if name in truth else "—"


def _particle_table(rows: Sequence[Sequence[str]], count: int) -> str:
    if not rows:
        return '<p class="note">No belief particles for this decision.</p>'
    header = "".join(f"<th>{h}</th>" for h in ("parameter", "mean", "std", "min", "max", "truth"))
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in rows)
    return (
        f'<p class="note">{count} particles of the {inspector.OBSERVER_LABEL} (not the agent\'s own belief, '
        "which is not stored).</p>"
        f'<div class="scroll"><table id="particles"><thead><tr>{header}</tr></thead><tbody>{body}</tbody>'
        "</table></div>"
    )


def _picture(frame: Any) -> str:
    from leaderboard.render.drawing import frame_figure

    fig = frame_figure(frame, size=(7.0, 3.8))
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100, metadata={"Software": None})
    data = base64.b64encode(buffer.getvalue()).decode("ascii")
    alt = (
        f"The reservoir before decision {frame.step}: true top surface, CO2 (trapped {frame.trapped:.4f}, "
        f"exited {frame.exited:.4f}), injector, sensors, and the {inspector.OBSERVER_LABEL}'s particles as "
        "surfaces"
    )
    return (
        f'<figure><img id="reservoir" src="data:image/png;base64,{data}" '
        f'alt="{html.escape(alt, quote=True)}">'
        "<figcaption>The reservoir before the decision, with the observer's belief particles (the truth is "
        "shown: this is a finished episode)</figcaption></figure>"
    )


def _particle_chart(belief: np.ndarray, truth: Mapping[str, float]) -> charts.Chart:
    values = [dict(zip(_PARAMETERS, map(float, p), strict=True)) | {"what": "particle"} for p in belief]
    if all(name in truth for name in _PARAMETERS):
        values.append({name: float(truth[name]) for name in _PARAMETERS} | {"what": "truth"})
    tooltip = [{"field": "what", "type": "nominal"}] + [
        {"field": n, "type": "quantitative", "format": ".4g"} for n in _PARAMETERS
    ]
    body = {
        "title": "Belief particles: center against lobe, coloured by porosity",
        "height": 260,
        "data": {"values": values},
        "mark": {"type": "point", "filled": True, "size": 40, "opacity": 0.7},
        "encoding": {
            "x": {"field": "center", "type": "quantitative", "scale": {"zero": False}},
            "y": {"field": "lobe", "type": "quantitative", "scale": {"zero": False}},
            "color": {"field": "porosity", "type": "quantitative", "scale": {"scheme": "viridis"}},
            "shape": {
                "field": "what",
                "type": "nominal",
                "scale": {"domain": ["particle", "truth"], "range": ["circle", "cross"]},
            },
            "size": {"condition": {"test": "datum.what === 'truth'", "value": 160}, "value": 40},
            "tooltip": tooltip,
        },
    }
    alt = f"Scatter plot of {len(belief)} belief particles: center against lobe, coloured by porosity"
    return charts.Chart("particles", body, alt, "Belief particles (hover one for its parameters)")


def _root_chart(info: Mapping[str, Any]) -> charts.Chart | None:
    rows = sorted(inspector.root_rows(info), key=lambda r: (-r["n"], -(r.get("p") or 0.0)))[:20]
    if not rows:
        return None
    values = [
        {"action": str(r["label"]), "n": int(r["n"]), "q": _finite(r.get("q")),
         "qc": ", ".join(_number(c) for c in r.get("qc") or []) or None,
         "p": _finite(r.get("p")), "policy": "yes" if r.get("p") else "no"}
        for r in rows
    ]  # fmt: skip
    body = {
        "title": "Root actions: visits N",
        "height": {"step": 18},
        "data": {"values": values},
        "mark": {"type": "bar"},
        "encoding": {
            "y": {"field": "action", "type": "nominal", "sort": None, "title": None,
                  "axis": {"labelLimit": 240}},
            "x": {"field": "n", "type": "quantitative", "title": "visits N",
                  "axis": {"tickMinStep": 1, "labelOverlap": "greedy"}},
            "color": {"field": "policy", "type": "nominal", "title": "in the root policy",
                      "scale": {"domain": ["no", "yes"], "range": ["#4c72b0", "#dd8452"]}},
            "tooltip": [
                {"field": "action", "type": "nominal"}, {"field": "n", "type": "quantitative", "title": "N"},
                {"field": "q", "type": "quantitative", "title": "Q", "format": ".3f"},
                {"field": "qc", "type": "nominal", "title": "Qc"},
                {"field": "p", "type": "quantitative", "title": "π", "format": ".2f"},
            ],
        },
    }  # fmt: skip
    alt = "Bar chart of the root actions' visits: " + "; ".join(f"{v['action']}: {v['n']}" for v in values)
    return charts.Chart("root-actions", body, alt, "Root actions, most visited first (hover a bar)")


def _finite(value: Any) -> float | None:
    return float(value) if value is not None and math.isfinite(float(value)) else None


# ---------------------------------------------------------------------------------------------------------
# the page


def _header(row: EpisodeRow, step: int, d: Mapping[str, Any]) -> list[str]:
    key = row.key
    episode = (
        f"{key.solver} on {key.scenario_set}, scenario {key.scenario_index}, repetition {key.repetition}: "
        f"return {row.metrics.get('return', float('nan')):.2f}, leaked {bool(row.metrics.get('leaked'))}"
        + (f", fault {row.fault}" if row.fault else "")
    )
    reward = d["reward"]
    played = (
        f"decision {step}: {json.dumps(d['action'])} → observation {json.dumps(d['observation'])}, "
        f"reward {f'{reward:.6g}' if isinstance(reward, float) else reward}"
    )
    return [
        f"<h1>Decision {step} of {html.escape(key.solver)}</h1>",
        f'<p class="meta" id="episode">{html.escape(episode)}</p>',
        f'<p class="meta" id="played">{html.escape(played)}</p>',
    ]


def _info_notes(info: Mapping[str, Any]) -> str:
    notes = {k: info[k] for k in ("remaining_budget", "belief") if k in info}
    if not notes:
        return ""
    return "<h2>Reported with the decision</h2><pre>" + html.escape(json.dumps(notes, indent=1)) + "</pre>"


def decision_page(row: EpisodeRow, step: int, interactive: bool | None = None) -> str:
    """Decision ``step`` of ``row`` as one self-contained HTML document (see the module docstring).

    ``interactive``: add the charts (default: when vl-convert is installed)."""
    d = inspector.decision(row, step)
    info = d["info"]
    if interactive is None:
        interactive = charts.available()
    frame = inspector.decision_frame(row, step)
    tree = info.get(TREE_INFO)
    left = ["<h2>Search tree</h2>"]
    if isinstance(tree, Mapping):
        left.append(tree_html(tree))
    else:
        left.append('<p class="note">No tree recorded (solvers with <code>record_tree=N</code> keep one); '
                    "the root actions the solver reported:</p>")  # fmt: skip
    left += ["<h2>Root actions</h2>", _root_table(info), _info_notes(info)]
    belief = frame.belief
    right = ["<h2>Reservoir and belief</h2>", _picture(frame)]
    figures = [c for c in (_root_chart(info),) if c is not None] if interactive else []
    if interactive and belief is not None and len(belief):
        figures.insert(0, _particle_chart(np.asarray(belief), row.scenario))
    right += [charts.figure_html(c) for c in figures]
    right.append(_particle_table(particle_rows(belief, row.scenario), 0 if belief is None else len(belief)))
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>ccsbench inspect · {html.escape(row.key.solver)} · decision {step}</title>",
        f"<style>{_CSS}</style></head><body><main>",
        *_header(row, step, d),
        f'<div class="columns"><section>{"".join(left)}</section><section>{"".join(right)}</section></div>',
        "</main>",
    ]
    if isinstance(tree, Mapping):
        parts.append(f"<script>{_TREE_SCRIPT}</script>")
    if figures:
        parts.append(f"<script>{charts.javascript()}</script><script>{charts.EMBED_SCRIPT}</script>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def write_decision_page(
    row: EpisodeRow, step: int, path: str | Path, interactive: bool | None = None
) -> Path:
    """Write :func:`decision_page` to ``path`` (through a temporary name); returns the path."""
    path = Path(path)
    page = decision_page(row, step, interactive)
    partial = path.with_name(f".{path.name}.partial")
    partial.write_text(page, encoding="utf-8")
    partial.replace(path)
    return path
