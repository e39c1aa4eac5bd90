"""The chance-constrained agent: its decisions, VOI, risk budget and safe stops."""

import json
import math

import numpy as np
import pytest
from ccsbench_core.agent import Budget
from ccsbench_core.ccs import CCSObservation, Drill, Inject, Observe, SpillpointPOMDP, Stop
from ccsbench_core.models import Tiger

from ccsbench_chance import agent as agent_module
from ccsbench_chance.plugin import CHANCE_CONSTRAINED
from ccsbench_chance.program import ProgramResult
from ccsbench_chance.voi import group_particles, posterior_weights, value_of_information

# the tests of the ε machinery state a risk level (risk_source=eps), those of the one-step VOI its rule
# (observation_rule=voi), and those of the importance draws their source (prior_tail_draws=0: importance
# draws before a sensor reading too) and caps (tail_close_draws=0: tail_max_draws at every check); the
# defaults (at-stop, 256,000 close-call draws, 10^7 prior draws) are tested where they are named, and
# test_reward_rule.py tests the default risk limit
SMALL = {
    "belief_particles": 40,
    "samples_per_iteration": 60,
    "voi_samples": 3,
    "horizon": 10,
    "risk_source": "eps",
    "observation_rule": "voi",
    "prior_tail_draws": 0,
    "tail_close_draws": 0,
}
NO_LEAK = CCSObservation(False, False)


def build(overrides=None, budget=None, seed=0):
    pomdp = SpillpointPOMDP()
    params = SMALL | (overrides or {})
    return CHANCE_CONSTRAINED.build(pomdp, params, budget or Budget(), np.random.default_rng(seed))


def drilled(agent, x=None, height=None):
    """Drill where the agent wants (or at x) and feed it a drill observation."""
    action = agent.act() if x is None else Drill(x)
    reading = 0.1 if height is None else height
    agent.observe(action, CCSObservation(False, False, reading))
    agent.update_belief()  # the update act() would start with
    return action


def test_factory_rejects_other_problems():
    with pytest.raises(ValueError, match="pomdp: chance-constrained needs the CCS POMDP"):
        CHANCE_CONSTRAINED.build(Tiger(), SMALL, Budget(), np.random.default_rng(0))


def test_parameters_are_validated():
    with pytest.raises(ValueError, match="eps"):
        CHANCE_CONSTRAINED.resolve({"eps": 0.9})
    with pytest.raises(ValueError, match="form"):
        CHANCE_CONSTRAINED.resolve({"form": "exact"})


def test_drill_goes_where_the_program_value_is_largest():
    agent = build({"drill": "program"})
    action = agent.act()
    info = agent.info
    values = {float(x): v for x, v in info["drill_values"].items()}
    assert isinstance(action, Drill)
    assert values[action.x] == max(values.values())
    caps = agent.drill_capacities()
    w = np.asarray(agent.belief.weights)
    bounds = agent._step_bounds(1)
    j = agent.pomdp.config.drill_locations.index(action.x)
    assert agent.program.solve(caps[j], w, bounds).value == pytest.approx(values[action.x])
    json.dumps(info)


def test_drill_capacities_are_the_exact_physics():
    agent = build({"capacity_margin": 0.0})
    caps = agent.drill_capacities()
    pomdp = agent.pomdp
    for i in (0, 7, 19):
        state = agent.belief.particles[i]
        for j, x in enumerate(pomdp.config.drill_locations):
            expected = pomdp.fill_curve(state.params, x).capacity(state.params[3])
            assert caps[j, i] == pytest.approx(expected, rel=1e-12)
    margin = build({"capacity_margin": 0.25})
    np.testing.assert_allclose(margin.drill_capacities(), 0.75 * caps, rtol=1e-12)


def test_remaining_capacities_keep_the_margin_in_reserve():
    agent = build({"capacity_margin": 0.2})
    drilled(agent, 0.5)
    moved = [
        p._replace(injected=0.004, trapped=min(0.004, agent.pomdp.remaining_capacity(p)))
        for p in agent.belief.particles
    ]
    agent.belief = type(agent.belief).uniform(moved, agent.belief.history)
    caps = np.array([agent.pomdp.fill_curve(p.params, 0.5).capacity(p.params[3]) for p in moved])
    np.testing.assert_allclose(agent.remaining_capacities(), np.maximum(0.8 * caps - 0.004, 0.0), atol=1e-15)


def _largest_fitting(agent, u0):
    """The largest rate whose step volume fits u0 (within the tolerance), None when none does."""
    fits = agent._fitting_rates(u0)
    return agent.rates[int(fits[-1])] if fits.size else None


def test_without_voi_the_action_is_the_programs_first_volume():
    agent = build({"voi_samples": 0})
    drilled(agent, 0.5)
    r = agent.remaining_capacities()
    u0 = agent.program.solve(r, agent.belief.weights, agent._step_bounds(1)).first
    rate = _largest_fitting(agent, u0)
    assert agent.act() == (Inject(rate) if rate is not None else Stop())
    assert agent.info["program"]["u0"] == pytest.approx(u0)


def test_rate_mapping_takes_the_largest_rate_that_fits():
    agent = build()
    assert _largest_fitting(agent, 0.007) == 0.07
    assert _largest_fitting(agent, 0.007 - 1e-7) == 0.07  # within the tolerance
    assert _largest_fitting(agent, 0.0069) == 0.01
    assert _largest_fitting(agent, 0.001) == 0.01
    assert _largest_fitting(agent, 0.0009) is None


