"""Pictures of the CCS POMDP, drawn headless with matplotlib's Agg canvas (no pyplot, no display).

* **Reservoir frames** (like Fig. 1a of Corso et al. 2022 and the original package's animation): per step
  the top surface h(x), the CO2 lakes (the exact plume of :mod:`ccsbench_core.spillpoint` for the
  cumulative injected volume), the injector, the sensors read at that step (measured top height and CO2
  column) and, faintly, the surfaces of belief particles. :func:`episode_frames` builds them from a
  simulated :class:`~ccsbench_core.simulate.Episode`, :func:`trajectory_frames` from a stored trajectory
  (the JSON of a leaderboard row); :func:`write_gif` and :func:`write_png_frames` save them.
* **Trapped and exited curves** (like Fig. 1b): :func:`co2_curves_figure`, cumulative trapped and exited
  CO2 volume over the steps of one or more episodes.
* **Belief comparison** (like Fig. 2): :func:`belief_comparison_figure`, the bootstrap ("basic") filter
  against the SIR filter after 0, 1 and 3 sensor observations, with the same number of particles.

``ccsbench render`` (:func:`main`) plays one leaderboard episode in-process and writes these pictures.

The plume of frame t is ``FillCurve(x, h(θ), x_inj).plume(V_t, ρ)`` with V_t the injected volume after
step t: the transition is deterministic given θ, so the frames need no replay of the noisy observations.
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import math
import sys
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ccsbench_core import spillpoint
from ccsbench_core.agent import Agent
from ccsbench_core.ccs import (
    CCSConfig,
    CCSObservation,
    CCSState,
    Drill,
    Inject,
    Observe,
    SpillpointPOMDP,
    Stop,
    decode_action,
    decode_observation,
)

__all__ = [
    "BeliefPanel",
    "BeliefRecorder",
    "Frame",
    "RenderedEpisode",
    "add_arguments",
    "belief_comparison",
    "belief_comparison_figure",
    "co2_curves_figure",
    "comparison_program",
    "describe_action",
    "draw_frame",
    "episode_frames",
    "figure_png",
    "figure_rgb",
    "frame_figure",
    "frame_rgb",
    "main",
    "observer_beliefs",
    "play",
    "trajectory_frames",
    "write_gif",
    "write_pictures",
    "write_png_frames",
]

#: Colours shared by every picture (and the legend).
SURFACE_COLOR = "#3d3d3d"
CO2_COLOR = "#2a9d8f"
BELIEF_COLOR = "#5a6fb0"
SENSOR_COLOR = "#e76f51"
TRUTH_COLOR = "black"
DPI = 100
#: Belief particles drawn per frame at most (the highest-weight distinct ones).
MAX_BELIEF_SURFACES = 120


# ---------------------------------------------------------------------------------------------------------
# frames


@dataclass(frozen=True)
class Frame:
    """What one reservoir picture shows: the state after ``step`` actions.

    ``action``, ``reward`` and ``observation`` belong to the step that led here (None for frame 0);
    ``belief`` holds θ rows (lobe, center, elev, porosity) of belief particles, or None.
    """

    step: int
    params: tuple[float, float, float, float]
    x: np.ndarray
    h: np.ndarray
    x_inj: float | None
    injected: float
    plume: spillpoint.Plume | None
    action: Hashable | None = None
    reward: float | None = None
    observation: CCSObservation | None = None
    belief: np.ndarray | None = None
    belief_label: str = ""

    @property
    def trapped(self) -> float:
        return self.plume.trapped if self.plume is not None else 0.0

    @property
    def exited(self) -> float:
        return self.plume.exited if self.plume is not None else 0.0

    @property
    def sensors(self) -> tuple[tuple[float, float, float], ...]:
        """(location, measured top height, measured thickness) of the sensors read at this step."""
        if not isinstance(self.action, Observe) or self.observation is None:
            return ()
        return tuple(
            (loc, height, thick)
            for loc, (height, thick) in zip(self.action.locations, self.observation.sensors, strict=True)
        )


def _frames(
    pomdp: SpillpointPOMDP,
    params: Sequence[float],
    actions: Sequence[Hashable],
    observations: Sequence[Any],
    rewards: Sequence[float],
    injected: Sequence[float],
    beliefs: Sequence[np.ndarray | None] | None,
    belief_label: str,
) -> list[Frame]:
    if len(injected) != len(actions) + 1:
        raise ValueError(
            f"injected: expected {len(actions) + 1} volumes (one per frame), got {len(injected)}"
        )
    if beliefs is not None and len(beliefs) != len(actions) + 1:
        raise ValueError(f"beliefs: expected {len(actions) + 1} entries (one per frame), got {len(beliefs)}")
    theta = tuple(float(v) for v in params)
    h = pomdp.surface(theta)
    frames, x_inj = [], None
    for t in range(len(actions) + 1):
        action = actions[t - 1] if t > 0 else None
        if isinstance(action, Drill):
            x_inj = action.x
        plume = None
        if x_inj is not None:
            plume = pomdp.fill_curve(theta, x_inj).plume(float(injected[t]), theta[3])
        frames.append(
            Frame(
                step=t,
                params=theta,
                x=pomdp.x,
                h=h,
                x_inj=x_inj,
                injected=float(injected[t]),
                plume=plume,
                action=action,
                reward=float(rewards[t - 1]) if t > 0 else None,
                observation=observations[t - 1] if t > 0 else None,
                belief=None if beliefs is None else beliefs[t],
                belief_label=belief_label,
            )
        )
    return frames


def episode_frames(
    pomdp: SpillpointPOMDP,
    initial_state: CCSState,
    episode: Any,
    beliefs: Sequence[np.ndarray | None] | None = None,
    belief_label: str = "belief",
) -> list[Frame]:
    """Frames 0..T of a simulated episode (T = its steps); ``beliefs[t]`` are θ rows for frame t."""
    records = list(episode.state_records)
    if not records:
        raise ValueError("episode: expected state records (simulate records them for the CCS POMDP)")
    injected = [r["injected"] for r in records]
    return _frames(
        pomdp, initial_state.params, episode.actions, episode.observations, episode.rewards, injected,
        beliefs, belief_label,
    )  # fmt: skip


def trajectory_frames(
    scenario: Mapping[str, float],
    trajectory: Mapping[str, Any],
    config: CCSConfig | Mapping[str, Any] | None = None,
) -> list[Frame]:
    """Frames of a stored episode: ``scenario`` = {lobe, center, elev, porosity}, ``trajectory`` = the JSON
    of :meth:`~ccsbench_core.simulate.Episode.to_json_dict` (as a leaderboard row keeps it).

    ``config``: the POMDP configuration (a CCSConfig, or a row's ``pomdp_config`` dict whose ``grid_nodes``
    is used); default the paper's.
    """
    if isinstance(config, Mapping):
        nodes = int(config.get("grid_nodes", spillpoint.DEFAULT_GRID.shape[0]))
        config = CCSConfig(grid_nodes=nodes)
    pomdp = SpillpointPOMDP(config)
    params = [float(scenario[name]) for name in SpillpointPOMDP.param_names]
    actions = [decode_action(a) for a in trajectory.get("actions", ())]
    observations = [decode_observation(o) for o in trajectory.get("observations", ())]
    rewards = [float(r) for r in trajectory.get("rewards", ())]
    records = trajectory.get("state_records") or []
    injected = [float(r["injected"]) for r in records]
    return _frames(pomdp, params, actions, observations, rewards, injected, None, "")


# ---------------------------------------------------------------------------------------------------------
# drawing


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


# ---------------------------------------------------------------------------------------------------------
# trapped / exited curves (Fig. 1b)


def co2_curves_figure(
    episodes: Mapping[str, Sequence[Mapping[str, float]]],
    capacity: float | None = None,
    size: tuple[float, float] = (7.0, 4.2),
) -> Figure:
    """Trapped (top panel) and exited (bottom panel) CO2 volume over the steps, one line per episode.

    ``episodes`` maps a label to the per-step state records (s_0 first, each with ``trapped`` and
    ``exited``); ``capacity``, when given, is drawn as the storage capacity at the injector.
    """
    if not episodes:
        raise ValueError("episodes: expected at least one labelled list of state records")
    fig = Figure(figsize=size, layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)
    from matplotlib import colormaps

    palette = colormaps["tab10"].colors
    for i, (label, records) in enumerate(episodes.items()):
        steps = np.arange(len(records))
        color = palette[i % len(palette)]
        top.step(steps, [r["trapped"] for r in records], where="post", color=color, lw=1.6, label=label)
        bottom.step(steps, [r["exited"] for r in records], where="post", color=color, lw=1.6, label=label)
    if capacity is not None:
        top.axhline(capacity, color="gray", ls=":", lw=1.2, label="capacity at injector")
    top.set_title("Trapped CO2", fontsize=9)
    bottom.set_title("Exited CO2", fontsize=9)
    top.set_ylabel("volume", fontsize=8)
    bottom.set_ylabel("volume", fontsize=8)
    bottom.set_xlabel("step", fontsize=8)
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
    top.legend(fontsize=7, loc="upper left")
    return fig


# ---------------------------------------------------------------------------------------------------------
# belief comparison (Fig. 2)


@dataclass(frozen=True)
class BeliefPanel:
    """One panel of the belief comparison: a filter's θ particles after ``observations`` sensor reads."""

    filter_name: str
    observations: int
    frame: Frame
    n_unique: int
    n_particles: int


