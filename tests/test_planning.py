"""ccsbench_core.planning: the leak alarm, the belief-tracking agent, budgets, root decisions, leaf values."""

from __future__ import annotations

import itertools
import time
from collections.abc import Hashable
from typing import Any

import numpy as np
import pytest

from ccsbench_core import spillpoint
from ccsbench_core.agent import Budget
from ccsbench_core.beliefs import BootstrapFilter, ParticleBelief
from ccsbench_core.ccs import CCSObservation, Drill, Inject, SpillpointPOMDP
from ccsbench_core.models.lightdark import LightDark1D
from ccsbench_core.models.tiger import Tiger
from ccsbench_core.planning import (
    LEAF_KINDS,
    MIN_SEARCH_CPU_SECONDS,
    BeliefTrackingAgent,
    best_root_action,
    capacity_estimator,
    leaf_estimator,
    leak_alarm,
    offers_capacity_bound,
    root_statistics,
    search_budget,
    search_cpu_seconds,
    update_cpu_cap,
)
from ccsbench_core.pomdp import CapacityModel
from ccsbench_core.testing import CCS_LEAKY_REALIZATIONS

# ---------------------------------------------------------------------------------------------------------
# leak_alarm


def test_leak_alarm_on_ccs_observations():
    assert leak_alarm(CCSObservation(True, False))
    assert leak_alarm(CCSObservation(False, True))
    assert leak_alarm(CCSObservation(True, True, sensors=((0.1, 0.2),)))
    assert not leak_alarm(CCSObservation(False, False))
    assert not leak_alarm(CCSObservation(False, False, drill_height=0.3))


def test_leak_alarm_agrees_with_the_ccs_leak_sensors_of_a_leaking_episode():
    pomdp = SpillpointPOMDP()
    rng = np.random.default_rng(0)
    state = pomdp.state_from_realization(*CCS_LEAKY_REALIZATIONS[0])
    state, observation, _ = pomdp.gen(state, Drill(0.5), rng)
    alarms = []
    for _ in range(3):  # the structure holds less than one step at the highest rate: the first leaks
        state, observation, _ = pomdp.gen(state, Inject(max(pomdp.config.injection_rates)), rng)
        assert leak_alarm(observation) == any(pomdp.leak_sensors(state))
        alarms.append(leak_alarm(observation))
    assert all(alarms)


def test_leak_alarm_never_fires_on_problems_without_leak_sensors():
    rng = np.random.default_rng(1)
    for pomdp in (Tiger(), LightDark1D()):
        state = pomdp.initial_state(rng)
        for _ in range(5):
            if pomdp.is_terminal(state):
                break
            state, observation, _ = pomdp.gen(state, pomdp.actions(state)[0], rng)
            assert leak_alarm(observation) is False
    assert leak_alarm(None) is False
    assert leak_alarm("hear-left") is False
    assert leak_alarm(0.25) is False


# ---------------------------------------------------------------------------------------------------------
# budgets


def test_search_budget_takes_each_given_bound_over_the_configured_one():
    assert search_budget(None, None, 5000, None) == (5000, None)
    assert search_budget(300, None, 5000, None) == (300, None)
    assert search_budget(None, 2.0, 5000, None) == (5000, 2.0)
    assert search_budget(None, None, None, 1.5) == (None, 1.5)
    assert search_budget(7, 0.5, 5000, 1.5) == (7, 0.5)
    # "not given" is None only: a falsy bound is still the caller's
    assert search_budget(0, 0.0, 5000, 1.5) == (0, 0.0)


def test_search_budget_without_any_bound_is_refused_with_the_solvers_name():
    with pytest.raises(ValueError, match="tree_queries, cpu_seconds: at least one budget"):
        search_budget(None, None, None, None)
    with pytest.raises(ValueError, match="iterations, cpu_seconds: at least one budget"):
        search_budget(None, None, None, None, "iterations")


def test_search_cpu_seconds_is_the_budget_left_after_the_update():
    assert search_cpu_seconds(None, 3.0) is None
    assert search_cpu_seconds(2.0, 0.5) == 1.5
    assert search_cpu_seconds(2.0, 0.0) == 2.0
    # an update that used up (or overran) the budget still leaves a positive, minimal search budget
    assert search_cpu_seconds(2.0, 2.0) == MIN_SEARCH_CPU_SECONDS
    assert search_cpu_seconds(2.0, 9.0) == MIN_SEARCH_CPU_SECONDS


