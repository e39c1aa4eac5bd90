"""``ccsbench render``: play one episode in-process and write its pictures."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ccsbench_core.agent import Agent
from ccsbench_core.ccs import (
    CCSState,
    SpillpointPOMDP,
)
from leaderboard.render.drawing import figure_png, frame_figure, write_gif, write_png_frames
from leaderboard.render.figures import belief_comparison_figure, co2_curves_figure
from leaderboard.render.frames import Frame, episode_frames

__all__ = [
    "BeliefRecorder",
    "RenderedEpisode",
    "add_arguments",
    "main",
    "observer_beliefs",
    "play",
    "write_pictures",
]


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
    env_rng, agent_rng, extra_rng = _streams(scenario_set, scenario, repetition, db, solver)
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
    scenario_set: Any, scenario: int, repetition: int, db: str | Path | None, solver: str = ""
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
            seeds = episode_seeds(store.secret, *key, store.seed_solver(solver))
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
