"""Costs and constraints: the constrained CCS variants, CostStep, the constraint metrics, Wilson intervals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ccsbench_core.agent import Agent
from ccsbench_core.ccs import CCSConfig, Drill, Inject, Observe, SpillpointPOMDP, Stop, config_hash
from ccsbench_core.metrics import constraint_metrics, constraint_summary, wilson_interval
from ccsbench_core.pomdp import ConstraintSpec, CostStep, Step, constraint_of, step_cost
from ccsbench_core.simulate import simulate

# capacity ≈ 0.0798 at the injector 0.5: 25 injections of 0.007 overflow it
REALIZATION = (0.11, 0.24, 0.063, 1.0)

# The hashes the published results of the unconstrained presets are keyed by (before costs existed).
PAPER_HASH = "8b1771241e78014159450e9611ae9cc0bf34241be476a931713dd763b0b5d5c4"
ORIGINAL_PACKAGE_HASH = "ecdc580657bc4fb47a8be8b99a68b5f351e71f6b842b58c92179e052eac13843"


class _Script(Agent):
    """Plays a fixed list of actions."""

    def __init__(self, actions):
        self.queue = list(actions)

    def act(self):
        return self.queue.pop(0)

    def observe(self, action, observation):
        pass


def _inject_to_overflow(pomdp: SpillpointPOMDP, steps: int = 20):
    """Drill at 0.5 and inject at the highest rate ``steps`` times: the list of gen results and states."""
    rng = np.random.default_rng(0)
    state = pomdp.state_from_realization(*REALIZATION)
    states, results = [state], []
    for action in [Drill(0.5), *([Inject(0.07)] * steps)]:
        result = pomdp.gen(state, action, rng)
        state = result.next_state
        states.append(state)
        results.append(result)
    return states, results


def test_unconstrained_presets_keep_their_hashes_and_plain_steps():
    assert config_hash(CCSConfig.paper()) == PAPER_HASH
    assert config_hash(CCSConfig.original_package()) == ORIGINAL_PACKAGE_HASH
    assert "cost_model" not in CCSConfig.paper().to_dict()
    pomdp = SpillpointPOMDP(CCSConfig.paper())
    assert pomdp.constraint is None and constraint_of(pomdp) is None
    _, results = _inject_to_overflow(pomdp, 3)
    assert all(type(r) is Step and step_cost(r) == () for r in results)


def test_variant_settings_are_the_reference_codes():
    """The numbers of docs/variants.md, read in CPOMDPExperiments, COBTSExperiments and BetaZero.jl."""
    icaps = CCSConfig.preset("cpomdp-icaps23")
    expected_icaps = {
        "sigma_height": 0.1, "sigma_thickness": 0.01, "sigma_drill": 0.01, "lambda_leak": 0.0,
        "lambda_exited": 0.0, "lambda_trapped": 100.0, "lambda_obs": -0.1, "discount": 0.9,
        "max_steps": 25, "cost_model": "exited-volume", "constraint_budget": 0.0,
        "injection_rates": (0.01, 0.07), "dt": 0.1,
    }  # fmt: skip
    assert {k: getattr(icaps, k) for k in expected_icaps} == expected_icaps
    cobets = CCSConfig.preset("cobets-icra24")
    assert cobets.to_dict() == {**icaps.to_dict(), "constraint_budget": 1e-6}
    ijcai = CCSConfig.preset("ccpomdp-ijcai24")
    expected_ijcai = {
        "sigma_height": 0.01, "sigma_thickness": 0.01, "sigma_drill": 0.01, "lambda_leak": 0.0,
        "lambda_exited": 0.0, "discount": 0.99, "max_steps": 25, "cost_model": "first-exit",
        "constraint_budget": 0.05,
    }  # fmt: skip
    assert {k: getattr(ijcai, k) for k in expected_ijcai} == expected_ijcai
    hashes = {config_hash(CCSConfig.preset(name)) for name in CCSConfig.preset_names()}
    assert len(hashes) == len(CCSConfig.preset_names()) == 5


def test_exited_volume_cost_is_the_step_leak_and_the_reward_has_no_penalty():
    pomdp = SpillpointPOMDP(CCSConfig.preset("cpomdp-icaps23"))
    states, results = _inject_to_overflow(pomdp)
    assert all(isinstance(r, CostStep) for r in results)
    assert states[-1].exited > 0.01  # it did overflow
    for before, after, result in zip(states[:-1], states[1:], results, strict=True):
        assert result.cost == (after.exited - before.exited,)
        assert result.reward == pytest.approx(100.0 * (after.trapped - before.trapped), abs=1e-12)
        next_state, _, reward = result  # still unpacks as (s', o, r)
        assert next_state == after and reward == result.reward
    total = sum(r.cost[0] for r in results)
    assert total == pytest.approx(states[-1].exited, rel=1e-12)


def test_first_exit_cost_fires_once_at_the_first_leak():
    pomdp = SpillpointPOMDP(CCSConfig.preset("ccpomdp-ijcai24"))
    states, results = _inject_to_overflow(pomdp)
    costs = [r.cost[0] for r in results]
    first_leak = next(i for i, s in enumerate(states[1:]) if s.exited > 0)
    assert costs == [1.0 if i == first_leak else 0.0 for i in range(len(costs))]


def test_episode_metrics_of_a_constrained_episode():
    config = CCSConfig.preset("cpomdp-icaps23")
    pomdp = SpillpointPOMDP(config)
    script = [Drill(0.5), Observe(config.observation_configurations[0]), *([Inject(0.07)] * 15), Stop()]
    truth = pomdp.state_from_realization(*REALIZATION)
    episode = simulate(pomdp, _Script(script), truth, np.random.default_rng(1), max_steps=25)
    exited = [r["exited"] for r in episode.state_records]
    by_hand = sum(0.9**t * (exited[t + 1] - exited[t]) for t in range(len(exited) - 1))
    assert by_hand > 0
    assert episode.metrics["discounted_cost"] == pytest.approx(by_hand, rel=1e-12)
    assert episode.metrics["constraint_exceeded"] == 1.0
    assert len(episode.costs) == episode.steps
    assert "costs" in episode.to_json_dict()
    # a cautious script stays within the budget 0
    safe = simulate(pomdp, _Script([Drill(0.5), Inject(0.07), Stop()]), truth, np.random.default_rng(1))
    assert safe.metrics["discounted_cost"] == 0.0 and safe.metrics["constraint_exceeded"] == 0.0


def test_unconstrained_episode_json_and_metrics_have_no_cost():
    pomdp = SpillpointPOMDP(CCSConfig.paper())
    truth = pomdp.state_from_realization(*REALIZATION)
    episode = simulate(pomdp, _Script([Drill(0.5), Inject(0.07), Stop()]), truth, np.random.default_rng(1))
    assert episode.costs == () and "costs" not in episode.to_json_dict()
    assert "discounted_cost" not in episode.metrics and "constraint_exceeded" not in episode.metrics


def test_constraint_spec_totals_and_exceedance():
    spec = ConstraintSpec("expected-cost", ("a", "b"), (0.5, 1.0), 0.5)
    assert spec.totals([(1.0, 0.0), (0.0, 2.0), (1.0, 1.0)]) == (1.0 + 0.25, 1.0 + 0.25)
    assert spec.exceeded((0.6, 0.0)) and not spec.exceeded((0.5, 1.0))
    assert constraint_metrics(spec, [(0.4, 0.0)]) == {
        "discounted_cost_a": 0.4,
        "discounted_cost_b": 0.0,
        "constraint_exceeded": 0.0,
    }
    chance = ConstraintSpec("chance", ("failure",), (0.05,), 1.0)
    assert chance.exceeded((1.0,)) and not chance.exceeded((0.0,))


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"kind": "soft"}, "kind"),
        ({"budgets": (0.1, 0.2)}, "budgets"),
        ({"budgets": (-1.0,)}, "budgets"),
        ({"kind": "chance", "budgets": (1.5,)}, "budgets"),
        ({"cost_discount": 0.0}, "cost_discount"),
    ],
)
def test_constraint_spec_rejects_bad_input(kwargs, name):
    args = {"kind": "expected-cost", "cost_names": ("c",), "budgets": (0.0,), "cost_discount": 0.9} | kwargs
    with pytest.raises(ValueError, match=name):
        ConstraintSpec(**args)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"cost_model": "leak-count"}, "cost_model"),
        ({"cost_model": "exited-volume", "constraint_budget": -1.0}, "constraint_budget"),
        ({"cost_model": "first-exit", "constraint_budget": 2.0}, "constraint_budget"),
        ({"constraint_budget": 0.1}, "constraint_budget"),
    ],
)
def test_config_rejects_bad_constraints(kwargs, name):
    with pytest.raises(ValueError, match=name):
        CCSConfig(**kwargs)


def test_wilson_interval_by_hand():
    # k = 1, n = 10, z = 1.959964: centre (0.1 + z²/20) / (1 + z²/10), half z/(1 + z²/10)·sqrt(0.009 + z²/400)
    z = 1.959963984540054
    centre = (0.1 + z * z / 20) / (1 + z * z / 10)
    half = z / (1 + z * z / 10) * math.sqrt(0.1 * 0.9 / 10 + z * z / 400)
    low, high = wilson_interval(1, 10)
    assert (low, high) == pytest.approx((centre - half, centre + half), rel=1e-12)
    assert (round(low, 4), round(high, 4)) == (0.0179, 0.4042)


def test_constraint_summary_flags_a_chance_constraint_only_beyond_noise():
    spec = ConstraintSpec("chance", ("failure",), (0.05,), 1.0)

    def rows(failures, n=100):
        return [
            {"discounted_cost": float(i < failures), "constraint_exceeded": float(i < failures)}
            for i in range(n)
        ]

    # Wilson lower bounds: 10/100 -> 0.0552 > 0.05 (above); 8/100 -> 0.0411 (not significantly above)
    above, within = constraint_summary(spec, rows(10)), constraint_summary(spec, rows(8))
    assert above["significantly_above"] and not within["significantly_above"]
    assert above["exceeded"] == 10 and above["exceeded_fraction"] == 0.1
    assert above["exceeded_ci"][0] == pytest.approx(0.05522, abs=1e-5)
    assert above["mean_cost"] == [0.1] and above["cost_se"][0] == pytest.approx(
        math.sqrt(0.1 * 0.9 * 100 / 99 / 100)
    )


def test_constraint_summary_of_a_cost_budget():
    spec = ConstraintSpec("expected-cost", ("exited_volume",), (0.0,), 0.9)
    clean = [{"discounted_cost": 0.0, "constraint_exceeded": 0.0}] * 10
    assert not constraint_summary(spec, clean)["significantly_above"]
    leaky = [{"discounted_cost": 1e-3, "constraint_exceeded": 1.0}] * 9 + clean[:1]
    summary = constraint_summary(spec, leaky)
    assert summary["significantly_above"] and summary["exceeded"] == 9
    assert summary["mean_cost"][0] == pytest.approx(9e-4)


@pytest.mark.parametrize("variant", ["cpomdp-icaps23", "cobets-icra24", "ccpomdp-ijcai24"])
def test_variant_dev_sets_hold_the_realizations_of_dev_v1(variant):
    from ccsbench_core.scenarios import content_hash, generate, registered

    sets = registered()
    scenario_set, dev = sets[f"{variant}-dev-v1"], sets["dev-v1"]
    assert scenario_set.config_name == variant and scenario_set.public and len(scenario_set) == 100
    assert scenario_set.realizations == dev.realizations  # paired with dev-v1 and across variants
    assert scenario_set.hash == content_hash(scenario_set.to_dict()) != dev.hash
    document = generate(scenario_set.id, scenario_set.description, 100, 7, variant)
    assert content_hash(document) == scenario_set.hash  # reproducible from its stated seed
    assert scenario_set.config.constrained


def test_cost_step_survives_pickling_copying_and_replace():
    import copy
    import pickle

    step = CostStep("s", "o", 2.0, (0.5,))
    for clone in (pickle.loads(pickle.dumps(step)), copy.deepcopy(step), copy.copy(step)):
        assert type(clone) is CostStep and tuple(clone) == ("s", "o", 2.0) and clone.cost == (0.5,)
    changed = step._replace(reward=3.0)
    assert type(changed) is CostStep and changed.reward == 3.0 and changed.cost == (0.5,)
    assert step._replace(cost=(1.0,)).cost == (1.0,)