def test_update_cpu_cap():
    assert update_cpu_cap(60.0, None) == 60.0
    assert update_cpu_cap(60.0, None, share=0.5) == 60.0
    assert update_cpu_cap(60.0, 2.0) == 2.0
    assert update_cpu_cap(60.0, 2.0, share=0.5) == 1.0
    assert update_cpu_cap(0.3, 2.0, share=0.5) == 0.3
    assert update_cpu_cap(60.0, 3) == 3.0 and isinstance(update_cpu_cap(60.0, 3), float)


# ---------------------------------------------------------------------------------------------------------
# the belief-tracking agent


def _burn(seconds: float) -> None:
    """Spend ``seconds`` of process CPU."""
    end = time.process_time() + seconds
    while time.process_time() < end:
        pass


class CountingUpdater:
    """A BeliefUpdater over integers: the belief after k updates holds the single particle k; each update
    spends ``burn`` CPU seconds and is logged."""

    def __init__(self, burn: float = 0.0) -> None:
        self.burn = burn
        self.calls: list[tuple[Hashable, Hashable]] = []

    def initial_belief(self, rng: np.random.Generator) -> ParticleBelief:
        return ParticleBelief.uniform([0], (), {"filter": "counting", "updates": 0})

    def update(
        self, belief: ParticleBelief, action: Hashable, observation: Hashable, rng: np.random.Generator
    ) -> ParticleBelief:
        _burn(self.burn)
        self.calls.append((action, observation))
        n = len(self.calls)
        return ParticleBelief.uniform([n], (*belief.history, (action, observation)), {"updates": n})


class RecordingAgent(BeliefTrackingAgent):
    """Records, at each decision, what the base class handed it."""

    def __init__(self, updater: CountingUpdater, budget: Budget, rng: np.random.Generator) -> None:
        super().__init__(updater, budget, rng)
        self.seen: list[dict[str, Any]] = []

    def decide(self) -> tuple[Hashable, dict[str, Any]]:
        self.seen.append(
            {
                "decision": self.decisions,
                "particle": self.belief.particles[0],
                "updates": len(getattr(self.updater, "calls", ())),
                "update_seconds": self.update_seconds,
                "search_cpu": self.search_cpu_seconds(),
            }
        )
        return f"a{self.decisions}", {"decision": self.decisions, "belief": self.belief_info()}


def test_observe_only_records_and_act_absorbs_exactly_once():
    updater = CountingUpdater()
    agent = RecordingAgent(updater, Budget(), np.random.default_rng(0))
    assert agent.act() == "a1"
    assert agent.seen[-1]["updates"] == 0 and agent.seen[-1]["particle"] == 0  # nothing to absorb yet
    agent.observe("a1", "o1")
    assert updater.calls == []  # observe computes nothing
    assert agent.act() == "a2"
    assert updater.calls == [("a1", "o1")]
    assert agent.seen[-1]["particle"] == 1  # decide() sees the updated belief
    agent.act()  # nothing observed in between: no second update of the same pair
    assert len(updater.calls) == 1
    agent.observe("a3", "o3")
    agent.observe("a3", "o3-again")  # a later observe replaces an unabsorbed one
    agent.act()
    assert updater.calls == [("a1", "o1"), ("a3", "o3-again")]
    assert [s["decision"] for s in agent.seen] == [1, 2, 3, 4]
    assert agent.belief.history == (("a1", "o1"), ("a3", "o3-again"))


def test_the_update_cpu_is_charged_to_its_decision_and_taken_from_the_search():
    burn, budget = 0.05, 1.0
    updater = CountingUpdater(burn=burn)
    agent = RecordingAgent(updater, Budget(cpu_seconds=budget), np.random.default_rng(0))
    agent.act()
    first = agent.seen[-1]
    assert first["update_seconds"] < burn  # no update in the first decision
    start = time.process_time()
    agent.observe("a1", "o1")
    observe_cpu = time.process_time() - start
    start = time.process_time()
    agent.act()
    act_cpu = time.process_time() - start
    second = agent.seen[-1]
    assert observe_cpu < burn <= second["update_seconds"] <= act_cpu
    assert second["search_cpu"] == pytest.approx(budget - second["update_seconds"])
    assert agent.update_seconds == second["update_seconds"]


