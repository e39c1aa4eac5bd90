"""Reports of a budget profile (``ccsbench profile``): a table (terminal via rich, Markdown, CSV, JSON), a
plot of return, leak fraction and trap efficiency against the budget (PNG), and a self-contained HTML page
that embeds the plot. Definitions: :mod:`leaderboard.ranking.budget_statistics`.
"""

from __future__ import annotations

import csv
import html
import io
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path

from matplotlib.axes import Axes
from matplotlib.figure import Figure
from rich import box
from rich.console import Console
from rich.table import Table
from rich.text import Text

from leaderboard.ranking.budget_statistics import BudgetPoint, BudgetProfile, Change
from leaderboard.report import html as report_html
from leaderboard.report.plots import Image
from leaderboard.report.text import DASH, FLAG, faults, interval, num, seconds

__all__ = [
    "FILES",
    "budget_text",
    "change_text",
    "headers",
    "plot",
    "print_table",
    "rich_table",
    "summary_lines",
    "table_rows",
    "to_csv",
    "to_html",
    "to_json",
    "to_markdown",
    "write_all",
]

#: Files written by :func:`write_all`.
FILES = {
    "md": "profile.md",
    "csv": "profile.csv",
    "json": "profile.json",
    "png": "profile.png",
    "html": "profile.html",
}
#: Marks a change whose paired CI excludes 0.
SIGNIFICANT = "*"
_DPI = 100

_LABELS = {"tree_queries": "tree queries per decision", "cpu_seconds": "CPU seconds per decision"}


def _pct(profile: BudgetProfile) -> str:
    return f"{profile.confidence * 100:g}%"


def budget_text(profile: BudgetProfile, budget: float) -> str:
    """A budget as the user gave it: an integer of tree queries, or seconds with ``:g``."""
    return str(int(budget)) if profile.kind == "tree_queries" else f"{budget:g} s"


def change_text(change: Change | None, digits: int = 2) -> str:
    """ "+0.31 [-0.10, 0.72]" with :data:`SIGNIFICANT` appended when the CI excludes 0; a dash for none."""
    if change is None or not math.isfinite(change.mean):
        return DASH
    mark = f" {SIGNIFICANT}" if change.significant else ""
    return f"{change.mean:+.{digits}f} {interval((change.ci_low, change.ci_high), digits)}{mark}"


def _with_ci(mean: float, ci: tuple[float, float]) -> str:
    return DASH if not math.isfinite(mean) else f"{num(mean)} {interval(ci)}"


def _leak(point: BudgetPoint) -> str:
    if not point.leak_episodes:
        return DASH
    share = f"{point.leaked_episodes}/{point.leak_episodes}"
    return f"{share} = {num(point.leak_fraction)} {interval(point.leak_ci)}"


def _episodes(point: BudgetPoint) -> str:
    flag = f" {FLAG}" if point.completed < point.scored else ""
    return f"{point.completed}/{point.episodes}{flag}"


_Column = tuple[str, Callable[[BudgetProfile, BudgetPoint], str]]
_COLUMNS: tuple[_Column, ...] = (
    ("Budget", lambda p, e: budget_text(p, e.budget)),
    ("Return [{pct} CI]", lambda p, e: _with_ci(e.return_mean, e.return_ci)),
    ("Δ return", lambda p, e: change_text(e.changes.get("return"))),
    ("Leak fraction [{pct} Wilson]", lambda p, e: _leak(e)),
    ("Δ leak fraction", lambda p, e: change_text(e.changes.get("leaked"))),
    ("Trap efficiency [{pct} CI]", lambda p, e: _with_ci(e.trap_efficiency_mean, e.trap_efficiency_ci)),
    ("Δ trap efficiency", lambda p, e: change_text(e.changes.get("trap_efficiency"))),
    ("CPU/decision", lambda p, e: seconds(e.mean_decision_cpu_seconds)),
    ("Episodes", lambda p, e: _episodes(e)),
    ("Faults", lambda p, e: faults(e.faults)),
)


