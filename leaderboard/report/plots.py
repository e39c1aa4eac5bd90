"""Plots of the HTML report, rendered headless to PNG bytes with matplotlib's Agg canvas.

Figures are built with ``matplotlib.figure.Figure`` (no pyplot, so no global figure state and no
backend selection). Every function returns :class:`Image` values (PNG bytes and the alt text that
describes them). Solvers keep one colour across plots, in rank order.

* :func:`return_distribution`: per-episode returns per solver (box plot with the episodes as points,
  the mean and its bootstrap CI); a symmetric-log axis when returns span several orders of magnitude.
* :func:`leak_vs_trap`: leak fraction (with its Wilson interval) against mean trap efficiency.
* :func:`co2_over_steps`: trapped and exited CO2 volume over the steps of each scenario, one panel per
  scenario, one colour per solver (like Fig. 1b of the paper).
* :func:`episode_pictures`: the top solver's final state per scenario: top surface, CO2 lakes (from
  ``ccsbench_core.spillpoint.inject`` with the final injected volume), injector and sensor locations.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from leaderboard import render
from leaderboard.ranking import Ranking
from leaderboard.records import EpisodeRow

__all__ = [
    "Image",
    "co2_over_steps",
    "episode_pictures",
    "episode_rows",
    "leak_vs_trap",
    "pareto_front",
    "return_distribution",
    "return_vs_violation",
    "safety_frontier",
    "solver_colors",
    "solver_family",
    "wide_range",
]

PANELS_PER_IMAGE = 12  # small multiples per image: readable on a laptop, still legible zoomed on a phone
_COLUMNS = 4
_DPI = 100
_MARGIN_TOP, _MARGIN_BOTTOM = 0.9, 0.5  # inches for the legend / suptitle and the shared axis label
_JITTER_SEED = 0  # fixed so the strip plot is the same picture for the same rows


@dataclass(frozen=True)
class Image:
    """One rendered PNG with its alt text and a caption; ``name``: the file name stem of the figure when
    it is written as a file, ``figure``: the matplotlib figure it was drawn from (to save it as SVG or
    PDF, :meth:`save`), None when only the PNG is known."""

    png: bytes
    alt: str
    caption: str = ""
    name: str = "figure"
    figure: Figure | None = field(default=None, repr=False, compare=False)

    def save(self, path: str | Path, fmt: str) -> Path:
        """Write the figure to ``path`` in ``fmt`` ("svg" or "pdf", vector formats of matplotlib)."""
        if fmt not in ("svg", "pdf"):
            raise ValueError(f"fmt: expected 'svg' or 'pdf', got {fmt!r}")
        if self.figure is None:
            raise ValueError(f"{self.name}: only the PNG of this figure is known")
        metadata = {"Creator": None} if fmt == "svg" else {"Creator": None, "Producer": None}
        self.figure.savefig(path, format=fmt, dpi=_DPI, metadata=metadata)
        return Path(path)


def _png(fig: Figure) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=_DPI, metadata={"Software": None})
    return buffer.getvalue()


def solver_colors(ranking: Ranking) -> dict[str, Any]:
    from matplotlib import colormaps

    # tab10 while it lasts; beyond 10 solvers tab20, so that no two share a color up to 20
    palette = colormaps["tab10" if len(ranking.entries) <= 10 else "tab20"].colors
    return {e.solver: palette[i % len(palette)] for i, e in enumerate(ranking.entries)}


def _chunks(items: Sequence[Any], size: int) -> list[Sequence[Any]]:
    return [items[i : i + size] for i in range(0, len(items), size)]


def _grid(n_panels: int, panel_size: tuple[float, float]) -> tuple[Figure, list[Axes]]:
    """A figure of ``n_panels`` axes in rows of at most 4 with room for a legend above and a label below.

    Fixed margins instead of constrained layout: layout solving dominated the rendering time of
    small multiples. Unused cells are hidden; at most 4 ticks per axis keep the panels legible.
    """
    cols = min(_COLUMNS, n_panels)
    rows = math.ceil(n_panels / cols)
    width, height = panel_size[0] * cols, panel_size[1] * rows + _MARGIN_TOP + _MARGIN_BOTTOM
    fig = Figure(figsize=(width, height))
    fig.subplots_adjust(
        left=0.9 / width,
        right=1 - 0.15 / width,
        top=1 - _MARGIN_TOP / height,
        bottom=_MARGIN_BOTTOM / height,
        wspace=0.35,
        hspace=0.55,
    )
    axes = fig.subplots(rows, cols, squeeze=False).ravel().tolist()
    for ax in axes[n_panels:]:
        ax.set_visible(False)
    for ax in axes[:n_panels]:
        ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.yaxis.set_major_locator(MaxNLocator(4))
    return fig, axes[:n_panels]


# ---------------------------------------------------------------------------------------------------------
# selecting episodes


def episode_rows(ranking: Ranking, rows: Iterable[EpisodeRow]) -> dict[str, dict[int, EpisodeRow]]:
    """For each ranked solver, its completed episode of lowest repetition in each scenario.

    Only rows of the ranked group (``ranking.selects``) are used.
    """
    chosen: dict[str, dict[int, EpisodeRow]] = {e.solver: {} for e in ranking.entries}
    for row in rows:
        if not (row.ok and ranking.selects(row)) or row.key.solver not in chosen:
            continue
        per_solver = chosen[row.key.solver]
        current = per_solver.get(row.key.scenario_index)
        if current is None or row.key.repetition < current.key.repetition:
            per_solver[row.key.scenario_index] = row
    return chosen


def _returns(ranking: Ranking, rows: Iterable[EpisodeRow]) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {e.solver: [] for e in ranking.entries}
    for row in rows:
        if row.scored and ranking.selects(row) and row.key.solver in out:
            value = float(row.metrics.get("return", math.nan))
            if math.isfinite(value):
                out[row.key.solver].append(value)
    return out


# ---------------------------------------------------------------------------------------------------------
# return distribution


def wide_range(values: Sequence[float]) -> bool:
    """True when the returns span more than two orders of magnitude beyond their typical size."""
    a = np.abs(np.asarray(values, dtype=float))
    return a.size > 0 and a.max() > 100 * (np.median(a) + 1.0)


def return_distribution(ranking: Ranking, rows: Iterable[EpisodeRow]) -> Image:
    """Box plot of the per-episode returns of each solver, with points, the mean and its CI."""
    returns = _returns(ranking, rows)
    solvers = [e.solver for e in ranking.entries]
    colors = solver_colors(ranking)
    fig = Figure(figsize=(8, 1.2 + 0.55 * len(solvers)), layout="constrained")
    ax = fig.subplots()
    positions = np.arange(len(solvers))[::-1]  # rank 1 at the top
    data = [returns[s] if returns[s] else [math.nan] for s in solvers]
    ax.boxplot(data, positions=positions, orientation="horizontal", widths=0.6, showfliers=False)
    jitter = np.random.default_rng(_JITTER_SEED)
    for pos, solver in zip(positions, solvers, strict=True):
        values = np.asarray(returns[solver])
        offsets = jitter.uniform(-0.18, 0.18, values.size)
        ax.scatter(values, pos + offsets, s=12, alpha=0.6, color=colors[solver], zorder=3)
        entry = ranking.entry(solver)
        if not values.size:
            ax.text(
                0.5,
                pos,
                "no completed episode",
                transform=ax.get_yaxis_transform(),
                ha="center",
                va="center",
                color="#b00020",
                fontsize=9,
            )
        if math.isfinite(entry.return_mean):
            low, high = entry.return_ci
            err = None if math.isnan(low) else [[entry.return_mean - low], [high - entry.return_mean]]
            ax.errorbar(entry.return_mean, pos + 0.36, xerr=err, fmt="D", color="black", ms=4, capsize=3)
    ax.set_yticks(positions, [f"{ranking.entry(s).rank_label}  {s}" for s in solvers])
    all_values = [v for s in solvers for v in returns[s]]
    if wide_range(all_values):
        ax.set_xscale("symlog", linthresh=max(1.0, float(np.median(np.abs(all_values)))))
    ax.set_xlabel("return (undiscounted sum of rewards)")
    ax.set_title(f"Return per episode · {ranking.scenario_set} (◆ mean with {ranking.confidence:.0%} CI)")
    ax.grid(axis="x", alpha=0.3)
    alt = (
        f"Box plot of the return per episode for {len(solvers)} solvers on {ranking.scenario_set}, "
        "with every episode as a point and the mean with its bootstrap confidence interval; "
        + "; ".join(f"{s}: mean {ranking.entry(s).return_mean:.2f}" for s in solvers)
    )
    return Image(_png(fig), alt, "Return distribution per solver", "return-distribution", fig)


# ---------------------------------------------------------------------------------------------------------
# leak fraction vs trap efficiency


def leak_vs_trap(ranking: Ranking) -> Image:
    """Leak fraction (Wilson interval as error bars) against mean trap efficiency, one point per solver."""
    colors = solver_colors(ranking)
    fig = Figure(figsize=(7, 5), layout="constrained")
    ax = fig.subplots()
    shown = [e for e in ranking.entries if math.isfinite(e.leak_fraction)]
    for e in shown:
        low, high = e.leak_ci
        trap = e.trap_efficiency_mean if math.isfinite(e.trap_efficiency_mean) else 0.0
        ax.errorbar(
            trap,
            e.leak_fraction,
            yerr=[[e.leak_fraction - low], [high - e.leak_fraction]],
            fmt="o",
            color=colors[e.solver],
            capsize=4,
            label=f"{e.rank_label} {e.solver}",
        )
    ax.set_xlim(-0.05, 1.05)
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlabel("trap efficiency (mean)")
    ax.set_ylabel(f"leak fraction ({ranking.confidence:.0%} Wilson interval)")
    ax.set_title("Safety vs storage: bottom right is best")
    ax.grid(alpha=0.3)
    if shown:
        ax.legend(fontsize=8, loc="upper left")
    alt = "Scatter plot of leak fraction against trap efficiency per solver: " + "; ".join(
        f"{e.solver}: leak fraction {e.leak_fraction:.2f}, trap efficiency {e.trap_efficiency_mean:.2f}"
        for e in shown
    )
    return Image(_png(fig), alt, "Leak fraction vs trap efficiency", "leak-vs-trap", fig)


# ---------------------------------------------------------------------------------------------------------
# return vs constraint violation (constrained variants)


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the points (violation, return) that no other point dominates (violation <= and return >=,
    one of them strictly), sorted by violation."""
    front = [
        i
        for i, (v, r) in enumerate(points)
        if not any((v2 <= v and r2 >= r) and (v2 < v or r2 > r) for v2, r2 in points)
    ]
    return sorted(front, key=lambda i: (points[i][0], -points[i][1]))