def test_an_update_over_the_budget_leaves_the_minimal_search_budget():
    agent = RecordingAgent(CountingUpdater(burn=0.03), Budget(cpu_seconds=0.01), np.random.default_rng(0))
    agent.act()
    agent.observe("a1", "o1")
    agent.act()
    assert agent.seen[-1]["search_cpu"] == MIN_SEARCH_CPU_SECONDS


def test_update_belief_absorbs_the_pending_pair_once_and_times_it():
    updater = CountingUpdater(burn=0.02)
    agent = RecordingAgent(updater, Budget(), np.random.default_rng(0))
    agent.observe("a0", "o0")
    agent.update_belief()
    assert updater.calls == [("a0", "o0")] and agent.update_seconds >= 0.02
    agent.update_belief()  # nothing pending any more: no update, about no time
    assert len(updater.calls) == 1 and agent.update_seconds < 0.02
    assert agent.act() == "a1" and len(updater.calls) == 1  # act() does not absorb the pair again


def test_without_a_cpu_budget_the_search_has_none():
    agent = RecordingAgent(CountingUpdater(), Budget(tree_queries=10), np.random.default_rng(0))
    agent.act()
    assert agent.seen[-1]["search_cpu"] is None


def test_info_is_the_last_decisions_and_the_alarm_sticks():
    agent = RecordingAgent(CountingUpdater(), Budget(), np.random.default_rng(0))
    agent.act()
    assert agent.info == {"decision": 1, "belief": {"filter": "counting", "updates": 0}}
    agent.observe("a1", CCSObservation(False, True))
    assert agent.alarm
    agent.observe("a2", CCSObservation(False, False))
    assert agent.alarm  # an alarm is never taken back
    agent.act()
    assert agent.info == {"decision": 2, "belief": {"updates": 1}}


def test_a_failing_update_is_not_retried_and_keeps_the_previous_info():
    class Failing(CountingUpdater):
        def update(self, belief, action, observation, rng):
            self.calls.append((action, observation))
            raise RuntimeError("update failed")

    updater = Failing()
    agent = RecordingAgent(updater, Budget(), np.random.default_rng(0))
    agent.act()
    before = agent.info
    agent.observe("a1", "o1")
    with pytest.raises(RuntimeError, match="update failed"):
        agent.act()
    assert agent.info is before
    agent.act()
    assert len(updater.calls) == 1


def test_the_belief_is_a_real_filters_update_with_the_agents_generator():
    pomdp = Tiger()
    updater = BootstrapFilter(pomdp, 30)
    agent = RecordingAgent(updater, Budget(), np.random.default_rng(5))  # type: ignore[arg-type]
    twin = np.random.default_rng(5)
    expected = updater.initial_belief(twin)
    agent.act()
    for observation in ("hear-left", "hear-left", "hear-right"):
        agent.observe("listen", observation)
        agent.act()
        expected = updater.update(expected, "listen", observation, twin)
        assert agent.belief.particles == expected.particles
        assert np.array_equal(agent.belief.weights, expected.weights)


def test_the_agent_refuses_bad_arguments():
    with pytest.raises(ValueError, match="rng"):
        RecordingAgent(CountingUpdater(), Budget(), 0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="budget"):
        RecordingAgent(CountingUpdater(), {"cpu_seconds": 1.0}, np.random.default_rng(0))  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------------------
# root decisions


def test_best_root_action_skips_unvisited_children_and_breaks_ties_by_order():
    labels = ["stop", "inject", "observe", "drill"]
    # node 2 has the largest Q but was never visited (node 3 is no root child): only visited ones count
    assert best_root_action([0, 1, 2], [3, 4, 0, 1], [-1.0, -0.5, 5.0, 9.0], labels) == "inject"
    assert best_root_action([0, 1], [1, 1], [2.0, 2.0], labels) == "stop"  # tie: the first child
    assert best_root_action([1, 0], [1, 1], [2.0, 2.0], labels) == "inject"  # ... in children order
    assert best_root_action([3, 1], [0, 0, 0, 0], [0.0, -1.0, 0.0, 0.0], labels) == "drill"  # none visited
    assert best_root_action([1, 3], [0, 0, 0, 0], [0.0, -1.0, 0.0, 0.5], labels) == "drill"


