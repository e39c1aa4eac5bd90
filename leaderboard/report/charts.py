"""Interactive plots of the HTML report: Vega-Lite specifications, rendered by ``vl-convert-python``.

One specification per plot serves three outputs: the HTML report draws it in the page with Vega-Embed,
from the bundle that vl-convert ships (:func:`javascript`, embedded inline: the page loads nothing), with
the values of every mark in a tooltip; :func:`to_svg` and :func:`to_pdf` render the same specification to
files, without a browser. vl-convert is optional (the ``charts`` extra); :func:`available` says whether it
is installed, and the report falls back to the matplotlib images of :mod:`leaderboard.report.plots` when
it is not.

The plots are those of :mod:`leaderboard.report.plots`, with the same colours per solver:

* :func:`return_distribution`: the returns of every episode per solver (box plot and points), with the
  mean and its bootstrap CI;
* :func:`leak_vs_trap`: leak fraction (Wilson interval) against mean trap efficiency;
* :func:`safety_frontier`: mean return against leak fraction, the configurations of one solver joined, the
  Pareto front dashed and the omniscient bound dotted;
* :func:`return_vs_violation`: mean return against the fraction of episodes over budget (constrained
  variants);
* :func:`co2_over_steps`: trapped and exited CO2 over the steps, one panel per scenario.
"""

from __future__ import annotations

import functools
import html
import importlib.util
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from leaderboard.ranking import Ranking, SolverStats
from leaderboard.records import EpisodeRow
from leaderboard.report import plots

__all__ = [
    "EMBED_SCRIPT",
    "EXPORT_WIDTH",
    "Chart",
    "available",
    "co2_over_steps",
    "figure_html",
    "javascript",
    "leak_vs_trap",
    "return_distribution",
    "return_vs_violation",
    "safety_frontier",
    "spec_json",
    "to_pdf",
    "to_svg",
]

#: Width in pixels of a single chart in the SVG and PDF files (in the page it fills its box).
EXPORT_WIDTH = 640
_SCHEMA = "https://vega.github.io/schema/vega-lite/v6.json"  # a name only: nothing is fetched
_PANEL_WIDTH, _PANEL_HEIGHT = 190, 130
_JITTER_SEED = 0  # the strip plot's offsets: one picture for the same rows


@dataclass(frozen=True)
class Chart:
    """One plot: its Vega-Lite specification (``width`` left to :meth:`spec`), a file name stem, the alt
    text and a caption. ``panels``: a faceted chart (fixed panel sizes, no responsive width)."""

    name: str
    body: dict[str, Any] = field(repr=False)
    alt: str
    caption: str = ""
    panels: bool = False

    def spec(self, responsive: bool = False) -> dict[str, Any]:
        """The complete Vega-Lite specification: as wide as its box in a page (``responsive``), else
        :data:`EXPORT_WIDTH` pixels wide."""
        spec: dict[str, Any] = {"$schema": _SCHEMA, **self.body}
        if not self.panels:
            spec["width"] = "container" if responsive else EXPORT_WIDTH
            spec.setdefault("autosize", {"type": "fit-x", "contains": "padding"})
        spec.setdefault("config", {}).update(_CONFIG)
        return spec


_CONFIG = {
    "font": "system-ui, -apple-system, Segoe UI, Roboto, sans-serif",
    "axis": {"labelFontSize": 11, "titleFontSize": 12, "gridOpacity": 0.5},
    "legend": {"labelFontSize": 11, "titleFontSize": 11, "labelLimit": 260},
    "title": {"fontSize": 14, "anchor": "start"},
    "view": {"stroke": "#d0d4da"},
}


def available() -> bool:
    """True when vl-convert is installed (``pip install 'ccsbench[charts]'``)."""
    return importlib.util.find_spec("vl_convert") is not None


def _vl_convert() -> Any:
    try:
        import vl_convert
    except ImportError as error:  # pragma: no cover - callers check available() first
        raise ImportError(
            "interactive charts need vl-convert-python: pip install 'ccsbench[charts]'", name="vl_convert"
        ) from error
    return vl_convert


