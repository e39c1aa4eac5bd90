"""Reports of a leaderboard Ranking: terminal table, Markdown, JSON, CSV and a static HTML page.

``render(ranking, rows, fmt)`` returns one format as text; ``write_one(ranking, rows, path, fmt)`` writes
it to one file; ``write_html(ranking, rows, path, figures=DIR)`` writes the HTML page and its figures as
SVG and PDF files into DIR; ``write_all(ranking, rows, out_dir)`` writes ``leaderboard.md``,
``leaderboard.json``, ``leaderboard.csv`` and ``leaderboard.html`` into ``out_dir``, and the figures into
``out_dir/figures/``; ``print_table(ranking)`` prints the rich table. ``rows`` are the stored episodes
(only the HTML report reads them, for its figures and its rerun commands; rows outside the ranked group
are ignored). ``store``: what the results store records beyond its rows
(:class:`~leaderboard.report.rerun.StoreFacts`), for the rerun commands of the HTML report.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from leaderboard.ranking import Ranking
from leaderboard.records import EpisodeRow
from leaderboard.report import charts
from leaderboard.report.figures import report_figures, write_figures
from leaderboard.report.html import to_html
from leaderboard.report.rerun import StoreFacts
from leaderboard.report.text import format_table, print_table, rich_table, to_csv, to_json, to_markdown

__all__ = [
    "FIGURES_DIR",
    "FILES",
    "FILE_SUFFIXES",
    "FORMATS",
    "StoreFacts",
    "format_table",
    "print_table",
    "render",
    "rich_table",
    "to_csv",
    "to_html",
    "to_json",
    "to_markdown",
    "write_all",
    "write_html",
    "write_one",
]

#: Formats of :func:`render`.
FORMATS = ("table", "md", "json", "csv", "html")
#: File written by :func:`write_all` for each format.
FILES = {
    "md": "leaderboard.md",
    "json": "leaderboard.json",
    "csv": "leaderboard.csv",
    "html": "leaderboard.html",
}

#: The directory of :func:`write_all` that holds the figures of the HTML report as SVG and PDF files.
FIGURES_DIR = "figures"

#: Report format of a file name's suffix (``ccsbench leaderboard --out report.html``).
FILE_SUFFIXES = {".md": "md", ".json": "json", ".csv": "csv", ".html": "html", ".txt": "table"}


def render(
    ranking: Ranking, rows: Iterable[EpisodeRow] = (), fmt: str = "md", *, store: StoreFacts | None = None
) -> str:
    """The report in format ``fmt`` (one of :data:`FORMATS`; "table" is the plain-text terminal table)."""
    if fmt == "table":
        return format_table(ranking)
    if fmt == "md":
        return to_markdown(ranking)
    if fmt == "json":
        return to_json(ranking)
    if fmt == "csv":
        return to_csv(ranking)
    if fmt == "html":
        return to_html(ranking, rows, store=store)
    raise ValueError(f"fmt: expected one of {list(FORMATS)}, got {fmt!r}")


def write_all(
    ranking: Ranking, rows: Iterable[EpisodeRow], out_dir: str | Path, *, store: StoreFacts | None = None
) -> list[Path]:
    """Write every file of :data:`FILES` into ``out_dir`` (created if missing), and the HTML report's
    figures as SVG and PDF files into ``out_dir/figures/`` (linked from the page); returns their paths.

    Each file is written to a temporary name first and then renamed, so a reader never sees half a report.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"out_dir: expected a directory, got the file {out}")
    out.mkdir(parents=True, exist_ok=True)
    rows = list(rows)
    written = [write_one(ranking, rows, out / name, fmt) for fmt, name in FILES.items() if fmt != "html"]
    return written + write_html(ranking, rows, out / FILES["html"], out / FIGURES_DIR, store=store)


def write_one(
    ranking: Ranking,
    rows: Iterable[EpisodeRow],
    path: str | Path,
    fmt: str,
    *,
    store: StoreFacts | None = None,
) -> Path:
    """Write the report in format ``fmt`` to the file ``path``; returns the path.

    The text goes to a temporary name first and is then renamed, so a reader never sees half a report."""
    return _replace(Path(path), render(ranking, rows, fmt, store=store))


def write_html(
    ranking: Ranking,
    rows: Iterable[EpisodeRow],
    path: str | Path,
    figures: str | Path | None = None,
    *,
    store: StoreFacts | None = None,
    interactive: bool | None = None,
) -> list[Path]:
    """Write the HTML report to ``path`` and, given ``figures`` (a directory), every figure of it as
    ``NAME.svg`` and ``NAME.pdf`` there, linked from the page's captions; returns the paths, the page's
    first. ``interactive``: as :func:`leaderboard.report.html.to_html`."""
    path = Path(path)
    rows = [r for r in rows if ranking.selects(r)]
    if interactive is None:
        interactive = charts.available()
    sections = report_figures(ranking, rows, interactive)
    if not sections:
        figures = None  # nothing to write
    href = None if figures is None else os.path.relpath(Path(figures).resolve(), path.resolve().parent)
    page = to_html(ranking, rows, sections=sections, figures_href=href, store=store)
    written = [_replace(path, page)]
    if figures is not None:
        written += write_figures(sections, figures)
    return written


def _replace(path: Path, text: str) -> Path:
    partial = path.with_name(f".{path.name}.partial")
    partial.write_text(text, encoding="utf-8")
    partial.replace(path)
    return path
