"""``ccsbench demo``: one episode of a simple built-in policy on a paper realization, as a step table.

The policy needs no belief: drill at 0.5, then repeat (inject at the highest rate, inject, observe with
the 3-sensor configuration) and stop as soon as a leak sensor fires. It shows the model, not a good plan.
"""

from __future__ import annotations

import argparse
from collections.abc import Hashable

import numpy as np

from ccsbench_core.ccs import CCSConfig, CCSObservation, Drill, Inject, Observe, SpillpointPOMDP
from ccsbench_core.ccs.policies import ScheduleAgent
from ccsbench_core.simulate import Episode, simulate

__all__ = ["add_arguments", "main", "run", "step_table"]


def _describe(action: Hashable) -> str:
    if isinstance(action, Drill):
        return f"drill x={action.x:g}"
    if isinstance(action, Inject):
        return f"inject rate={action.rate:g}"
    if isinstance(action, Observe):
        return f"observe {len(action.locations)} sensors"
    return "stop"


def _describe_observation(observation: CCSObservation) -> str:
    parts = [f"leak L={int(observation.leak_left)} R={int(observation.leak_right)}"]
    if observation.drill_height is not None:
        parts.append(f"height={observation.drill_height:.4f}")
    if observation.sensors:
        parts.append("thickness=[" + ", ".join(f"{t:.3f}" for _, t in observation.sensors) + "]")
    return "; ".join(parts)


def step_table(episode: Episode) -> str:
    """The episode as a fixed-width text table: step, action, observation, reward, trapped, exited."""
    header = f"{'step':>4}  {'action':<18} {'observation':<46} {'reward':>10} {'trapped':>9} {'exited':>9}"
    lines = [header, "-" * len(header)]
    for t, (action, observation, reward) in enumerate(
        zip(episode.actions, episode.observations, episode.rewards, strict=True)
    ):
        record = episode.state_records[t + 1]
        lines.append(
            f"{t + 1:>4}  {_describe(action):<18} {_describe_observation(observation):<46} "
            f"{reward:>10.3f} {record['trapped']:>9.5f} {record['exited']:>9.5f}"
        )
    return "\n".join(lines)


def run(lobe: float, center: float, elev: float, porosity: float, seed: int, max_steps: int) -> Episode:
    """Simulate the demo policy on one realization of the paper's POMDP."""
    pomdp = SpillpointPOMDP(CCSConfig.paper())
    state = pomdp.state_from_realization(lobe, center, elev, porosity)
    return simulate(pomdp, ScheduleAgent(pomdp), state, np.random.default_rng(seed), max_steps)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``ccsbench demo`` (defaults: a realization with a merge chain, see the docs)."""
    parser.add_argument("--lobe", type=float, default=0.11, help="h_lobe of the realization (0.05-0.25)")
    parser.add_argument("--center", type=float, default=0.24, help="h_center of the realization (0.05-0.5)")
    parser.add_argument("--elev", type=float, default=0.063, help="h_elev of the realization (0.05-0.5)")
    parser.add_argument("--porosity", type=float, default=1.0, help="porosity of the realization (0.5-1.5)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the observation noise")
    parser.add_argument("--max-steps", type=int, default=50, help="episode length cap (default 50)")


def main(args: argparse.Namespace) -> int:
    """Run the demo and print the step table and the episode's metrics."""
    if args.max_steps < 1:
        raise ValueError(f"--max-steps: expected an integer >= 1, got {args.max_steps}")
    episode = run(args.lobe, args.center, args.elev, args.porosity, args.seed, args.max_steps)
    print(
        f"ccsbench demo: realization lobe={args.lobe:g} center={args.center:g} elev={args.elev:g} "
        f"porosity={args.porosity:g}; policy: drill at 0.5, inject at the top rate, observe every third "
        "step, stop on a leak\n"
    )
    print(step_table(episode))
    metrics = episode.metrics
    print(
        f"\nreturn {metrics['return']:.3f} (discounted {metrics['discounted_return']:.3f}), "
        f"leaked {bool(metrics['leaked'])}, trap efficiency {metrics['trap_efficiency']:.3f}, "
        f"sensor locations used {metrics['observations']:.0f}, steps {metrics['steps']:.0f}"
    )
    return 0
