"""COBeTS: option generation, option runs and their termination, the search's option steps and their
discounting, the safe final rule, the budget update, determinism, the spec and the conformance kit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ccsbench_constrained.agent import expected_step_cost, options_budget
from ccsbench_constrained.cobets import FINALS, LEAVES, COBeTS, COBeTSConfig, OptionTree, safe_action_policy
from ccsbench_constrained.options import Option, OptionRun, generate_options, injection_plan, safe_volume
from ccsbench_constrained.plugin import COBETS_PARAMETERS, SPECS, build_cobets_planner
from ccsbench_constrained.problems import Gamble, variant_problem

from ccsbench_core.agent import Budget
from ccsbench_core.beliefs import BootstrapFilter, ParticleBelief
from ccsbench_core.ccs import CCSConfig, Drill, Inject, Observe, SpillpointPOMDP, Stop
from ccsbench_core.models.tiger import Tiger
from ccsbench_core.testing import CCS_LEAKY_REALIZATIONS, conformance_tests

COBETS_SPEC = next(spec for spec in SPECS if spec.name == "cobets")
SMALL = {
    "n_particles": 30, "samples_per_iteration": 30, "search_filter": "bootstrap", "search_particles": 10,
    "depth": 3, "cost_draws": 20,
}  # fmt: skip
# a query runs at most one option of at most depth + 1 = 4 steps, each one gen for the drawn state plus
# one per particle the search filter moves with gen (Tiger; the CCS POMDP moves them with propagate); a
# decision adds the agent's bootstrap update (30 on Tiger) and the expected cost of its step (20 draws)
BOUNDS = {"gen_per_query": 44, "gen_allowance": 50}
TestConformance = conformance_tests("cobets", overrides=SMALL, **BOUNDS)
TestVariantConformance = conformance_tests(
    "cobets", problems=[variant_problem("cobets-icra24")], overrides=SMALL, **BOUNDS
)

VARIANT = SpillpointPOMDP(CCSConfig.preset("cobets-icra24"))
# a wide symmetric lobe: a large trap under the injector at 0.5
ROOMY = VARIANT.state_from_realization(0.5, 0.5, 0.2, 0.3)


def drilled(state, x=0.5):
    return VARIANT.gen(state, Drill(x), np.random.default_rng(0)).next_state


def leak_onset(state) -> float:
    """The injected volume at which CO2 first exits, by bisection on the fill curve's split (independent
    of the curve's capacity formula): the trap capacity at the injector."""
    low, high = 0.0, 10.0
    for _ in range(200):
        mid = 0.5 * (low + high)
        _, exited = state.curve.split(mid, state.porosity)
        low, high = (mid, high) if exited <= 0.0 else (low, mid)
    return low


# -- option generation -------------------------------------------------------------------------------------


def test_options_before_drilling_are_the_drill_locations():
    options = generate_options(VARIANT, [ROOMY])
    assert options == tuple(Option("single", Drill(x)) for x in VARIANT.config.drill_locations)
    assert len(options) == 9


def test_the_eleven_options_after_drilling():
    """run_spillpoint.jl l. 56-66: Stop, two rates, two configurations, five InferGeology, SafeFill."""
    o1, o2 = (Observe(c) for c in VARIANT.config.observation_configurations)
    expected = (
        Option("single", Stop()),
        Option("single", Inject(0.01)),
        Option("single", Inject(0.07)),
        Option("single", o1),
        Option("single", o2),
        Option("infer-geology", monitor=(o1,)),
        Option("infer-geology", monitor=(o1, o1)),
        Option("infer-geology", monitor=(o2,)),
        Option("infer-geology", monitor=(o2, o2)),
        Option("infer-geology", monitor=(o1, o2)),
        Option("safe-fill"),
    )
    assert generate_options(VARIANT, [drilled(ROOMY)]) == expected
    assert len(VARIANT.config.observation_configurations[0]) == 3


def test_other_pomdps_get_single_action_options():
    tiger = Tiger()
    state = tiger.initial_state(np.random.default_rng(0))
    assert generate_options(tiger, [state]) == tuple(Option("single", a) for a in tiger.actions(state))


def test_bad_options_name_the_argument():
    with pytest.raises(ValueError, match="kind"):
        Option("macro")
    with pytest.raises(ValueError, match="action"):
        Option("safe-fill", action=Stop())
    with pytest.raises(ValueError, match="monitor"):
        Option("infer-geology")


# -- option runs ---------------------------------------------------------------------------------------------


