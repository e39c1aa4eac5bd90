"""The bootstrap filter's accounting on hand-made cases (ccsbench_core.beliefs.bootstrap).

A generic POMDP whose observation density is a table per state (NaN, +inf, a negative value or zero where
asked) and whose transitions are counted: which particles are propagated (weighted, live ones; each
distinct state once for a ReplayModel), which densities make the update non-finite or impossible, and
the predictive recovery over the live particles only. On LightDark1D, a near-degenerate update whose
prior refill is worse than what it has keeps its particles.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import pytest

from ccsbench_core.beliefs import BootstrapFilter, ParticleBelief
from ccsbench_core.models.lightdark import ACTIVE, LightDark1D, LightDarkState
from ccsbench_core.pomdp import POMDP, Step


@dataclasses.dataclass(frozen=True)
class Cell:
    value: int
    done: bool = False


class TablePOMDP(POMDP[Cell, str, int]):
    """'tick' adds 1 to the value; Z(o | s') = ``table[s.value]`` (default 1); transitions counted."""

    discount = 0.9

    def __init__(self, table: dict[int, float] | None = None) -> None:
        self.table = table or {}
        self.propagated: list[Cell] = []

    def initial_state(self, rng: np.random.Generator) -> Cell:
        return Cell(0)

    def actions(self, state: Cell) -> Sequence[str]:
        return ("tick",)

    def gen(self, state: Cell, action: str, rng: np.random.Generator) -> Step:
        self.propagated.append(state)
        return Step(Cell(state.value + 1), state.value + 1, 0.0)

    def obs_weight(self, state, action, next_state, observation) -> float:
        return self.table.get(state.value, 1.0)

    def is_terminal(self, state: Cell) -> bool:
        return state.done


def _update(pomdp: TablePOMDP, particles, weights=None):
    belief = (
        ParticleBelief.uniform(particles) if weights is None else ParticleBelief(tuple(particles), weights)
    )
    return BootstrapFilter(pomdp, n_particles=10).update(belief, "tick", 0, np.random.default_rng(0))


def test_bootstrap_one_nan_or_infinite_density_makes_the_update_non_finite() -> None:
    for bad in (float("nan"), float("inf")):
        info = _update(TablePOMDP({0: bad}), [Cell(0), Cell(1), Cell(2)]).info
        assert info["depleted"] is True and info["depletion"] == "non-finite", bad
        assert info["ess"] == 0.0  # no usable weight
        assert info["recovery"] == "predictive"


def test_bootstrap_a_negative_density_is_impossible() -> None:
    belief = _update(TablePOMDP({0: -1.0}), [Cell(0), Cell(1), Cell(2)])
    assert belief.info["depleted"] is False
    assert {p.value for p in belief.particles} == {2, 3}  # Cell(0) moved to 1 and weighs nothing


def test_bootstrap_propagates_only_weighted_live_particles() -> None:
    """Weights (0, 0.5, 0.5) over a zero-weight, a live and a terminal particle: one transition."""
    pomdp = TablePOMDP()
    belief = _update(pomdp, [Cell(1), Cell(0), Cell(2, done=True)], [0.0, 0.5, 0.5])
    assert pomdp.propagated == [Cell(0)]
    assert {p.value for p in belief.particles} == {1}
    assert belief.info["depleted"] is False and belief.info["ess"] == 1.0  # the others weigh exactly 0


def test_bootstrap_propagates_every_copy_of_a_generic_state() -> None:
    """A generic POMDP's transitions may be random: three copies of a state take three transitions."""
    pomdp = TablePOMDP()
    _update(pomdp, [Cell(0), Cell(0), Cell(0)])
    assert pomdp.propagated == [Cell(0)] * 3


def test_bootstrap_predictive_recovery_keeps_only_live_particles() -> None:
    """An impossible observation: the one-step prediction of the live particle, never the terminal."""
    belief = _update(TablePOMDP({0: 0.0}), [Cell(0), Cell(5, done=True)])
    assert belief.info["depletion"] == "all-zero" and belief.info["recovery"] == "predictive"
    assert set(belief.particles) == {Cell(1)}


class CountingLightDark(LightDark1D):
    def __init__(self) -> None:
        super().__init__()
        self.transitions = 0

    def gen(self, state, action, rng):
        self.transitions += 1
        return super().gen(state, action, rng)


def test_bootstrap_propagates_each_distinct_replay_state_once() -> None:
    """A ReplayModel's transitions are deterministic given θ: three copies of a state and one other
    take two transitions."""
    model = CountingLightDark()
    s, t = LightDarkState(ACTIVE, 1.0, 1.0), LightDarkState(ACTIVE, 2.0, 2.0)
    belief = BootstrapFilter(model, n_particles=10).update(
        ParticleBelief.uniform([s, s, s, t]), 1, 2.5, np.random.default_rng(0)
    )
    assert model.transitions == 2
    assert {p.y for p in belief.particles} <= {2.0, 3.0}


def test_bootstrap_rejects_a_prior_refill_worse_than_its_particles() -> None:
    """Particles at y0 ≈ 4 observed at the light (o = 5 after one step, σ ≈ 0.01): their ESS is high, but
    min_ess = 1000 calls it near-degenerate; 1000 prior draws N(2, 3²) put only a few near y0 = 4, so
    the refill's ESS is lower and the update keeps its own particles."""
    model = LightDark1D()
    rng = np.random.default_rng(4)
    y0 = 4.0 + 0.004 * rng.standard_normal(100)
    belief = ParticleBelief.uniform([LightDarkState(ACTIVE, y, y) for y in y0])
    bf = BootstrapFilter(model, n_particles=100, min_ess=1000, recover_near_degenerate=True)
    updated = bf.update(belief, 1, 5.0, rng)
    info = updated.info
    assert info["near_degenerate"] is True and info["degeneracy_ess"] > 20
    assert info["refill_ess"] < info["degeneracy_ess"]
    assert info["refill_rejected"] is True and info["recovery"] == "none"
    assert {p.y0 for p in updated.particles} <= set(y0.tolist())


def test_bootstrap_degeneracy_pools_the_copies_of_a_replay_state() -> None:
    """Four particles, three copies of s and one t, equally likely (y = 4 and 6 after one step, both at
    distance 1 from the light, observed at 5): the ESS over particles is 4; over the two distinct
    hypotheses, weighing 3/4 and 1/4, it is 1 / (9/16 + 1/16) = 1.6. A generic POMDP's states are not
    pooled: its degeneracy ESS is the particles' 4."""
    s, t = LightDarkState(ACTIVE, 3.0, 3.0), LightDarkState(ACTIVE, 5.0, 5.0)
    bf = BootstrapFilter(LightDark1D(), n_particles=10)
    info = bf.update(ParticleBelief.uniform([s, s, s, t]), 1, 5.0, np.random.default_rng(0)).info
    assert info["ess"] == pytest.approx(4.0) and info["degeneracy_ess"] == pytest.approx(1.6)
    generic = _update(TablePOMDP(), [Cell(0), Cell(0), Cell(0), Cell(1)]).info
    assert generic["ess"] == pytest.approx(4.0) and generic["degeneracy_ess"] == pytest.approx(4.0)


@pytest.mark.parametrize(("min_ess", "near"), [(2.0, False), (2.0000001, True), (1.9999999, False)])
def test_bootstrap_near_degeneracy_is_an_ess_strictly_below_min_ess(min_ess: float, near: bool) -> None:
    """Two equally likely hypotheses (y = 4 and 6, observed at the light, 5): ESS exactly 2.0."""
    s, t = LightDarkState(ACTIVE, 3.0, 3.0), LightDarkState(ACTIVE, 5.0, 5.0)
    bf = BootstrapFilter(LightDark1D(), n_particles=10, min_ess=min_ess)
    info = bf.update(ParticleBelief.uniform([s, t]), 1, 5.0, np.random.default_rng(0)).info
    assert info["degeneracy_ess"] == 2.0 and info["near_degenerate"] is near


@pytest.mark.parametrize(("refill_ess", "taken"), [(2.0, False), (2.0000001, True), (1.9999999, False)])
def test_bootstrap_takes_a_refill_only_when_its_ess_is_higher(refill_ess: float, taken: bool) -> None:
    """Two equally likely hypotheses (ESS exactly 2.0) under min_ess = 3 call for a refill; a refill of
    the same ESS is no better, so the update keeps its particles, and takes one of a higher ESS."""
    s, t = LightDarkState(ACTIVE, 3.0, 3.0), LightDarkState(ACTIVE, 5.0, 5.0)
    bf = BootstrapFilter(LightDark1D(), n_particles=10, min_ess=3.0, recover_near_degenerate=True)
    refill = [LightDarkState(ACTIVE, 7.0, 7.0)] * 10
    bf._refill = lambda history, rng: (refill, {"refill_ess": refill_ess})  # type: ignore[method-assign]
    updated = bf.update(ParticleBelief.uniform([s, t]), 1, 5.0, np.random.default_rng(0))
    assert updated.info["degeneracy_ess"] == 2.0 and updated.info["near_degenerate"] is True
    assert updated.info.get("refill_rejected", False) is not taken
    assert (set(updated.particles) == {refill[0]}) is taken