def comparison_program(config: CCSConfig, n_observations: int) -> list[Hashable]:
    """Drill at the middle drill location, then (inject at the lowest rate, observe with the largest sensor
    configuration) ``n_observations`` times, after a first injection: the actions behind the comparison."""
    drill = config.drill_locations[len(config.drill_locations) // 2]
    inject = Inject(min(config.injection_rates))
    sensors = max(config.observation_configurations, key=len)
    program: list[Hashable] = [Drill(drill), inject]
    for _ in range(n_observations):
        program += [Observe(sensors), inject]
    return program[:-1] if n_observations else program


def belief_comparison(
    pomdp: SpillpointPOMDP,
    truth: CCSState,
    rng: np.random.Generator,
    filters: Mapping[str, Any],
    after: Sequence[int] = (0, 1, 3),
) -> list[BeliefPanel]:
    """Run every filter along :func:`comparison_program` on ``truth`` and keep its belief after each
    count of sensor observations in ``after``.

    The observations come from ``pomdp.gen`` with ``rng``; every filter sees the same ones. Each filter
    (``initial_belief(rng)``, ``update(belief, a, o, rng)``) gets its own generator spawned from ``rng``.
    """
    if not after or any(not isinstance(n, int) or n < 0 for n in after):
        raise ValueError(f"after: expected counts of observations >= 0, got {after!r}")
    program = comparison_program(pomdp.config, max(after))
    history, state = [], truth
    for action in program:
        state, observation, reward = pomdp.gen(state, action, rng)
        history.append((action, observation, reward, state))
    seeds = rng.spawn(len(filters))
    panels = []
    for (name, updater), child in zip(filters.items(), seeds, strict=True):
        panels += _filter_panels(pomdp, truth, name, updater, history, after, child)
    return panels


def _filter_panels(
    pomdp: SpillpointPOMDP,
    truth: CCSState,
    name: str,
    updater: Any,
    history: list[tuple[Hashable, CCSObservation, float, CCSState]],
    after: Sequence[int],
    rng: np.random.Generator,
) -> list[BeliefPanel]:
    belief = updater.initial_belief(rng)
    panels, seen = [], 0
    for i, (action, observation, _, _) in enumerate(history):
        belief = updater.update(belief, action, observation, rng)
        seen += isinstance(action, Observe)
        # 0 observations: after the drill and the first injection; n > 0: right after the n-th Observe
        here = (seen == 0 and i == 1) or (seen > 0 and isinstance(action, Observe))
        if here and seen in after:
            panels.append(_panel(pomdp, truth, name, belief, history[: i + 1], seen))
    return panels


def _panel(
    pomdp: SpillpointPOMDP,
    truth: CCSState,
    name: str,
    belief: Any,
    history: list[tuple[Hashable, CCSObservation, float, CCSState]],
    seen: int,
) -> BeliefPanel:
    actions, observations, rewards, states = (list(column) for column in zip(*history, strict=True))
    injected = [0.0] + [s.injected for s in states]
    theta = np.stack([pomdp.state_params(s) for s in belief.particles])
    frame = _frames(pomdp, truth.params, actions, observations, rewards, injected, None, name)[-1]
    frame = dataclasses.replace(frame, belief=theta, belief_label=name)
    return BeliefPanel(name, seen, frame, belief.n_unique, len(belief))


def belief_comparison_figure(
    pomdp: SpillpointPOMDP,
    truth: CCSState,
    rng: np.random.Generator,
    n_particles: int = 200,
    after: Sequence[int] = (0, 1, 3),
    sir_cpu_seconds: float = 10.0,
) -> Figure:
    """Fig. 2 of the paper: bootstrap ("basic", left) vs SIR (right) with ``n_particles`` each, one row per
    count of sensor observations in ``after``; each panel shows the true surface and plume, the sensors of
    the last observation and the particles' surfaces."""
    from ccsbench_core.beliefs import BootstrapFilter, SIRFilter

    filters = {
        "basic": BootstrapFilter(pomdp, n_particles=n_particles),
        "SIR": SIRFilter(pomdp, n_particles=n_particles, max_cpu_seconds=sir_cpu_seconds),
    }
    panels = belief_comparison(pomdp, truth, rng, filters, after)
    rows = sorted({p.observations for p in panels})
    fig = Figure(figsize=(10.0, 2.9 * len(rows) + 0.6), layout="constrained")
    axes = fig.subplots(len(rows), len(filters), squeeze=False, sharex=True)
    for panel in panels:
        ax = axes[rows.index(panel.observations), list(filters).index(panel.filter_name)]
        draw_frame(ax, panel.frame, title=False, note=False)
        noun = "observation" if panel.observations == 1 else "observations"
        ax.set_title(
            f"{panel.filter_name}: after {panel.observations} {noun} "
            f"({panel.n_unique} distinct of {panel.n_particles} particles)",
            fontsize=9,
        )
    fig.legend(handles=legend_handles(True), loc="outside lower center", ncols=5, fontsize=8)
    return fig


# ---------------------------------------------------------------------------------------------------------
# ccsbench render


class BeliefRecorder(Agent):
    """Forwards to an agent and keeps, per frame t, the θ rows of the agent's own particle belief when
    the agent exposes a ``belief`` (a :class:`~ccsbench_core.beliefs.ParticleBelief`) that has seen exactly
    the first t observations."""

    def __init__(self, agent: Agent, pomdp: SpillpointPOMDP) -> None:
        self.inner = agent
        self.pomdp = pomdp
        self.beliefs: dict[int, np.ndarray] = {}
        self._snapshot()

    def _snapshot(self) -> None:
        belief = getattr(self.inner, "belief", None)
        particles = getattr(belief, "particles", None)
        history = getattr(belief, "history", None)
        if particles and history is not None and len(history) not in self.beliefs:
            self.beliefs[len(history)] = np.stack([self.pomdp.state_params(s) for s in particles])

    def act(self) -> Hashable:
        action = self.inner.act()
        self._snapshot()  # lazy agents update their belief inside act()
        return action

    def observe(self, action: Hashable, observation: Hashable) -> None:
        self.inner.observe(action, observation)
        self._snapshot()

    @property
    def info(self) -> dict[str, Any]:
        return self.inner.info


def observer_beliefs(
    pomdp: SpillpointPOMDP, episode: Any, rng: np.random.Generator, n_particles: int, cpu_seconds: float
) -> list[np.ndarray]:
    """θ rows of an SIR filter fed the episode's (action, observation) pairs: one belief per frame."""
    from ccsbench_core.beliefs import SIRFilter

    sir = SIRFilter(pomdp, n_particles=n_particles, max_cpu_seconds=cpu_seconds)
    belief = sir.initial_belief(rng)
    out = [np.stack([pomdp.state_params(s) for s in belief.particles])]
    for action, observation in zip(episode.actions, episode.observations, strict=True):
        belief = sir.update(belief, action, observation, rng)
        out.append(np.stack([pomdp.state_params(s) for s in belief.particles]))
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``ccsbench render``."""
    parser.add_argument(
        "--solver", required=True, metavar="NAME[params]", help="solver string, e.g. 'random'"
    )
    parser.add_argument(
        "--scenarios", default="paper-v1", help="scenario set id or .json path (default paper-v1)"
    )
    parser.add_argument(
        "--scenario", type=int, default=0, metavar="K", help="scenario index in the set (default 0)"
    )
    parser.add_argument(
        "--repetition", type=int, default=0, help="repetition index for the seeds (default 0)"
    )
    parser.add_argument(
        "--db", type=Path, default=None,
        help="replay the episode of this results database (its secret seeds); default: the public seeds",
    )  # fmt: skip
    parser.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="FILE",
        help="FILE.gif: animation; FILE.png: one PNG per step",
    )
    parser.add_argument(
        "--step", type=int, default=None, help="with a .png: write only this step's frame to FILE"
    )
    parser.add_argument(
        "--curves", type=Path, default=None, metavar="FILE.png", help="also write Fig. 1b curves"
    )
    parser.add_argument(
        "--beliefs", type=Path, default=None, metavar="FILE.png",
        help="also write the basic-vs-SIR belief comparison (Fig. 2) on this scenario's truth",
    )  # fmt: skip
    parser.add_argument(
        "--belief", choices=("auto", "agent", "sir", "none"), default="auto",
        help="belief particles in the frames: the agent's own (if it exposes one), an SIR filter fed the "
        "episode's observations, none; auto: the agent's, else sir",
    )  # fmt: skip
    parser.add_argument(
        "--particles", type=int, default=100, help="particles of the SIR belief (default 100)"
    )
    parser.add_argument("--fps", type=float, default=2.0, help="frames per second of the GIF (default 2)")
    parser.add_argument(
        "--tree-queries", type=int, default=None, help="planning budget: tree queries per decision"
    )
    parser.add_argument(
        "--cpu-seconds", type=float, default=None, help="planning budget: CPU seconds per decision"
    )


@dataclass
class RenderedEpisode:
    """An episode played for pictures: the POMDP, the truth, the episode and its frames."""

    pomdp: SpillpointPOMDP
    truth: CCSState
    episode: Any
    frames: list[Frame]
    extra_rng: np.random.Generator


def play(
    solver: str,
    scenarios: str,
    scenario: int,
    repetition: int = 0,
    budget: Mapping[str, Any] | None = None,
    belief: str = "auto",
    particles: int = 100,
    registry: Any = None,
    db: str | Path | None = None,
) -> RenderedEpisode:
    """Play episode (``scenario``, ``repetition``) of a scenario set in-process.

    Seeds: with ``db`` (a results store), the store's seeds of that episode (``ccsbench_core.episode``), so
    the actions, observations and rewards equal the stored episode's for a deterministic solver; without,
    the scenario set's public seeds (``ScenarioSet.public_seeds``). A third stream drives the SIR observer
    belief and the belief comparison.
    """
    from ccsbench_core.agent import Budget
    from ccsbench_core.plugins import discover, parse_solver
    from ccsbench_core.scenarios import resolve
    from ccsbench_core.simulate import simulate

    if belief not in ("auto", "agent", "sir", "none"):
        raise ValueError(f"belief: expected one of auto, agent, sir, none, got {belief!r}")
    if isinstance(particles, bool) or not isinstance(particles, int) or particles < 1:
        raise ValueError(f"--particles: expected an integer >= 1, got {particles!r}")
    scenario_set = resolve(scenarios)
    if not 0 <= scenario < len(scenario_set):
        raise ValueError(f"--scenario: expected an index in [0, {len(scenario_set) - 1}], got {scenario}")
    env_rng, agent_rng, extra_rng = _streams(scenario_set, scenario, repetition, db)
    pomdp = SpillpointPOMDP(scenario_set.config)
    name, overrides = parse_solver(solver)
    spec = (registry or discover()).spec(name)
    # the agent plans on its own POMDP instance, as in the leaderboard's agent process
    agent_pomdp = SpillpointPOMDP(scenario_set.config)
    agent = spec.build(agent_pomdp, overrides, Budget.from_dict(budget), agent_rng)
    recorder = BeliefRecorder(agent, pomdp)
    r = scenario_set.realizations[scenario]
    truth = pomdp.state_from_realization(r.lobe, r.center, r.elev, r.porosity)
    episode = simulate(pomdp, recorder, truth, env_rng, scenario_set.config.max_steps)
    beliefs, label = _frame_beliefs(pomdp, episode, recorder, belief, particles, extra_rng)
    frames = episode_frames(pomdp, truth, episode, beliefs, label)
    return RenderedEpisode(pomdp, truth, episode, frames, extra_rng)


def _streams(
    scenario_set: Any, scenario: int, repetition: int, db: str | Path | None
) -> tuple[np.random.Generator, np.random.Generator, np.random.Generator]:
    """(environment, agent, extra) Generators of an episode: the store's or the public ones (see play)."""
    if db is None:
        seeds = scenario_set.public_seeds(scenario, repetition)
    else:
        from ccsbench_core.ccs import config_hash
        from ccsbench_core.episode import episode_seeds
        from leaderboard.store import Store

        if repetition < 0:
            raise ValueError(f"--repetition: expected an integer >= 0, got {repetition}")
        with Store(db, readonly=True) as store:
            key = (scenario_set.hash, config_hash(scenario_set.config), scenario, repetition)
            seeds = episode_seeds(store.secret, *key)
    return seeds.environment_rng(), seeds.agent_rng(), seeds.extra_rng()


def _frame_beliefs(
    pomdp: SpillpointPOMDP,
    episode: Any,
    recorder: BeliefRecorder,
    mode: str,
    particles: int,
    rng: np.random.Generator,
) -> tuple[list[np.ndarray | None] | None, str]:
    if mode == "none":
        return None, ""
    if mode in ("agent", "auto") and recorder.beliefs:
        return [recorder.beliefs.get(t) for t in range(episode.steps + 1)], "agent's belief"
    if mode == "agent":
        raise ValueError("--belief agent: this solver's agent exposes no particle belief (try --belief sir)")
    return observer_beliefs(pomdp, episode, rng, particles, cpu_seconds=5.0), "SIR belief"


def _budget(args: argparse.Namespace) -> dict[str, Any]:
    from ccsbench_core.agent import Budget

    return Budget(tree_queries=args.tree_queries, cpu_seconds=args.cpu_seconds).to_dict()


def _check_out(path: Path, suffixes: tuple[str, ...], option: str) -> None:
    if path.suffix.lower() not in suffixes:
        raise ValueError(f"{option}: expected a file name ending in {' or '.join(suffixes)}, got {path}")
    if not path.resolve().parent.is_dir():
        raise ValueError(f"{option}: the directory {path.resolve().parent} does not exist")


def write_pictures(args: argparse.Namespace, log: Callable[[str], None] = print) -> list[Path]:
    """Play the episode named by ``args`` and write every requested picture; returns the paths."""
    _check_out(args.out, (".gif", ".png"), "--out")
    for option in ("curves", "beliefs"):
        if getattr(args, option) is not None:
            _check_out(getattr(args, option), (".png",), f"--{option}")
    played = play(
        args.solver,
        args.scenarios,
        args.scenario,
        args.repetition,
        _budget(args),
        args.belief,
        args.particles,
        db=args.db,
    )
    frames = played.frames
    if args.step is not None and not 0 <= args.step < len(frames):
        raise ValueError(f"--step: expected a step in [0, {len(frames) - 1}], got {args.step}")
    written: list[Path] = []
    if args.out.suffix.lower() == ".gif":
        written.append(write_gif(frames, args.out, fps=args.fps))
    elif args.step is not None:
        args.out.write_bytes(figure_png(frame_figure(frames[args.step])))
        written.append(args.out)
    else:
        written += write_png_frames(frames, args.out)
    if args.curves is not None:
        records = list(played.episode.state_records)
        capacity = None
        if frames[-1].x_inj is not None:
            capacity = played.pomdp.fill_curve(played.truth.params, frames[-1].x_inj).capacity(
                played.truth.porosity
            )
        args.curves.write_bytes(figure_png(co2_curves_figure({args.solver: records}, capacity)))
        written.append(args.curves)
    if args.beliefs is not None:
        fig = belief_comparison_figure(
            played.pomdp, played.truth, played.extra_rng, n_particles=args.particles
        )
        args.beliefs.write_bytes(figure_png(fig))
        written.append(args.beliefs)
    metrics = played.episode.metrics
    log(
        f"{args.solver} on {args.scenarios}[{args.scenario}]: {played.episode.steps} steps, return "
        f"{metrics.get('return', math.nan):.3f}, trapped {metrics.get('trapped', math.nan):.4f}, "
        f"exited {metrics.get('exited', math.nan):.4f}"
    )
    return written


def main(args: argparse.Namespace) -> int:
    """``ccsbench render``: write the pictures and list them."""
    written = write_pictures(args, log=lambda line: print(line, file=sys.stderr))
    if len(written) > 4:
        print(f"wrote {written[0]} ... {written[-1]} ({len(written)} files)")
    else:
        print("wrote " + ", ".join(str(p) for p in written))
    return 0