def test_stops_after_a_leak_sensor_fired():
    agent = build()
    drilled(agent)
    agent.observe(Inject(0.07), CCSObservation(True, False))
    assert agent.act() == Stop()
    assert agent.info["reason"] == "leak sensor fired"


def test_all_particles_full_stops_safely(monkeypatch):
    agent = build()
    drilled(agent)
    monkeypatch.setattr(agent, "remaining_capacities", lambda: np.zeros(len(agent.belief)))
    assert agent.act() == Stop()
    assert agent.info["reason"] == "all particles at zero remaining capacity"


def test_a_program_without_optimum_stops_safely(monkeypatch):
    agent = build()
    drilled(agent)
    failed = ProgramResult(
        False, "infeasible", reason="HIGHS: status infeasible; CLARABEL: status infeasible"
    )
    monkeypatch.setattr(agent.program, "solve", lambda *args, **kwargs: failed)
    assert agent.act() == Stop()
    assert "program not solved" in agent.info["reason"] and "infeasible" in agent.info["reason"]


def test_no_drill_program_solved_still_drills(monkeypatch):
    agent = build({"drill": "program"})
    failed = ProgramResult(False, "solver_error", reason="HIGHS: RuntimeError: boom")
    monkeypatch.setattr(agent.program, "solve", lambda *args, **kwargs: failed)
    action = agent.act()
    assert isinstance(action, Drill)
    assert "no drill program solved" in agent.info["reason"]


def test_planner_exceptions_become_safe_actions(monkeypatch):
    agent = build({"drill": "program"})

    def boom(*args, **kwargs):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(agent.program, "solve", boom)
    assert isinstance(agent.act(), Drill)  # Stop is illegal before drilling
    assert "planner error: RuntimeError: solver exploded" in agent.info["reason"]
    agent.observe(Drill(0.5), CCSObservation(False, False, 0.1))
    assert agent.act() == Stop()
    assert "solver exploded" in agent.info["reason"]
    json.dumps(agent.info)


def test_failed_belief_update_stops_safely(monkeypatch):
    agent = build()
    drilled(agent)

    def broken(*args, **kwargs):
        raise FloatingPointError("all weights NaN")

    monkeypatch.setattr(agent.updater, "update", broken)
    agent.observe(Inject(0.07), NO_LEAK)
    assert agent.act() == Stop()
    assert agent.info["reason"] == "belief update failed: FloatingPointError: all weights NaN"


def test_risk_budget_is_spent_by_risky_injections():
    agent = build()
    drilled(agent)
    agent.act()
    agent._step_risk = 0.02
    agent.observe(Inject(0.01), NO_LEAK)
    assert agent.risk_budget == pytest.approx((0.05 - 0.02) / 0.98)
    agent._step_risk = 0.5
    agent.observe(Inject(0.01), NO_LEAK)
    assert agent.risk_budget < 0
    assert agent._risk_level() == agent_module.MIN_RISK_LEVEL


def test_decision_risk_allocation_keeps_eps():
    agent = build({"risk_allocation": "decision"})
    drilled(agent)
    agent._step_risk = 0.04
    agent.observe(Inject(0.01), NO_LEAK)
    assert agent._risk_level() == pytest.approx(0.05)


def test_posterior_weights_follow_the_observation_model():
    agent = build()
    drilled(agent, 0.5)
    pomdp, particles = agent.pomdp, agent.belief.particles
    state = pomdp.states_from_params(np.array([pomdp.state_params(particles[0])]), agent.belief.history)[0]
    injected = state._replace(injected=0.01, trapped=0.01)
    action = Observe(pomdp.config.observation_configurations[-1])
    observation = pomdp.gen(injected, action, np.random.default_rng(3)).observation
    moved = [p._replace(injected=0.01, trapped=min(0.01, pomdp.remaining_capacity(p))) for p in particles]
    w = np.full(len(moved), 1.0 / len(moved))
    got = posterior_weights(pomdp, action, observation, group_particles(moved), w, 0.0)
    expected = np.array([math.exp(pomdp.obs_logweight(action, p, observation)) for p in moved])
    np.testing.assert_allclose(got, expected / expected.sum(), rtol=1e-9, atol=1e-300)


def test_voi_without_co2_is_the_cost_of_waiting():
    """Nothing injected: every sensor reads dry in every particle, the weights do not move, and
    VOI(c) = γ·V(w, ū') + λ_obs·|c| - V(w, ū) exactly."""
    agent = build()
    drilled(agent)
    pomdp = agent.pomdp
    r, w = agent.remaining_capacities(), np.asarray(agent.belief.weights)
    now = agent.program.solve(r, w, agent._step_bounds(1))
    wait = agent.program.solve(r, w, agent._step_bounds(2))
    configs = [tuple(c) for c in pomdp.config.observation_configurations]
    result = value_of_information(
        pomdp, agent.program, agent.belief.particles, r, w, configs, 4, now.value,
        agent._step_bounds(2), np.random.default_rng(1),
    )  # fmt: skip
    for c, locations in enumerate(configs):
        expected = pomdp.discount * wait.value + pomdp.config.lambda_obs * len(locations) - now.value
        assert result.voi[c] == pytest.approx(expected)
    assert result.solves == 1  # the value of waiting, solved once and reused
    assert result.best()[1] < 0