@functools.cache
def javascript() -> str:
    """Vega, Vega-Lite and Vega-Embed as one script (``window.vegaEmbed``), vl-convert's own bundle of the
    versions it renders files with (about 0.9 MB)."""
    return str(_vl_convert().javascript_bundle()).replace("</script", "<\\/script")


def to_svg(chart: Chart) -> str:
    """The chart as an SVG document."""
    return str(_vl_convert().vegalite_to_svg(chart.spec()))


def to_pdf(chart: Chart) -> bytes:
    """The chart as a PDF document (vector)."""
    return bytes(_vl_convert().vegalite_to_pdf(chart.spec()))


# ---------------------------------------------------------------------------------------------------------
# shared pieces


def _finite(value: float) -> float | None:
    """``value`` for the chart data, None (a missing value) when it is not finite."""
    return float(value) if value is not None and math.isfinite(value) else None


def _hex(rgb: Sequence[float]) -> str:
    return "#" + "".join(f"{round(255 * c):02x}" for c in rgb[:3])


def _color(ranking: Ranking, legend: bool = True) -> dict[str, Any]:
    """The colour channel: one colour per solver, in rank order, as the matplotlib plots have it."""
    colors = plots.solver_colors(ranking)
    solvers = [e.solver for e in ranking.entries]
    return {
        "field": "solver",
        "type": "nominal",
        "title": "solver",
        "sort": solvers,
        "scale": {"domain": solvers, "range": [_hex(colors[s]) for s in solvers]},
        "legend": {"orient": "bottom", "columns": 2} if legend else None,
    }


def _q(name: str, title: str, **extra: Any) -> dict[str, Any]:
    return {"field": name, "type": "quantitative", "title": title, **extra}


def _tip(name: str, title: str, fmt: str = ".3f") -> dict[str, Any]:
    return {"field": name, "type": "quantitative", "title": title, "format": fmt}


_SOLVER_TIP = {"field": "solver", "type": "nominal", "title": "solver"}


def _entry_values(entry: SolverStats) -> dict[str, Any]:
    """The figures of one leaderboard entry that the charts plot and their tooltips show."""
    return {
        "solver": entry.solver,
        "rank": entry.rank_label,
        "family": plots.solver_family(entry.solver),
        "return": _finite(entry.return_mean),
        "return_low": _finite(entry.return_ci[0]),
        "return_high": _finite(entry.return_ci[1]),
        "leak": _finite(entry.leak_fraction),
        "leak_low": _finite(entry.leak_ci[0]),
        "leak_high": _finite(entry.leak_ci[1]),
        "leaked": entry.leaked_episodes,
        "episodes": entry.scored,
        "trap": _finite(entry.trap_efficiency_mean),
    }


# ---------------------------------------------------------------------------------------------------------
# return distribution


def _episode_values(ranking: Ranking, rows: Iterable[EpisodeRow]) -> list[dict[str, Any]]:
    jitter = np.random.default_rng(_JITTER_SEED)
    values = []
    for row in rows:
        value = float(row.metrics.get("return", math.nan))
        if row.scored and ranking.selects(row) and math.isfinite(value):
            values.append(
                {
                    "solver": row.key.solver,
                    "scenario": row.key.scenario_index,
                    "repetition": row.key.repetition,
                    "return": value,
                    "leaked": "yes" if row.metrics.get("leaked") else "no",
                    "fault": row.fault or "none",
                    "jitter": float(jitter.uniform(-0.6, 0.6)),
                }
            )
    return [v for v in values if v["solver"] in {e.solver for e in ranking.entries}]


