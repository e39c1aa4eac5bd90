"""``chance-constrained``: plan the injection as a risk-constrained LP over the belief's particles.

CCS only. The belief is the SMC posterior (``belief``: incremental by default, or from the prior, or the
paper's SIR filter).

Decision t (b_t the belief after the first t observations, particles s_i with weights w_i):

* before drilling: ``Drill`` where the drill book (:mod:`ccsbench_chance.drill_book`) says, the location
  whose episodes earned the most when the planner itself was raced from every drill location on draws of
  this configuration's prior (``drill="book"``); where the book has no entry for the configuration, or with
  ``drill="program"``: for each drill location x, r_i(x) = capacity of particle i's surface at x (exact
  physics, one batch over the particles); solve the injection program (:mod:`ccsbench_chance.program`) for
  (r(x), w); ``Drill`` where its optimal value is largest;
* once a leak sensor has fired: ``Stop`` (nothing is injected after a leak);
* otherwise r_i = remaining capacity of particle i (capacity at the injector minus what is trapped);
  solve the program for the next min(T, remaining steps) steps at risk level ε_t; with
  ``observation_rule="voi"`` (``"voi-then-at-stop"``: until the first observation) compute the VOI of every
  observation configuration (:mod:`ccsbench_chance.voi`; with ``voi_objective="return"`` on undiscounted
  values) and observe with the configuration of the largest VOI when it exceeds ``voi_threshold`` (0); else
  inject the largest rate whose step volume v = rate·Δt <= u_0 + ``rate_tolerance`` (any rate with
  ``rate_choice="step-check"``) and whose leak probability δ(v) fits the episode's remaining risk budget
  (the step check, below) and, with ``value_check``, whose expected return (1 - δ)·J + δ·λ_leak beats
  stopping (J the program's value, λ_leak the POMDP's leak penalty); else, where the step check stops,
  observe once more per injected volume when the posterior after the reading is expected to release more
  reward than the reading costs (``observation_rule="at-stop"``, the default, and ``"voi-then-at-stop"``
  after its first observation: :meth:`ChanceConstrainedAgent._observation_worth`; under ``"voi"`` as
  ``observe_at_stop`` says: :meth:`ChanceConstrainedAgent._observe_before_stopping`); else ``Stop``.

Step check: N particles cannot see a leak probability below 1/N, and the LP steps right up to the lowest
particle's capacity, so δ(v) is the predictive tail probability of :mod:`ccsbench_chance.risk` over
independent importance draws of the posterior around the particles (``SMCPosterior.posterior_importance``),
made at every check in batches of 4,000 while their ESS is below ``tail_resolution`` / budget and δ of some
candidate rate lies within a factor 30 of the budget (at most ``tail_max_draws``; on a close call, some
candidate's δ within a factor 3 of its own limit, at most ``tail_close_draws``); δ is read from these
draws alone, whose weights correct the particles' own errors (docs/calibration.md measures it). With
``prior_tail_draws`` = N > 0, a check before the first sensor reading reads δ instead from N prior draws
weighted by the drill reading and the leak checks, made once after the drill (:meth:`_prior_tail`): there
that weighted sample is the posterior itself, and it resolves a tail the kernels around the particles
under-sample (docs/calibration.md, "Claims against exact leak probabilities"). ``info
["claimed_episode_risk"]`` is 1 - Π(1 - δ_t) over the episode's Injects: the planner's own probability of a
leak, to be compared with the observed leak fraction.

Risk limit (``risk_source="reward"``, the default): on an unconstrained POMDP each Inject of volume v must
pay for its own risk: its leak probability δ is held to the break-even δ*(v) = λ_trapped·v /
(λ_trapped·v - λ_leak - λ_exited·v) (:func:`break_even_risk`), where the step's expected return
(1 - δ)·λ_trapped·v + δ·(λ_leak + λ_exited·v) is zero; no ε is stated, no episode budget is kept, and the
program and the VOI are solved at δ* of a full step. With ``continuation="sequential"`` the step's gain also
counts the value of injecting on afterwards (:mod:`ccsbench_chance.sequential`): the Bellman recursion
over the episode's remaining steps on the step check's predictive distribution of the remaining capacity,
undiscounted as the ranked return is; an Inject is taken when its Q value beats stopping, the rate of the
largest Q among those that fit u_0; with ``continuation="at-stop"`` the recursion decides only where the
break-even rule refuses every rate. On a constrained variant the variant's constraint
rules (as with ``"constraint"``). ``risk_source="eps"`` states a risk level ε instead, as follows.

Risk allocation (``risk_allocation="episode"``, the default): ε is a budget for the whole episode, since
re-planning every step with the same ε would let the risk add up (each small last injection looks safe to a
belief just conditioned on no leak so far). An Inject of volume v has the belief probability
δ_t = P_b(v > r) of leaking; after it, the budget becomes ε_{t+1} = (ε_t - δ_t)/(1 - δ_t), since
P(leak ever) = δ_t + (1 - δ_t)·P(leak later | no leak now). Under the belief model the episode's leak
probability is then at most ε. The program is solved at level max(ε_t, 1e-4). ``"decision"`` uses ε at
every decision. On a constrained variant (``risk_source="constraint"`` or ``"reward"``) ε is the variant's
constraint level (:func:`risk_level`); ``risk_source="eps"`` keeps the ``eps`` parameter there too.

Cost rule: on a variant with an expected-cost budget β on E[Σ_t γ^t ΔV_exited] (and ``risk_source`` not
``"eps"``) the steps are held to the budget in its own units: an Inject of volume v at step t is charged
c = γ^t·E[(v − r)^+] = γ^t·∫_0^v F(s) ds (F the step check's predictive CDF of the remaining capacity r)
and taken when c <= B, the budget left, which becomes (B − c)/(1 − δ); B starts at max(β, 1e-4·v_max)
(:func:`expected_cost_budget`). The program and the VOI are solved at :func:`risk_level`'s ε.

Capacity margin μ (``capacity_margin``, default 0): every particle's capacity is planned as
(1 - μ)·capacity; with the calibrated posterior and the step check ε alone bounds the risk.

Robustness: an empty belief, every particle at zero remaining capacity, a failed belief update, or a program
that no solver solved to optimality all end in ``Stop`` (before drilling, where Stop is illegal: the drill
location with the largest CVaR-safe volume) with the reason in ``info``; an exception of the planner is
caught the same way and reported as ``info["planner_error"]``, which every report counts.

Budget: the agent makes no tree search; each VOI outcome is one generative simulation, so with
``Budget(tree_queries=q)`` the VOI (and ``observe_at_stop="posterior"``'s worth) uses at most q
simulations per decision. With ``Budget(cpu_seconds=c)`` the belief update gets ``belief_share``·c (the SIR
filter's cap; the SMC posterior has none), and planning stops drawing VOI outcomes (and evaluating drill
locations, best mean capacity first; and adding the step check's importance batches and prior chunks, at
least one of each) once the decision's CPU time reaches c. The history of the planner's
rules is in CHANGELOG.md and plugins/ccsbench-chance/README.md.
"""

