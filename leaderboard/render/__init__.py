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

from leaderboard.render.command import (
    BeliefRecorder,
    RenderedEpisode,
    add_arguments,
    main,
    observer_beliefs,
    play,
    write_pictures,
)
from leaderboard.render.drawing import (
    describe_action,
    draw_frame,
    figure_png,
    figure_rgb,
    frame_figure,
    frame_rgb,
    legend_handles,
    write_gif,
    write_png_frames,
)
from leaderboard.render.figures import (
    BeliefPanel,
    belief_comparison,
    belief_comparison_figure,
    co2_curves_figure,
    comparison_program,
)
from leaderboard.render.frames import Frame, episode_frames, trajectory_frames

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
    "legend_handles",
    "main",
    "observer_beliefs",
    "play",
    "trajectory_frames",
    "write_gif",
    "write_pictures",
    "write_png_frames",
]