def headers(profile: BudgetProfile) -> list[str]:
    """The column names of the Markdown and HTML tables, with the profile's confidence level."""
    return [name.format(pct=_pct(profile)) for name, _ in _COLUMNS]


def table_rows(profile: BudgetProfile) -> list[list[str]]:
    """The cells of the table, one row per budget in increasing order."""
    return [[cell(profile, point) for _, cell in _COLUMNS] for point in profile.points]


def summary_lines(profile: BudgetProfile) -> list[str]:
    """What the profile shows and how it was computed (Markdown and HTML)."""
    pct = _pct(profile)
    return [
        f"Budget profile of `{profile.solver}`: {_LABELS[profile.kind]} at "
        f"{', '.join(budget_text(profile, p.budget) for p in profile.points)}; each budget is the "
        f"leaderboard entry `{profile.solver}@{profile.kind}=B`.",
        f"Scenario set `{profile.scenario_set}` (content hash `{profile.scenario_set_hash[:12]}`), POMDP "
        f"config hash `{profile.config_hash[:12]}`: {profile.n_rows} episodes over {profile.n_scenarios} "
        "scenarios, with the same seeds (truth and observation noise) at every budget.",
        "Return: undiscounted sum of rewards, mean over scenarios of the per-scenario mean; trap efficiency "
        f"likewise; {pct} CI: percentile bootstrap over scenarios (B = {profile.n_bootstrap}, seed "
        f"{profile.bootstrap_seed}). Leak fraction: leaked episodes / scored episodes with the {pct} Wilson "
        "interval.",
        "Δ: the paired change from the previous budget (this - previous) over the scenarios both have "
        f"played, with its paired bootstrap {pct} CI (scenarios resampled jointly for every budget); "
        f"{SIGNIFICANT} marks a CI that excludes 0.",
        "Every episode counts: one that a fault of the solver ended scores what was played up to it "
        f"({FLAG} after the episode count); CPU per decision is measured by the environment over the "
        "agent's process tree.",
    ]


# ---------------------------------------------------------------------------------------------------------
# text


def to_markdown(profile: BudgetProfile) -> str:
    """The profile as a Markdown table with the summary above it."""
    lines = [f"# Budget profile: `{profile.solver}` on {profile.scenario_set}", ""]
    lines += [*(f"{line}" for line in summary_lines(profile)), ""]
    names = headers(profile)
    lines.append("| " + " | ".join(names) + " |")
    lines.append("|" + "---|" * len(names))
    lines += [
        "| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in table_rows(profile)
    ]
    return "\n".join(lines) + "\n"


#: The terminal table: each figure with its change from the previous budget on a second line (narrow).
_TERMINAL: tuple[_Column, ...] = (
    ("Budget", lambda p, e: budget_text(p, e.budget)),
    ("Return [{pct} CI]\nΔ [{pct} CI]", lambda p, e: _two_lines(_COLUMNS[1], _COLUMNS[2], p, e)),
    ("Leak fraction [Wilson]\nΔ [{pct} CI]", lambda p, e: _two_lines(_COLUMNS[3], _COLUMNS[4], p, e)),
    ("Trap efficiency [{pct} CI]\nΔ [{pct} CI]", lambda p, e: _two_lines(_COLUMNS[5], _COLUMNS[6], p, e)),
    ("CPU/decision", lambda p, e: seconds(e.mean_decision_cpu_seconds)),
    ("Episodes", lambda p, e: _episodes(e)),
    ("Faults", lambda p, e: faults(e.faults)),
)


def _two_lines(value: _Column, change: _Column, profile: BudgetProfile, point: BudgetPoint) -> str:
    delta = change[1](profile, point)
    return value[1](profile, point) + ("" if delta == DASH else f"\nΔ {delta}")


