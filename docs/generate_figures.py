"""Draw the figures of the documentation into docs/img/ with ``leaderboard.render``.

    python docs/generate_figures.py

* ``spillpoint.png``: fill-spill-merge on the surface (lobe 0.11, center 0.24, elev 0.063), porosity 1,
  injector at 0.1, at four cumulative volumes: the first region fills, spills into its neighbour, the
  merged lake fills up to the capacity 0.09359, and beyond it CO2 exits over a fault.
* ``episode.gif`` and ``co2-curves.png``: one episode of the ``ccsbench demo`` schedule on paper-v1's
  scenario 2, with the leaderboard's seeds and an SIR belief drawn faintly.
* ``belief-comparison.png``: basic (bootstrap) vs SIR filter after 0, 1 and 3 observations (Fig. 2).

Everything is seeded, so the same code draws the same pictures.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ccsbench_core.ccs import SpillpointPOMDP
from ccsbench_core.ccs.policies import ScheduleAgent
from ccsbench_core.simulate import simulate
from leaderboard import render, spillpoint

IMG = Path(__file__).resolve().parent / "img"
SURFACE = (0.11, 0.24, 0.063)
X_INJ = 0.1


def spillpoint_figure() -> Figure:
    """Four fill states of one surface, with the spill-region peaks and the valley floors (saddles)."""
    x, h = spillpoint.paper_surface(*SURFACE)
    capacity = spillpoint.capacity(x, h, X_INJ, 1.0)
    volumes = (0.02, 0.05, capacity, capacity + 0.02)
    fig = Figure(figsize=(10.0, 5.6), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True, sharey=True).ravel()
    peaks = spillpoint.region_peaks(x, h)
    floors = [i for i in range(1, len(x) - 1) if h[i] < h[i - 1] and h[i] <= h[i + 1]]
    for ax, volume in zip(axes, volumes, strict=True):
        plume = spillpoint.inject(x, h, X_INJ, volume, 1.0)
        frame = render.Frame(0, (*SURFACE, 1.0), x, h, X_INJ, volume, plume)
        render.draw_frame(ax, frame, title=False)
        ax.plot(peaks, np.interp(peaks, x, h), "^", color="#b5651d", ms=7, label="region peak")
        ax.plot(x[floors], h[floors], "s", color="#6a4c93", ms=5, label="saddle (valley floor)")
        where = f", over the {plume.leak_side} fault" if plume.exited > 0 else ""
        ax.set_title(
            f"V = {volume:.4f}: trapped {plume.trapped:.4f}, exited {plume.exited:.4f}{where}", fontsize=9
        )
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"Fill-spill-merge, injector at x = {X_INJ}; capacity {capacity:.5f}", fontsize=10)
    return fig


def demo_episode() -> render.RenderedEpisode:
    """The demo schedule on paper-v1 scenario 2 with the leaderboard's seeds and an SIR observer belief."""
    from ccsbench_core.scenarios import resolve

    scenario_set = resolve("paper-v1")
    pomdp = SpillpointPOMDP(scenario_set.config)
    r = scenario_set.realizations[2]
    truth = pomdp.state_from_realization(r.lobe, r.center, r.elev, r.porosity)
    seeds = scenario_set.public_seeds(2, 0)
    episode = simulate(pomdp, ScheduleAgent(pomdp), truth, seeds.environment_rng())
    rng = seeds.extra_rng()
    beliefs = render.observer_beliefs(pomdp, episode, rng, n_particles=100, cpu_seconds=5.0)
    frames = render.episode_frames(pomdp, truth, episode, beliefs, "SIR belief")
    return render.RenderedEpisode(pomdp, truth, episode, frames, rng)


def main() -> None:
    IMG.mkdir(exist_ok=True)
    (IMG / "spillpoint.png").write_bytes(render.figure_png(spillpoint_figure()))
    played = demo_episode()
    render.write_gif(played.frames[:16], IMG / "episode.gif", fps=2)
    curve = played.pomdp.fill_curve(played.truth.params, played.frames[-1].x_inj)
    curves = render.co2_curves_figure({"demo schedule": played.episode.state_records}, curve.capacity(1.0))
    (IMG / "co2-curves.png").write_bytes(render.figure_png(curves))
    pomdp = SpillpointPOMDP()
    truth = pomdp.state_from_realization(0.2, 0.3, 0.1, 0.8)
    figure = render.belief_comparison_figure(pomdp, truth, np.random.default_rng(2022), n_particles=200)
    (IMG / "belief-comparison.png").write_bytes(render.figure_png(figure))
    print(f"wrote the figures into {IMG}")


if __name__ == "__main__":
    main()
