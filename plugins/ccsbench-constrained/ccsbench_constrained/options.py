"""The options (macro-actions) of COBeTS: what they are, how they are generated, how one runs and ends.

An option is a closed-loop policy over primitive actions with a termination rule. COBeTS on the CCS
POMDP (sisl/COBTSExperiments ``experiments/run_spillpoint.jl`` l. 56-66 and 98-106,
``src/policies/spillpoint_policies.jl``) uses, before drilling, one single-action option per drill
location, and afterwards these 11:

* ``single``: one primitive action (Stop, Inject at each listed rate, Observe with each sensor
  configuration), terminated after that one step;
* ``infer-geology(m_1, …, m_k)``: inject the safe volume V_safe(b) (below), then the monitoring
  actions m_1, …, m_k in order; terminated when the last one is done. The five of the experiment are
  (O_1), (O_1, O_1), (O_2), (O_2, O_2), (O_1, O_2), O_j the j-th sensor configuration;
* ``safe-fill``: inject the safe volume V_safe(b), then Stop; terminated after the Stop.

The safe volume at the belief b where the option starts is

    V_safe(b) = 0.9 · min_{i=1..100} max(0, C(s_i) − V_trapped(s_i) − V_exited(s_i)),   s_i ~ b,

C(s) the trap capacity at the injector, with 100 draws from b with replacement. The reference injects
V_safe in one step at the rate V_safe / Δt, a rate that the CCS POMDP does not list (its rates are
0.01 and 0.07); ccsbench only plays listed rates, so an option injects V_safe in steps: each step at the
largest listed rate r with r·Δt <= the volume still to inject, until no listed rate fits (less than
min r · Δt is left). On any other POMDP only single-action options exist.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ccsbench_core.ccs import Inject, Observe, SpillpointPOMDP, Stop
from ccsbench_core.pomdp import POMDP

__all__ = [
    "SAFE_DRAWS",
    "SAFE_FRACTION",
    "Option",
    "OptionRun",
    "generate_options",
    "injection_plan",
    "safe_volume",
    "state_room",
]

#: Draws from the belief behind V_safe (``spillpoint_policies.jl`` l. 37 and 79).
SAFE_DRAWS = 100
#: The share of the smallest remaining capacity that V_safe injects (l. 45 and 85).
SAFE_FRACTION = 0.9
#: Slack on a step's volume against what is left to inject (rounding of r·Δt).
_VOLUME_TOLERANCE = 1e-12

KINDS = ("single", "infer-geology", "safe-fill")


@dataclass(frozen=True)
class Option:
    """One option: its ``kind`` (one of ``KINDS``), the primitive ``action`` of a single-action option,
    and the ``monitor`` actions of an infer-geology option."""

    kind: str
    action: Hashable | None = None
    monitor: tuple[Hashable, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind: expected one of {list(KINDS)}, got {self.kind!r}")
        if (self.kind == "single") != (self.action is not None):
            raise ValueError("action: a single-action option needs one, the others none")
        if self.kind == "infer-geology" and not self.monitor:
            raise ValueError("monitor: an infer-geology option needs at least one monitoring action")

    @property
    def label(self) -> str:
        """A readable name: the action of a single-action option, else the kind and its monitors."""
        if self.kind == "single":
            return repr(self.action)
        if self.kind == "infer-geology":
            return f"InferGeology({', '.join(repr(a) for a in self.monitor)})"
        return "SafeFill()"

    def __repr__(self) -> str:
        return self.label


def generate_options(pomdp: POMDP, particles: Sequence[Any]) -> tuple[Option, ...]:
    """The options available at a belief with these particles: on the CCS POMDP the drill options
    before drilling and the 11 of the experiment afterwards (module docstring); elsewhere one
    single-action option per legal action (``pomdp.belief_actions``)."""
    legal = pomdp.belief_actions(particles)
    if not isinstance(pomdp, SpillpointPOMDP) or not particles[0].drilled:
        return tuple(Option("single", a) for a in legal)
    observe = [Observe(c) for c in pomdp.config.observation_configurations]
    singles = [Stop(), *(Inject(r) for r in pomdp.config.injection_rates), *observe]
    monitors: list[tuple[Hashable, ...]] = []
    if observe:
        first, second = observe[0], observe[min(1, len(observe) - 1)]
        monitors = [(first,), (first, first), (second,), (second, second), (first, second)]
    return (
        *(Option("single", a) for a in singles),
        *(Option("infer-geology", monitor=m) for m in monitors),
        Option("safe-fill"),
    )


def state_room(pomdp: SpillpointPOMDP, state: Any) -> float:
    """max(0, C(s) − V_trapped(s) − V_exited(s)), C the trap capacity at the injector (before drilling,
    ``remaining_capacity``: the largest capacity over the drill locations)."""
    if not state.drilled:
        return float(pomdp.remaining_capacity(state))
    return max(0.0, float(state.curve.capacity(state.porosity)) - state.trapped - state.exited)


def safe_volume(pomdp: SpillpointPOMDP, belief: Any, rng: np.random.Generator) -> float:
    """V_safe(b) = 0.9 · min over 100 draws s ~ b of :func:`state_room` (module docstring)."""
    draws = belief.sample_many(rng, SAFE_DRAWS)
    return SAFE_FRACTION * min(state_room(pomdp, s) for s in draws)


def injection_plan(volume: float, rates: Sequence[float], dt: float) -> list[float]:
    """The rates that inject ``volume`` in listed steps: repeatedly the largest r with r·Δt <= what is
    left, until no rate fits; [] when even the smallest step is more than ``volume``."""
    plan: list[float] = []
    left = volume
    ordered = sorted(rates, reverse=True)
    while True:
        rate = next((r for r in ordered if r * dt <= left + _VOLUME_TOLERANCE), None)
        if rate is None:
            return plan
        plan.append(rate)
        left -= rate * dt


class OptionRun:
    """One execution of an option from its first step: ``next_action(b, rng)`` gives the primitive
    action at belief b, ``terminated`` whether the option ends after the step just taken.

    An injecting option fixes its plan (:func:`injection_plan` of V_safe at the starting belief) at its
    first step; the terminations are deterministic (``Deterministic`` in the reference)."""

    def __init__(self, option: Option, pomdp: POMDP) -> None:
        self.option = option
        self.pomdp = pomdp
        self.steps = 0
        self.terminated = False
        self._queue: list[Hashable] | None = None

    def next_action(self, belief: Any, rng: np.random.Generator) -> Hashable:
        """The next primitive action at ``belief`` (ValueError once the option has terminated)."""
        if self.terminated:
            raise ValueError(f"option: {self.option.label} has terminated; start a new run")
        if self._queue is None:
            self._queue = self._plan(belief, rng)
        action = self._queue.pop(0)
        self.steps += 1
        self.terminated = not self._queue
        return action

    def _plan(self, belief: Any, rng: np.random.Generator) -> list[Hashable]:
        """The option's primitive actions, fixed at its first step."""
        option = self.option
        if option.kind == "single":
            return [option.action]
        pomdp = self.pomdp
        assert isinstance(pomdp, SpillpointPOMDP)  # generate_options makes injecting options on CCS only
        config = pomdp.config
        rates = injection_plan(safe_volume(pomdp, belief, rng), config.injection_rates, config.dt)
        tail = list(option.monitor) if option.kind == "infer-geology" else [Stop()]
        return [*(Inject(r) for r in rates), *tail]
