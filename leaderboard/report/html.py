"""A self-contained static HTML report: one file with inline CSS and PNG plots as base64 data URIs.

Structure (stable, for tools and browser tests): ``table#leaderboard`` has one ``<tr>`` per solver in its
``<tbody>``; ``table#improvement`` is the probability-of-improvement matrix; every plot is an ``<img>``
with alt text inside a ``<figure>``. The page has a viewport meta tag and puts each table in a
horizontally scrolling box, so it reads on a laptop and on a phone-width screen. The leaderboard table
sorts by any column at a click on its header (or Enter on the focused header; a second click reverses):
numbers by their first figure (a cell "12.3 ± 4.5" by 12.3, an interval by its lower end), empty cells
last, the solver column by its text; the header's ``aria-sort`` tells the order (a small inline script,
the page stays one file without anything to load).
"""

from __future__ import annotations

import base64
import html
from collections.abc import Iterable, Sequence

from leaderboard.ranking import Ranking
from leaderboard.records import EpisodeRow
from leaderboard.report import plots, text

__all__ = ["to_html"]

_CSS = """
:root { color-scheme: light; --line: #d0d4da; --muted: #5b6470; --accent: #1d4e89; }
* { box-sizing: border-box; }
body { margin: 0; font: 15px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; color: #1b1f24; }
main { max-width: 1200px; margin: 0 auto; padding: 1rem; }
h1 { font-size: 1.5rem; margin: 0.2rem 0 0.6rem; color: var(--accent); }
h2 { font-size: 1.15rem; margin: 1.6rem 0 0.5rem; border-bottom: 1px solid var(--line); }
p.meta, p.note, li { color: var(--muted); font-size: 0.9rem; }
code { font: 0.85em ui-monospace, SFMono-Regular, Menlo, monospace; background: #f1f3f5; padding: 0 0.2em; }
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
th[aria-sort] { cursor: pointer; }
th[aria-sort="ascending"]::after { content: " \\25B2"; }
th[aria-sort="descending"]::after { content: " \\25BC"; }
@media (max-width: 600px) { body { font-size: 14px; } main { padding: 0.6rem; } th, td { padding: 0.3rem; } }
"""


#: Sorts every ``table.sortable`` by the column whose header is clicked (see the module docstring).
_SORT_SCRIPT = """
(() => {
  const number = (cell) => {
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
})();
"""


def _code(line: str) -> str:
    """Escape ``line`` and turn its `backtick` spans into <code> elements."""
    parts = line.split("`")
    return "".join(f"<code>{html.escape(p)}</code>" if i % 2 else html.escape(p) for i, p in enumerate(parts))


def _row(cells: Sequence[str], solver_column: int | None = 1, cls: str = "") -> str:
    tds = "".join(
        f'<td class="solver">{html.escape(c)}</td>' if i == solver_column else f"<td>{html.escape(c)}</td>"
        for i, c in enumerate(cells)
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


def _leaderboard_table(ranking: Ranking) -> str:
    pct = text.level(ranking)
    names = [
        "Rank", "Solver", "Return", f"{pct} CI", "Of bound", f"Δ to above [{pct} CI]", "Discounted return",
        "Observations", "Leak fraction", f"Leak {pct} CI", "Trap efficiency", "Decision time",
        "CPU per decision", "Episodes", "Faults",
    ]  # fmt: skip
    if ranking.constrained:
        names += ["Discounted cost", f"Over budget [{pct} CI]"]
    body = "".join(
        _row(
            [
                e.rank_label,
                text.solver_label(e),
                text.pm(e.return_mean, e.return_std),
                text.interval(e.return_ci),
                text.num(e.return_fraction_of_bound),
                text.diff_to_above(e),
                text.pm(e.discounted_return_mean, e.discounted_return_std),
                text.pm(e.observations_mean, e.observations_std),
                text.num(e.leak_fraction),
                text.interval(e.leak_ci),
                text.pm(e.trap_efficiency_mean, e.trap_efficiency_std),
                text.seconds(e.mean_decision_seconds),
                text.seconds(e.mean_decision_cpu_seconds),
                f"{e.completed}/{e.episodes}",
                text.faults_cell(e),
            ]
            + ([text.cost_cell(e), text.over_budget_cell(e)] if ranking.constrained else []),
            cls="nodata" if e.scored == 0 else "",
        )
        for e in ranking.entries
    )
    caption = f"Solvers ranked by mean return on {ranking.scenario_set}; = marks a tie with the solver above"
    return (
        '<div class="scroll"><table id="leaderboard" class="sortable">'
        f"<caption hidden>{html.escape(caption)}</caption>"
        f"{_header(names)}<tbody>{body}</tbody></table></div>"
    )


def _improvement_table(ranking: Ranking) -> str:
    solvers = ranking.improvement.solvers
    body = "".join(
        _row([s, *cells], solver_column=0)
        for s, cells in zip(solvers, text.improvement_cells(ranking), strict=True)
    )
    return (
        f'<div class="scroll"><table id="improvement">{_header(["P(row > column)", *solvers], 0)}'
        f"<tbody>{body}</tbody></table></div>"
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


def _figure(image: plots.Image) -> str:
    data = base64.b64encode(image.png).decode("ascii")
    return (
        f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(image.alt, quote=True)}">'
        f"<figcaption>{html.escape(image.caption)}</figcaption></figure>"
    )


def _plots(ranking: Ranking, rows: list[EpisodeRow]) -> str:
    sections = [("Return distribution", [plots.return_distribution(ranking, rows)])]
    sections.append(("Leak fraction vs trap efficiency", [plots.leak_vs_trap(ranking)]))
    if ranking.constrained:
        sections.append(("Return vs constraint violation", [plots.return_vs_violation(ranking)]))
    else:
        sections.append(("Safety frontier: return vs leak fraction", [plots.safety_frontier(ranking)]))
    co2 = plots.co2_over_steps(ranking, rows)
    if co2:
        sections.append(("Trapped and exited CO2 over the steps", co2))
    # the pictures draw the true surfaces: never for a private set
    shows_truth = ranking.entries[0].completed and ranking.public_set is not False
    pictures = plots.episode_pictures(ranking, rows) if shows_truth else []
    if pictures:
        sections.append((f"Episodes of the top solver ({ranking.entries[0].solver})", pictures))
    return "".join(
        f"<h2>{html.escape(title)}</h2>" + "".join(_figure(i) for i in images) for title, images in sections
    )


def to_html(ranking: Ranking, rows: Iterable[EpisodeRow] = ()) -> str:
    """The report as one self-contained HTML document.

    ``rows``: the episode rows behind the ranking (rows of other groups are ignored); the episode plots
    are left out when none are given.
    """
    rows = [r for r in rows if ranking.selects(r)]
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
        parts.append(_plots(ranking, rows))
    parts.append(f"</main><script>{_SORT_SCRIPT}</script></body></html>")
    return "\n".join(parts) + "\n"
