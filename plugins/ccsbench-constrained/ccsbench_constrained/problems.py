"""Problems to check constrained planners on: a one-decision gamble whose answer is known, and the CCS
variants as conformance-kit problems."""

from __future__ import annotations

from collections.abc import Hashable

import numpy as np

from ccsbench_core.ccs import CCSConfig, SpillpointPOMDP
from ccsbench_core.planning import leak_alarm
from ccsbench_core.pomdp import POMDP, ConstraintSpec, CostStep
from ccsbench_core.testing import Problem, ccs_leaky_truths

__all__ = ["Gamble", "variant_problem"]


class Gamble(POMDP[str, str, str]):
    """One decision: ``safe`` (reward 0, cost 0) or ``risky`` (reward 1, cost 1), then terminal.

    With budget β < 1 (discount 0.9) the constrained optimum is ``safe``; with β >= 1, or without a
    constraint (``budget=None``), it is ``risky``.
    """

    discount = 0.9

    def __init__(self, budget: float | None) -> None:
        self.constraint = (
            None if budget is None else ConstraintSpec("expected-cost", ("risk",), (budget,), self.discount)
        )

    def initial_state(self, rng: np.random.Generator) -> str:
        return "start"

    def actions(self, state: str) -> tuple[str, ...]:
        return () if state == "done" else ("safe", "risky")

    def gen(self, state: str, action: str, rng: np.random.Generator) -> CostStep[str, str]:
        reward = 1.0 if action == "risky" else 0.0
        return CostStep("done", "o", reward, () if self.constraint is None else (reward,))

    def costs(self, state: Hashable, action: Hashable, next_state: Hashable) -> tuple[float, ...]:
        return (1.0 if action == "risky" else 0.0,)

    def obs_weight(self, state: str, action: str, next_state: str, observation: str) -> float:
        return 1.0

    def is_terminal(self, state: str) -> bool:
        return state == "done"


def variant_problem(preset: str, max_steps: int = 10) -> Problem:
    """A CCS variant (a preset name) as a conformance-kit problem; leak sensors are alarms."""
    CCSConfig.preset(preset)  # ValueError naming the presets for an unknown name
    return Problem(
        preset,
        lambda: SpillpointPOMDP(CCSConfig.preset(preset)),
        max_steps=max_steps,
        is_alarm=leak_alarm,
        alarm_truths=ccs_leaky_truths,
    )
