"""A self-contained static HTML report: one file with inline CSS, scripts and figures.

Structure (stable, for tools and browser tests): ``table#leaderboard`` has one ``<tr>`` per solver in its
``<tbody>``; ``table#improvement`` is the probability-of-improvement matrix; ``pre#rerun`` holds the
``ccsbench`` commands that reproduce the table (:mod:`leaderboard.report.rerun`). The figures
(:mod:`leaderboard.report.figures`) are, with vl-convert installed, interactive charts: a
``div.chart`` per plot, drawn by Vega-Embed from its Vega-Lite specification in a ``<script
type="application/json">`` (the Vega bundle is inline: the page loads nothing), each mark's values in a
tooltip on hover (``#vg-tooltip-element``); without it, and always for the reservoir pictures, an
``<img>`` (an inline PNG) with alt text inside a ``<figure>``. The page has a viewport meta tag and puts
each table and chart in a horizontally scrolling box, so it reads on a laptop and on a phone-width screen.

Both tables sort by any column at a click on its header (or Enter on the focused header; a second click
reverses): a number by its value (each cell's ``data-value``: a return by its mean, an interval by its
lower end, a duration in seconds; else the cell's first figure), empty cells last, the solver column by
its text; the header's ``aria-sort`` tells the order. The filter box above the leaderboard
(``input#leaderboard-filter``, with ``select#leaderboard-filter-column``: every column or one) hides the
rows that do not contain its text (case-insensitive); in one numeric column, ``> 0.5``, ``<= 10`` and
the like compare the cell's value instead. ``#leaderboard-count`` says how many rows are shown.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Iterable, Sequence

from leaderboard.ranking import Ranking, SolverStats
from leaderboard.records import EpisodeRow
from leaderboard.report import charts, plots, text
from leaderboard.report.figures import Section, report_figures
from leaderboard.report.rerun import StoreFacts, rerun_commands

__all__ = ["Cell", "to_html"]

_CSS = """
:root { color-scheme: light; --line: #d0d4da; --muted: #5b6470; --accent: #1d4e89; }
* { box-sizing: border-box; }
body { margin: 0; font: 15px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; color: #1b1f24; }
main { max-width: 1200px; margin: 0 auto; padding: 1rem; }
h1 { font-size: 1.5rem; margin: 0.2rem 0 0.6rem; color: var(--accent); }
h2 { font-size: 1.15rem; margin: 1.6rem 0 0.5rem; border-bottom: 1px solid var(--line); }
p.meta, p.note, li { color: var(--muted); font-size: 0.9rem; }
code { font: 0.85em ui-monospace, SFMono-Regular, Menlo, monospace; background: #f1f3f5; padding: 0 0.2em; }
pre { overflow-x: auto; background: #f1f3f5; border: 1px solid var(--line); padding: 0.6rem; }
pre code { background: none; padding: 0; }
.scroll { overflow-x: auto; -webkit-overflow-scrolling: touch; border: 1px solid var(--line); }
table { border-collapse: collapse; white-space: nowrap; font-size: 0.88rem; width: 100%; }
th, td { padding: 0.35rem 0.6rem; border-bottom: 1px solid var(--line); text-align: right; }
th { background: #eef1f5; position: sticky; top: 0; }
td.solver, th.solver { text-align: left; position: sticky; left: 0; background: #fff; }
th.solver { background: #eef1f5; }
tbody tr:nth-child(even) td { background: #f8f9fb; }
tr.nodata td { color: #b00020; }
figure { margin: 1rem 0; }
figure img { display: block; max-width: 100%; height: auto; border: 1px solid var(--line); }
figcaption { color: var(--muted); font-size: 0.85rem; margin-top: 0.3rem; }
.chart { width: 100%; min-height: 120px; }
.chart svg { display: block; }
.filter { display: flex; flex-wrap: wrap; gap: 0.4rem 0.8rem; align-items: center; margin: 0.4rem 0;
  font-size: 0.9rem; }
.filter input { font: inherit; padding: 0.2rem 0.4rem; min-width: 14rem; max-width: 100%; }
.filter select { font: inherit; max-width: 100%; }
#leaderboard-count { color: var(--muted); }
th[aria-sort] { cursor: pointer; }
th[aria-sort="ascending"]::after { content: " \\25B2"; }
th[aria-sort="descending"]::after { content: " \\25BC"; }
#vg-tooltip-element { font-size: 0.8rem; }
@media (max-width: 600px) { body { font-size: 14px; } main { padding: 0.6rem; } th, td { padding: 0.3rem; }
  .filter input { min-width: 0; width: 100%; } }
"""


#: Sorts every ``table.sortable`` by the column whose header is clicked, and filters ``table#leaderboard``
#: by the filter box (see the module docstring).
_TABLE_SCRIPT = """
(() => {
  const number = (cell) => {
    const value = cell.dataset.value;
    if (value !== undefined) return value === '' ? null : parseFloat(value);
    const found = cell.textContent.replace(/\\u2212/g, '-').match(/-?\\d+(?:\\.\\d+)?(?:e[-+]?\\d+)?/i);
    return found ? parseFloat(found[0]) : null;
  };
  for (const table of document.querySelectorAll('table.sortable')) {
    const headers = Array.from(table.tHead.rows[0].cells);
    headers.forEach((header, column) => {
      header.tabIndex = 0;
      header.title = 'sort by this column';
      header.setAttribute('aria-sort', 'none');
      const sort = () => {
        const direction = header.getAttribute('aria-sort') === 'ascending' ? -1 : 1;
        headers.forEach((h) => h.setAttribute('aria-sort', 'none'));
        header.setAttribute('aria-sort', direction === 1 ? 'ascending' : 'descending');
        const body = table.tBodies[0];
        const rows = Array.from(body.rows);
        const numeric = !header.classList.contains('solver')
          && rows.some((r) => number(r.cells[column]) !== null);
        rows.sort((a, b) => {
          const [p, q] = [a.cells[column], b.cells[column]];
          if (!numeric) return direction * p.textContent.localeCompare(q.textContent);
          const x = number(p), y = number(q);
          if (x === null || y === null) return (x === null) - (y === null);
          return direction * (x - y);
        });
        rows.forEach((r) => body.appendChild(r));
      };
      header.addEventListener('click', sort);
      header.addEventListener('keydown', (event) => {
        if (event.key === 'Enter' || event.key === ' ') { event.preventDefault(); sort(); }
      });
    });
  }
  const table = document.getElementById('leaderboard');
  const box = document.getElementById('leaderboard-filter');
  const column = document.getElementById('leaderboard-filter-column');
  const count = document.getElementById('leaderboard-count');
  if (!table || !box || !column) return;
  const comparisons = {'<': (a, b) => a < b, '<=': (a, b) => a <= b, '>': (a, b) => a > b,
    '>=': (a, b) => a >= b, '=': (a, b) => a === b};
  const matcher = (query, index) => {
    const compared = query.match(/^(<=|>=|<|>|=)\\s*(-?\\d+(?:\\.\\d+)?(?:e[-+]?\\d+)?)$/i);
    if (compared && index !== null) {
      const [test, bound] = [comparisons[compared[1]], parseFloat(compared[2])];
      return (row) => { const x = number(row.cells[index]); return x !== null && test(x, bound); };
    }
    const needle = query.toLowerCase();
    const cells = (row) => (index === null ? Array.from(row.cells) : [row.cells[index]]);
    return (row) => cells(row).some((c) => c.textContent.toLowerCase().includes(needle));
  };
  const apply = () => {
    const query = box.value.trim();
    const index = column.value === '' ? null : parseInt(column.value, 10);
    const keep = query === '' ? () => true : matcher(query, index);
    const rows = Array.from(table.tBodies[0].rows);
    rows.forEach((row) => { row.hidden = !keep(row); });
    const shown = rows.filter((row) => !row.hidden).length;
    if (count) count.textContent = `${shown} of ${rows.length} solvers shown`;
  };
  box.addEventListener('input', apply);
  column.addEventListener('change', apply);
  apply();
})();
"""


class Cell:
    """A table cell: its text and the number it sorts by (None: its text's first figure, NaN: empty)."""

    __slots__ = ("text", "value")

    def __init__(self, text: str, value: float | None = None) -> None:
        self.text = text
        self.value = value

    def html(self, solver: bool = False) -> str:
        """The ``<td>`` of the cell, with ``data-value`` when it sorts by a number."""
        attrs = ' class="solver"' if solver else ""
        if self.value is not None:
            value = repr(float(self.value)) if math.isfinite(self.value) else ""
            attrs += f' data-value="{value}"'
        return f"<td{attrs}>{html.escape(self.text)}</td>"


def _code(line: str) -> str:
    """Escape ``line`` and turn its `backtick` spans into <code> elements."""
    parts = line.split("`")
    return "".join(f"<code>{html.escape(p)}</code>" if i % 2 else html.escape(p) for i, p in enumerate(parts))


def _row(cells: Sequence[str | Cell], solver_column: int | None = 1, cls: str = "") -> str:
    tds = "".join(
        (c if isinstance(c, Cell) else Cell(c)).html(solver=i == solver_column) for i, c in enumerate(cells)
    )
    attr = f' class="{cls}"' if cls else ""
    return f"<tr{attr}>{tds}</tr>"


def _header(names: Sequence[str], solver_column: int | None = 1) -> str:
    ths = "".join(
        f'<th scope="col" class="solver">{html.escape(n)}</th>'
        if i == solver_column
        else f'<th scope="col">{html.escape(n)}</th>'
        for i, n in enumerate(names)
    )
    return f"<thead><tr>{ths}</tr></thead>"


def _column_names(ranking: Ranking) -> list[str]:
    pct = text.level(ranking)
    names = [
        "Rank", "Solver", "Return", f"{pct} CI", "Of bound", f"Δ to above [{pct} CI]", "Discounted return",
        "Observations", "Leak fraction", f"Leak {pct} CI", "Trap efficiency", "Decision time",
        "CPU per decision", "Episodes", "Faults",
    ]  # fmt: skip
    if ranking.constrained:
        names += ["Discounted cost", f"Over budget [{pct} CI]"]
    return names


def _cells(e: SolverStats, constrained: bool) -> list[Cell]:
    """The leaderboard cells of one entry, each with the number it sorts by."""
    diff = e.diff_to_above
    cells = [
        Cell(e.rank_label, e.rank),
        Cell(text.solver_label(e)),
        Cell(text.pm(e.return_mean, e.return_std), e.return_mean),
        Cell(text.interval(e.return_ci), e.return_ci[0]),
        Cell(text.num(e.return_fraction_of_bound), e.return_fraction_of_bound),
        Cell(text.diff_to_above(e), diff.mean if diff is not None else math.nan),
        Cell(text.pm(e.discounted_return_mean, e.discounted_return_std), e.discounted_return_mean),
        Cell(text.pm(e.observations_mean, e.observations_std), e.observations_mean),
        Cell(text.num(e.leak_fraction), e.leak_fraction),
        Cell(text.interval(e.leak_ci), e.leak_ci[0]),
        Cell(text.pm(e.trap_efficiency_mean, e.trap_efficiency_std), e.trap_efficiency_mean),
        Cell(text.seconds(e.mean_decision_seconds), e.mean_decision_seconds),
        Cell(text.seconds(e.mean_decision_cpu_seconds), e.mean_decision_cpu_seconds),
        Cell(f"{e.completed}/{e.episodes}", e.completed),
        Cell(text.faults_cell(e), e.faulted + e.planner_error_decisions),
    ]
    if constrained:
        c = e.constraint
        cells += [
            Cell(text.cost_cell(e), c.cost_mean if c is not None else math.nan),
            Cell(text.over_budget_cell(e), c.exceeded_fraction if c is not None else math.nan),
        ]
    return cells


def _filter(names: Sequence[str], solvers: int) -> str:
    options = '<option value="">every column</option>' + "".join(
        f'<option value="{i}">{html.escape(n)}</option>' for i, n in enumerate(names)
    )
    return (
        '<div class="filter" role="search"><label for="leaderboard-filter">Filter</label>'
        '<input type="search" id="leaderboard-filter" placeholder="solver name, text, or &gt; 0.5" '
        'autocomplete="off" aria-controls="leaderboard">'
        '<label for="leaderboard-filter-column">in</label>'
        f'<select id="leaderboard-filter-column" aria-controls="leaderboard">{options}</select>'
        f'<span id="leaderboard-count" aria-live="polite">{solvers} of {solvers} solvers shown</span></div>'
    )


def _leaderboard_table(ranking: Ranking) -> str:
    names = _column_names(ranking)
    body = "".join(
        _row(_cells(e, ranking.constrained), cls="nodata" if e.scored == 0 else "") for e in ranking.entries
    )
    caption = f"Solvers ranked by mean return on {ranking.scenario_set}; = marks a tie with the solver above"
    return (
        _filter(names, len(ranking.entries)) + '<div class="scroll"><table id="leaderboard" class="sortable">'
        f"<caption hidden>{html.escape(caption)}</caption>"
        f"{_header(names)}<tbody>{body}</tbody></table></div>"
    )


def _improvement_table(ranking: Ranking) -> str:
    solvers = ranking.improvement.solvers
    imp = ranking.improvement
    body = "".join(
        _row([s, *(Cell(c, imp.probability[i][j]) for j, c in enumerate(cells))], solver_column=0)
        for i, (s, cells) in enumerate(zip(solvers, text.improvement_cells(ranking), strict=True))
    )
    return (
        '<div class="scroll"><table id="improvement" class="sortable">'
        f"{_header(['P(row > column)', *solvers], 0)}<tbody>{body}</tbody></table></div>"
    )


def _excluded(ranking: Ranking) -> str:
    if not ranking.excluded:
        return '<p class="note">None: every stored row of this scenario set is compatible.</p>'
    items = "".join(
        f"<li>{x.rows} episode(s) of {x.solvers} solver(s), scenario set <code>{html.escape(x.scenario_set)}"
        f"</code> (hash <code>{html.escape(x.scenario_set_hash[:12])}</code>, config "
        f"<code>{html.escape(x.config_hash[:12])}</code>): {html.escape(x.reason)}</li>"
        for x in ranking.excluded
    )
    return f'<ul id="excluded">{items}</ul>'


def _links(name: str, href: str | None) -> str:
    """Links to the figure's SVG and PDF files in the directory ``href`` (relative to the page)."""
    if href is None:
        return ""
    base = html.escape(href.rstrip("/") + "/" + name, quote=True)
    return f' · <a href="{base}.svg">SVG</a> · <a href="{base}.pdf">PDF</a>'


def _image(image: plots.Image, href: str | None) -> str:
    data = base64.b64encode(image.png).decode("ascii")
    return (
        f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(image.alt, quote=True)}">'
        f"<figcaption>{html.escape(image.caption)}{_links(image.name, href)}</figcaption></figure>"
    )


def _chart(chart: charts.Chart, href: str | None) -> str:
    return charts.figure_html(chart, _links(chart.name, href), cls="scroll")


def _figures(sections: Sequence[Section], href: str | None) -> str:
    return "".join(
        f"<h2>{html.escape(section.title)}</h2>"
        + "".join(
            _chart(f, href) if isinstance(f, charts.Chart) else _image(f, href) for f in section.figures
        )
        for section in sections
    )


def _rerun(ranking: Ranking, rows: Sequence[EpisodeRow], facts: StoreFacts | None) -> str:
    lines = rerun_commands(ranking, rows, facts)
    return (
        "<h2>Reproduce this table</h2>"
        '<p class="note">The commands that play these episodes again (same scenarios, solver strings, '
        "budgets, repetitions and seeds) and write this report, from what the store records with each "
        "row:</p>"
        f'<pre id="rerun"><code>{html.escape(chr(10).join(lines))}</code></pre>'
    )


def to_html(
    ranking: Ranking,
    rows: Iterable[EpisodeRow] = (),
    *,
    interactive: bool | None = None,
    sections: Sequence[Section] | None = None,
    figures_href: str | None = None,
    store: StoreFacts | None = None,
) -> str:
    """The report as one self-contained HTML document.

    ``rows``: the episode rows behind the ranking (rows of other groups are ignored); the figures are left
    out when none are given. ``interactive``: draw the plots as interactive charts (default: when
    vl-convert is installed, :func:`leaderboard.report.charts.available`), else as PNG images.
    ``sections``: figures already made (:func:`leaderboard.report.figures.report_figures`) instead of
    making them; ``figures_href``: the directory (relative to the page) where their SVG and PDF files
    are, linked from each caption; ``store``: what the store records beyond the rows, for the rerun
    commands (:mod:`leaderboard.report.rerun`).
    """
    rows = [r for r in rows if ranking.selects(r)]
    if interactive is None:
        interactive = charts.available()
    if sections is None:
        sections = report_figures(ranking, rows, interactive)
    has_charts = any(isinstance(f, charts.Chart) for s in sections for f in s.figures)
    summary = "".join(f'<p class="meta">{_code(line)}</p>' for line in text.summary_lines(ranking))
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>ccsbench leaderboard · {html.escape(ranking.scenario_set)}</title>",
        f"<style>{_CSS}</style></head><body><main>",
        f"<h1>ccsbench leaderboard: {html.escape(ranking.scenario_set)}</h1>",
        summary,
        "<h2>Ranking</h2>",
        _leaderboard_table(ranking),
    ]
    if len(ranking.entries) > 1:
        parts += [
            f"<h2>Probability of improvement [{text.level(ranking)} CI]</h2>",
            '<p class="note">Fraction of common scenarios where the row solver\'s per-scenario return '
            "beats the column solver's (ties count ½).</p>",
            _improvement_table(ranking),
        ]
    parts += ["<h2>Excluded rows</h2>", _excluded(ranking)]
    if rows:
        parts.append(_rerun(ranking, rows, store))
    if has_charts:
        parts.append('<p class="note">Hover a mark of a chart (or tap it) for its values.</p>')
    parts.append(_figures(sections, figures_href))
    parts.append(f"</main><script>{_TABLE_SCRIPT}</script>")
    if has_charts:
        parts.append(f"<script>{charts.javascript()}</script><script>{charts.EMBED_SCRIPT}</script>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