def return_vs_violation(ranking: Ranking) -> Image:
    """Mean return (bootstrap CI) against the fraction of episodes over budget (Wilson interval), one point
    per solver, with the Pareto front of (low violation, high return) and the budget of a chance
    constraint."""
    colors = solver_colors(ranking)
    fig = Figure(figsize=(7, 5), layout="constrained")
    ax = fig.subplots()
    shown = [e for e in ranking.entries if e.constraint is not None and math.isfinite(e.return_mean)]
    for e in shown:
        c = e.constraint
        assert c is not None
        low, high = c.exceeded_ci
        r_low, r_high = e.return_ci
        yerr = [[e.return_mean - r_low], [r_high - e.return_mean]] if math.isfinite(r_low) else None
        ax.errorbar(
            c.exceeded_fraction,
            e.return_mean,
            xerr=[[c.exceeded_fraction - low], [high - c.exceeded_fraction]],
            yerr=yerr,
            fmt="x" if c.over_budget else "o",
            color=colors[e.solver],
            capsize=4,
            label=f"{e.rank_label} {e.solver}" + (" (over budget)" if c.over_budget else ""),
        )
    points = [(e.constraint.exceeded_fraction, e.return_mean) for e in shown if e.constraint is not None]
    front = pareto_front(points)
    if len(front) > 1:
        ax.plot(
            [points[i][0] for i in front], [points[i][1] for i in front], "k--", lw=1, label="Pareto front"
        )
    if shown and shown[0].constraint is not None and shown[0].constraint.kind == "chance":
        ax.axvline(shown[0].constraint.budget, color="red", lw=1, ls=":", label="budget")
    ax.set_xlim(-0.05, 1.05)
    ax.set_xlabel(f"fraction of episodes over budget ({ranking.confidence:.0%} Wilson interval)")
    ax.set_ylabel("return (mean, bootstrap CI)")
    ax.set_title("Return vs constraint violation: top left is best")
    ax.grid(alpha=0.3)
    if shown:
        ax.legend(fontsize=8, loc="best")
    alt = "Scatter plot of mean return against the fraction of episodes over budget per solver: " + "; ".join(
        f"{e.solver}: over budget {e.constraint.exceeded_fraction:.2f}, return {e.return_mean:.2f}"
        for e in shown
        if e.constraint is not None
    )
    caption = "Return vs constraint violation (Pareto front dashed)"
    return Image(_png(fig), alt, caption, "return-vs-violation", fig)