def return_distribution(ranking: Ranking, rows: Iterable[EpisodeRow]) -> Chart:
    """Box plot of the per-episode returns of each solver with every episode as a point (hover: its
    scenario, repetition, return, leak and fault), and the mean with its bootstrap CI (black)."""
    episodes = _episode_values(ranking, rows)
    solvers = [e.solver for e in ranking.entries]
    means = [_entry_values(e) for e in ranking.entries if math.isfinite(e.return_mean)]
    returns = [v["return"] for v in episodes]
    scale: dict[str, Any] = {"zero": False}
    if plots.wide_range(returns):
        scale = {"type": "symlog", "constant": max(1.0, float(np.median(np.abs(returns))))}
    axis = {"tickCount": 6, "labelOverlap": "greedy"}
    x = _q("return", "return (undiscounted sum of rewards)", scale=scale, axis=axis)
    y = {"field": "solver", "type": "nominal", "sort": solvers, "title": None, "axis": {"labelLimit": 260}}
    pct = f"{ranking.confidence:.0%}"
    layers = [
        {
            "data": {"values": episodes},
            "mark": {"type": "boxplot", "extent": "min-max", "size": 16, "opacity": 0.35, "tooltip": False},
            "encoding": {"x": x, "y": y, "color": {"value": "#8a939e"}},
        },
        {
            "data": {"values": episodes},
            "mark": {"type": "circle", "size": 36, "opacity": 0.7},
            "encoding": {
                "x": x,
                "y": y,
                "color": _color(ranking, legend=False),
                "yOffset": {"field": "jitter", "type": "quantitative", "scale": {"domain": [-1, 1]}},
                "tooltip": [
                    _SOLVER_TIP,
                    {"field": "scenario", "type": "ordinal"},
                    {"field": "repetition", "type": "ordinal"},
                    _tip("return", "return", ".2f"),
                    {"field": "leaked", "type": "nominal"},
                    {"field": "fault", "type": "nominal"},
                ],
            },
        },
        {
            "data": {"values": means},
            "mark": {"type": "rule", "color": "black", "strokeWidth": 1.5},
            "encoding": {"x": {**x, "field": "return_low"}, "x2": {"field": "return_high"}, "y": y},
        },
        {
            "data": {"values": means},
            "mark": {"type": "point", "shape": "diamond", "filled": True, "color": "black", "size": 70},
            "encoding": {
                "x": x,
                "y": y,
                "tooltip": [
                    _SOLVER_TIP,
                    {"field": "rank", "type": "nominal"},
                    _tip("return", "mean return", ".2f"),
                    _tip("return_low", f"{pct} CI low", ".2f"),
                    _tip("return_high", f"{pct} CI high", ".2f"),
                ],
            },
        },
    ]
    body = {
        "title": f"Return per episode · {ranking.scenario_set} (◆ mean with {pct} CI)",
        "height": {"step": 34},
        "layer": layers,
    }
    alt = (
        f"Box plot of the return per episode for {len(solvers)} solvers on {ranking.scenario_set}, with "
        "every episode as a point and the mean with its bootstrap confidence interval; "
        + "; ".join(f"{e.solver}: mean {e.return_mean:.2f}" for e in ranking.entries)
    )
    return Chart("return-distribution", body, alt, "Return distribution per solver (hover a point)")


# ---------------------------------------------------------------------------------------------------------
# leak fraction vs trap efficiency


def _entry_tooltip(ranking: Ranking) -> list[dict[str, Any]]:
    pct = f"{ranking.confidence:.0%}"
    return [
        _SOLVER_TIP,
        {"field": "rank", "type": "nominal"},
        _tip("return", "mean return", ".2f"),
        _tip("leak", "leak fraction"),
        _tip("leak_low", f"leak {pct} low"),
        _tip("leak_high", f"leak {pct} high"),
        {"field": "leaked", "type": "quantitative", "title": "leaked episodes"},
        {"field": "episodes", "type": "quantitative", "title": "scored episodes"},
        _tip("trap", "trap efficiency"),
    ]


def leak_vs_trap(ranking: Ranking) -> Chart:
    """Leak fraction (Wilson interval as a vertical bar) against mean trap efficiency, a point per solver."""
    shown = [_entry_values(e) for e in ranking.entries if math.isfinite(e.leak_fraction)]
    for values in shown:
        values["trap"] = 0.0 if values["trap"] is None else values["trap"]
    unit = {"domain": [0, 1], "nice": False}
    x = _q("trap", "trap efficiency (mean)", scale=unit)
    pct = f"{ranking.confidence:.0%}"
    body = {
        "title": "Safety vs storage: bottom right is best",
        "height": 320,
        "data": {"values": shown},
        "layer": [
            {
                "mark": {"type": "rule", "strokeWidth": 1.5},
                "encoding": {
                    "x": x,
                    "y": _q("leak_low", f"leak fraction ({pct} Wilson interval)", scale=unit),
                    "y2": {"field": "leak_high"},
                    "color": _color(ranking),
                },
            },
            {
                "mark": {"type": "point", "filled": True, "size": 90},
                "encoding": {
                    "x": x,
                    "y": _q("leak", "leak fraction", scale=unit),
                    "color": _color(ranking),
                    "tooltip": _entry_tooltip(ranking),
                },
            },
        ],
    }
    alt = "Scatter plot of leak fraction against trap efficiency per solver: " + "; ".join(
        f"{v['solver']}: leak fraction {v['leak']:.2f}, trap efficiency {v['trap']:.2f}" for v in shown
    )
    return Chart("leak-vs-trap", body, alt, "Leak fraction vs trap efficiency (hover a point)")


