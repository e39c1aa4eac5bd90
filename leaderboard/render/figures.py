"""Figures of whole episodes: trapped / exited curves (Fig. 1b) and the belief comparison (Fig. 2)."""

from __future__ import annotations

import dataclasses
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ccsbench_core.ccs import (
    CCSConfig,
    CCSObservation,
    CCSState,
    Drill,
    Inject,
    Observe,
    SpillpointPOMDP,
)
from leaderboard.render.drawing import draw_frame, legend_handles
from leaderboard.render.frames import Frame, _frames

__all__ = [
    "BeliefPanel",
    "belief_comparison",
    "belief_comparison_figure",
    "co2_curves_figure",
    "comparison_program",
]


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