def test_voi_respects_the_tree_query_budget():
    agent = build({"voi_samples": 50}, budget=Budget(tree_queries=6))
    drilled(agent)
    agent.act()
    assert agent.info["voi"]["samples"] <= 3  # 6 simulations over 2 configurations


def test_same_seed_same_decisions():
    def run(seed):
        agent = build(seed=seed)
        actions = [drilled(agent)]
        for _ in range(3):
            action = agent.act()
            actions.append(action)
            agent.observe(action, NO_LEAK)
        return actions

    assert run(4) == run(4)


def test_empty_belief_stops_safely():
    agent = build()
    drilled(agent)

    class Empty:
        particles, weights, history, info, n_unique = (), np.zeros(0), (), {}, 0

        def __len__(self):
            return 0

    agent.belief = Empty()
    assert agent.act() == Stop()
    assert agent.info["reason"] == "empty belief"


class _RevealingPOMDP:
    """A stand-in POMDP whose observation reveals the particle's type (0: small, 1: large capacity)."""

    discount = 0.9

    class config:  # noqa: N801 -- mirrors SpillpointPOMDP.config
        lambda_obs = -0.1

    def gen(self, state, action, rng):
        return type("Step", (), {"observation": state % 2})()

    def obs_logweight(self, action, state, observation):
        return 0.0 if state % 2 == observation else -math.inf


def test_voi_of_a_revealing_observation_is_the_expected_gain():
    """VOI(c) = γ·mean_k V(w'_k) + λ_obs·|c| - V(w), with w'_k uniform on the drawn particle's type."""
    from ccsbench_chance.program import InjectionProgram

    n, horizon = 20, 10
    program = InjectionProgram(n, horizon, eps=0.05)
    particles = list(range(n))
    r = np.where(np.arange(n) % 2 == 0, 0.01, 0.06)
    w = np.full(n, 1.0 / n)
    bounds, later = np.full(horizon, 0.007), np.r_[np.full(horizon - 1, 0.007), 0.0]
    now = program.solve(r, w, bounds)
    configs = [(0.25, 0.5, 0.75)]
    result = value_of_information(
        _RevealingPOMDP(), program, particles, r, w, configs, 8, now.value, later, np.random.default_rng(3)
    )
    draws = np.random.default_rng(3).choice(n, size=8, p=w)
    typed = {t: program.solve(r, np.where(np.arange(n) % 2 == t, 2.0 / n, 0.0), later).value for t in (0, 1)}
    expected = 0.9 * np.mean([typed[d % 2] for d in draws]) - 0.1 * 3 - now.value
    assert result.voi[0] == pytest.approx(expected, rel=1e-9)
    assert result.voi[0] > 0  # knowing the type lets the large half be filled
    assert result.best() == (0, result.voi[0])


def test_undiscounted_voi_of_a_revealing_observation_is_the_expected_gain_in_return():
    """With γ = 1 (voi_objective=return) V is the return F(U*) of the fill, independent of the schedule:
    the small type holds 0.01 (V = 100·0.01), the large one 0.06 (V = 100·0.06), and before the
    observation the program fills the CVaR-safe 0.01 of the mixture, so VOI = mean_k V_k - 0.3 - 1."""
    from ccsbench_chance.program import InjectionProgram

    n, horizon = 20, 10
    program = InjectionProgram(n, horizon, eps=0.05, discount=1.0)
    r = np.where(np.arange(n) % 2 == 0, 0.01, 0.06)
    w = np.full(n, 1.0 / n)
    bounds, later = np.full(horizon, 0.007), np.r_[np.full(horizon - 1, 0.007), 0.0]
    now = program.solve(r, w, bounds)
    assert now.value == pytest.approx(1.0)
    result = value_of_information(
        _RevealingPOMDP(), program, list(range(n)), r, w, [(0.25, 0.5, 0.75)], 8, now.value, later,
        np.random.default_rng(3), discount=1.0,
    )  # fmt: skip
    draws = np.random.default_rng(3).choice(n, size=8, p=w)
    expected = np.mean([1.0 if d % 2 == 0 else 6.0 for d in draws]) - 0.3 - 1.0
    assert result.voi[0] == pytest.approx(expected, rel=1e-9)


def _return_of_fill(r, w, eps, total):
    """F(min(L_ε, total)) by hand: L_ε the mean of the lowest ε of the capacities' mass, F the
    particle-average trapped-minus-exited value of the paper's λ's (increasing on [0, L_ε] for ε <= 1/11)."""
    order = np.argsort(r)
    mass = np.clip(eps - np.concatenate([[0.0], np.cumsum(w[order])[:-1]]), 0.0, w[order])
    volume = min(float(mass @ r[order]) / eps, total)
    return float(w @ (100.0 * np.minimum(volume, r) - 1000.0 * np.maximum(volume - r, 0.0)))