# ---------------------------------------------------------------------------------------------------------
# safety frontier and return vs constraint violation


def _front_layer(points: list[dict[str, Any]], x: str, y: str) -> list[dict[str, Any]]:
    """The dashed Pareto front of (low ``x``, high ``y``) over ``points`` (none for fewer than two)."""
    front = plots.pareto_front([(p[x], p[y]) for p in points])
    if len(front) < 2:
        return []
    values = [{x: points[i][x], y: points[i][y], "order": k} for k, i in enumerate(front)]
    return [
        {
            "data": {"values": values},
            "mark": {"type": "line", "color": "black", "strokeDash": [5, 4], "strokeWidth": 1},
            "encoding": {
                "x": {"field": x, "type": "quantitative"},
                "y": {"field": y, "type": "quantitative"},
                "order": {"field": "order"},
            },
        }
    ]


def _interval_layers(ranking: Ranking, x: str, y: str, y_scale: dict[str, Any]) -> list[dict[str, Any]]:
    """Error bars of both axes (``x_low``..``x_high`` and ``y_low``..``y_high``) in each solver's colour."""
    color = _color(ranking)
    qx, qy = {"field": f"{x}_low", "type": "quantitative"}, {"field": y, "type": "quantitative"}
    return [
        {
            "mark": {"type": "rule"},
            "encoding": {
                "x": qx,
                "x2": {"field": f"{x}_high"},
                "y": {**qy, "scale": y_scale},
                "color": color,
            },
        },
        {
            "mark": {"type": "rule"},
            "encoding": {
                "x": {"field": x, "type": "quantitative"},
                "y": {"field": f"{y}_low", "type": "quantitative", "scale": y_scale},
                "y2": {"field": f"{y}_high"},
                "color": color,
            },
        },
    ]


def safety_frontier(ranking: Ranking) -> Chart:
    """Mean return (bootstrap CI) against leak fraction (Wilson interval) per solver string; one solver's
    configurations joined in order of leak fraction (grey), the Pareto front dashed, the omniscient bound
    dotted; a symmetric-log return axis."""
    shown = [
        _entry_values(e)
        for e in ranking.entries
        if math.isfinite(e.leak_fraction) and math.isfinite(e.return_mean)
    ]
    y_scale = {"type": "symlog", "constant": 10}
    pct = f"{ranking.confidence:.0%}"
    x = _q("leak", f"leak fraction ({pct} Wilson interval)", scale={"domain": [0, 1], "nice": False})
    y = _q("return", "return (mean, bootstrap CI; symmetric log)", scale=y_scale)
    families = {v["family"] for v in shown if sum(w["family"] == v["family"] for w in shown) > 1}
    layers: list[dict[str, Any]] = [
        {
            "transform": [{"filter": {"field": "family", "oneOf": sorted(families)}}],
            "mark": {"type": "line", "color": "gray", "strokeWidth": 0.8},
            "encoding": {"x": x, "y": y, "detail": {"field": "family"}, "order": {"field": "leak"}},
        },
        *_interval_layers(ranking, "leak", "return", y_scale),
        *_front_layer(shown, "leak", "return"),
        {
            "mark": {"type": "point", "filled": True, "size": 80},
            "encoding": {"x": x, "y": y, "color": _color(ranking), "tooltip": _entry_tooltip(ranking)},
        },
    ]
    if math.isfinite(ranking.omniscient_bound):
        layers.append(_bound_rule("y", ranking.omniscient_bound, "green", "omniscient bound"))
    body = {
        "title": "Safety frontier: top left is best",
        "height": 340,
        "data": {"values": shown},
        "layer": layers,
    }
    alt = "Scatter plot of mean return against leak fraction per solver: " + "; ".join(
        f"{v['solver']}: leak fraction {v['leak']:.3f}, return {v['return']:.2f}" for v in shown
    )
    return Chart(
        "safety-frontier", body, alt, "Safety frontier: return vs leak fraction (Pareto front dashed)"
    )


