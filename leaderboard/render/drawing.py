"""Drawing frames headless (matplotlib Agg): one figure per frame, PNG and GIF files, RGB arrays."""

from __future__ import annotations

import io
import math
from collections.abc import Hashable, Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ccsbench_core import spillpoint
from ccsbench_core.ccs import (
    Drill,
    Inject,
    Observe,
    Stop,
)
from leaderboard.render.frames import (
    BELIEF_COLOR,
    CO2_COLOR,
    DPI,
    MAX_BELIEF_SURFACES,
    SENSOR_COLOR,
    SURFACE_COLOR,
    TRUTH_COLOR,
    Frame,
)

__all__ = [
    "describe_action",
    "draw_frame",
    "figure_png",
    "figure_rgb",
    "frame_figure",
    "frame_rgb",
    "legend_handles",
    "write_gif",
    "write_png_frames",
]


def describe_action(action: Hashable | None) -> str:
    """Short text of a CCS action ("drill 0.5", "inject 0.07", "observe 7 sensors", "stop")."""
    if action is None:
        return "start"
    if isinstance(action, Drill):
        return f"drill {action.x:g}"
    if isinstance(action, Inject):
        return f"inject {action.rate:g}"
    if isinstance(action, Observe):
        return f"observe {len(action.locations)} sensors"
    if isinstance(action, Stop):
        return "stop"
    return repr(action)


def _belief_rows(belief: np.ndarray, limit: int) -> np.ndarray:
    """At most ``limit`` distinct θ rows, in their first-seen order (belief particles often repeat)."""
    rows = np.atleast_2d(np.asarray(belief, dtype=float))
    _, first = np.unique(rows, axis=0, return_index=True)
    return rows[np.sort(first)[:limit]]


def _draw_surfaces(ax: Axes, x: np.ndarray, theta: np.ndarray, limit: int = MAX_BELIEF_SURFACES) -> int:
    """Faint surfaces of belief particles; returns how many distinct ones were drawn."""
    rows = _belief_rows(theta, limit)
    if rows.shape[0] == 0:
        return 0
    surfaces = spillpoint.paper_surfaces(rows[:, :3], x)
    alpha = float(np.clip(4.0 / rows.shape[0], 0.04, 0.5))
    for h in surfaces:
        ax.plot(x, h, color=BELIEF_COLOR, lw=0.8, alpha=alpha, zorder=1)
    return rows.shape[0]


def _draw_plume(ax: Axes, x: np.ndarray, h: np.ndarray, plume: spillpoint.Plume) -> None:
    """Fill each lake between its contact level and the surface above it."""
    for lake in plume.lakes:
        inside = x[(x > lake.x_left) & (x < lake.x_right)]
        xs = np.concatenate(([lake.x_left], inside, [lake.x_right]))
        hs = np.interp(xs, x, h)
        ax.fill_between(
            xs, lake.level, hs, where=hs >= lake.level, color=CO2_COLOR, alpha=0.85, lw=0, zorder=3
        )


def _draw_injector(ax: Axes, x: np.ndarray, h: np.ndarray, x_inj: float, top: float) -> None:
    surface = float(np.interp(x_inj, x, h))
    ax.vlines(x_inj, surface, top, color=TRUTH_COLOR, lw=1.6, zorder=4)
    ax.plot(x_inj, surface, marker="v", color=TRUTH_COLOR, ms=6, zorder=5)


def _draw_sensors(
    ax: Axes, x: np.ndarray, h: np.ndarray, sensors: Sequence[tuple[float, float, float]]
) -> None:
    """A marker per sensor on the surface; where CO2 was measured, a bar of the measured column."""
    for loc, height, thick in sensors:
        ax.plot(loc, float(np.interp(loc, x, h)), "o", mfc="none", color=SENSOR_COLOR, ms=6, zorder=6)
        if thick > 0.0 or height != 0.0:
            ax.vlines(loc, height - thick, height, color=SENSOR_COLOR, lw=3.0, zorder=6)


def _limits(h: np.ndarray) -> tuple[float, float, float]:
    low, top = float(h.min()), float(h.max())
    span = (top - low) or 1.0
    return low - 0.08 * span, top + 0.25 * span, top + 0.18 * span