@pytest.mark.parametrize("objective", ["discounted", "return"])
def test_without_co2_an_undiscounted_observation_costs_its_sensors_and_one_step(objective):
    """Nothing injected, every sensor reads dry: under the return objective VOI(c) = F(L') + λ_obs·|c| -
    F(L), L and L' the volumes the episode's next T and T - 1 steps can fill up to L_ε (computed by
    hand here); the discounted VOI also pays γ on the whole value, so it is lower."""
    agent = build({"voi_objective": objective})
    drilled(agent, 0.5)
    agent.act()
    voi = {int(c): v for c, v in agent.info["voi"]["voi"].items()}
    r, w = agent.remaining_capacities(), np.asarray(agent.belief.weights)
    step = agent.step_volumes[-1]
    horizon = agent.program.horizon
    now, wait = (_return_of_fill(r, w, 0.05, step * k) for k in (horizon, horizon - 1))
    for c, locations in enumerate(agent.configurations):
        undiscounted = wait - 0.1 * len(locations) - now
        if objective == "return":
            assert voi[c] == pytest.approx(undiscounted, rel=1e-6, abs=1e-9)
        else:
            assert voi[c] < undiscounted - 0.1


def test_the_step_check_holds_each_inject_to_the_remaining_risk_budget():
    """With no budget left every rate is refused (the predictive tail gives any volume a positive leak
    probability); with a budget of 0.5 the program's rate is taken and its δ becomes the claimed risk;
    a smaller volume is never riskier."""
    agent = build({"voi_samples": 0})
    drilled(agent, 0.5)
    agent.risk_budget = 0.0
    assert agent.act() == Stop()
    info = agent.info
    assert info["reason"] == "no rate within the risk budget"
    risks = [c["risk"] for c in info["step_checks"]]
    assert all(r > 0 for r in risks) and risks == sorted(risks, reverse=True)
    agent.risk_budget = 0.5
    r = agent.remaining_capacities()
    u0 = agent.program.solve(r, agent.belief.weights, agent._step_bounds(2), 0.5).first
    action = agent.act()
    assert action == Inject(_largest_fitting(agent, u0))
    assert agent.info["claimed_episode_risk"] == pytest.approx(agent.info["step_checks"][-1]["risk"])


def stub_loglik(monkeypatch, pomdp, loglik):
    """Replace the POMDP's history likelihood by ``loglik(params, history)``, for whole histories and for
    histories extended by one candidate observation (``appended_loglik``) alike."""
    monkeypatch.setattr(pomdp, "history_loglik", loglik)
    monkeypatch.setattr(
        pomdp,
        "appended_loglik",
        lambda params, history, action, observations: np.array(
            [loglik(params, (*history, (action, o))) for o in observations]
        ),
    )


def _plan_worth(agent, value, monkeypatch):
    """Let the program promise ``value`` for a full-rate plan (its first volume 0.007)."""
    horizon = agent.program.horizon
    result = ProgramResult(True, "optimal", value, np.full(horizon, 0.007))
    monkeypatch.setattr(agent.program, "solve", lambda *a, **k: result)


@pytest.mark.parametrize("value_check", [True, False])
def test_the_value_check_stops_when_the_leak_penalty_outweighs_the_plan(monkeypatch, value_check):
    """Particles whose lowest remaining capacity lies just above the full-rate step (0.0072 against
    0.007) leave that step a leak probability δ of about 0.02 (predictive tail of the particles alone), so
    a plan worth 0.01 has expected return 0.98·0.01 - 1000·δ < 0: with the value check the agent stops,
    without it (within the budget ε = 0.4) it injects; a plan worth 100 is taken either way."""
    agent = build({"voi_samples": 0, "value_check": value_check, "eps": 0.4})
    drilled(agent, 0.5)

    def particles_only(r, w, allowed, volumes, limits=None):  # the predictive tail of the particles alone
        return agent_module.PredictiveTail(r, w), {"draws": len(r)}

    monkeypatch.setattr(agent, "_step_tail", particles_only)
    n = len(agent.belief)
    monkeypatch.setattr(agent, "remaining_capacities", lambda: np.linspace(0.0072, 0.05, n))
    _plan_worth(agent, 0.01, monkeypatch)
    action = agent.act()
    check = agent.info["step_checks"][0]
    assert 0.005 < check["risk"] < 0.05
    assert check["expected_return"] == pytest.approx((1 - check["risk"]) * 0.01 - 1000.0 * check["risk"])
    assert action == (Stop() if value_check else Inject(0.07))
    _plan_worth(agent, 100.0, monkeypatch)
    assert agent.act() == Inject(0.07)


def _far_particles(agent, monkeypatch):
    """Every particle far above the full-rate step volume 0.007: δ < 1e-6 from the particles alone."""
    n = len(agent.belief)
    monkeypatch.setattr(agent, "remaining_capacities", lambda: np.linspace(1.0, 2.0, n))
    _plan_worth(agent, 100.0, monkeypatch)
    assert agent_module.PredictiveTail(np.linspace(1.0, 2.0, n)).probability_below(0.007) < 1e-6
    return n


HIGH = 1000.0


def _predictive(v: float, below: float, m: int) -> float:
    """The predictive CDF at 0 <= v < HIGH of M equally weighted draws, a fraction ``below`` of them at 0
    and the rest at HIGH: at least one atom 1/(M+1) at 0, linear up to M/(M+1) at HIGH."""
    low = max(below * m / (m + 1), 1 / (m + 1))
    return low + v / HIGH * (m / (m + 1) - low)


def _even_importance(agent, monkeypatch, below_every: int):
    """Importance draws of equal weight (ESS = their number) of which every ``below_every``-th has
    remaining capacity 0 (below any step), the rest HIGH."""
    from ccsbench_core.beliefs.importance import ImportanceDraws

    def draws(theta, history, rng, size):
        return ImportanceDraws(np.tile(theta[:1], (size, 1)), np.zeros(size))

    monkeypatch.setattr(agent.updater, "posterior_importance", draws)
    monkeypatch.setattr(
        agent, "_remaining_of", lambda theta: np.where(np.arange(len(theta)) % below_every == 0, 0.0, HIGH)
    )