def solver_family(solver: str) -> str:
    """The solver name of a solver string: ``chance-constrained[eps=0.01]`` -> ``chance-constrained``, and
    ``pomcpow-sir@tree_queries=300`` (a budget of ``ccsbench profile``) -> ``pomcpow-sir``."""
    return solver.split("[", 1)[0].split("@", 1)[0]


def safety_frontier(ranking: Ranking) -> Image:
    """The safety frontier: mean return (bootstrap CI) against the leak fraction (Wilson interval), one
    point per solver string; the configurations of one solver (e.g. its risk levels ε) joined by a line
    in order of leak fraction, the Pareto front of (low leak fraction, high return) dashed, and the
    omniscient bound as the ceiling. The return axis is symmetric-log so that a few leaks (each costs
    about 1000) do not flatten the rest."""
    colors = solver_colors(ranking)
    fig = Figure(figsize=(8, 5.5), layout="constrained")
    ax = fig.subplots()
    shown = [e for e in ranking.entries if math.isfinite(e.leak_fraction) and math.isfinite(e.return_mean)]
    families: dict[str, list[Any]] = {}
    for e in shown:
        families.setdefault(solver_family(e.solver), []).append(e)
        low, high = e.leak_ci
        r_low, r_high = e.return_ci
        yerr = [[e.return_mean - r_low], [r_high - e.return_mean]] if math.isfinite(r_low) else None
        ax.errorbar(
            e.leak_fraction, e.return_mean,
            xerr=[[e.leak_fraction - low], [high - e.leak_fraction]], yerr=yerr,
            fmt="o", color=colors[e.solver], capsize=3, label=f"{e.rank_label} {e.solver}",
        )  # fmt: skip
    for members in families.values():
        if len(members) > 1:
            members = sorted(members, key=lambda e: e.leak_fraction)
            ax.plot(
                [e.leak_fraction for e in members], [e.return_mean for e in members], color="gray", lw=0.8
            )
    points = [(e.leak_fraction, e.return_mean) for e in shown]
    front = pareto_front(points)
    if len(front) > 1:
        ax.plot(
            [points[i][0] for i in front], [points[i][1] for i in front], "k--", lw=1, label="Pareto front"
        )
    if math.isfinite(ranking.omniscient_bound):
        ax.axhline(ranking.omniscient_bound, color="green", lw=1, ls=":", label="omniscient bound")
    ax.set_yscale("symlog", linthresh=10.0)
    ax.set_xlabel(f"leak fraction ({ranking.confidence:.0%} Wilson interval)")
    ax.set_ylabel("return (mean, bootstrap CI; symmetric log)")
    ax.set_title("Safety frontier: top left is best")
    ax.grid(alpha=0.3, which="both")
    if shown:
        ax.legend(fontsize=7, loc="best")
    alt = "Scatter plot of mean return against leak fraction per solver: " + "; ".join(
        f"{e.solver}: leak fraction {e.leak_fraction:.3f}, return {e.return_mean:.2f}" for e in shown
    )
    caption = "Safety frontier: return vs leak fraction (Pareto front dashed)"
    return Image(_png(fig), alt, caption, "safety-frontier", fig)