def test_injection_plan_by_hand():
    # 0.0505 = 7 · 0.007 + 0.0015: seven steps at 0.07, one at 0.01 (0.001), and 0.0005 is left
    assert injection_plan(0.0505, (0.01, 0.07), 0.1) == [0.07] * 7 + [0.01]
    assert injection_plan(0.007, (0.01, 0.07), 0.1) == [0.07]
    assert injection_plan(0.0009, (0.01, 0.07), 0.1) == []


def test_safe_volume_is_ninety_percent_of_the_least_room():
    s = drilled(ROOMY)
    half = VARIANT.gen(s, Inject(0.07), np.random.default_rng(0)).next_state
    belief = ParticleBelief.uniform([s, half, s], ())
    capacity = leak_onset(s)
    # the least room is the one of the state with 0.007 trapped already; every state is drawn
    # with probability 1/3, so 100 draws miss it with probability (2/3)^100
    expected = 0.9 * (capacity - half.trapped)
    assert safe_volume(VARIANT, belief, np.random.default_rng(1)) == pytest.approx(expected, rel=1e-9)


def test_safe_fill_injects_the_safe_volume_then_stops():
    s = drilled(ROOMY)
    belief = ParticleBelief.uniform([s], ())
    steps = injection_plan(0.9 * leak_onset(s), (0.01, 0.07), 0.1)
    run = OptionRun(Option("safe-fill"), VARIANT)
    actions = []
    while not run.terminated:
        actions.append(run.next_action(belief, np.random.default_rng(0)))
    assert actions == [*(Inject(r) for r in steps), Stop()]
    assert run.steps == len(steps) + 1 and len(steps) > 1
    with pytest.raises(ValueError, match="terminated"):
        run.next_action(belief, np.random.default_rng(0))


def test_infer_geology_injects_then_monitors_in_order():
    s = drilled(ROOMY)
    o1, o2 = (Observe(c) for c in VARIANT.config.observation_configurations)
    belief = ParticleBelief.uniform([s], ())
    steps = injection_plan(0.9 * leak_onset(s), (0.01, 0.07), 0.1)
    run = OptionRun(Option("infer-geology", monitor=(o1, o2)), VARIANT)
    actions = [run.next_action(belief, np.random.default_rng(0)) for _ in range(len(steps) + 1)]
    assert actions == [*(Inject(r) for r in steps), o1] and not run.terminated
    assert run.next_action(belief, np.random.default_rng(0)) == o2 and run.terminated


def test_infer_geology_without_room_only_monitors():
    # a leaky realization of the kit stores less than one step at 0.8: nothing is injected
    s = drilled(VARIANT.state_from_realization(0.05, 0.1, 0.5, 0.5), 0.8)
    assert 0.9 * leak_onset(s) < 0.001
    o1 = Observe(VARIANT.config.observation_configurations[0])
    run = OptionRun(Option("infer-geology", monitor=(o1,)), VARIANT)
    assert run.next_action(ParticleBelief.uniform([s], ()), np.random.default_rng(0)) == o1
    assert run.terminated


def test_a_single_action_option_terminates_after_one_step():
    run = OptionRun(Option("single", Stop()), VARIANT)
    assert run.next_action(None, np.random.default_rng(0)) == Stop() and run.terminated


def test_the_search_runs_an_option_with_discounted_reward_and_stops_at_the_depth():
    """A deterministic belief (one state): the option's reward is Σ_j γ^j r_{j+1} over its steps, and
    the run ends once d − k < 0 (at most d + 1 steps, COTS.jl's loop condition)."""
    s = drilled(ROOMY)
    belief = ParticleBelief.uniform([s] * 10, ())
    planner = COBeTS(VARIANT, COBeTSConfig(), BootstrapFilter(VARIANT, 10))
    steps = injection_plan(0.9 * leak_onset(s), (0.01, 0.07), 0.1)
    assert len(steps) > 4
    for d in (1, 3):
        end, r, c, k = planner._run_option(Option("safe-fill"), belief, d, np.random.default_rng(0))
        assert k == d + 1
        expected = sum(0.9**j * 100 * steps[j] * 0.1 for j in range(k))
        assert r == pytest.approx(expected, rel=1e-9) and c == (0.0,)
        assert end.particles[0].injected == pytest.approx(sum(steps[:k]) * 0.1, rel=1e-12)
    _, r, _, k = planner._run_option(Option("safe-fill"), belief, 25, np.random.default_rng(0))
    assert k == len(steps) + 1  # the whole plan and the Stop
    assert r == pytest.approx(sum(0.9**j * 100 * v * 0.1 for j, v in enumerate(steps)), rel=1e-9)