def _bound_rule(axis: str, value: float, color: str, label: str) -> dict[str, Any]:
    """A dotted rule at ``value`` on ``axis`` whose tooltip names it."""
    return {
        "data": {"values": [{"value": value, "what": label}]},
        "mark": {"type": "rule", "color": color, "strokeDash": [2, 3], "strokeWidth": 1.5},
        "encoding": {
            axis: {"field": "value", "type": "quantitative"},
            "tooltip": [{"field": "what", "type": "nominal"}, _tip("value", "value", ".3f")],
        },
    }


def return_vs_violation(ranking: Ranking) -> Chart:
    """Mean return (bootstrap CI) against the fraction of episodes over budget (Wilson interval) per
    solver, the Pareto front dashed and a chance constraint's budget dotted (constrained variants)."""
    shown = []
    for e in ranking.entries:
        if e.constraint is None or not math.isfinite(e.return_mean):
            continue
        c = e.constraint
        values = _entry_values(e) | {
            "over": c.exceeded_fraction,
            "over_low": c.exceeded_ci[0],
            "over_high": c.exceeded_ci[1],
            "over_budget": "yes" if c.over_budget else "no",
            "cost": _finite(c.cost_mean),
        }
        shown.append(values)
    pct = f"{ranking.confidence:.0%}"
    x = _q("over", f"fraction of episodes over budget ({pct} Wilson interval)", scale={"domain": [0, 1]})
    y = _q("return", "return (mean, bootstrap CI)", scale={"zero": False})
    tooltip = [
        _SOLVER_TIP,
        _tip("return", "mean return", ".2f"),
        _tip("over", "over budget"),
        _tip("over_low", f"{pct} low"),
        _tip("over_high", f"{pct} high"),
        {"field": "over_budget", "type": "nominal", "title": "significantly over budget"},
        _tip("cost", "discounted cost", ".3e"),
    ]
    layers: list[dict[str, Any]] = [
        *_interval_layers(ranking, "over", "return", {"zero": False}),
        *_front_layer(shown, "over", "return"),
        {
            "mark": {"type": "point", "filled": True, "size": 80},
            "encoding": {
                "x": x,
                "y": y,
                "color": _color(ranking),
                "tooltip": tooltip,
                "shape": {
                    "field": "over_budget",
                    "type": "nominal",
                    "title": "over budget",
                    "scale": {"domain": ["no", "yes"], "range": ["circle", "cross"]},
                },
            },
        },
    ]
    first = next((e.constraint for e in ranking.entries if e.constraint is not None), None)
    if first is not None and first.kind == "chance":
        layers.append(_bound_rule("x", first.budget, "red", "budget"))
    body = {
        "title": "Return vs constraint violation: top left is best",
        "height": 320,
        "data": {"values": shown},
        "layer": layers,
    }
    alt = "Scatter plot of mean return against the fraction of episodes over budget per solver: " + "; ".join(
        f"{v['solver']}: over budget {v['over']:.2f}, return {v['return']:.2f}" for v in shown
    )
    return Chart("return-vs-violation", body, alt, "Return vs constraint violation (Pareto front dashed)")


# ---------------------------------------------------------------------------------------------------------
# trapped and exited CO2 over the steps


def _step_values(solver: str, scenario: int, row: EpisodeRow) -> list[dict[str, Any]]:
    values = []
    for step, record in enumerate(row.trajectory.get("state_records") or []):
        for quantity in ("trapped", "exited"):
            volume = _finite(float(record.get(quantity, math.nan)))
            values.append(
                {"solver": solver, "scenario": scenario, "step": step, "quantity": quantity, "volume": volume}
            )
    return values