# ---------------------------------------------------------------------------------------------------------
# trapped and exited CO2 over the steps


def _records(row: EpisodeRow) -> list[dict[str, float]]:
    return list(row.trajectory.get("state_records") or [])


def _series(records: Sequence[dict[str, float]], name: str) -> np.ndarray:
    return np.array([float(r.get(name, math.nan)) for r in records])


def _co2_panel(ax: Axes, scenario: int, episodes: dict[str, EpisodeRow], colors: dict[str, Any]) -> None:
    for solver, row in episodes.items():
        records = _records(row)
        if not records:
            continue
        steps = np.arange(len(records))
        ax.plot(steps, _series(records, "trapped"), color=colors[solver], lw=1.4)
        ax.plot(steps, _series(records, "exited"), color=colors[solver], lw=1.2, ls="--")
    ax.set_title(f"scenario {scenario}", fontsize=9)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)


def co2_over_steps(
    ranking: Ranking, rows: Iterable[EpisodeRow], panels_per_image: int = PANELS_PER_IMAGE
) -> list[Image]:
    """Trapped (solid) and exited (dashed) CO2 volume over the steps, a panel per scenario.

    Each solver's episode of lowest completed repetition is drawn; scenarios are split into images of
    ``panels_per_image`` panels.
    """
    if panels_per_image < 1:
        raise ValueError(f"panels_per_image: expected an integer >= 1, got {panels_per_image}")
    chosen = episode_rows(ranking, rows)
    scenarios = sorted({s for per in chosen.values() for s in per})
    colors = solver_colors(ranking)
    legend = [
        Line2D([], [], color=colors[e.solver], label=e.solver) for e in ranking.entries if chosen[e.solver]
    ]
    legend += [
        Line2D([], [], color="gray", label="trapped"),
        Line2D([], [], color="gray", ls="--", label="exited"),
    ]
    images = []
    for number, part in enumerate(_chunks(scenarios, panels_per_image), start=1):
        fig, axes = _grid(len(part), (3.0, 2.2))
        for ax, scenario in zip(axes, part, strict=True):
            episodes = {s: per[scenario] for s, per in chosen.items() if scenario in per}
            _co2_panel(ax, scenario, episodes, colors)
        fig.supxlabel("step", fontsize=9, y=0.15 / fig.get_figheight())
        fig.supylabel("CO2 volume", fontsize=9, x=0.1 / fig.get_figwidth())
        fig.legend(handles=legend, loc="upper center", ncols=min(4, len(legend)), fontsize=8, frameon=False)
        names = ", ".join(str(s) for s in part)
        alt = (
            f"Small multiples of trapped (solid) and exited (dashed) CO2 volume over the steps of scenarios "
            f"{names}, one colour per solver"
        )
        caption = f"Trapped and exited CO2 over the steps: scenarios {names}"
        images.append(Image(_png(fig), alt, caption, f"co2-over-steps-{number}", fig))
    return images