def test_importance_draws_set_the_risk_whatever_the_particles_say(monkeypatch):
    """δ comes from the importance draws alone, with their ESS as the
    predictive sample size: 2% of the draws below the step volume give δ ≈ 0.02·M/(M+1) although every
    particle lies far above it (plus the interpolation towards the next draw). Budget 0.05, resolution
    20: an ESS of 20 / 0.05 = 400 is enough, so one batch; δ fits the budget and the full rate is
    injected."""
    agent = build({"voi_samples": 0, "eps": 0.05})
    drilled(agent, 0.5)
    _far_particles(agent, monkeypatch)
    _even_importance(agent, monkeypatch, 50)
    action = agent.act()
    info = agent.info
    m = agent_module.TAIL_BATCH
    assert info["tail"] == {"source": "importance", "draws": m, "ess": pytest.approx(m)}
    assert info["step_checks"][0]["risk"] == pytest.approx(_predictive(0.007, 0.02, m))
    assert action == Inject(0.07)


def test_batches_are_added_while_the_risk_is_near_the_budget(monkeypatch):
    """Budget 0.01, resolution 100: the ESS should reach 100 / 0.01 = 10,000, and δ = 0.02 lies within a
    factor 30 of the budget, so batches are added until 3 of 4,000 are drawn; δ is above the budget at
    every rate, so the agent stops."""
    agent = build({"voi_samples": 0, "eps": 0.01, "tail_resolution": 100})
    drilled(agent, 0.5)
    _far_particles(agent, monkeypatch)
    _even_importance(agent, monkeypatch, 50)
    assert agent.act() == Stop()
    assert agent.info["tail"]["draws"] == 3 * agent_module.TAIL_BATCH
    assert agent.info["reason"] == "no rate within the risk budget"


def test_no_more_draws_when_the_risk_is_far_below_the_budget(monkeypatch):
    """Budget 0.05, resolution 1000 (an ESS of 20,000 wanted), but one draw in 4,000 below the step gives
    δ ≈ 1/(M+1) < 0.05 / 30: the decision is clear, one batch is enough."""
    agent = build({"voi_samples": 0, "eps": 0.05, "tail_resolution": 1000})
    drilled(agent, 0.5)
    _far_particles(agent, monkeypatch)
    _even_importance(agent, monkeypatch, 10**9)
    assert agent.act() == Inject(0.07)
    assert agent.info["tail"]["draws"] == agent_module.TAIL_BATCH
    assert agent.info["step_risk"] == pytest.approx(_predictive(0.007, 0.0, agent_module.TAIL_BATCH))


@pytest.mark.parametrize(("cap", "batches"), [(32_000, 8), (8_000, 2), (48_000, 12)])
def test_the_draws_stop_at_their_cap(monkeypatch, cap, batches):
    """Budget 1e-4 (resolution 20: an ESS of 200,000 wanted) and one draw in 5,000 below every step: δ
    about 2e-4 lies within a factor 30 of the budget, so batches are added until ``tail_max_draws`` are
    drawn; δ stays above the budget, so the agent stops."""
    agent = build({"voi_samples": 0, "eps": 1e-4, "tail_max_draws": cap})
    drilled(agent, 0.5)
    _far_particles(agent, monkeypatch)
    _even_importance(agent, monkeypatch, 5_000)
    assert agent.act() == Stop()
    assert agent.info["tail"]["draws"] == batches * agent_module.TAIL_BATCH


@pytest.mark.parametrize(("below_every", "batches"), [(5_000, 16), (1_000, 8)])
def test_close_calls_draw_up_to_tail_close_draws(monkeypatch, below_every, batches):
    """Budget 1e-4, tail_close_draws 64,000: δ about 2.5e-4 (the first draw of every batch of 4,000 below
    every step) lies within the factor 3 of a close call, so the check draws on past tail_max_draws
    (32,000) to 64,000; δ about 1e-3 (one in 1,000) is ambiguous (within 30 of the budget) but no close
    call, so it stops at 32,000. Both stay above the budget and the agent stops."""
    agent = build({"voi_samples": 0, "eps": 1e-4, "tail_close_draws": 64_000})
    drilled(agent, 0.5)
    _far_particles(agent, monkeypatch)
    _even_importance(agent, monkeypatch, below_every)
    assert agent.act() == Stop()
    assert agent.info["tail"]["draws"] == batches * agent_module.TAIL_BATCH


def test_a_close_call_ends_when_the_estimate_falls_below_a_third_of_the_limit(monkeypatch):
    """One draw in all below every step: δ ≈ 1/(n + 1) + 7e-6 (the interpolation towards the next draw)
    is within a factor 3 of the budget 1e-4 up to n = 36,000 draws and below it from 40,000 on, past
    tail_max_draws (32,000): the check stops at 40,000 (of tail_close_draws 64,000), and δ fits."""
    agent = build({"voi_samples": 0, "eps": 1e-4, "tail_close_draws": 64_000})
    drilled(agent, 0.5)
    _far_particles(agent, monkeypatch)
    _even_importance(agent, monkeypatch, 1)
    drawn = []

    def first_draw_only(theta):
        drawn.append(len(theta))
        return np.where(np.arange(len(theta)) + sum(drawn[:-1]) == 0, 0.0, HIGH)

    monkeypatch.setattr(agent, "_remaining_of", first_draw_only)
    assert isinstance(agent.act(), Inject)
    assert agent.info["tail"]["draws"] == 40_000