def co2_over_steps(
    ranking: Ranking, rows: Iterable[EpisodeRow], panels_per_chart: int = plots.PANELS_PER_IMAGE
) -> list[Chart]:
    """Trapped (solid) and exited (dashed) CO2 volume over the steps, a panel per scenario (hover a point
    for its step and volume): each solver's episode of lowest completed repetition, in charts of
    ``panels_per_chart`` panels."""
    if panels_per_chart < 1:
        raise ValueError(f"panels_per_chart: expected an integer >= 1, got {panels_per_chart}")
    chosen = plots.episode_rows(ranking, rows)
    scenarios = sorted({s for per in chosen.values() for s in per})
    charts = []
    for number, start in enumerate(range(0, len(scenarios), panels_per_chart), start=1):
        part = scenarios[start : start + panels_per_chart]
        values = [
            v
            for solver, per in chosen.items()
            for s in part
            if s in per
            for v in _step_values(solver, s, per[s])
        ]
        body = {
            "title": "Trapped (solid) and exited (dashed) CO2 over the steps",
            "data": {"values": values},
            "facet": {"field": "scenario", "type": "ordinal", "title": "scenario"},
            "columns": 4,
            "spec": {
                "width": _PANEL_WIDTH,
                "height": _PANEL_HEIGHT,
                "mark": {"type": "line", "point": {"size": 18}, "strokeWidth": 1.4},
                "encoding": {
                    "x": _q("step", "step"),
                    "y": _q("volume", "CO2 volume"),
                    "color": _color(ranking),
                    "strokeDash": {
                        "field": "quantity",
                        "type": "nominal",
                        "title": None,
                        "scale": {"domain": ["trapped", "exited"], "range": [[1, 0], [5, 3]]},
                    },
                    "tooltip": [
                        _SOLVER_TIP,
                        {"field": "scenario", "type": "ordinal"},
                        {"field": "step", "type": "ordinal"},
                        {"field": "quantity", "type": "nominal"},
                        _tip("volume", "volume", ".4f"),
                    ],
                },
            },
            "resolve": {"scale": {"y": "independent"}},
        }
        names = ", ".join(str(s) for s in part)
        alt = (
            f"Small multiples of trapped (solid) and exited (dashed) CO2 volume over the steps of scenarios "
            f"{names}, one colour per solver"
        )
        caption = f"Trapped and exited CO2 over the steps: scenarios {names} (hover a point)"
        charts.append(Chart(f"co2-over-steps-{number}", body, alt, caption, panels=True))
    return charts


#: Draws every ``div.chart`` of a page from its specification with Vega-Embed, as SVG (each mark an
#: element); ``data-rendered`` says when it is drawn ("true") or failed ("error").
EMBED_SCRIPT = """
(() => {
  for (const box of document.querySelectorAll('div.chart[data-spec]')) {
    const spec = JSON.parse(document.getElementById(box.dataset.spec).textContent);
    vegaEmbed(box, spec, {renderer: 'svg', actions: false})
      .then(() => { box.dataset.rendered = 'true'; })
      .catch((error) => { box.dataset.rendered = 'error'; box.textContent = 'chart failed: ' + error; });
  }
})();
"""


def figure_html(chart: Chart, caption_tail: str = "", cls: str = "") -> str:
    """A ``<figure>`` with the chart's ``div.chart`` (its alt text as the label), its responsive
    specification in a ``<script type="application/json">`` and its caption (``caption_tail``: HTML added
    after it); the page draws it with :func:`javascript` and :data:`EMBED_SCRIPT`."""
    spec_id = f"spec-{chart.name}"
    attr = f' class="{cls}"' if cls else ""
    return (
        f'<figure{attr}><div class="chart" id="chart-{chart.name}" data-spec="{spec_id}" role="img" '
        f'aria-label="{html.escape(chart.alt, quote=True)}"></div>'
        f'<script type="application/json" id="{spec_id}">{spec_json(chart.spec(responsive=True))}</script>'
        f"<figcaption>{html.escape(chart.caption)}{caption_tail}</figcaption></figure>"
    )


def spec_json(spec: dict[str, Any]) -> str:
    """``spec`` as JSON that is safe inside an HTML ``<script>`` element (no ``</``)."""
    return json.dumps(spec, allow_nan=False, separators=(",", ":")).replace("</", "<\\/")