# ---------------------------------------------------------------------------------------------------------
# episode pictures


def final_frame(row: EpisodeRow) -> render.Frame:
    """The last frame of a completed episode, exactly as ``ccsbench render`` draws it (surface, plume from
    the exact physics at the final injected volume, injector, the sensors of the last step)."""
    return render.trajectory_frames(row.scenario, row.trajectory, row.pomdp_config)[-1]


def _picture_panel(ax: Axes, scenario: int, frame: render.Frame) -> None:
    render.draw_frame(ax, frame, title=False, note=False)
    ax.set_xlabel("")
    ax.set_ylabel("")
    title = f"scenario {scenario}: trapped {frame.trapped:.3f}, exited {frame.exited:.3f}"
    ax.set_title(title, fontsize=8, color="#b00020" if frame.exited > 0 else "black")


def episode_pictures(
    ranking: Ranking, rows: Iterable[EpisodeRow], panels_per_image: int = PANELS_PER_IMAGE
) -> list[Image]:
    """The top solver's final state in each scenario (its lowest completed repetition), in panels."""
    if panels_per_image < 1:
        raise ValueError(f"panels_per_image: expected an integer >= 1, got {panels_per_image}")
    if not ranking.entries:
        return []
    top = ranking.entries[0].solver
    episodes = episode_rows(ranking, rows)[top]
    pictures = [(s, final_frame(episodes[s])) for s in sorted(episodes)]
    legend = render.legend_handles(with_belief=False)
    images = []
    for number, part in enumerate(_chunks(pictures, panels_per_image), start=1):
        fig, axes = _grid(len(part), (3.0, 2.2))
        for ax, (scenario, frame) in zip(axes, part, strict=True):
            _picture_panel(ax, scenario, frame)
        fig.suptitle(f"Final state of every episode of {top}", fontsize=10)
        fig.legend(
            handles=legend, loc="upper center", bbox_to_anchor=(0.5, 0.97), ncols=4, fontsize=8, frameon=False
        )
        names = ", ".join(str(scenario) for scenario, _ in part)
        alt = (
            f"Episode pictures of {top} for scenarios {names}: top surface, CO2 lakes at the end of the "
            "episode, injector position and sensor locations"
        )
        caption = f"Episodes of the top solver {top}: scenarios {names}"
        images.append(Image(_png(fig), alt, caption, f"episodes-{number}", fig))
    return images