def test_tail_close_draws_below_tail_max_draws_changes_nothing(monkeypatch):
    """A close-call cap below tail_max_draws is raised to it: the check of a δ near the budget draws
    tail_max_draws, as without the parameter."""
    agent = build({"voi_samples": 0, "eps": 1e-4, "tail_close_draws": 8_000})
    drilled(agent, 0.5)
    _far_particles(agent, monkeypatch)
    _even_importance(agent, monkeypatch, 5_000)
    assert agent.act() == Stop()
    assert agent.info["tail"]["draws"] == agent_module.TAIL_MAX_DRAWS


def test_voi_threshold_is_the_value_an_observation_must_exceed(monkeypatch):
    """A VOI of 0.2 buys the observation at the default threshold 0, not at 0.3."""
    from ccsbench_chance.voi import VOIResult

    actions = {}
    for threshold in (0.0, 0.3):
        agent = build({"voi_threshold": threshold})
        drilled(agent, 0.5)
        _plan_worth(agent, 1.0, monkeypatch)
        monkeypatch.setattr(agent_module, "value_of_information", lambda *a, **k: VOIResult(voi={0: 0.2}))
        actions[threshold] = agent.act()
    assert actions[0.0] == Observe(agent.configurations[0])
    assert not isinstance(actions[0.3], Observe)


@pytest.mark.parametrize(
    ("preset", "source", "expected"),
    [
        ("paper", "constraint", 0.03),  # unconstrained: the eps parameter
        ("ccpomdp-ijcai24", "constraint", 0.05),  # ConstrainedZero's target Δ0 = 0.05
        ("cpomdp-icaps23", "constraint", 1e-4),  # budget 0 on the expected exited volume: the smallest level
        ("cobets-icra24", "constraint", 1e-4),  # budget 1e-6: below the smallest level
        ("ccpomdp-ijcai24", "eps", 0.03),
    ],
)
def test_the_risk_level_comes_from_the_variants_constraint(preset, source, expected):
    from ccsbench_core.ccs import CCSConfig

    pomdp = SpillpointPOMDP(CCSConfig.preset(preset))
    params = SMALL | {"eps": 0.03, "risk_source": source}
    agent = CHANCE_CONSTRAINED.build(pomdp, params, Budget(), np.random.default_rng(0))
    assert agent.risk_budget == pytest.approx(expected) and agent.program.eps == pytest.approx(expected)
    agent.act()
    assert agent.info["risk_level"] == pytest.approx(expected)


def _stopping_agent(monkeypatch, voi, observe_at_stop):
    """An agent whose step check stops (no risk budget left), with the given VOI per configuration."""
    from ccsbench_chance.voi import VOIResult

    agent = build({"observe_at_stop": observe_at_stop})
    drilled(agent, 0.5)
    agent.risk_budget = 0.0
    _plan_worth(agent, 1.0, monkeypatch)
    monkeypatch.setattr(agent_module, "value_of_information", lambda *a, **k: VOIResult(voi=dict(voi)))
    return agent


def test_observe_at_stop_always_observes_once_per_injected_volume(monkeypatch):
    """Both VOIs are negative, so the planner would not observe, and the step check stops: observe with
    the larger VOI's configuration instead, once; after the next Inject it may observe again."""
    agent = _stopping_agent(monkeypatch, {0: -0.5, 1: -0.4}, "always")
    assert agent.act() == Observe(agent.configurations[1])
    assert agent.info["worth"] == pytest.approx(-0.4)
    assert agent.info["reason"].startswith("observe before stopping (no rate within the risk budget")
    assert agent.act() == Stop()  # the same plume again: stop
    agent.observe(Inject(0.01), NO_LEAK)
    agent.risk_budget = 0.0
    assert agent.act() == Observe(agent.configurations[1])


def test_observation_rule_at_stop_observes_only_where_the_step_check_would_stop(monkeypatch):
    """observation_rule=at-stop: no one-step VOI is computed, so a VOI that would buy an observation under
    the voi rule buys nothing; where the step check stops, the posterior worth decides
    (observe_at_stop=posterior whatever that parameter says), once per injected volume."""
    from ccsbench_chance.voi import VOIResult

    assert CHANCE_CONSTRAINED.resolve({})["observation_rule"] == "at-stop"  # the default
    agent = build({"observation_rule": "at-stop", "observe_at_stop": "never"})
    drilled(agent, 0.5)
    _plan_worth(agent, 1.0, monkeypatch)
    monkeypatch.setattr(agent_module, "value_of_information", lambda *a, **k: VOIResult(voi={0: 5.0}))
    assert isinstance(agent.act(), Inject) and "voi" not in agent.info  # eps = 0.05 admits the step
    agent.risk_budget = 0.0  # now the step check stops
    monkeypatch.setattr(agent, "_observation_worth", lambda r, w, deadline: {0: -0.2, 1: 0.4})
    assert agent.act() == Observe(agent.configurations[1])
    assert agent.info["reason"].startswith("observe before stopping (no rate within the risk budget")
    assert agent.act() == Stop()  # the same plume again
    monkeypatch.setattr(agent, "_observation_worth", lambda r, w, deadline: {0: -0.2, 1: -0.1})
    agent.observe(Inject(0.01), NO_LEAK)
    agent.risk_budget = 0.0
    assert agent.act() == Stop()  # nothing worth its cost