def test_root_statistics():
    stats = root_statistics([2, 0], [5, 0, 3], [1.5, 0.0, -2.0], ["a", "b", "c"])
    assert stats == [{"action": "'c'", "n": 3, "q": -2.0}, {"action": "'a'", "n": 5, "q": 1.5}]


# ---------------------------------------------------------------------------------------------------------
# leaf values


class Reservoir:
    """A minimal CapacityModel: a tank of volume 2 whose states are the volumes stored."""

    class Config:
        lambda_trapped = 3.0

    config = Config()

    def remaining_capacity(self, state: float) -> float:
        return max(2.0 - state, 0.0)


class Unpriced:
    """remaining_capacity without a storage price in its config."""

    config = object()

    def remaining_capacity(self, state: float) -> float:
        return 1.0


def test_capacity_model_is_a_capability_not_a_class():
    assert isinstance(SpillpointPOMDP(), CapacityModel)
    assert isinstance(Reservoir(), CapacityModel)
    assert not isinstance(Tiger(), CapacityModel)
    assert offers_capacity_bound(SpillpointPOMDP()) and offers_capacity_bound(Reservoir())  # type: ignore[arg-type]
    assert not offers_capacity_bound(Tiger())
    assert not offers_capacity_bound(Unpriced())  # type: ignore[arg-type]


def test_the_capacity_leaf_against_a_hand_computation_on_ccs():
    pomdp = SpillpointPOMDP()
    lobe, center, elev, porosity = 0.15, 0.3, 0.3, 1.0
    state = pomdp.state_from_realization(lobe, center, elev, porosity)
    rate = pomdp.config.injection_rates[0]
    estimate = capacity_estimator(pomdp)  # scale 0.1: the paper's
    _, h = spillpoint.paper_surface(lobe, center, elev, pomdp.x)
    lam = pomdp.config.lambda_trapped

    # before drilling: the best capacity over the drill sites
    best = max(spillpoint.capacity(pomdp.x, h, x, porosity) for x in pomdp.config.drill_locations)
    assert estimate(state) == pytest.approx(0.1 * lam * best, rel=1e-9)

    # after Drill(0.5) and two small injections (no leak: all of it trapped)
    rng = np.random.default_rng(0)
    for action in (Drill(0.5), Inject(rate), Inject(rate)):
        state = pomdp.gen(state, action, rng).next_state
    injected = 2 * rate * pomdp.config.dt
    assert state.exited == 0.0 and state.trapped == pytest.approx(injected)
    capacity = spillpoint.capacity(pomdp.x, h, 0.5, porosity)
    assert capacity > injected
    assert estimate(state) == pytest.approx(0.1 * lam * (capacity - injected), rel=1e-9)
    assert capacity_estimator(pomdp, scale=1.0)(state) == pytest.approx(lam * (capacity - injected), rel=1e-9)


def test_leaf_estimator_kinds():
    reservoir = Reservoir()
    assert LEAF_KINDS == ("auto", "zero", "capacity")
    for pomdp in (reservoir, Tiger(), Unpriced()):
        assert leaf_estimator("zero", pomdp) is None  # type: ignore[arg-type]
    assert leaf_estimator("auto", reservoir, 0.5)(0.5) == 0.5 * 3.0 * 1.5  # type: ignore[arg-type, misc]
    assert leaf_estimator("capacity", reservoir)(3.0) == 0.0  # type: ignore[arg-type, misc]
    assert leaf_estimator("auto", Tiger()) is None
    assert leaf_estimator("auto", Unpriced()) is None  # type: ignore[arg-type]
    for pomdp in (Tiger(), Unpriced()):
        with pytest.raises(ValueError, match="'capacity' needs a POMDP with remaining_capacity"):
            leaf_estimator("capacity", pomdp)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="leaf_estimate: expected one of"):
        leaf_estimator("rollout", reservoir)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------------------