def draw_frame(ax: Axes, frame: Frame, title: bool = True, note: bool = True) -> None:
    """Draw ``frame`` into ``ax``: belief surfaces, top surface, CO2, injector, sensors, a title and
    (``note``) the count of distinct belief particles."""
    x, h = frame.x, frame.h
    ymin, ymax, well_top = _limits(h)
    drawn = _draw_surfaces(ax, x, frame.belief) if frame.belief is not None else 0
    ax.plot(x, h, color=SURFACE_COLOR, lw=1.8, zorder=2)
    if frame.plume is not None:
        _draw_plume(ax, x, h, frame.plume)
    if frame.x_inj is not None:
        _draw_injector(ax, x, h, frame.x_inj, well_top)
    _draw_sensors(ax, x, h, frame.sensors)
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(ymin, ymax)
    ax.set_xlabel("x", fontsize=8)
    ax.set_ylabel("top surface height", fontsize=8)
    ax.tick_params(labelsize=7)
    if title:
        reward = "" if frame.reward is None else f", reward {frame.reward:+.2f}"
        ax.set_title(f"step {frame.step}: {describe_action(frame.action)}{reward}", fontsize=9, loc="left")
        color = "#b00020" if frame.exited > 0 else TRUTH_COLOR
        ax.set_title(
            f"trapped {frame.trapped:.4f}  exited {frame.exited:.4f}", fontsize=8, loc="right", color=color
        )
    if drawn and note:
        ax.text(
            0.01, 0.02, f"{frame.belief_label}: {drawn} distinct particles", transform=ax.transAxes,
            fontsize=7, color=BELIEF_COLOR,
        )  # fmt: skip


def legend_handles(with_belief: bool) -> list[Line2D]:
    """Legend entries of :func:`draw_frame` (top surface, CO2, injector, sensor, belief particles)."""
    handles = [
        Line2D([], [], color=SURFACE_COLOR, lw=1.8, label="top surface"),
        Line2D([], [], color=CO2_COLOR, lw=6, label="CO2"),
        Line2D([], [], color=TRUTH_COLOR, marker="v", ls="-", label="injector"),
        Line2D([], [], color=SENSOR_COLOR, marker="o", mfc="none", ls="none", label="sensor"),
    ]
    if with_belief:
        handles.append(Line2D([], [], color=BELIEF_COLOR, alpha=0.6, label="belief particles"))
    return handles


def frame_figure(frame: Frame, size: tuple[float, float] = (7.0, 3.6)) -> Figure:
    """A figure holding one frame and the legend."""
    fig = Figure(figsize=size, layout="constrained")
    ax = fig.subplots()
    draw_frame(ax, frame)
    handles = legend_handles(frame.belief is not None)
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=7, frameon=False)
    return fig


def figure_rgb(fig: Figure) -> np.ndarray:
    """The figure rendered by Agg as an (H, W, 3) uint8 array."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()


def figure_png(fig: Figure) -> bytes:
    """The figure as PNG bytes (no timestamp metadata, so the same figure gives the same bytes)."""
    buffer = io.BytesIO()
    FigureCanvasAgg(fig)
    fig.savefig(buffer, format="png", dpi=DPI, metadata={"Software": None})
    return buffer.getvalue()


def frame_rgb(frame: Frame, size: tuple[float, float] = (7.0, 3.6)) -> np.ndarray:
    """One frame as an (H, W, 3) uint8 image."""
    fig = frame_figure(frame, size)
    fig.set_dpi(DPI)
    return figure_rgb(fig)


def write_png_frames(frames: Sequence[Frame], out: str | Path) -> list[Path]:
    """One PNG per frame: ``out`` = "dir/name.png" writes dir/name-000.png, dir/name-001.png, ..."""
    out = Path(out)
    if not frames:
        raise ValueError("frames: expected at least one frame")
    digits = max(3, len(str(len(frames) - 1)))
    paths = []
    for frame in frames:
        path = out.with_name(f"{out.stem}-{frame.step:0{digits}d}{out.suffix or '.png'}")
        path.write_bytes(figure_png(frame_figure(frame)))
        paths.append(path)
    return paths


def write_gif(frames: Sequence[Frame], out: str | Path, fps: float = 2.0) -> Path:
    """An animated GIF of the frames (looping; the last frame held three times as long)."""
    from PIL import Image  # matplotlib depends on Pillow, so it is always there

    if not frames:
        raise ValueError("frames: expected at least one frame")
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps: expected a number > 0, got {fps!r}")
    images = [Image.fromarray(frame_rgb(f)) for f in frames]
    duration = [round(1000 / fps)] * len(images)
    duration[-1] *= 3
    out = Path(out)
    images[0].save(out, save_all=True, append_images=images[1:], duration=duration, loop=0, optimize=False)
    return out