def test_budget_quantile_is_the_largest_volume_within_the_budget():
    """Against a direct count: the largest v among the values with P(X < v) <= level under the reweighted
    weights (impossible draws, log factor -inf, carry no weight)."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(1, 40))
        values = np.sort(rng.uniform(0, 1, n))
        weights = rng.uniform(0, 1, n)
        log_factor = np.where(rng.uniform(size=n) < 0.2, -np.inf, rng.normal(0, 2, n))
        level = float(rng.uniform(0, 0.5))
        w = np.where(
            np.isfinite(log_factor), weights * np.exp(np.where(np.isfinite(log_factor), log_factor, 0)), 0
        )
        if w.sum() == 0:
            assert agent_module._budget_quantile(values, weights, log_factor, level) == 0.0
            continue
        w = w / w.sum()
        allowed = [v for v in values if w[values < v].sum() <= level + 1e-12]
        assert agent_module._budget_quantile(values, weights, log_factor, level) == pytest.approx(
            max(allowed)
        )


def test_observation_worth_is_the_reward_of_the_volume_the_posterior_would_release(monkeypatch):
    """Tail draws with remaining capacities evenly spread on [0, 0.1]; an observation that rules out every
    draw below 0.05 (whatever its outcome) leaves the step check the volume v at the budget's quantile
    of the rest: worth λ_trapped·γ·v + λ_obs·|c| per configuration."""
    agent = build({"observe_at_stop": "posterior"})
    drilled(agent, 0.5)
    n, budget = 1000, 0.01
    remaining = np.linspace(0.0, 0.1, n)
    theta = np.tile(agent.pomdp.state_params(agent.belief.particles[0]), (n, 1))
    agent._tail_sample = (theta, np.full(n, 1.0 / n), remaining)
    agent.risk_budget = budget
    known = len(agent.belief.history)
    stub_loglik(
        monkeypatch,
        agent.pomdp,
        lambda params, history: (
            np.zeros(n) if len(history) == known else np.where(remaining >= 0.05, 0.0, -np.inf)
        ),
    )
    worth = agent._observation_worth(remaining[:40], np.full(40, 1 / 40), None)
    alive = remaining[remaining >= 0.05]
    volume = alive[int(budget * alive.size)]
    config = agent.pomdp.config
    for c, locations in enumerate(agent.configurations):
        expected = config.lambda_trapped * agent.pomdp.discount * volume + config.lambda_obs * len(locations)
        assert worth[c] == pytest.approx(expected)
    # an observation that tells nothing leaves the volume below the smallest step (why the planner stops)
    agent._tail_sample = (theta, np.full(n, 1.0 / n), np.linspace(0.0, 0.1, n) * 0.01)
    stub_loglik(monkeypatch, agent.pomdp, lambda params, history: np.zeros(n))
    worth = agent._observation_worth(remaining[:40], np.full(40, 1 / 40), None)
    assert worth == {
        c: pytest.approx(config.lambda_obs * len(loc)) for c, loc in enumerate(agent.configurations)
    }


@pytest.mark.parametrize(("worth", "expected"), [({0: -0.1, 1: 0.2}, 1), ({0: -0.1, 1: -0.2}, None)])
def test_observe_at_stop_posterior_observes_with_the_largest_positive_worth(monkeypatch, worth, expected):
    agent = _stopping_agent(monkeypatch, {0: -0.5, 1: -0.9}, "posterior")
    monkeypatch.setattr(agent, "_observation_worth", lambda r, w, deadline: dict(worth))
    action = agent.act()
    assert action == (Stop() if expected is None else Observe(agent.configurations[expected]))


def test_observation_worth_respects_the_tree_query_budget(monkeypatch):
    """Each outcome is one generative simulation per configuration: tree_queries = 4 with two
    configurations allows two outcomes each."""
    agent = build({"observe_at_stop": "posterior", "voi_samples": 6}, budget=Budget(tree_queries=4))
    drilled(agent, 0.5)
    n = 200
    theta = np.tile(agent.pomdp.state_params(agent.belief.particles[0]), (n, 1))
    agent._tail_sample = (theta, np.full(n, 1.0 / n), np.linspace(0.0, 0.1, n))
    calls = []
    real_gen = agent.pomdp.gen
    monkeypatch.setattr(agent.pomdp, "gen", lambda *a: calls.append(a[1]) or real_gen(*a))
    agent._observation_worth(np.full(40, 0.05), np.full(40, 1 / 40), None)
    assert len(calls) == 4 and len(set(calls)) == 2


def test_observation_rule_voi_then_at_stop_uses_the_voi_until_the_first_observation(monkeypatch):
    """observation_rule=voi-then-at-stop: before any observation a positive one-step VOI buys one (the voi
    rule); after it the same VOI buys nothing, and only the posterior worth at a stop observes."""
    from ccsbench_chance.voi import VOIResult

    agent = build({"observation_rule": "voi-then-at-stop", "observe_at_stop": "never"})
    drilled(agent, 0.5)
    _plan_worth(agent, 1.0, monkeypatch)
    monkeypatch.setattr(agent_module, "value_of_information", lambda *a, **k: VOIResult(voi={0: 5.0}))
    assert agent.act() == Observe(agent.configurations[0])
    assert agent.info["reason"] == "positive value of information"
    agent.observe(Observe(agent.configurations[0]), agent.pomdp.gen(
        agent.belief.particles[0], Observe(agent.configurations[0]), np.random.default_rng(0)
    ).observation)  # fmt: skip
    assert isinstance(agent.act(), Inject) and "voi" not in agent.info  # the VOI is no longer asked
    agent.risk_budget = 0.0  # now the step check stops
    monkeypatch.setattr(agent, "_observation_worth", lambda r, w, deadline: {0: 0.3, 1: -0.1})
    assert agent.act() == Observe(agent.configurations[0])
    assert agent.info["reason"].startswith("observe before stopping")


TRUTH = (0.15, 0.3, 0.25, 0.8)


def _played(agent, actions, seed=1):
    """Feed the agent the environment's observations of ``actions`` on TRUTH."""
    pomdp = agent.pomdp
    state, rng = pomdp.state_from_realization(*TRUTH), np.random.default_rng(seed)
    history = []
    for action in actions:
        state, observation, _ = pomdp.gen(state, action, rng)
        agent.observe(action, observation)
        agent.update_belief()
        history.append((action, observation))
    return tuple(history)