def test_an_option_cost_is_discounted_per_step():
    # a leaky realization: every injection step exits all of its volume after the first
    s = drilled(VARIANT.state_from_realization(0.05, 0.1, 0.5, 0.5), 0.8)
    planner = COBeTS(VARIANT, COBeTSConfig(), BootstrapFilter(VARIANT, 10))
    o1 = Observe(VARIANT.config.observation_configurations[0])
    belief = ParticleBelief.uniform([s] * 10, ())
    _, r, c, k = planner._run_option(
        Option("infer-geology", monitor=(o1, o1)), belief, 25, np.random.default_rng(0)
    )
    assert k == 2 and c == (0.0,) and r == pytest.approx(-0.3 - 0.9 * 0.3)


# -- the search and the agent --------------------------------------------------------------------------------


def test_safe_action_policy_by_hand():
    tree = OptionTree(1)
    b = tree.add_belief(ParticleBelief.uniform(["s"], ()))
    for option in (Option("single", "a"), Option("single", "b"), Option("single", "c")):
        tree.add_action(b, option)
    tree.q[:] = [3.0, 2.0, 2.0]
    tree.qc[:] = [(2e-6,), (1e-7,), (0.0,)]
    assert safe_action_policy(tree, b, (1e-6,)) == 1  # the best q within the budget, the first on ties
    assert safe_action_policy(tree, b, (1e-5,)) == 0
    tree.qc[:] = [(3e-6,), (5e-6,), (2e-6,)]
    assert safe_action_policy(tree, b, (1e-6,)) == 2  # none feasible: the least violation


def test_dual_ascent_and_the_safe_rule_on_a_gamble():
    settings = {"n_iterations": 200, "dual_step": 0.5, "leaf": "zero"}
    tight = COBeTS(Gamble(0.0), COBeTSConfig(**settings), BootstrapFilter(Gamble(0.0), 10))
    result = tight.search(ParticleBelief.uniform(["start"], ()), (0.0,), np.random.default_rng(0))
    assert result.option == Option("single", "safe") and result.lam[0] > 0.5
    loose = COBeTS(Gamble(1.0), COBeTSConfig(**settings), BootstrapFilter(Gamble(1.0), 10))
    result = loose.search(ParticleBelief.uniform(["start"], ()), (1.0,), np.random.default_rng(0))
    assert result.option == Option("single", "risky") and result.lam == (0.0,)


def test_same_seed_same_search():
    planner = build_cobets_planner(VARIANT, COBETS_SPEC.resolve(SMALL))
    # half of the particles leak at the first injection: the returns depend on the draws
    states = [VARIANT.initial_state(np.random.default_rng(i)) for i in range(4)]
    states += [VARIANT.state_from_realization(*r) for r in CCS_LEAKY_REALIZATIONS]
    reading = VARIANT.gen(states[0], Drill(0.5), np.random.default_rng(0)).observation
    belief = ParticleBelief.uniform([drilled(s) for s in states], ((Drill(0.5), reading),))
    first = planner.search(belief, (1e-6,), np.random.default_rng(5), tree_queries=30)
    again = planner.search(belief, (1e-6,), np.random.default_rng(5), tree_queries=30)
    other = planner.search(belief, (1e-6,), np.random.default_rng(6), tree_queries=30)
    assert first.option == again.option and first.stats["root"] == again.stats["root"]
    assert first.stats["lambda"] == again.stats["lambda"] and first.stats["tree_queries"] == 30
    assert other.stats["root"] != first.stats["root"]


def test_an_option_cost_is_the_discounted_sum_over_its_steps(monkeypatch):
    """C = Σ_j γ^j c_{j+1}: three injections into a trap that holds less than one step."""
    s = drilled(VARIANT.state_from_realization(0.05, 0.1, 0.5, 0.5), 0.8)
    monkeypatch.setattr(OptionRun, "_plan", lambda self, belief, rng: [Inject(0.07)] * 3 + [Stop()])
    planner = COBeTS(VARIANT, COBeTSConfig(), BootstrapFilter(VARIANT, 10))
    _, r, c, k = planner._run_option(
        Option("safe-fill"), ParticleBelief.uniform([s] * 10, ()), 25, np.random.default_rng(0)
    )
    exited = [s.curve.split(0.007 * j, s.porosity)[1] for j in range(4)]
    trapped = [s.curve.split(0.007 * j, s.porosity)[0] for j in range(4)]
    steps = [exited[j + 1] - exited[j] for j in range(3)]
    assert k == 4 and all(step > 0 for step in steps)
    assert c[0] == pytest.approx(sum(0.9**j * steps[j] for j in range(3)), rel=1e-12)
    assert r == pytest.approx(sum(0.9**j * 100 * (trapped[j + 1] - trapped[j]) for j in range(3)), abs=1e-12)