# the search plugins use the core's agent


@pytest.mark.parametrize(
    ("module", "name"),
    [("ccsbench_mcts.agent", "BestGuessMDPAgent"), ("ccsbench_pomcpow.agent", "POMCPOWAgent")],
)
def test_the_search_agents_are_belief_tracking_agents(module: str, name: str):
    cls = getattr(pytest.importorskip(module), name)
    assert issubclass(cls, BeliefTrackingAgent)
    assert cls.act is BeliefTrackingAgent.act and cls.observe is BeliefTrackingAgent.observe


@pytest.mark.parametrize(
    ("module", "name"),
    [
        ("ccsbench_chance.agent", "ChanceConstrainedAgent"),
        ("ccsbench_baselines.fixed_schedule", "FixedScheduleAgent"),
    ],
)
def test_the_belief_planners_update_inside_act(module: str, name: str):
    """The chance and fixed-schedule agents keep the base's act(): the update runs inside the decision."""
    cls = getattr(pytest.importorskip(module), name)
    assert issubclass(cls, BeliefTrackingAgent)
    assert cls.act is BeliefTrackingAgent.act and cls.update_belief is BeliefTrackingAgent.update_belief


def test_root_sampler_draws_by_the_cumulative_weights():
    from ccsbench_core.planning import root_sampler

    draw = root_sampler(["a", "b", "c"], [1.0, 0.0, 3.0])
    # inverse CDF on W = (1, 1, 4): u·4 < 1 -> a; [1, 4) -> c; b has no mass
    assert [draw(u) for u in (0.0, 0.2499, 0.25, 0.9999)] == ["a", "a", "c", "c"]
    assert [root_sampler(["a", "b"], None)(u) for u in (0.49, 0.5)] == ["a", "b"]
    for bad in ([1.0], [1.0, -1.0], [0.0, 0.0], [1.0, float("nan")]):
        with pytest.raises(ValueError, match="weights"):
            root_sampler(["a", "b"], bad)


def test_uniform_stream_is_the_generators_block_draws():
    from ccsbench_core.planning import UNIFORM_BLOCK, uniform_stream

    draw = uniform_stream(np.random.default_rng(3))
    got = [draw() for _ in range(UNIFORM_BLOCK + 2)]
    reference = np.random.default_rng(3)
    assert got == reference.random(UNIFORM_BLOCK).tolist() + reference.random(UNIFORM_BLOCK).tolist()[:2]


def test_root_sampler_with_equal_weights_is_floor_of_u_m_and_closes_at_u_one():
    """Equal weights take the documented shortcut i = floor(u·m), the compiled cores' formula: at
    u = 3/10 with ten weights of 0.1 it gives index 3, where the cumulative sums (0.30000000000000004 >
    0.3·0.9999999999999999) would give 2. u = 1, the closed end, draws the last particle."""
    from ccsbench_core.planning import root_sampler

    items = list("abcdefghij")
    for weights in (None, [0.1] * 10, [2.5] * 10):
        draw = root_sampler(items, weights)
        assert [draw(k / 10) for k in range(10)] == items
        assert [draw(k / 10 - 1e-9) for k in range(1, 10)] == items[:-1]
    assert root_sampler(["a", "b", "c"], [1.0, 0.0, 3.0])(1.0) == "c"
    assert root_sampler(["a", "b", "c"], [1.0, 3.0, 0.0])(1.0) == "c"  # the last, whatever its weight
    # weights (1, 1, 2) rise from the first: W = (1, 2, 4), u = 0.5 is at W = 2, so c (floor(u·m) gives b)
    rising = root_sampler(["a", "b", "c"], [1.0, 1.0, 2.0])
    assert [rising(u) for u in (0.24, 0.25, 0.49, 0.5)] == list("abbc")
    assert root_sampler(["a"], [2.0])(0.7) == "a"
    # weights (2, 1, 1) fall from the first: W = (2, 3, 4), u = 0.4 is below W = 2, so a (floor gives b)
    assert root_sampler(["a", "b", "c"], [2.0, 1.0, 1.0])(0.4) == "a"
    assert root_sampler(["a", "b"], [1.0, 3.0])(1.0) == "b"  # u = 1 with an even number of particles