from __future__ import annotations

import math
import time
import traceback
from collections.abc import Hashable, Mapping
from typing import Any

import numpy as np
from ccsbench_core.agent import PLANNER_ERROR, Budget, Parameter, planner_error
from ccsbench_core.beliefs import belief_parameter
from ccsbench_core.planning import BeliefTrackingAgent, update_cpu_cap
from ccsbench_core.pomdp import POMDP, constraint_of

from ccsbench_chance.program import FORMS, InjectionProgram, ProgramResult, cvar_safe_volume
from ccsbench_chance.risk import PredictiveTail
from ccsbench_chance.sequential import sequential_values
from ccsbench_chance.voi import VOIResult, value_of_information

__all__ = [
    "CONTINUATIONS",
    "DRILL_RULES",
    "MIN_RISK_LEVEL",
    "OBSERVE_AT_STOP",
    "PARAMETERS",
    "TAIL_AMBIGUITY",
    "TAIL_BATCH",
    "TAIL_CLOSE",
    "TAIL_MAX_DRAWS",
    "ChanceConstrainedAgent",
    "break_even_risk",
    "build_chance_constrained",
    "expected_cost_budget",
    "risk_level",
]

#: Choices of ``observe_at_stop`` (see :meth:`ChanceConstrainedAgent._observe_before_stopping`).
OBSERVE_AT_STOP = ("never", "posterior", "always")
#: Choices of ``continuation`` (see :mod:`ccsbench_chance.sequential`).
CONTINUATIONS = ("stop", "sequential", "at-stop")
#: Choices of ``drill`` (see :meth:`ChanceConstrainedAgent._drill`).
DRILL_RULES = ("book", "program")
#: Choices of ``voi_objective`` (see :meth:`ChanceConstrainedAgent._voi`).
VOI_OBJECTIVES = ("discounted", "return")
#: Choices of ``observation_rule`` (see :meth:`ChanceConstrainedAgent._inject_or_observe`).
OBSERVATION_RULES = ("voi", "at-stop", "voi-then-at-stop")
#: Choices of ``rate_choice`` (see :meth:`ChanceConstrainedAgent._checked_inject`).
RATE_CHOICES = ("program", "step-check")

#: Importance draws of a step check: per batch, and at most in all by default (``tail_max_draws``).
TAIL_BATCH = 4000
TAIL_MAX_DRAWS = 32000

PARAMETERS: dict[str, Parameter] = {
    "eps": Parameter(
        float,
        0.05,
        "risk level ε of the chance constraint P(leak) <= ε (risk_source=eps)",
        low=1e-4,
        high=0.5,
    ),
    "horizon": Parameter(int, 20, "planning horizon T of the injection program (steps)", low=1, high=200),
    "form": Parameter(
        str, "cvar", "chance constraint: cvar (Rockafellar-Uryasev) or scenario", choices=FORMS
    ),
    "voi_samples": Parameter(
        int, 6, "simulated outcomes K per observation configuration (0: never observe)", low=0, high=1000
    ),
    "rate_choice": Parameter(
        str,
        "program",
        "the rates a step check tries: those within the program's first volume (program), or every rate, "
        "largest first, so that the calibrated step check alone decides (step-check)",
        choices=RATE_CHOICES,
    ),
    "voi_threshold": Parameter(
        float,
        0.0,
        "observe when the largest VOI exceeds this value (0: when it is positive)",
        low=-10.0,
        high=10.0,
    ),
    "belief": belief_parameter("smc-incremental", ("smc-incremental", "smc", "paper-sir")),
    "belief_particles": Parameter(int, 200, "particles N of the belief", low=2, high=100_000),
    "samples_per_iteration": Parameter(int, 500, "SIR samples per iteration", low=1, high=100_000),
    "belief_cpu_seconds": Parameter(float, 60.0, "CPU seconds cap of one SIR update", low=1e-3),
    "segments": Parameter(int, 32, "segments kept in the compressed LP (exactness is certified)", low=2),
    "rate_tolerance": Parameter(
        float, 1e-6, "slack when mapping u_0 to a discrete rate's step volume", low=0.0, high=1e-2
    ),
    "belief_share": Parameter(
        float, 0.5, "share of a cpu_seconds budget given to the belief update", low=0.05, high=0.95
    ),
    "capacity_margin": Parameter(
        float, 0.0, "fraction μ of every particle's capacity kept in reserve", low=0.0, high=0.9
    ),
    "value_check": Parameter(
        bool,
        False,
        "Inject only when (1 - δ)·(program value) + δ·λ_leak > 0: the step's expected return beats Stop",
    ),
    "tail_resolution": Parameter(
        int,
        20,
        "importance draws are added until their effective sample size reaches this many per unit of the "
        "risk budget (ESS >= resolution / budget) or the estimate is far from the budget",
        low=1,
        high=1000,
    ),
    "tail_max_draws": Parameter(
        int,
        TAIL_MAX_DRAWS,
        "most importance draws of one step check (in batches of 4,000)",
        low=4_000,
        high=2_048_000,
    ),
    "tail_close_draws": Parameter(
        int,
        256_000,
        "most importance draws of a step check where some candidate rate's leak probability lies within a "
        "factor 3 of its own limit (a close call; at most tail_max_draws elsewhere); 0 or any number below "
        "tail_max_draws: tail_max_draws",
        low=0,
        high=2_048_000,
    ),
    "prior_tail_draws": Parameter(
        int,
        10_000_000,
        "before the first sensor reading, read a step's leak probability from this many prior draws "
        "weighted by the drill reading, made once after the drill (0: importance draws throughout)",
        low=0,
        high=100_000_000,
    ),
    "observation_rule": Parameter(
        str,
        "at-stop",
        "when to observe: at any decision where the one-step VOI exceeds voi_threshold, and at stops as "
        "observe_at_stop says (voi); only where the step check would stop, when the posterior after the "
        "observation is expected to release more reward than the observation costs (at-stop, which is "
        "observe_at_stop=posterior without the one-step VOI); the one-step VOI as well until the first "
        "observation, at-stop alone after it (voi-then-at-stop)",
        choices=OBSERVATION_RULES,
    ),
    "observe_at_stop": Parameter(
        str,
        "never",
        "when the step check would stop: observe once more (per injected volume) if the posterior after the "
        "observation is expected to allow injecting more than the observation costs (posterior), with the "
        "largest-VOI configuration whatever it is worth (always), or stop (never)",
        choices=OBSERVE_AT_STOP,
    ),
    "risk_source": Parameter(
        str,
        "reward",
        "where the risk limit comes from: the POMDP's constraint when it has one, else eps (constraint); "
        "always eps (eps); the constraint when there is one, else the reward: each Inject's leak probability "
        "below its break-even δ* = λ_trapped·v / (λ_trapped·v - λ_leak - λ_exited·v) (reward)",
        choices=("constraint", "eps", "reward"),
    ),
    "continuation": Parameter(
        str,
        "stop",
        "what an Inject's gain counts under the reward rule: its trapped volume, as if the planner stopped "
        "after it (stop), or that plus the value of injecting on afterwards, by the Bellman recursion over "
        "the episode's remaining steps on the predictive capacity distribution (sequential)",
        choices=CONTINUATIONS,
    ),
    "drill": Parameter(
        str,
        "book",
        "where to drill: the location the drill book raced the planner to for this POMDP configuration, "
        "the program rule where the book has no entry (book), or the largest program value on the prior "
        "(program)",
        choices=DRILL_RULES,
    ),
    "drill_at": Parameter(
        float,
        0.0,
        "drill at the listed location nearest to this one, whatever the drill rule (0: by the drill rule)",
        low=0.0,
        high=1.0,
    ),
    "voi_objective": Parameter(
        str,
        "discounted",
        "the values an observation is judged by: the program's discounted value at the POMDP's discount "
        "(discounted), or the undiscounted return that the leaderboard ranks (return)",
        choices=VOI_OBJECTIVES,
    ),
    "risk_allocation": Parameter(
        str,
        "episode",
        "ε bounds the whole episode's leak risk (episode) or each decision's plan (decision)",
        choices=("episode", "decision"),
    ),
}