def rich_table(profile: BudgetProfile) -> Table:
    """The profile as a rich Table, each change under its figure; cells are plain text (never markup)."""
    pct = _pct(profile)
    title = f"Budget profile: {profile.solver} on {profile.scenario_set} ({profile.n_scenarios} scenarios)"
    caption = f"Δ: paired change from the previous budget [{pct} CI]; {SIGNIFICANT}: the CI excludes 0"
    table = Table(title=Text(title), caption=Text(caption), box=box.SIMPLE_HEAVY)
    for i, (name, _) in enumerate(_TERMINAL):
        table.add_column(Text(name.format(pct=pct)), justify="left" if i == 0 else "right", overflow="fold")
    for point in profile.points:
        table.add_row(*(Text(cell(profile, point)) for _, cell in _TERMINAL))
    return table


def print_table(profile: BudgetProfile, console: Console | None = None) -> None:
    """Print :func:`rich_table` (to ``console``, default a new one on standard output)."""
    (console or Console()).print(rich_table(profile))


def to_csv(profile: BudgetProfile) -> str:
    """One row per budget with every figure as a number (empty cell where undefined)."""
    records = profile.to_rows()
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(records[0]), lineterminator="\n")
    writer.writeheader()
    for record in records:
        writer.writerow(
            {k: "" if isinstance(v, float) and not math.isfinite(v) else v for k, v in record.items()}
        )
    return buffer.getvalue()


def to_json(profile: BudgetProfile) -> str:
    """The profile's provenance and one record per budget (``null`` where undefined)."""
    head = {
        "solver": profile.solver,
        "budget_kind": profile.kind,
        "scenario_set": profile.scenario_set,
        "scenario_set_hash": profile.scenario_set_hash,
        "config_hash": profile.config_hash,
        "n_scenarios": profile.n_scenarios,
        "n_rows": profile.n_rows,
        "confidence": profile.confidence,
        "n_bootstrap": profile.n_bootstrap,
        "bootstrap_seed": profile.bootstrap_seed,
    }
    records = [
        {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in r.items()}
        for r in profile.to_rows()
    ]
    return json.dumps(head | {"budgets": records}, indent=2) + "\n"


# ---------------------------------------------------------------------------------------------------------
# plot


def _errors(means: Sequence[float], cis: Sequence[tuple[float, float]]) -> list[list[float]]:
    """Asymmetric error bars from CIs (0 where a CI is undefined)."""
    low = [m - c[0] if math.isfinite(c[0]) else 0.0 for m, c in zip(means, cis, strict=True)]
    high = [c[1] - m if math.isfinite(c[1]) else 0.0 for m, c in zip(means, cis, strict=True)]
    return [low, high]


def _panel(
    ax: Axes,
    budgets: Sequence[float],
    means: Sequence[float],
    cis: Sequence[tuple[float, float]],
    changes: Sequence[Change | None],
    ylabel: str,
) -> None:
    """Means with their CIs against the budget; a segment is solid when the paired change it spans is
    significant, dotted when it is not."""
    for i in range(1, len(budgets)):
        change = changes[i]
        solid = change is not None and change.significant
        ax.plot(
            budgets[i - 1 : i + 1], means[i - 1 : i + 1], color="#1d4e89", lw=1.6 if solid else 1.0,
            ls="-" if solid else ":",
        )  # fmt: skip
    ax.errorbar(budgets, means, yerr=_errors(means, cis), fmt="o", color="#1d4e89", capsize=4, zorder=3)
    ax.set_xscale("log")
    ax.set_xticks(budgets, [f"{b:g}" for b in budgets])
    ax.minorticks_off()
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)


