"""Speed of the belief updaters (pytest-benchmark; numbers, never pass/fail gates).

Run: ``.venv/bin/pytest benchmarks/bench_beliefs.py --benchmark-only``.

Scenario: the CCS paper configuration, true θ = (0.15, 0.3, 0.25, 1.0), the history
Drill(0.5), Inject(0.07) x2, Observe(7 sensors), Inject(0.07) x2, Observe(7), Inject(0.01) x2, Observe(7).
The beliefs after the first nine steps are built once; each round times the tenth update (an Observe
with 7 sensors, whose likelihood replays all ten steps). Target for the SIR update with the paper's
settings (N = 200, 100 samples per iteration): < 2 s on one core.
"""

from __future__ import annotations

import numpy as np
import pytest

from ccsbench_core.beliefs import BootstrapFilter, ParticleBelief, SIRFilter
from ccsbench_core.ccs import Drill, Inject, Observe, SpillpointPOMDP
from ccsbench_core.models.lightdark import LightDark1D, LightDarkState

TRUTH = (0.15, 0.3, 0.25, 1.0)


def _ccs_history(pomdp: SpillpointPOMDP) -> list:
    seven = next(c for c in pomdp.config.observation_configurations if len(c) == 7)
    hi, lo = Inject(0.07), Inject(0.01)
    actions = [Drill(0.5), hi, hi, Observe(seven), hi, hi, Observe(seven), lo, lo, Observe(seven)]
    rng = np.random.default_rng(0)
    state = pomdp.state_from_realization(*TRUTH)
    history = []
    for a in actions:
        step = pomdp.gen(state, a, rng)
        history.append((a, step.observation))
        state = step.next_state
    assert state.exited == 0.0
    return history


def _prefix_belief(filt, history, seed: int) -> ParticleBelief:
    rng = np.random.default_rng(seed)
    belief = filt.initial_belief(rng)
    for a, o in history:
        belief = filt.update(belief, a, o, rng)
    return belief


@pytest.fixture(scope="module")
def ccs():
    pomdp = SpillpointPOMDP()
    return pomdp, _ccs_history(pomdp)


def _record(benchmark, belief: ParticleBelief) -> None:
    for key in ("iterations", "samples", "n_unique", "ess", "stopped_by", "depleted", "recovery"):
        if key in belief.info:
            benchmark.extra_info[key] = belief.info[key]


@pytest.mark.parametrize("weighting", ["per-iteration", "all-proposals"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_sir_update_after_10_observations(benchmark, ccs, seed: int, weighting: str) -> None:
    """The belief after nine updates (its own seed) is updated with the tenth observation."""
    pomdp, history = ccs
    sir = SIRFilter(pomdp, n_particles=200, samples_per_iteration=100, weighting=weighting)
    belief = _prefix_belief(sir, history[:9], seed=seed)
    action, observation = history[9]
    result = benchmark.pedantic(
        lambda: sir.update(belief, action, observation, np.random.default_rng(seed)), rounds=3
    )
    _record(benchmark, result)


def test_bootstrap_update_after_10_observations(benchmark, ccs) -> None:
    pomdp, history = ccs
    bf = BootstrapFilter(pomdp, n_particles=2000)
    belief = _prefix_belief(bf, history[:9], seed=1)
    action, observation = history[9]
    result = benchmark(lambda: bf.update(belief, action, observation, np.random.default_rng(2)))
    _record(benchmark, result)


def test_bootstrap_update_first_observe(benchmark, ccs) -> None:
    """The fourth update (first Observe, 7 sensors) with 2000 particles: the plain path, no depletion;
    copies of a particle share one propagation (ReplayModel transitions are deterministic)."""
    pomdp, history = ccs
    bf = BootstrapFilter(pomdp, n_particles=2000)
    belief = _prefix_belief(bf, history[:3], seed=1)
    result = benchmark(lambda: bf.update(belief, *history[3], np.random.default_rng(2)))
    _record(benchmark, result)


def test_bootstrap_drill_update_2000_cold(benchmark) -> None:
    """The first update (Drill) builds a fill curve per distinct particle: 2000 surfaces, cold cache."""
    probe = SpillpointPOMDP()
    drill = _ccs_history(probe)[0]

    def setup():
        pomdp = SpillpointPOMDP()  # a fresh model: no cached fill curves
        bf = BootstrapFilter(pomdp, n_particles=2000)
        return (bf, bf.initial_belief(np.random.default_rng(1))), {}

    def run(bf, belief):
        return bf.update(belief, *drill, np.random.default_rng(2))

    result = benchmark.pedantic(run, setup=setup, rounds=5)
    _record(benchmark, result)


def test_sir_update_lightdark(benchmark) -> None:
    model = LightDark1D()
    rng = np.random.default_rng(0)
    state = LightDarkState(0, -1.3, -1.3)
    history = []
    for a in (5, 1, 1, -1, 1, -5, -1, 1, 1, -1):
        step = model.gen(state, a, rng)
        history.append((a, step.observation))
        state = step.next_state
    sir = SIRFilter(model, n_particles=200)
    belief = _prefix_belief(sir, history[:9], seed=1)
    result = benchmark(lambda: sir.update(belief, *history[9], np.random.default_rng(2)))
    _record(benchmark, result)


def test_bootstrap_update_lightdark_2000(benchmark) -> None:
    """2000 distinct continuous particles: one gen and one obs_weight call per particle."""
    model = LightDark1D()
    bf = BootstrapFilter(model, n_particles=2000)
    belief = bf.initial_belief(np.random.default_rng(1))
    result = benchmark(lambda: bf.update(belief, 5, 3.2, np.random.default_rng(2)))
    _record(benchmark, result)
