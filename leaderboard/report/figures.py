"""The figures of the HTML report, in sections, and their SVG and PDF files.

:func:`report_figures` chooses them: with vl-convert installed (``interactive``), the data plots are
Vega-Lite charts (:mod:`leaderboard.report.charts`, values on hover), else matplotlib images
(:mod:`leaderboard.report.plots`); the reservoir pictures of the top solver's episodes are always
matplotlib images. :func:`write_figures` writes every figure as ``NAME.svg`` and ``NAME.pdf`` into a
directory: a chart rendered by vl-convert from its specification, an image saved by matplotlib.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from leaderboard.ranking import Ranking
from leaderboard.records import EpisodeRow
from leaderboard.report import charts, plots

__all__ = ["FIGURE_FORMATS", "Section", "report_figures", "write_figures"]

#: The file formats :func:`write_figures` writes for every figure.
FIGURE_FORMATS = ("svg", "pdf")

Figure = charts.Chart | plots.Image


@dataclass(frozen=True)
class Section:
    """A titled group of figures of the report."""

    title: str
    figures: tuple[Figure, ...]


def report_figures(ranking: Ranking, rows: Iterable[EpisodeRow], interactive: bool) -> list[Section]:
    """The report's figure sections for ``rows`` (those of the ranked group): interactive charts where
    ``interactive``, matplotlib images otherwise; none without rows."""
    rows = [r for r in rows if ranking.selects(r)]
    if not rows:
        return []
    kit = charts if interactive else plots
    sections = [
        Section("Return distribution", (kit.return_distribution(ranking, rows),)),
        Section("Leak fraction vs trap efficiency", (kit.leak_vs_trap(ranking),)),
    ]
    if ranking.constrained:
        sections.append(Section("Return vs constraint violation", (kit.return_vs_violation(ranking),)))
    else:
        sections.append(Section("Safety frontier: return vs leak fraction", (kit.safety_frontier(ranking),)))
    co2: Sequence[Figure] = kit.co2_over_steps(ranking, rows)
    if co2:
        sections.append(Section("Trapped and exited CO2 over the steps", tuple(co2)))
    # the pictures draw the true surfaces: never for a private set
    shows_truth = ranking.entries[0].completed and ranking.public_set is not False
    pictures = plots.episode_pictures(ranking, rows) if shows_truth else []
    if pictures:
        title = f"Episodes of the top solver ({ranking.entries[0].solver})"
        sections.append(Section(title, tuple(pictures)))
    return sections


def write_figures(sections: Iterable[Section], out_dir: str | Path) -> list[Path]:
    """Write every figure of ``sections`` as ``NAME.svg`` and ``NAME.pdf`` into ``out_dir`` (created if
    missing); returns the paths. Each file goes to a temporary name first and is then renamed."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"figures: expected a directory, got the file {out}")
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for section in sections:
        for figure in section.figures:
            for fmt in FIGURE_FORMATS:
                written.append(_write(figure, out / f"{figure.name}.{fmt}", fmt))
    return written


def _write(figure: Figure, path: Path, fmt: str) -> Path:
    partial = path.with_name(f".{path.name}.partial")
    if isinstance(figure, charts.Chart):
        data = charts.to_svg(figure).encode("utf-8") if fmt == "svg" else charts.to_pdf(figure)
        partial.write_bytes(data)
    else:
        figure.save(partial, fmt)
    partial.replace(path)
    return path
