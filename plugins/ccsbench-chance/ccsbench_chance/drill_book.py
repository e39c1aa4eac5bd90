"""The drill book: where to drill, chosen by playing the planner itself from every drill location.

The drill decision is made on the prior, before any observation, so it is the same decision in every
episode of a POMDP configuration. Its value is not the injection program's on the prior (which sees only
the lowest particle's capacity at each location) but what the whole episode earns after it: what the drill
reading tells, and what the sensors can see of the plume in that location's trap. The book estimates that
directly. For truths θ_1..θ_n drawn from the configuration's own prior (a fixed seed, no scenario set), and
for every drill location x, the planner plays one episode with its Drill fixed at x (``drill_at=x``) and
its own rules from then on; the episodes of one truth share their truth, the planner's generator seed and
the environment's (common random numbers), so the locations are compared paired. The book's location is
the one with the largest mean return

    x* = argmax_x (1/n)·Σ_i R(x, θ_i),

found by a race: every location on the first ``truths`` truths, then the ``finalists`` best on ``more``
truths besides, x* the best of the finalists on all of theirs. An estimate from n draws carries a
winner's curse (the largest of several noisy means is biased upward); the book reports each mean with its
standard error and the paired difference of x* to the runner-up, and it is judged on held-out draws, not on
these.

The book is planning on the model (the prior, the physics, the planner's rules), done once per
configuration because the decision it makes does not depend on the episode; it is not fitted to a scenario
set. An entry is keyed by the configuration's hash (:func:`ccsbench_core.ccs.config_hash`) and records the
planner version and parameters it was computed with; another configuration falls back to the program rule.

Run: ``python -m ccsbench_chance.drill_book --preset paper --truths 30 --finalists 3 --more 70 --seed S
--workers 2 --out FILE`` (merges into FILE, by default the book shipped with the plugin).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "BOOK_FILE",
    "DrillBookEntry",
    "RaceEpisode",
    "book_entry",
    "build_entry",
    "load_book",
    "main",
    "play_fixed_drill",
    "race_episode",
]

#: The book shipped with the plugin (package data).
BOOK_FILE = "drill_book.json"


@dataclass(frozen=True)
class DrillBookEntry:
    """One configuration's drill location and the race that chose it."""

    config_hash: str
    location: float
    means: dict[str, float]
    standard_errors: dict[str, float]
    truths: dict[str, int]
    runner_up: float | None
    paired_difference: float | None
    paired_standard_error: float | None
    planner_version: str
    parameters: dict[str, Any]
    seed: int

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DrillBookEntry:
        return cls(**{k: data[k] for k in cls.__dataclass_fields__})


def load_book(path: str | Path | None = None) -> dict[str, DrillBookEntry]:
    """The book's entries by configuration hash (the shipped book when ``path`` is None; {} when absent)."""
    if path is None:
        source = resources.files("ccsbench_chance").joinpath(BOOK_FILE)
        if not source.is_file():
            return {}
        text = source.read_text(encoding="utf-8")
    else:
        path = Path(path)
        if not path.is_file():
            return {}
        text = path.read_text(encoding="utf-8")
    data = json.loads(text)
    return {key: DrillBookEntry.from_dict(entry) for key, entry in data.get("entries", {}).items()}


def book_entry(config: Any) -> DrillBookEntry | None:
    """The shipped book's entry for a CCS configuration, or None."""
    from ccsbench_core.ccs import config_hash

    entry = load_book().get(config_hash(config))
    if entry is None or entry.location not in tuple(config.drill_locations):
        return None
    return entry


@dataclass(frozen=True)
class RaceEpisode:
    """What one race episode is played with: the POMDP, the truth, the planner and the environment's
    generator (:func:`race_episode`)."""

    pomdp: Any
    truth: Any
    agent: Any
    env_rng: np.random.Generator


def race_episode(config: Any, seed: int, index: int, x: float, overrides: Mapping[str, Any]) -> RaceEpisode:
    """Truth ``index`` of ``seed`` from the configuration's prior and the planner (default parameters with
    ``overrides``) drilling at ``x``. The truth, the planner's seed and the environment's depend on
    (seed, index) only, not on x."""
    from ccsbench_core.agent import Budget
    from ccsbench_core.ccs import SpillpointPOMDP

    from ccsbench_chance.agent import PARAMETERS, build_chance_constrained

    truth_seq, agent_seq, env_seq = np.random.SeedSequence([seed, index]).spawn(3)
    pomdp = SpillpointPOMDP(config)
    theta = pomdp.sample_prior_params(np.random.default_rng(truth_seq), 1)[0]
    truth = pomdp.state_from_realization(*theta)
    params = {k: p.default for k, p in PARAMETERS.items()} | dict(overrides) | {"drill_at": float(x)}
    agent = build_chance_constrained(pomdp, params, Budget(), np.random.default_rng(agent_seq))
    return RaceEpisode(pomdp, truth, agent, np.random.default_rng(env_seq))