#: Smallest risk level of a solve: once the episode's budget is spent the program is (almost) the robust one.
MIN_RISK_LEVEL = 1e-4

#: Zero remaining capacity: below this volume a particle is treated as full.
_ZERO_CAPACITY = 1e-12
#: Prior draws per chunk of ``prior_tail_draws``.
PRIOR_CHUNK = 200_000
#: ``prior_tail_draws`` drops the draws whose drill term lies more than this many nats below its maximum.
DRILL_CUT = 25.0
#: A step's leak probability within this factor of the risk budget (either way) calls for more draws.
TAIL_AMBIGUITY = 30.0
#: A candidate's leak probability within this factor of its own limit (either way) is a close call: its
#: step check may draw up to ``tail_close_draws``.
TAIL_CLOSE = 3.0


def break_even_risk(config: Any, volume: float) -> float:
    """δ*(v) = g / (g − c): the leak probability at which an Inject of volume v gains as much as it risks.

    g = λ_trapped·v is what the step traps without a leak, c = λ_leak + λ_exited·v what it costs with one
    (the penalty, and at worst the whole step exiting); its expected return (1 − δ)·g + δ·c is positive
    exactly when δ < δ*(v). 1 when a leak costs nothing (c >= 0), 0 when trapping gains nothing (g <= 0).
    """
    gain = config.lambda_trapped * volume
    cost = config.lambda_leak + config.lambda_exited * volume
    if gain <= 0.0:
        return 0.0
    if cost >= 0.0:
        return 1.0
    return gain / (gain - cost)


def expected_cost_budget(pomdp: POMDP, source: str, largest_volume: float) -> float | None:
    """B, the budget the cost rule holds the steps to, or None when no expected-cost constraint applies.

    On a variant with an expected-cost budget β on E[Σ_t γ_c^t ΔV_exited] (and ``source`` not ``"eps"``)
    each Inject's expected discounted exited volume is charged to the budget: B = max(β,
    MIN_RISK_LEVEL·v_max). β = 0 admits no uncertain step at all, so it needs a floor; at this one the
    rule is nowhere stricter than reading the budget as the leak probability MIN_RISK_LEVEL (as versions
    up to 0.9 did), since a step of v <= v_max with leak probability δ is charged at most v·δ.
    """
    constraint = constraint_of(pomdp)
    if source == "eps" or constraint is None or constraint.kind != "expected-cost":
        return None
    return max(min(constraint.budgets), MIN_RISK_LEVEL * float(largest_volume))


def risk_level(pomdp: POMDP, eps: float, source: str) -> tuple[float, str]:
    """The episode's risk level ε and where it came from.

    With ``source="constraint"`` a constrained POMDP (:func:`ccsbench_core.pomdp.constraint_of`) sets it: a
    chance constraint P(failure) <= β gives ε = β (the planner's leak is the CCS failure event: CO2 exits);
    a budget β on the expected discounted exited volume gives ε = max(β, MIN_RISK_LEVEL), since an episode
    without a leak costs nothing and one with a leak costs its exited volume, unbounded in advance: no ε > 0
    guarantees the budget, and the smallest level is the closest the planner comes (documented as a
    heuristic mapping in the plugin's README). An unconstrained POMDP, or ``source="eps"``, uses ``eps``;
    with ``source="reward"`` an unconstrained POMDP states no ε: each Inject is held to its break-even risk
    (:func:`break_even_risk`) and the level is that of the largest step.
    """
    constraint = constraint_of(pomdp)
    if source == "reward" and constraint is None:
        config = pomdp.config
        largest = max(config.injection_rates) * config.dt
        return max(break_even_risk(config, largest), MIN_RISK_LEVEL), "reward"
    if source == "eps" or constraint is None:
        return eps, "eps"
    budget = min(constraint.budgets)
    if constraint.kind == "chance":
        return max(budget, MIN_RISK_LEVEL), f"chance constraint P(failure) <= {budget:g}"
    return max(budget, MIN_RISK_LEVEL), f"expected-cost budget {budget:g}, as the risk level"