def plot(profile: BudgetProfile) -> Image:
    """Return, leak fraction and trap efficiency against the budget (log axis), one panel each."""
    points = profile.points
    budgets = [p.budget for p in points]
    pct = _pct(profile)
    fig = Figure(figsize=(12, 4), layout="constrained")
    axes = fig.subplots(1, 3)
    panels = (
        (
            "return",
            [p.return_mean for p in points],
            [p.return_ci for p in points],
            f"return (mean, {pct} CI)",
        ),
        (
            "leaked",
            [p.leak_fraction for p in points],
            [p.leak_ci for p in points],
            f"leak fraction ({pct} Wilson)",
        ),
        (
            "trap_efficiency",
            [p.trap_efficiency_mean for p in points],
            [p.trap_efficiency_ci for p in points],
            f"trap efficiency (mean, {pct} CI)",
        ),
    )
    for ax, (metric, means, cis, label) in zip(axes, panels, strict=True):
        _panel(ax, budgets, means, cis, [p.changes.get(metric) for p in points], label)
        if metric != "return":
            ax.set_ylim(-0.05, 1.05)
        elif any(math.isfinite(r) and abs(r) > 100 for r in means):  # a leak costs about 1000
            ax.set_yscale("symlog", linthresh=10.0)
    for ax in axes:
        ax.set_xlabel(_LABELS[profile.kind])
    fig.suptitle(
        f"{profile.solver} on {profile.scenario_set} ({profile.n_scenarios} scenarios): solid segments are "
        "significant paired changes",
        fontsize=10,
    )
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=_DPI, metadata={"Software": None})
    alt = (
        f"Return, leak fraction and trap efficiency of {profile.solver} against {_LABELS[profile.kind]}: "
        + (
            "; ".join(
                f"{budget_text(profile, p.budget)}: return {num(p.return_mean)}, leak fraction "
                f"{num(p.leak_fraction)}, trap efficiency {num(p.trap_efficiency_mean)}"
                for p in points
            )
        )
    )
    return Image(buffer.getvalue(), alt, f"Budget profile of {profile.solver} on {profile.scenario_set}")


# ---------------------------------------------------------------------------------------------------------
# HTML and files


def to_html(profile: BudgetProfile, image: Image | None = None) -> str:
    """One self-contained page: the summary, the table (``table#profile``, one row per budget) and the
    plot as an inline PNG (drawn here unless given)."""
    image = image or plot(profile)
    head = "".join(f'<th scope="col">{html.escape(n)}</th>' for n in headers(profile))
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(cell)}</td>" for cell in row) + "</tr>"
        for row in table_rows(profile)
    )
    summary = "".join(f'<p class="meta">{report_html._code(line)}</p>' for line in summary_lines(profile))
    title = f"ccsbench budget profile: {profile.solver} on {profile.scenario_set}"
    return (
        "\n".join(
            [
                "<!DOCTYPE html>",
                '<html lang="en"><head><meta charset="utf-8">',
                '<meta name="viewport" content="width=device-width, initial-scale=1">',
                f"<title>{html.escape(title)}</title>",
                f"<style>{report_html._CSS}</style></head><body><main>",
                f"<h1>{html.escape(title)}</h1>",
                summary,
                f'<h2>Profile</h2><div class="scroll"><table id="profile"><thead><tr>{head}</tr></thead>'
                f"<tbody>{body}</tbody></table></div>",
                "<h2>Return, leak fraction and trap efficiency against the budget</h2>",
                report_html._image(image, None),
                "</main></body></html>",
            ]
        )
        + "\n"
    )


def write_all(profile: BudgetProfile, out_dir: str | Path) -> list[Path]:
    """Write every file of :data:`FILES` into ``out_dir`` (created if missing), each to a temporary name
    first and then renamed; returns their paths."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out: expected a directory, got the file {out}")
    out.mkdir(parents=True, exist_ok=True)
    image = plot(profile)
    contents: dict[str, str | bytes] = {
        "md": to_markdown(profile),
        "csv": to_csv(profile),
        "json": to_json(profile),
        "png": image.png,
        "html": to_html(profile, image),
    }
    written = []
    for fmt, name in FILES.items():
        path, partial = out / name, out / f".{name}.partial"
        data = contents[fmt]
        if isinstance(data, bytes):
            partial.write_bytes(data)
        else:
            partial.write_text(data, encoding="utf-8")
        partial.replace(path)
        written.append(path)
    return written
