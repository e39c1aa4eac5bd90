"""What the reference's one-step injections are worth to COBeTS on ``cobets-icra24``: a paired what-if.

Run: ``.venv/bin/python benchmarks/cobets_rates.py --episodes 30 'cobets[search_filter=bootstrap]'``

COTS.jl's SafeFill and InferGeology inject the safe volume V_safe in one step at the rate V_safe / Δt,
which SpillpointPOMDP.jl accepts although it is none of the listed rates; ccsbench plays listed rates
only, so its options inject V_safe in listed steps (plugins/ccsbench-constrained/README.md). This script
plays the first ``--episodes`` realizations of ``cobets-icra24-dev-v1`` in process (no sandbox: a
measurement, not a leaderboard entry) with the public seeds of each episode, twice: as ccsbench plays
it, and on a copy of the POMDP that also accepts ``Inject(r)`` at any rate r > 0 after drilling, with
options that inject V_safe at once, as the reference does. It prints both means of the discounted return
R = Σ γ^t r_t with their standard errors, the paired difference, and the episodes over budget.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Hashable, Sequence
from typing import Any

import numpy as np
from ccsbench_constrained import options as option_module

from ccsbench_core.agent import Budget
from ccsbench_core.ccs import Inject, SpillpointPOMDP
from ccsbench_core.ccs.model import CCSState, _new_state
from ccsbench_core.episode import true_state
from ccsbench_core.plugins import discover, parse_solver
from ccsbench_core.pomdp import CostStep, Step
from ccsbench_core.scenarios import registered
from ccsbench_core.simulate import simulate


class _AnyRate(tuple):
    """Listed actions whose ``in`` also accepts Inject(r) at any r > 0 where ``open`` (after drilling)."""

    def __new__(cls, items: tuple[Any, ...], open_: bool) -> _AnyRate:
        out = super().__new__(cls, items)
        out.open_ = open_  # type: ignore[attr-defined]
        return out

    def __contains__(self, action: object) -> bool:
        if type(action) is Inject and self.open_:  # type: ignore[attr-defined]
            return action.rate > 0
        return tuple.__contains__(self, action)


class AnyRatePOMDP(SpillpointPOMDP):
    """The CCS POMDP that also takes Inject(r) at any rate r > 0 after drilling (SpillpointPOMDP.jl's
    ``gen``): volume r·Δt, the same physics, reward and cost."""

    def _listed(self, action: Hashable) -> bool:
        return type(action) is not Inject or action in self._legal_all

    def actions(self, state: CCSState) -> tuple[Any, ...]:
        """The listed actions, as a tuple that also contains every Inject at a rate > 0 after drilling."""
        return _AnyRate(super().actions(state), state.drilled and not state.stopped)

    def is_legal(self, state: CCSState, action: Hashable) -> bool:
        if self._listed(action):
            return super().is_legal(state, action)
        return not state.stopped and state.drilled and action.rate > 0  # type: ignore[attr-defined]

    def gen(self, state: CCSState, action: Any, rng: np.random.Generator) -> Any:
        if self._listed(action):
            return super().gen(state, action, rng)
        next_state = self._inject(state, action.rate)
        reward = self.reward(state, action, next_state)
        observation = self._leak_observation(next_state)
        if self.constraint is None:
            return Step(next_state, observation, reward)
        return CostStep(next_state, observation, reward, self.exit_costs(state.exited, next_state.exited))

    def propagate(self, states: Sequence[CCSState], action: Any, rng: np.random.Generator) -> list[CCSState]:
        if self._listed(action):
            return super().propagate(states, action, rng)
        return [self._inject(s, action.rate) for s in states]

    def _inject(self, state: CCSState, rate: float) -> CCSState:
        injected = state.injected + rate * self.config.dt
        trapped, exited = state.curve.split(injected, state.params[3])  # type: ignore[union-attr]
        return _new_state(CCSState, (state[0], state[1], injected, trapped, exited, False, state[6]))


def one_step_plan(volume: float, rates: Sequence[float], dt: float) -> list[float]:
    """The reference's injection: V_safe in one step at the rate V_safe / Δt (none when V_safe = 0)."""
    return [volume / dt] if volume > 0 else []


def play(
    spec: Any, overrides: dict[str, Any], pomdp: SpillpointPOMDP, episodes: int
) -> list[dict[str, float]]:
    """The metrics of the first ``episodes`` realizations of cobets-icra24-dev-v1 with public seeds."""
    scenario_set = registered()["cobets-icra24-dev-v1"]
    out = []
    for index, realization in enumerate(scenario_set.realizations[:episodes]):
        seeds = scenario_set.public_seeds(index, 0)
        agent = spec.build(pomdp, overrides, Budget(), seeds.agent_rng())
        episode = simulate(
            pomdp, agent, true_state(pomdp, realization), seeds.environment_rng(), pomdp.config.max_steps
        )
        out.append(episode.metrics)
        print(f"  {index:3d} R={episode.metrics['discounted_return']:.4f}", flush=True)
    return out


def summary(label: str, metrics: list[dict[str, float]]) -> np.ndarray:
    r = np.array([m["discounted_return"] for m in metrics])
    over = sum(int(m["constraint_exceeded"]) for m in metrics)
    print(
        f"{label}: R = {r.mean():.2f} ± {r.std(ddof=1) / math.sqrt(len(r)):.2f}, over budget {over}/{len(r)}"
    )
    return r


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("solver", nargs="?", default="cobets[search_filter=bootstrap]")
    parser.add_argument("--episodes", type=int, default=30)
    args = parser.parse_args()
    scenario_set = registered()["cobets-icra24-dev-v1"]
    name, overrides = parse_solver(args.solver)
    spec = next(entry.spec for entry in discover().entries if entry.spec.name == name)
    print("listed rates (ccsbench)")
    listed = summary(
        "listed rates", play(spec, overrides, SpillpointPOMDP(scenario_set.config), args.episodes)
    )
    print("any rate, one-step options (the reference)")
    option_module.injection_plan = one_step_plan  # type: ignore[assignment]
    anyrate = summary("one step", play(spec, overrides, AnyRatePOMDP(scenario_set.config), args.episodes))
    d = anyrate - listed
    print(f"paired difference: {d.mean():.2f} ± {d.std(ddof=1) / math.sqrt(len(d)):.2f}")


if __name__ == "__main__":
    main()
