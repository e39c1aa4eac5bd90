"""Reports of a leaderboard Ranking: terminal table, Markdown, JSON, CSV and a static HTML page.

``render(ranking, rows, fmt)`` returns one format as text; ``write_one(ranking, rows, path, fmt)`` writes
it to one file; ``write_all(ranking, rows, out_dir)`` writes ``leaderboard.md``, ``leaderboard.json``,
``leaderboard.csv`` and ``leaderboard.html`` into ``out_dir``;
``print_table(ranking)`` prints the rich table. ``rows`` are the stored episodes (only the HTML plots read
them; rows outside the ranked group are ignored).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from leaderboard.ranking import Ranking
from leaderboard.records import EpisodeRow
from leaderboard.report.html import to_html
from leaderboard.report.text import format_table, print_table, rich_table, to_csv, to_json, to_markdown

__all__ = [
    "FILES",
    "FILE_SUFFIXES",
    "FORMATS",
    "format_table",
    "print_table",
    "render",
    "rich_table",
    "to_csv",
    "to_html",
    "to_json",
    "to_markdown",
    "write_all",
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

#: Report format of a file name's suffix (``ccsbench leaderboard --out report.html``).
FILE_SUFFIXES = {".md": "md", ".json": "json", ".csv": "csv", ".html": "html", ".txt": "table"}


def render(ranking: Ranking, rows: Iterable[EpisodeRow] = (), fmt: str = "md") -> str:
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
        return to_html(ranking, rows)
    raise ValueError(f"fmt: expected one of {list(FORMATS)}, got {fmt!r}")


def write_all(ranking: Ranking, rows: Iterable[EpisodeRow], out_dir: str | Path) -> list[Path]:
    """Write every file of :data:`FILES` into ``out_dir`` (created if missing); returns their paths.

    Each file is written to a temporary name first and then renamed, so a reader never sees half a report.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"out_dir: expected a directory, got the file {out}")
    out.mkdir(parents=True, exist_ok=True)
    rows = list(rows)
    return [write_one(ranking, rows, out / name, fmt) for fmt, name in FILES.items()]


def write_one(ranking: Ranking, rows: Iterable[EpisodeRow], path: str | Path, fmt: str) -> Path:
    """Write the report in format ``fmt`` to the file ``path``; returns the path.

    The text goes to a temporary name first and is then renamed, so a reader never sees half a report."""
    path = Path(path)
    text = render(ranking, rows, fmt)
    partial = path.with_name(f".{path.name}.partial")
    partial.write_text(text, encoding="utf-8")
    partial.replace(path)
    return path