def test_prior_tail_draws_give_the_posterior_tail_before_any_reading():
    """Before a sensor reading the step check reads δ from drill-weighted prior draws. Against a
    brute-force posterior (fresh prior draws weighted by the POMDP's full history likelihood, no drill
    cut) the tail agrees within the Monte Carlo errors of both at three volumes; the draws are made once
    per drill reading."""
    agent = build({"prior_tail_draws": 1_000_000})
    history = _played(agent, [Drill(0.3), Inject(0.07), Inject(0.07)])
    pomdp, injected = agent.pomdp, 2 * 0.07 * agent.pomdp.config.dt
    r, w = agent.remaining_capacities(), np.full(len(agent.belief), 1.0)
    tail, info = agent._prior_tail(r, w)
    assert info["source"] == "prior" and info["ess"] > 2_000
    sample = agent._drill_sample
    assert agent._prior_tail(r, w)[1]["ess"] == info["ess"] and agent._drill_sample is sample
    rng = np.random.default_rng(9)
    theta = np.vstack([pomdp.sample_prior_params(rng, 200_000) for _ in range(10)])
    loglik = pomdp.history_loglik(theta, history)
    weights = np.exp(loglik - loglik.max())
    remaining = pomdp.capacities(theta, 0.3) - injected
    for volume in (0.01, 0.03, 0.06):
        below = remaining < volume
        expected = weights[below].sum() / weights.sum()
        se = np.sqrt(np.sum((weights * (below - expected)) ** 2)) / weights.sum()
        se_claim = math.sqrt(expected * (1 - expected) / info["ess"])
        assert 0.005 < expected < 0.995
        assert abs(tail.probability_below(volume) - expected) <= 4 * math.hypot(se, se_claim)


def test_prior_tail_draws_stop_at_the_first_reading():
    sources = []
    for actions in ([Drill(0.3), Inject(0.07)], [Drill(0.3), Inject(0.07), Observe((0.25, 0.5, 0.75))]):
        agent = build({"prior_tail_draws": 400_000, "voi_samples": 0})
        _played(agent, actions)
        agent.act()
        sources.append(agent.info["tail"]["source"])
    assert sources == ["prior", "importance"]


def test_a_cpu_budget_ends_the_prior_draws_after_the_chunk_that_reaches_its_deadline():
    """With Budget(cpu_seconds=c) the prior tail draws chunks of PRIOR_CHUNK until the decision's deadline
    (at least one): a budget far below one chunk's CPU makes exactly one, reported as the draws made; the
    same history without a budget makes all of them."""
    made = {}
    for budget in (Budget(cpu_seconds=1e-3), Budget()):
        agent = build({"prior_tail_draws": 4 * agent_module.PRIOR_CHUNK, "voi_samples": 0}, budget)
        _played(agent, [Drill(0.3), Inject(0.07)])
        agent.act()
        made[budget.cpu_seconds] = (agent.info["tail"], agent.info.get("budget_stopped", False))
    assert made[1e-3][0]["source"] == "prior" and made[1e-3][0]["draws"] == agent_module.PRIOR_CHUNK
    assert made[1e-3][1] is True
    assert made[None][0]["draws"] == 4 * agent_module.PRIOR_CHUNK and made[None][1] is False


def test_a_cpu_budget_ends_the_importance_batches_at_its_deadline(monkeypatch):
    """The check of test_the_draws_stop_at_their_cap draws 8 batches without a budget; a budget far
    below one batch's CPU (each batch made to take 5 ms here) stops it after the first (and it still
    stops: δ is above the budget)."""
    import time

    agent = build({"voi_samples": 0, "eps": 1e-4}, Budget(cpu_seconds=1e-3))
    drilled(agent, 0.5)
    _far_particles(agent, monkeypatch)
    _even_importance(agent, monkeypatch, 5_000)
    remaining_of = agent._remaining_of

    def slow(theta):
        start = time.process_time()
        while time.process_time() - start < 5e-3:
            pass
        return remaining_of(theta)

    monkeypatch.setattr(agent, "_remaining_of", slow)
    assert agent.act() == Stop()
    assert agent.info["tail"]["draws"] == agent_module.TAIL_BATCH