def play_fixed_drill(job: tuple[Any, int, int, float, dict[str, Any]]) -> float:
    """The undiscounted return of the race episode ``job`` = (config, seed, index, x, overrides)
    (:func:`race_episode`)."""
    from ccsbench_core.simulate import simulate

    config, seed, index, x, overrides = job
    race = race_episode(config, seed, index, x, overrides)
    episode = simulate(race.pomdp, race.agent, race.truth, race.env_rng, race.pomdp.config.max_steps)
    return float(episode.undiscounted_return)


def _returns(config, seed, indices, locations, overrides, workers) -> dict[float, list[float]]:
    jobs = [(config, seed, i, x, overrides) for x in locations for i in indices]
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            values = list(pool.map(play_fixed_drill, jobs, chunksize=1))
    else:
        values = [play_fixed_drill(job) for job in jobs]
    n = len(indices)
    return {x: values[k * n : (k + 1) * n] for k, x in enumerate(locations)}


def _mean_se(values: Sequence[float]) -> tuple[float, float]:
    a = np.asarray(values, dtype=float)
    se = float(a.std(ddof=1) / math.sqrt(a.size)) if a.size > 1 else math.inf
    return float(a.mean()), se


def build_entry(
    config: Any,
    seed: int,
    truths: int,
    finalists: int,
    more: int,
    overrides: Mapping[str, Any] | None = None,
    workers: int = 1,
    locations: Sequence[float] | None = None,
) -> DrillBookEntry:
    """Race the drill locations (module docstring) and return the book's entry for ``config``."""
    from ccsbench_core.ccs import config_hash

    from ccsbench_chance import __version__

    for name, value, low in (("truths", truths, 2), ("finalists", finalists, 1), ("more", more, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{name}: expected an integer >= {low}, got {value!r}")
    if workers < 1:
        raise ValueError(f"workers: expected an integer >= 1, got {workers!r}")
    locations = tuple(config.drill_locations if locations is None else locations)
    unknown = [x for x in locations if x not in config.drill_locations]
    if not locations or unknown:
        wrong = unknown or locations
        raise ValueError(f"locations: expected drill locations of the configuration, got {wrong}")
    overrides = dict(overrides or {})
    returns = _returns(config, seed, range(truths), locations, overrides, workers)
    ranked = sorted(locations, key=lambda x: (-float(np.mean(returns[x])), x))
    best = ranked[: min(finalists, len(ranked))]
    if more > 0:
        extra = _returns(config, seed, range(truths, truths + more), best, overrides, workers)
        for x in best:
            returns[x] = returns[x] + extra[x]
    stats = {x: _mean_se(returns[x]) for x in locations}
    finals = sorted(best, key=lambda x: (-stats[x][0], x))
    chosen = finals[0]
    runner_up = finals[1] if len(finals) > 1 else None
    difference = se = None
    if runner_up is not None:
        d = np.asarray(returns[chosen]) - np.asarray(returns[runner_up])
        difference, se = _mean_se(d)
    return DrillBookEntry(
        config_hash=config_hash(config),
        location=float(chosen),
        means={str(x): stats[x][0] for x in locations},
        standard_errors={str(x): stats[x][1] for x in locations},
        truths={str(x): len(returns[x]) for x in locations},
        runner_up=None if runner_up is None else float(runner_up),
        paired_difference=difference,
        paired_standard_error=se,
        planner_version=__version__,
        parameters=overrides,
        seed=int(seed),
    )


def main(argv: list[str] | None = None) -> int:
    from ccsbench_core.ccs import CCSConfig

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--preset", default="paper", help="CCSConfig preset (default: paper)")
    parser.add_argument("--truths", type=int, default=30, help="truths every location plays")
    parser.add_argument("--finalists", type=int, default=3, help="locations that play the extra truths")
    parser.add_argument("--more", type=int, default=70, help="extra truths of the finalists")
    parser.add_argument("--seed", type=int, required=True, help="seed of the truths and the episodes")
    parser.add_argument("--params", default="{}", help="planner parameters other than the defaults, as JSON")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", help="book file to merge the entry into (default: the shipped book)")
    args = parser.parse_args(argv)
    config = CCSConfig.preset(args.preset)
    start = time.time()
    entry = build_entry(
        config, args.seed, args.truths, args.finalists, args.more, json.loads(args.params), args.workers
    )
    out = Path(args.out) if args.out else Path(str(resources.files("ccsbench_chance").joinpath(BOOK_FILE)))
    book = {k: v.to_dict() for k, v in load_book(out).items()} | {entry.config_hash: entry.to_dict()}
    about = "ccsbench_chance.drill_book: drill locations raced by the planner itself"
    data = {"about": about, "entries": book}
    out.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    report = entry.to_dict() | {"preset": args.preset, "wall_seconds": time.time() - start}
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