class ChanceConstrainedAgent(BeliefTrackingAgent):
    """The chance-constrained convex injection planner; see the module docstring.

    A :class:`~ccsbench_core.planning.BeliefTrackingAgent`: ``observe`` keeps the episode's risk account
    (the budget left after an Inject, whether a leak sensor fired or a drill happened) and records the pair;
    ``act`` absorbs it into the belief (no update once a leak was seen or after ``Stop``; a failed update is
    kept in :attr:`failure`, and the decision then stops) and plans with what is left of the decision's CPU.
    """

    def __init__(self, pomdp: POMDP, params: Mapping[str, Any], budget: Budget, rng: np.random.Generator):
        from ccsbench_core.beliefs import posterior_updater
        from ccsbench_core.ccs import Drill, Inject, Observe, SpillpointPOMDP, Stop

        if not isinstance(pomdp, SpillpointPOMDP):
            raise ValueError(
                f"pomdp: chance-constrained needs the CCS POMDP (SpillpointPOMDP), got {type(pomdp).__name__}"
            )
        self.pomdp = pomdp
        config = pomdp.config
        self._Drill, self._Inject, self._Observe, self._Stop = Drill, Inject, Observe, Stop
        self.rates = sorted(config.injection_rates)
        self.step_volumes = np.array([rate * config.dt for rate in self.rates])
        self.configurations = [tuple(c) for c in config.observation_configurations]
        self.voi_samples = int(params["voi_samples"])
        self.voi_threshold = float(params["voi_threshold"])
        self.rate_choice = str(params["rate_choice"])
        self.margin = float(params["capacity_margin"])
        self.risk_allocation = str(params["risk_allocation"])
        eps, self.risk_source = risk_level(pomdp, float(params["eps"]), str(params["risk_source"]))
        self.risk_budget = eps
        self._step_risk = 0.0  # belief probability that the pending Inject leaks
        self._step_cost = 0.0  # its expected discounted exited volume (the cost rule)
        self.cost_budget = expected_cost_budget(pomdp, str(params["risk_source"]), self.step_volumes[-1])
        self.cost_left = self.cost_budget  # None: no expected-cost constraint governs the steps
        constraint = constraint_of(pomdp)
        self._cost_discount = 1.0 if constraint is None else constraint.cost_discount  # γ_c
        # The predictive tail of the latest step check (None before one): read by calibration measurements.
        self.step_tail: PredictiveTail | None = None
        # (θ, weights, remaining capacity) of the latest importance draws of a step check, None before one.
        self._tail_sample: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.rate_tolerance = float(params["rate_tolerance"])
        self.tail_resolution = int(params["tail_resolution"])
        self.tail_max_draws = int(params["tail_max_draws"])
        self.tail_close_draws = max(int(params["tail_close_draws"]), self.tail_max_draws)
        self.prior_tail_draws = int(params["prior_tail_draws"])
        # ((drill location, reading), θ, drill log-likelihood, capacity, prior draws made) of the
        # drill-conditioned draws
        self._drill_sample: tuple[tuple[float, float], np.ndarray, np.ndarray, np.ndarray, int] | None = None
        self._deadline: float | None = None  # this decision's CPU deadline (a cpu_seconds budget)
        self.value_check = bool(params["value_check"])
        self.observation_rule = str(params["observation_rule"])
        # observation_rule=at-stop: observe only where the step check would stop, by the posterior's worth
        # (voi-then-at-stop: so after the first observation, and by the one-step VOI before it)
        self.observe_at_stop = (
            "posterior" if self.observation_rule != "voi" else str(params["observe_at_stop"])
        )
        self.observations = 0  # Observe actions of the episode so far
        self.continuation = str(params["continuation"])
        self._observed_at_stop = False  # an observe-at-stop since the latest Inject
        self.claimed_risk = 0.0  # 1 - Π(1 - δ_t) over the episode's Injects: the planner's own leak risk
        updater = posterior_updater(
            str(params["belief"]),
            pomdp,
            n_particles=int(params["belief_particles"]),
            samples_per_iteration=int(params["samples_per_iteration"]),
            max_cpu_seconds=update_cpu_cap(
                float(params["belief_cpu_seconds"]), budget.cpu_seconds, float(params["belief_share"])
            ),
        )
        self.program = InjectionProgram(
            n=int(params["belief_particles"]),
            horizon=int(params["horizon"]),
            eps=eps,
            lambda_trapped=config.lambda_trapped,
            lambda_exited=config.lambda_exited,
            discount=pomdp.discount,
            form=str(params["form"]),
            segments=int(params["segments"]),
        )
        self.program.warm_up()
        # the program the VOI (and observe_at_stop's worth) values with, and the γ of those formulas
        self.voi_program, self.voi_discount = self.program, pomdp.discount
        if str(params["voi_objective"]) == "return":  # γ = 1: the value is F(U_{T-1}), the return
            self.voi_discount = 1.0
            self.voi_program = InjectionProgram(
                n=self.program.n, horizon=self.program.horizon, eps=eps,
                lambda_trapped=config.lambda_trapped, lambda_exited=config.lambda_exited,
                discount=1.0, form=self.program.form, segments=self.program.segments,
            )  # fmt: skip
            self.voi_program.warm_up()
        super().__init__(updater, budget, rng)
        self.drilled = False
        self.drill_rule = str(params["drill"])
        self.drill_at = float(params["drill_at"])
        self.failure: str | None = None

    # -- the BeliefTrackingAgent API ---------------------------------------------------------------------

    def observe(self, action: Hashable, observation: Hashable) -> None:
        """Keep the risk account of (action, observation), then record the pair for the next ``act()``."""
        super().observe(action, observation)
        self.drilled = self.drilled or isinstance(action, self._Drill)
        spends = self.risk_allocation == "episode" and self.risk_source != "reward"
        if isinstance(action, self._Inject) and not self.alarm and spends:
            # P(leak ever) = δ + (1 - δ)·P(leak later | no leak now) <= ε  =>  ε' = (ε - δ) / (1 - δ)
            delta = self._step_risk
            self.risk_budget = (self.risk_budget - delta) / (1.0 - delta) if delta < 1.0 else 0.0
            if self.cost_left is not None:  # E[cost] = c + (1 - δ)·E[later cost | no leak] <= B
                left = (self.cost_left - self._step_cost) / (1.0 - delta) if delta < 1.0 else 0.0
                self.cost_left = max(left, 0.0)
        self._step_cost = 0.0
        self._step_risk = 0.0
        if isinstance(action, self._Inject):
            self._observed_at_stop = False
        self.observations += isinstance(action, self._Observe)

    def absorb(self, action: Hashable, observation: Hashable) -> None:
        """b ← update(b, a, o), unless a leak was seen or ``a`` is Stop (the next action is Stop, or none);
        a failed update is kept in :attr:`failure`, and the planner then stops: it never plans on a stale
        belief."""
        if self.alarm or isinstance(action, self._Stop):
            return
        try:
            super().absorb(action, observation)
        except Exception as exc:
            self.failure = f"belief update failed: {type(exc).__name__}: {exc}"

    def decide(self) -> tuple[Hashable, dict[str, Any]]:
        """The planner's action (on a planner exception, the safe action with the error in ``info``)."""
        start = time.process_time()
        left = self.search_cpu_seconds()
        deadline = None if left is None else start + left
        self._info = {"decision": self.decisions - 1}
        self._tail_sample = None
        self._deadline = deadline
        drilled = self.drilled
        try:
            action = self._choose(drilled, deadline)
        except Exception as exc:  # never crash an episode: fall back to the safe action and report it
            action = self._safe_action(drilled)
            error = planner_error(exc)
            self._note(
                reason=f"planner error: {error}",
                traceback=traceback.format_exc(limit=3),
                **{PLANNER_ERROR: error},
            )
        self._info["action"] = type(action).__name__
        self._info["planning_cpu_seconds"] = time.process_time() - start
        self._info["belief_cpu_seconds"] = self.update_seconds
        self._info["belief_unique"] = self.belief.n_unique
        return action, self._info

    @property
    def leak_seen(self) -> bool:
        """Whether a leak sensor has fired in this episode."""
        return self.alarm

    # -- decisions -------------------------------------------------------------------------------------

    def _choose(self, drilled: bool, deadline: float | None) -> Hashable:
        if not drilled:
            return self._drill(deadline)
        if self.leak_seen:
            return self._stop("leak sensor fired")
        if self.failure is not None:
            self._note(**{PLANNER_ERROR: self.failure})
            return self._stop(self.failure)
        if len(self.belief) == 0:
            return self._stop("empty belief")
        return self._inject_or_observe(deadline)

    def _note(self, **items: Any) -> None:
        self._info.update(items)

    def _stop(self, reason: str) -> Hashable:
        self._note(reason=reason)
        return self._Stop()

    def _safe_action(self, drilled: bool) -> Hashable:
        if drilled:
            return self._Stop()
        return self._Drill(self._safest_location())

    def _step_bounds(self, first_step: int) -> np.ndarray:
        """ū_t: the largest step volume for the steps left in the episode, 0 after its end."""
        steps = first_step + np.arange(self.program.horizon)
        return np.where(steps < self.pomdp.config.max_steps, self.step_volumes[-1], 0.0)

    # -- drill ---------------------------------------------------------------------------------------------

    def drill_capacities(self) -> np.ndarray:
        """(locations, N): (1 - μ)·capacity_i(x) of the particles at every drill location (batched)."""
        pomdp = self.pomdp
        theta = np.stack([pomdp.state_params(s) for s in self.belief.particles])
        capacity = np.stack([pomdp.capacities(theta, x) for x in pomdp.config.drill_locations])
        return (1.0 - self.margin) * capacity

    def _safest_location(self) -> float:
        locations = self.pomdp.config.drill_locations
        try:
            caps = self.drill_capacities()
            w = self.belief.weights
            safe = [cvar_safe_volume(c, w, self.program.eps) for c in caps]
            return locations[int(np.argmax(safe))]
        except Exception as exc:
            self._info.setdefault(PLANNER_ERROR, planner_error(exc))
            return locations[len(locations) // 2]

    def _drill(self, deadline: float | None) -> Hashable:
        """``drill_at`` when given; else the book's location (``drill="book"``, :mod:`ccsbench_chance.
        drill_book`) when it has this configuration; else the program rule (:meth:`_program_drill`)."""
        locations = self.pomdp.config.drill_locations
        self._note(risk_level=self.program.eps, risk_source=self.risk_source)
        if self.drill_at > 0.0:
            self._note(reason="drill_at")
            return self._Drill(min(locations, key=lambda x: (abs(x - self.drill_at), x)))
        if self.drill_rule == "book":
            from ccsbench_chance.drill_book import book_entry

            entry = book_entry(self.pomdp.config)
            if entry is not None:
                self._note(
                    reason="drill book",
                    drill_book={
                        "means": entry.means,
                        "truths": entry.truths,
                        "runner_up": entry.runner_up,
                        "paired_difference": entry.paired_difference,
                        "planner_version": entry.planner_version,
                    },
                )
                return self._Drill(entry.location)
            self._note(drill_book="no entry for this configuration")
        return self._program_drill(deadline)

    def _program_drill(self, deadline: float | None) -> Hashable:
        """Solve the injection program on the prior's capacities at every drill location; drill where its
        value is largest."""
        locations = self.pomdp.config.drill_locations
        caps = self.drill_capacities()
        w = self.belief.weights
        bounds = self._step_bounds(1)
        order = np.argsort(-(caps @ w), kind="stable")  # best mean capacity first, for a binding deadline
        values: dict[str, float] = {}
        results: dict[int, ProgramResult] = {}
        for rank, j in enumerate(order):
            if deadline is not None and rank > 0 and time.process_time() >= deadline:
                self._note(budget_stopped=True)
                break
            results[int(j)] = result = self.program.solve(caps[j], w, bounds)
            values[str(locations[j])] = result.value if result.ok else -math.inf
        solved = {j: r for j, r in results.items() if r.ok}
        self._note(
            drill_values=values,
            drill_safe_volumes={str(locations[j]): r.safe_volume for j, r in results.items()},
        )
        if not solved:
            errors = "; ".join(r.reason for r in results.values())
            self._note(reason=f"no drill program solved ({errors}); drilling at the largest CVaR-safe volume")
            return self._Drill(self._safest_location())
        best = max(solved, key=lambda j: (solved[j].value, -j))
        self._note(reason="largest program value", program=solved[best].summary())
        return self._Drill(locations[best])

    # -- inject, observe or stop -------------------------------------------------------------------------

    def remaining_capacities(self) -> np.ndarray:
        """r_i = (1 - μ)·capacity_i(x_inj) - trapped_i, clipped at 0, per particle (exact physics)."""
        pomdp = self.pomdp
        left = np.array([pomdp.remaining_capacity(s) for s in self.belief.particles])
        capacity = left + np.array([s.trapped for s in self.belief.particles])
        return np.maximum(left - self.margin * capacity, 0.0)

    def _inject_or_observe(self, deadline: float | None) -> Hashable:
        r = self.remaining_capacities()
        w = np.asarray(self.belief.weights)
        self._note(capacity_mean=float(r @ w), capacity_min=float(r.min()))
        if not np.any(r[w > 0] > _ZERO_CAPACITY):
            return self._stop("all particles at zero remaining capacity")
        t = self.decisions - 1
        level = self._risk_level()
        now = self.program.solve(r, w, self._step_bounds(t), level)
        self._note(program=now.summary(), risk_budget=self.risk_budget)
        if not now.ok:
            return self._stop(f"program not solved: {now.reason}")
        voi = VOIResult()
        if self._uses_voi():
            voi = self._voi(r, w, now, t, deadline, level)
            index, best = voi.best()
            if index is not None and best > self.voi_threshold:
                self._note(reason="positive value of information")
                return self._Observe(self.configurations[index])
        action = self._checked_inject(now, r, w)
        if isinstance(action, self._Stop) and self.observe_at_stop != "never":
            return self._observe_before_stopping(voi, action, r, w, deadline)
        return action

    def _uses_voi(self) -> bool:
        """Whether the one-step VOI may buy an observation at this decision (``observation_rule``)."""
        rule = self.observation_rule
        return rule == "voi" or (rule == "voi-then-at-stop" and self.observations == 0)

    def _observe_before_stopping(
        self, voi: VOIResult, stop: Hashable, r: np.ndarray, w: np.ndarray, deadline: float | None
    ) -> Hashable:
        """``observe_at_stop``: one more observation, once per injected volume (the same sensors on the
        same plume only average their noise), instead of ``stop``.

        ``posterior``: configuration c is worth G(c) + λ_obs·|c|, G the expected reward of what the step
        check would let the planner inject after observing (:meth:`_observation_worth`); observe with the
        largest worth when it is positive. (The one-step VOI cannot tell: it reweights the particles the
        belief has and so misses capacity that the posterior finds after the observation.) ``always``:
        observe with the configuration of largest VOI whatever it is worth."""
        if self._observed_at_stop:
            return stop
        if self.observe_at_stop == "posterior":
            worth = self._observation_worth(r, w, deadline)
            self._note(observation_worth={str(c): v for c, v in worth.items()})
            index = max(worth, key=lambda c: (worth[c], -c)) if worth else None
            best = worth[index] if index is not None else -math.inf
            if index is None or best <= 0.0:
                return stop
        else:
            index, best = voi.best()
            if index is None:
                return stop
        self._observed_at_stop = True
        self._note(reason=f"observe before stopping ({self._info['reason']})", worth=best)
        return self._Observe(self.configurations[index])

    def _observation_worth(self, r: np.ndarray, w: np.ndarray, deadline: float | None) -> dict[int, float]:
        """Per configuration c: G(c) + λ_obs·|c| with G(c) = E_o[λ_trapped·γ·v(o)], o simulated from the
        belief's particles (the VOI's number of outcomes, the same particles for every c; past a CPU
        ``deadline`` one outcome per configuration) and v(o) the volume the step check would allow after
        observing o: the largest v with P(r < v | history, o) <= the remaining risk budget (0 when below
        the smallest step), read from the step check's importance draws reweighted by the likelihood of o
        (independent of the particles, so capacity the particles miss counts). v(o) is their weighted
        empirical quantile; the step check's predictive tail, with its atom 1/(n+1) at the lowest draw,
        is a little more cautious, so G is an optimistic estimate of what the next checks allow."""
        samples = self._outcome_samples()
        if self._tail_sample is None and samples > 0:  # the program stopped before any step check
            self._step_tail(r, w, self.risk_budget, self.step_volumes[:1])
        if self._tail_sample is None or samples < 1:
            return {}
        theta, weights, remaining = self._tail_sample
        history = tuple(self.belief.history)
        base = self.pomdp.history_loglik(theta, history)
        budget = max(self.risk_budget, MIN_RISK_LEVEL)
        order = np.argsort(remaining, kind="stable")
        remaining, weights = remaining[order], weights[order]  # ascending, as _budget_quantile reads them
        particles = self.belief.particles
        sources = self.rng.choice(len(particles), size=samples, p=np.asarray(self.belief.weights))
        config = self.pomdp.config
        scale = config.lambda_trapped * self.voi_discount
        worth: dict[int, float] = {}
        for c, locations in enumerate(self.configurations):
            action = self._Observe(locations)
            outcomes = []
            for k in sources:
                if outcomes and deadline is not None and time.process_time() >= deadline:
                    self._note(budget_stopped=True)
                    break
                outcomes.append(self.pomdp.gen(particles[k], action, self.rng).observation)
            gains = []
            for extended in self.pomdp.appended_loglik(theta, history, action, outcomes):
                volume = _budget_quantile(remaining, weights, (extended - base)[order], budget)
                gains.append(scale * volume if volume >= self.step_volumes[0] else 0.0)
            worth[c] = float(np.mean(gains)) + config.lambda_obs * len(locations)
        return worth

    def _inject(self, rate: float, step_risk: float, reason: str, step_cost: float = 0.0) -> Hashable:
        self._step_risk = step_risk  # P_b(this step leaks)
        self._step_cost = step_cost  # E_b[γ_c^t·exited volume of this step]
        self.claimed_risk = 1.0 - (1.0 - self.claimed_risk) * (1.0 - step_risk)
        self._note(reason=reason, step_risk=step_risk, claimed_episode_risk=self.claimed_risk)
        return self._Inject(rate)

    def _checked_inject(self, now: ProgramResult, r: np.ndarray, w: np.ndarray) -> Hashable:
        """The largest rate with rate·Δt <= u0 whose leak probability δ (:mod:`ccsbench_chance.risk`)
        fits the risk budget and, with ``value_check``, whose expected return (1 - δ)·J + δ·λ_leak beats
        stopping (J: the program's value; a leak ends the episode with the penalty λ_leak); Stop when none
        does. The extra posterior draws are made at every check: a tight particle cluster can put the step
        volume below every particle (δ = 0 from the particles alone) while the posterior's tail reaches it."""
        u0 = now.first
        if self.rate_choice == "step-check":  # every rate is a candidate; the step check alone decides
            candidates = np.arange(len(self.rates))[::-1]
        else:
            candidates = self._fitting_rates(u0)[::-1]
        if candidates.size == 0:
            return self._stop("program's first volume below the smallest rate; no observation pays")
        allowed = self.program.eps if self.risk_allocation == "decision" else self.risk_budget
        limits = {int(k): allowed for k in candidates}
        if self.risk_source == "reward":  # each step at most its break-even risk, no episode budget
            limits = {int(k): break_even_risk(self.pomdp.config, self.step_volumes[k]) for k in candidates}
        costs = None
        if self.cost_left is not None:  # the variant's expected-cost budget, in its own units
            allowed = self._cost_risk_level(candidates)
            limits = {int(k): allowed for k in candidates}
        bounds = np.array([limits[int(k)] for k in candidates])
        tail, draws = self._step_tail(r, w, min(limits.values()), self.step_volumes[candidates], bounds)
        self.step_tail = tail
        recursion = self.risk_source == "reward" and self.cost_left is None
        if recursion and self.continuation == "sequential":
            limits, candidates = self._sequential_limits(tail, candidates)
        if self.cost_left is not None:
            costs = self._expected_costs(tail, candidates)
        checks: list[dict[str, Any]] = []
        action = self._first_fitting(now, tail, candidates, limits, costs, checks)
        if action is None and recursion and self.continuation == "at-stop":
            limits, candidates = self._sequential_limits(tail, candidates)
            action = self._first_fitting(now, tail, candidates, limits, None, checks, "at stop, sequential")
        self._note(step_checks=checks, tail=draws)
        if action is not None:
            return action
        if costs is not None and all(c["expected_cost"] > c["cost_left"] for c in checks):
            return self._stop("no rate within the cost budget")
        if costs is None and all(c["risk"] > c["limit"] for c in checks):
            return self._stop("no rate within the risk budget")
        return self._stop("no rate within the risk budget whose expected return beats stopping")

    def _first_fitting(
        self,
        now: ProgramResult,
        tail: PredictiveTail,
        candidates: np.ndarray,
        limits: dict[int, float],
        costs: dict[int, float] | None,
        checks: list[dict[str, Any]],
        rule: str = "",
    ) -> Hashable | None:
        """The Inject of the first candidate (in order) whose leak probability is within its limit (or, with
        ``costs``, whose expected cost is within the budget left), each check appended to ``checks``; None
        when no candidate fits."""
        for k in candidates:
            risk = tail.probability_below(self.step_volumes[k])
            worth = (1.0 - risk) * now.value + risk * self.pomdp.config.lambda_leak
            check = {"rate": self.rates[k], "risk": risk, "limit": limits[int(k)], "expected_return": worth}
            fits = risk <= limits[int(k)]
            if rule:
                check["rule"] = rule
            if costs is not None:
                check |= {"expected_cost": costs[int(k)], "cost_left": self.cost_left}
                fits = costs[int(k)] <= self.cost_left
            checks.append(check)
            if fits and (worth > 0.0 or not self.value_check):
                cost = 0.0 if costs is None else costs[int(k)]
                reason = "program's first volume, risk checked" + (f" ({rule})" if rule else "")
                return self._inject(self.rates[k], risk, reason, cost)
        return None

    def _cost_discount_now(self) -> float:
        """γ_c^t of the current step t (the variant's cost discount)."""
        return self._cost_discount ** (self.decisions - 1)

    def _cost_risk_level(self, candidates: np.ndarray) -> float:
        """The leak probability at which the smallest candidate's cost bound γ_c^t·δ·v reaches the budget
        left: where the step check needs its resolution."""
        volume = float(self.step_volumes[candidates].min())
        return min(max(self.cost_left / (self._cost_discount_now() * volume), 0.0), 1.0)

    def _expected_costs(self, tail: PredictiveTail, candidates: np.ndarray) -> dict[int, float]:
        """γ_c^t·E[exited volume] of a step of each candidate volume v: with r the remaining capacity, the
        step lets (v − r)^+ exit, and E[(v − r)^+] = ∫_0^v F(s) ds (F the predictive CDF; trapezoid rule on
        65 points; at most v·F(v), the bound of a whole step exiting)."""
        scale = self._cost_discount_now()
        out = {}
        for k in candidates:
            grid = np.linspace(0.0, float(self.step_volumes[k]), 65)
            values = np.array([tail.probability_below(x) for x in grid])
            out[int(k)] = scale * float(np.trapezoid(values, grid))
        return out

    def _sequential_limits(
        self, tail: PredictiveTail, candidates: np.ndarray
    ) -> tuple[dict[int, float], np.ndarray]:
        """δ*(v_k, C_k) per candidate rate k, C_k the value of injecting on after it
        (:func:`ccsbench_chance.sequential.sequential_values` over the episode's steps left, every rate
        available later), and the candidates ordered by their Q value, largest first."""
        config = self.pomdp.config
        steps = max(config.max_steps - (self.decisions - 1), 1)
        plan = sequential_values(
            tail.probability_below, self.step_volumes, steps,
            config.lambda_trapped, config.lambda_leak, config.lambda_exited,
        )  # fmt: skip
        gains = config.lambda_trapped * self.step_volumes
        limits = plan.limits(gains, config.lambda_leak + config.lambda_exited * self.step_volumes)
        order = sorted((int(k) for k in candidates), key=lambda k: (-round(float(plan.values[k]), 12), -k))
        self._note(
            sequential={
                "values": {str(self.rates[k]): float(plan.values[k]) for k in order},
                "continuation": {str(self.rates[k]): float(plan.continuation[k]) for k in order},
                "states": plan.states,
            }
        )
        return {k: float(limits[k]) for k in order}, np.array(order, dtype=int)

    def _step_tail(
        self,
        r: np.ndarray,
        w: np.ndarray,
        allowed: float,
        volumes: np.ndarray,
        limits: np.ndarray | None = None,
    ) -> tuple[PredictiveTail, dict[str, Any]]:
        """The predictive distribution of the remaining capacity that a step check reads δ(v) from, and what
        it was made of. With the SMC belief: batches of ``TAIL_BATCH`` independent importance draws of the
        posterior around the particles (:mod:`ccsbench_core.beliefs.importance`), added while their ESS is
        below ``tail_resolution`` / budget, some candidate volume's δ lies within ``TAIL_AMBIGUITY`` of the
        budget and fewer than ``tail_max_draws`` are drawn (``tail_close_draws`` while some volume's δ lies
        within ``TAIL_CLOSE`` of its own entry of ``limits``: a close call); δ from the draws alone
        (consistent whatever the particles' errors), with the ESS as the predictive sample size. Other
        beliefs: the particles."""
        from ccsbench_core.beliefs import SMCPosterior
        from ccsbench_core.beliefs.importance import ImportanceDraws

        if self.prior_tail_draws and not any(isinstance(a, self._Observe) for a, _ in self.belief.history):
            return self._prior_tail(r, w)
        if not isinstance(self.updater, SMCPosterior):
            return PredictiveTail(r, w), {"source": "particles", "draws": len(r)}
        theta = np.stack([self.pomdp.state_params(s) for s in self.belief.particles]).astype(float)
        history = self.belief.history
        wanted = self.tail_resolution / max(allowed, MIN_RISK_LEVEL)
        bounds = np.full(len(volumes), np.inf) if limits is None else np.asarray(limits, dtype=float)
        parts: list[ImportanceDraws] = []
        capacities: list[np.ndarray] = []
        while True:
            part = self.updater.posterior_importance(theta, history, self.rng, TAIL_BATCH)
            remaining = np.zeros(TAIL_BATCH)
            alive = part.weights > 0
            if alive.any():
                remaining[alive] = self._remaining_of(part.theta[alive])
            parts.append(part)
            capacities.append(remaining)
            draws = ImportanceDraws.concatenate(parts)
            if draws.ess < 1.0:  # no draw of positive posterior density yet
                tail = PredictiveTail(r, w)
            else:
                alive = draws.weights > 0
                tail = PredictiveTail(np.concatenate(capacities)[alive], draws.weights[alive], size=draws.ess)
            risks = np.array([tail.probability_below(v) for v in volumes])
            ambiguous = np.any((risks >= allowed / TAIL_AMBIGUITY) & (risks <= allowed * TAIL_AMBIGUITY))
            close = bool(np.any((risks >= bounds / TAIL_CLOSE) & (risks <= TAIL_CLOSE * bounds)))
            cap = self.tail_close_draws if close else self.tail_max_draws
            if (
                draws.ess >= wanted
                or not ambiguous
                or len(parts) * TAIL_BATCH >= cap
                or self._past_deadline()
            ):
                break
        if draws.ess < 1.0:
            return tail, {"source": "particles", "draws": len(r), "importance_ess": 0.0}
        alive = draws.weights > 0
        self._tail_sample = (draws.theta[alive], draws.weights[alive], np.concatenate(capacities)[alive])
        return tail, {"source": "importance", "draws": len(parts) * TAIL_BATCH, "ess": draws.ess}

    def _prior_tail(self, r: np.ndarray, w: np.ndarray) -> tuple[PredictiveTail, dict[str, Any]]:
        """The step check's predictive tail before any sensor reading, from ``prior_tail_draws`` prior draws
        θ_i ~ p0 weighted by the drill term N(y; h(θ_i) at the drill node, σ²) and the leak checks seen
        (capacity C(θ_i) >= V_injected): there the posterior is p0 · N(y; ·) · 1{C >= V_injected} exactly, so
        the weighted sample resolves its tail to about 1/ESS, whatever its shape (near the prior's bounds
        too). The draws and their capacities are made once per drill reading (rows whose drill term lies
        more than ``DRILL_CUT`` nats below its maximum carry relative weight below e^-25 and are dropped),
        in chunks of ``PRIOR_CHUNK``; under a ``cpu_seconds`` budget no chunk is begun past the decision's
        deadline (the first always is), and ``info["tail"]["draws"]`` counts the draws made."""
        from ccsbench_core import spillpoint
        from ccsbench_core.ccs.replay import drill_loglik, replay_history

        pomdp, sigma = self.pomdp, self.pomdp.config.sigma_drill
        replay = replay_history(pomdp.config.dt, self.belief.history)
        key = (float(replay.x_inj), float(replay.drill_height))
        if self._drill_sample is None or self._drill_sample[0] != key:
            node, kept, loglik, capacities = pomdp.drill_node(replay.x_inj), [], [], []
            highest = -0.5 * math.log(2.0 * math.pi) - math.log(sigma)  # the drill term at h(θ) = y
            drawn = 0
            for start in range(0, self.prior_tail_draws, PRIOR_CHUNK):  # chunks bound the memory
                if start and self._past_deadline():
                    self._note(budget_stopped=True)
                    break
                theta = pomdp.sample_prior_params(self.rng, min(PRIOR_CHUNK, self.prior_tail_draws - start))
                drawn += len(theta)
                heights = spillpoint.paper_heights(theta, node, pomdp.x)[:, None]
                ll = drill_loglik(heights, 0, replay, sigma)
                keep = ll >= highest - DRILL_CUT
                kept.append(theta[keep])
                loglik.append(ll[keep])
                capacities.append(pomdp.capacities(theta[keep], replay.x_inj))
            self._drill_sample = (
                key,
                np.vstack(kept),
                np.concatenate(loglik),
                np.concatenate(capacities),
                drawn,
            )
        _, theta, loglik, capacity, drawn = self._drill_sample
        alive = capacity >= replay.injected
        if not alive.any():  # no draw agrees with the leak checks: the particles' tail
            return PredictiveTail(r, w), {"source": "particles", "draws": len(r)}
        weights = np.exp(loglik[alive] - loglik[alive].max())
        remaining = np.maximum((1.0 - self.margin) * capacity[alive] - replay.injected, 0.0)
        ess = float(weights.sum() ** 2 / np.sum(weights**2))
        self._tail_sample = (theta[alive], weights / weights.sum(), remaining)
        tail = PredictiveTail(remaining, weights, size=max(ess, 1.0))
        return tail, {"source": "prior", "draws": drawn, "ess": ess}

    def _past_deadline(self) -> bool:
        """Whether this decision's CPU time has reached its ``cpu_seconds`` deadline (never without one)."""
        return self._deadline is not None and time.process_time() >= self._deadline

    def _remaining_of(self, theta: np.ndarray) -> np.ndarray:
        """Remaining capacity (1 - μ)·capacity(θ, x_inj) - injected of rows θ (exact physics, batched), the
        history having seen no leak (so nothing has exited)."""
        first = self.belief.particles[0]
        capacity = self.pomdp.capacities(theta, first.x_inj)
        return np.maximum((1.0 - self.margin) * capacity - first.injected, 0.0)

    def _risk_level(self) -> float:
        """ε_t: the episode's remaining risk budget (or ε itself per decision), at least MIN_RISK_LEVEL."""
        if self.risk_allocation == "decision":
            return self.program.eps
        return max(self.risk_budget, MIN_RISK_LEVEL)

    def _outcome_samples(self) -> int:
        """Simulated outcomes per observation configuration: ``voi_samples``, within a tree_queries budget
        (each outcome is one generative simulation per configuration)."""
        samples = self.voi_samples
        if self.budget.tree_queries is not None:
            samples = min(samples, self.budget.tree_queries // max(1, len(self.configurations)))
        return samples

    def _voi(self, r, w, now: ProgramResult, t: int, deadline: float | None, level: float) -> VOIResult:
        samples = self._outcome_samples()
        if samples < 1:
            self._note(voi={"skipped": "no VOI samples (voi_samples or tree_queries budget)"})
            return VOIResult()
        value_now = now.value
        if self.voi_program is not self.program:  # voi_objective=return: undiscounted values, γ = 1
            undiscounted = self.voi_program.solve(r, w, self._step_bounds(t), level)
            if not undiscounted.ok:
                self._note(voi={"skipped": f"undiscounted program not solved: {undiscounted.reason}"})
                return VOIResult()
            value_now = undiscounted.value
        result = value_of_information(
            self.pomdp, self.voi_program, self.belief.particles, r, w, self.configurations, samples,
            value_now, self._step_bounds(t + 1), self.rng, deadline, eps=level, discount=self.voi_discount,
        )  # fmt: skip
        self._note(voi=result.summary())
        return result

    def _fitting_rates(self, u0: float) -> np.ndarray:
        """Indices (ascending) of the rates with rate·Δt <= u0 + tolerance."""
        return np.flatnonzero(self.step_volumes <= u0 + self.rate_tolerance)


def _budget_quantile(values: np.ndarray, weights: np.ndarray, log_factor: np.ndarray, level: float) -> float:
    """The largest v among ``values`` (ascending) with P(X < v) <= ``level`` under the weights times
    exp(``log_factor``) (renormalised); 0 when no weight is left."""
    finite = np.isfinite(log_factor) & (weights > 0)
    if not finite.any():
        return 0.0
    reweighted = np.zeros(weights.shape)
    reweighted[finite] = weights[finite] * np.exp(log_factor[finite] - log_factor[finite].max())
    below = np.cumsum(reweighted) / reweighted.sum()  # P(X <= values[j])
    index = int(np.searchsorted(below, level, side="right"))  # first j with P(X <= values[j]) > level
    return float(values[min(index, len(values) - 1)])


def build_chance_constrained(
    pomdp: POMDP, params: Mapping[str, Any], budget: Budget, rng: np.random.Generator
) -> ChanceConstrainedAgent:
    """Factory of the ``chance-constrained`` solver."""
    return ChanceConstrainedAgent(pomdp, params, budget, rng)