@pytest.mark.parametrize("bad", [[1.0, 1.0, 1.0], [1.0, -0.5], [-1.0, -2.0]])
def test_root_sampler_refuses_too_many_or_negative_weights(bad):
    from ccsbench_core.planning import root_sampler

    with pytest.raises(ValueError, match="weights"):
        root_sampler(["a", "b"], bad)


def test_max_depth_from_eps_is_the_first_depth_whose_discount_is_below_eps():
    """Against counting: the smallest d >= 1 with γ^d <= ε, found by multiplying (no case lies within
    1e-9 of a power of γ, where the float logarithms could round either way)."""
    from ccsbench_core.planning import max_depth_from_eps

    checked = 0
    for discount in (0.1, 0.3, 0.5, 0.9, 0.95, 0.99, 0.999):
        for eps in (0.95, 0.9, 0.5, 0.2, 0.1, 0.01, 1e-3, 1e-6):
            d, power = 1, discount
            while power > eps:
                d, power = d + 1, power * discount
            if min(abs(power / eps - 1.0), abs(power / discount / eps - 1.0)) < 1e-9:  # ε ≈ a power of γ
                continue
            assert max_depth_from_eps(discount, eps) == d, (discount, eps)
            checked += 1
    assert checked >= 45
    assert max_depth_from_eps(0.1, 0.9) == 1  # γ¹ already below ε: one step, never zero
    assert max_depth_from_eps(1.0, 0.01) == 1000  # no discount: the cap


@pytest.mark.parametrize(
    ("discount", "eps", "name"),
    [(0.9, 0.0, "eps"), (0.9, 1.0, "eps"), (0.9, -0.1, "eps"), (0.9, 1.5, "eps"), (0.0, 0.1, "discount"),
     (-0.5, 0.1, "discount"), (1.0001, 0.1, "discount"), (2.0, 0.1, "discount")],
)  # fmt: skip
def test_max_depth_from_eps_refuses_values_outside_its_ranges(discount, eps, name):
    from ccsbench_core.planning import max_depth_from_eps

    with pytest.raises(ValueError, match=name):
        max_depth_from_eps(discount, eps)


def test_leaf_estimator_reads_a_kind_built_at_run_time():
    """A kind that is equal to "zero" but not the interned literal (joined at run time) is still zero."""
    zero = "".join(["ze", "ro"])
    assert zero == "zero" and zero is not "zero"  # noqa: F632
    assert leaf_estimator(zero, Reservoir()) is None  # type: ignore[arg-type]
    auto = "".join(["au", "to"])
    assert leaf_estimator(auto, Tiger()) is None


def test_the_update_cpu_is_the_clocks_difference_on_a_fake_clock(monkeypatch):
    """On a clock that reads 10 s when act() starts and 25 s after the update, the update took 15 s (not,
    say, 25 mod 10): the decision's search gets 20 − 15 = 5 s of its 20 s."""
    readings = itertools.chain([10.0], itertools.repeat(25.0))
    agent = RecordingAgent(CountingUpdater(), Budget(cpu_seconds=20.0), np.random.default_rng(0))
    agent.observe("a0", "o0")
    monkeypatch.setattr(time, "process_time", lambda: next(readings))
    agent.act()
    monkeypatch.undo()
    assert agent.update_seconds == 15.0 and agent.seen[-1]["search_cpu"] == 5.0


def test_best_root_action_counts_a_child_visited_once_as_visited():
    labels = ["stop", "drill"]
    assert best_root_action([0, 1], [1, 0], [-1.0, 0.0], labels) == "stop"  # drill never visited


def test_leaf_estimator_default_scale_is_the_papers_tenth():
    """V̂(s) = 0.1 · λ_trapped · remaining capacity by default: 0.1 · 3 · (2 − 0.5) on the tank."""
    assert leaf_estimator("capacity", Reservoir())(0.5) == pytest.approx(0.45)  # type: ignore[arg-type, misc]
    assert leaf_estimator("auto", Reservoir())(0.5) == pytest.approx(0.45)  # type: ignore[arg-type, misc]