def test_the_budget_update_by_hand():
    eps = float(np.finfo(float).eps)
    assert options_budget((1e-6,), (0.0,), 0.9) == (1e-6 / 0.9,)
    assert options_budget((1e-6,), (2e-6,), 0.9) == (eps,)


def test_expected_step_cost_of_a_sure_leak():
    s = drilled(VARIANT.state_from_realization(0.05, 0.1, 0.5, 0.5), 0.8)
    after = VARIANT.gen(s, Inject(0.07), np.random.default_rng(0)).next_state
    belief = ParticleBelief.uniform([s, s], ())
    cost = expected_step_cost(VARIANT, belief, Inject(0.07), np.random.default_rng(0), 10)
    assert after.exited > 0 and cost == pytest.approx((after.exited,), rel=1e-12)
    assert expected_step_cost(VARIANT, belief, Stop(), np.random.default_rng(0), 10) == (0.0,)


def test_the_agent_keeps_an_option_until_it_terminates():
    agent = COBETS_SPEC.build(VARIANT, SMALL, Budget(tree_queries=10), np.random.default_rng(3))
    state, rng = ROOMY, np.random.default_rng(4)
    options = []
    for _ in range(12):
        action = agent.act()
        info = agent.info
        assert info["new_option"] == ("search" in info) and info["option_step"] >= 1
        assert info["new_option"] == (info["option_step"] == 1)
        assert info["remaining_budget"][0] > 0
        options.append((info["option"], info["new_option"]))
        step = VARIANT.gen(state, action, rng)
        agent.observe(action, step.observation)
        state = step.next_state
        if VARIANT.is_terminal(state):
            break
    # every step continues the option before it, or starts one after a terminated run
    pairs = zip(options[1:], options[:-1], strict=True)
    assert all(new or option == previous for (option, new), (previous, _) in pairs)


def test_defaults_are_the_icra_experiment():
    """sisl/COBTSExperiments experiments/run_spillpoint.jl, lines 23-37, 68-94 and 168-176."""
    d = COBETS_SPEC.defaults()
    expected = {
        "tree_queries": 100, "depth": 25, "c": 30.0, "nu": 0.0, "k_state": 5.0, "alpha_state": 0.25,
        "enable_action_pw": False, "dual_step": 1e4, "init_lambda": 0.0, "lambda_max": 0.0,
        "final": "safe", "leaf": "qmdp", "search_filter": "sir", "search_particles": 100,
        "search_samples": 50, "search_cpu_seconds": 1.0, "n_particles": 200, "samples_per_iteration": 100,
        "max_cpu_seconds": 60.0, "belief": "paper-sir", "budget_update": True, "cost_draws": 100,
    }  # fmt: skip
    assert {k: d[k] for k in expected} == expected
    assert COBETS_PARAMETERS["final"].choices == FINALS and COBETS_PARAMETERS["leaf"].choices == LEAVES
    planner = build_cobets_planner(VARIANT, d)
    assert planner.lambda_max == (math.inf,) and planner.search_filter.n_particles == 100


def test_bad_configuration_names_the_parameter():
    with pytest.raises(ValueError, match="final"):
        COBeTSConfig(final="best")
    with pytest.raises(ValueError, match="depth"):
        COBeTSConfig(depth=0)


def test_the_ucb_final_rule_draws_from_the_options_within_nu():
    """final="ucb": the decision is a draw from the greedy λ-rule's maximisers and the options within ν
    (CPFT-DPW's stochastic policy); the safe rule keeps one option."""
    gamble, belief = Gamble(1.0), ParticleBelief.uniform(["start"], ())
    for final, nu, size in (("ucb", 10.0, 2), ("ucb", 0.0, 1), ("safe", 10.0, 1)):
        config = COBeTSConfig(n_iterations=50, final=final, nu=nu, leaf="zero")
        result = COBeTS(gamble, config, BootstrapFilter(gamble, 10)).search(
            belief, (1.0,), np.random.default_rng(0)
        )
        assert len(result.policy) == size
        assert result.option in [result.tree.a_labels[n] for n in result.policy]
        assert result.stats["policy"] == [result.tree.a_labels[n].label for n in result.policy]
