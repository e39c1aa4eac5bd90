"""Conformance kit: the checks every solver plugin runs in its own tests.

One line in a plugin's test module runs the whole suite under pytest::

    from ccsbench_core.testing import conformance_tests

    TestConformance = conformance_tests("random")                 # an installed solver's name
    TestFast = conformance_tests(MY_SPEC, overrides={"particles": 50}, gen_per_query=20)

The checks (each also a plain method of :class:`ConformanceSuite`, usable without pytest):

* **spec**: non-empty name (a valid solver name), version and one-line description; every
  parameter has a doc line and a default that validates to itself; the factory is callable;
  ``resolve()`` rejects an unknown parameter and accepts the kit's overrides.
* **legal actions**: on every problem and truth, each action lies in A(s) of the true state
  (:func:`~ccsbench_core.simulate.simulate` raises otherwise); ``agent.info`` is JSON-serialisable.
* **determinism**: the same seeds give the same actions (run twice, fresh objects each time).
* **budget**: the agent plans on a counting copy of the POMDP. With ``Budget(tree_queries=q)`` the
  ``gen`` calls of one decision (the ``observe`` that precedes an ``act`` plus the ``act``) must
  not exceed ``gen_per_query · q + gen_allowance``, numbers the plugin declares; with
  ``Budget(cpu_seconds=c)`` the process CPU time of one decision (its belief update included) must not
  exceed what the leaderboard allows, :func:`~ccsbench_core.agent.decision_cpu_limit` (``c`` plus 10%
  and 0.1 s), or ``c + cpu_slack`` when the plugin declares a slack.
* **alarms and terminals**: episodes run to a terminal state or the step cap without errors; on
  problems with alarm observations (the CCS leak sensors) the agent keeps acting legally after an
  alarm fired. If no alarm happened in any episode the check is skipped, saying so.
* **no true state**: the actions of a recorded episode are replayed without any environment: a
  fresh agent with the same seed, fed the recorded observations, must choose the same actions. An
  agent whose choices depend on anything but its observations (the true state, the environment's
  generator) fails.

Problems are injectable (:class:`Problem`); the defaults are Tiger and the CCS POMDP. A problem
whose module is not importable is skipped with the reason.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ccsbench_core.agent import Agent, Budget, SolverSpec, decision_cpu_limit
from ccsbench_core.planning import leak_alarm
from ccsbench_core.plugins import SOLVER_NAME_RE, discover
from ccsbench_core.pomdp import POMDP
from ccsbench_core.simulate import Episode, IllegalActionError, simulate


class ConformanceError(AssertionError):
    """A solver failed a conformance check; the message says which and why."""


class CheckSkipped(Exception):  # noqa: N818 -- mirrors pytest.skip: a reason, not an error
    """A check could not run (its reason is the message)."""


class ProblemUnavailable(CheckSkipped):
    """A problem's module is not importable (yet)."""


# ------------------------------------------------------------------------------------ problems

TruthSampler = Callable[[POMDP, np.random.Generator, int], list[Hashable]]


def _prior_truths(pomdp: POMDP, rng: np.random.Generator, n: int) -> list[Hashable]:
    return [pomdp.initial_state(rng) for _ in range(n)]


@dataclass(frozen=True)
class Problem:
    """A POMDP to run solvers on, with the truths to test against.

    ``make()`` builds a fresh POMDP (raise ImportError when a dependency is missing: the problem is
    then skipped). ``truths(pomdp, rng, n)`` draws n true initial states (default: from b0);
    ``is_alarm(observation)`` marks alarm observations (leak sensors), and ``alarm_truths`` draws
    truths in which alarms are likely.
    """

    name: str
    make: Callable[[], POMDP]
    max_steps: int = 20
    truths: TruthSampler = _prior_truths
    is_alarm: Callable[[Hashable], bool] | None = None
    alarm_truths: TruthSampler | None = None

    def build(self) -> POMDP:
        """A fresh POMDP, or ProblemUnavailable naming the missing module."""
        try:
            return self.make()
        except ImportError as exc:
            raise ProblemUnavailable(f"problem {self.name!r} is not available: {exc}") from exc


def _make_tiger() -> POMDP:
    return importlib.import_module("ccsbench_core.models.tiger").Tiger()


def _make_ccs() -> POMDP:
    return importlib.import_module("ccsbench_core.ccs").SpillpointPOMDP()


#: Realizations (lobe, center, elev, porosity) inside the paper's prior where the best drill
#: location stores less than 0.004, below one step at the highest rate (0.07 · Δt = 0.007): any
#: injection program leaks at once, so leak handling gets exercised.
CCS_LEAKY_REALIZATIONS: tuple[tuple[float, float, float, float], ...] = (
    (0.051, 0.051, 0.499, 0.51),
    (0.052, 0.06, 0.495, 0.55),
    (0.05, 0.1, 0.5, 0.5),
    (0.055, 0.052, 0.49, 0.6),
)


def ccs_leaky_truths(pomdp: POMDP, rng: np.random.Generator, n: int) -> list[Hashable]:
    """n initial states from :data:`CCS_LEAKY_REALIZATIONS` (cycled); ``rng`` is not needed."""
    make = pomdp.state_from_realization  # type: ignore[attr-defined]
    return [make(*CCS_LEAKY_REALIZATIONS[i % len(CCS_LEAKY_REALIZATIONS)]) for i in range(n)]


def tiger_problem() -> Problem:
    """Tiger (discrete, infinite horizon): 10 steps per episode."""
    return Problem("tiger", _make_tiger, max_steps=10)


def ccs_problem(max_steps: int = 20) -> Problem:
    """The paper's CCS POMDP; leak sensors are alarms; alarm truths leak at the first injection."""
    return Problem(
        "ccs",
        _make_ccs,
        max_steps=max_steps,
        is_alarm=leak_alarm,
        alarm_truths=ccs_leaky_truths,
    )


def default_problems() -> list[Problem]:
    """Tiger and the CCS POMDP."""
    return [tiger_problem(), ccs_problem()]


# ------------------------------------------------------------------------------------- metering


class _CallCounter:
    """gen calls made on a counting POMDP."""

    def __init__(self) -> None:
        self.gen = 0


_COUNTING_CLASSES: dict[type, type] = {}


def counting_pomdp(pomdp: POMDP) -> tuple[POMDP, _CallCounter]:
    """Make ``pomdp`` count its ``gen`` calls; returns (the same object, its counter).

    The object's class is swapped for a subclass whose ``gen`` counts, so ``isinstance`` checks and
    every other attribute keep working for the agent.
    """
    cls = type(pomdp)
    sub = _COUNTING_CLASSES.get(cls)
    if sub is None:

        def gen(self, state, action, rng):
            self._conformance_counter.gen += 1
            return cls.gen(self, state, action, rng)

        sub = type(f"Counting{cls.__name__}", (cls,), {"gen": gen, "__module__": cls.__module__})
        _COUNTING_CLASSES[cls] = sub
    counter = _CallCounter()
    pomdp.__class__ = sub
    # an attribute of the counting instance only (read by the subclass's gen), which POMDP does not declare
    setattr(pomdp, "_conformance_counter", counter)  # noqa: B010
    return pomdp, counter


class _MeteredAgent(Agent):
    """Forwards to an agent and records the gen calls of each decision (observe + following act)."""

    def __init__(self, agent: Agent, counter: _CallCounter) -> None:
        self.inner = agent
        self.counter = counter
        self.gen_per_decision: list[int] = []
        self._pending = 0

    def act(self) -> Hashable:
        before = self.counter.gen
        action = self.inner.act()
        self.gen_per_decision.append(self._pending + self.counter.gen - before)
        self._pending = 0
        return action

    def observe(self, action: Hashable, observation: Hashable) -> None:
        before = self.counter.gen
        self.inner.observe(action, observation)
        self._pending = self.counter.gen - before

    @property
    def info(self) -> dict[str, Any]:
        return self.inner.info


# -------------------------------------------------------------------------------------- options


@dataclass(frozen=True)
class KitOptions:
    """How hard the kit pushes: small budgets so the suite runs fast, and the declared bounds.

    ``overrides``: solver parameters for every run (e.g. fewer particles). ``tree_queries``: the
    budget of the deterministic runs. Budget bound: gen calls per decision
    <= ``gen_per_query · tree_queries + gen_allowance``. CPU bound: CPU seconds per decision
    <= ``decision_cpu_limit(cpu_seconds)``, the leaderboard's own bound (``cpu_seconds + cpu_slack``
    when a slack is given), measured over ``cpu_decisions`` decisions with
    ``Budget(cpu_seconds=cpu_seconds)``. ``n_truths`` truths per problem (drawn by
    ``Problem.truths``) and ``alarm_episodes`` more from ``Problem.alarm_truths``; ``max_steps``
    overrides the problems' step caps.
    """

    overrides: Mapping[str, Any] = field(default_factory=dict)
    seed: int = 20220101
    n_truths: int = 2
    alarm_episodes: int = 4
    tree_queries: int = 20
    gen_per_query: float = 1.0
    gen_allowance: int = 0
    cpu_seconds: float = 0.25
    cpu_slack: float | None = None
    cpu_decisions: int = 3
    max_steps: int | None = None

    def __post_init__(self) -> None:
        _positive_int("n_truths", self.n_truths)
        _positive_int("alarm_episodes", self.alarm_episodes)
        _positive_int("tree_queries", self.tree_queries)
        _positive_int("cpu_decisions", self.cpu_decisions)
        if self.max_steps is not None:
            _positive_int("max_steps", self.max_steps)
        for name in ("gen_per_query", "gen_allowance", "cpu_slack"):
            value = getattr(self, name)
            if name == "cpu_slack" and value is None:
                continue
            if not isinstance(value, int | float) or isinstance(value, bool) or value < 0:
                raise ValueError(f"{name}: expected a number >= 0, got {value!r}")
        if not isinstance(self.cpu_seconds, int | float) or self.cpu_seconds <= 0:
            raise ValueError(f"cpu_seconds: expected a number > 0, got {self.cpu_seconds!r}")

    def gen_bound(self) -> float:
        """Largest number of gen calls allowed in one decision of the deterministic runs."""
        return self.gen_per_query * self.tree_queries + self.gen_allowance


def _positive_int(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name}: expected an integer >= 1, got {value!r}")


@dataclass(frozen=True)
class _Run:
    """A recorded episode plus the gen calls of each decision."""

    episode: Episode
    gen_per_decision: tuple[int, ...]
    truth: Hashable


# ---------------------------------------------------------------------------------------- suite


class ConformanceSuite:
    """The conformance checks for one solver spec on a list of problems.

    Each ``check_*`` method returns a short summary string on success, raises
    :class:`ConformanceError` on failure and :class:`CheckSkipped` when it cannot run. Recorded
    episodes are shared between checks, so running all of them costs little more than one.
    """

    def __init__(
        self,
        spec: SolverSpec,
        problems: Sequence[Problem] | None = None,
        options: KitOptions | None = None,
    ) -> None:
        self.spec = spec
        self.problems = list(default_problems() if problems is None else problems)
        self.options = options or KitOptions()
        self._runs: dict[tuple[str, str, int], _Run] = {}
        self._truths: dict[tuple[str, str], list[Hashable]] = {}

    # ---------------------------------------------------------------- checks

    def check_spec(self) -> str:
        """The spec is complete and its parameters are sane; see the module docstring."""
        problems = spec_problems(self.spec)
        try:
            self.spec.resolve(self.options.overrides)
        except ValueError as exc:
            problems.append(f"the kit's overrides do not resolve: {exc}")
        if problems:
            raise ConformanceError(f"{self.spec.name!r}: " + "; ".join(problems))
        return f"spec {self.spec.name} {self.spec.version}: {len(self.spec.parameters)} parameters"

    def check_legal_actions(self, problem: Problem) -> str:
        """Every action of every recorded episode was legal (simulate enforces it)."""
        runs = [self._run(problem, "prior", i) for i in range(self.options.n_truths)]
        steps = sum(r.episode.steps for r in runs)
        return f"{problem.name}: {len(runs)} episodes, {steps} legal actions"

    def check_deterministic(self, problem: Problem) -> str:
        """Two runs with the same seeds choose the same actions."""
        for i in range(self.options.n_truths):
            first = self._run(problem, "prior", i)
            second = self._play(problem, first.truth, i, self._budget())
            _same_actions(first.episode.actions, second.episode.actions, "a second run", problem)
        return f"{problem.name}: {self.options.n_truths} episodes reproduced"

    def check_budget(self, problem: Problem) -> str:
        """Bounded gen calls per decision with a query budget; bounded CPU with a time budget."""
        bound = self.options.gen_bound()
        most = 0
        for i in range(self.options.n_truths):
            run = self._run(problem, "prior", i)
            for t, calls in enumerate(run.gen_per_decision):
                if calls > bound:
                    raise ConformanceError(
                        f"{problem.name}: decision {t} made {calls} gen calls with "
                        f"Budget(tree_queries={self.options.tree_queries}); declared bound "
                        f"{self.options.gen_per_query} x tree_queries + "
                        f"{self.options.gen_allowance} = {bound:g}"
                    )
                most = max(most, calls)
        worst_cpu = self._check_cpu(problem)
        return f"{problem.name}: at most {most} gen calls and {worst_cpu:.3f} CPU s per decision"

    def check_alarms_and_terminals(self, problem: Problem) -> str:
        """Episodes end cleanly; after an alarm the agent keeps acting legally."""
        runs = [self._run(problem, "prior", i) for i in range(self.options.n_truths)]
        if problem.is_alarm is not None and problem.alarm_truths is not None:
            runs += [self._run(problem, "alarm", i) for i in range(self.options.alarm_episodes)]
        for run in runs:
            if not (run.episode.terminated or run.episode.truncated):
                raise ConformanceError(f"{problem.name}: an episode ended neither way")
        ended = sum(r.episode.terminated for r in runs)
        if problem.is_alarm is None:
            return f"{problem.name}: {len(runs)} episodes ended cleanly ({ended} at a terminal)"
        after = [_actions_after_alarm(r.episode, problem.is_alarm) for r in runs]
        alarmed = [n for n in after if n is not None]
        if not alarmed:
            raise CheckSkipped(
                f"{problem.name}: no alarm occurred in {len(runs)} episodes; the agent's handling "
                "of alarm observations was not exercised"
            )
        return (
            f"{problem.name}: {len(alarmed)} of {len(runs)} episodes raised an alarm; "
            f"{sum(alarmed)} legal actions after alarms"
        )

    def check_no_true_state(self, problem: Problem) -> str:
        """A fresh agent fed the recorded observations, with no environment, repeats the actions."""
        for i in range(self.options.n_truths):
            run = self._run(problem, "prior", i)
            replayed = self._replay(problem, i, run.episode)
            _same_actions(run.episode.actions, replayed, "a replay without environment", problem)
        return f"{problem.name}: {self.options.n_truths} episodes replayed without environment"

    def checks(self) -> list[tuple[str, Callable[[], str]]]:
        """Every (check name, thunk) pair: the spec check, then each check on each problem."""
        out: list[tuple[str, Callable[[], str]]] = [("spec", self.check_spec)]
        per_problem = {
            "legal_actions": self.check_legal_actions,
            "deterministic": self.check_deterministic,
            "budget": self.check_budget,
            "alarms_and_terminals": self.check_alarms_and_terminals,
            "no_true_state": self.check_no_true_state,
        }
        for problem in self.problems:
            for name, check in per_problem.items():
                out.append((f"{name}[{problem.name}]", _bind(check, problem)))
        return out

    def run_all(self) -> list[CheckResult]:
        """Run every check; failures and skips are recorded, not raised."""
        results = []
        for name, thunk in self.checks():
            try:
                results.append(CheckResult(name, "passed", thunk()))
            except CheckSkipped as exc:
                results.append(CheckResult(name, "skipped", str(exc)))
            except ConformanceError as exc:
                results.append(CheckResult(name, "failed", str(exc)))
        return results

    # ---------------------------------------------------------------- episodes

    def _budget(self) -> Budget:
        return Budget(tree_queries=self.options.tree_queries)

    def _max_steps(self, problem: Problem) -> int:
        return self.options.max_steps or problem.max_steps

    def _seeds(self, index: int) -> tuple[np.random.Generator, np.random.Generator]:
        """(environment rng, agent rng) of truth ``index``: independent streams."""
        seq = np.random.SeedSequence([self.options.seed, index])
        env, agent = seq.spawn(2)
        return np.random.default_rng(env), np.random.default_rng(agent)

    def _truth(self, problem: Problem, kind: str, index: int) -> Hashable:
        key = (problem.name, kind)
        if key not in self._truths:
            sampler = problem.truths if kind == "prior" else problem.alarm_truths
            assert sampler is not None
            rng = np.random.default_rng([self.options.seed, 7 if kind == "prior" else 11])
            n = self.options.n_truths if kind == "prior" else self.options.alarm_episodes
            self._truths[key] = list(sampler(problem.build(), rng, n))
        return self._truths[key][index]

    def _run(self, problem: Problem, kind: str, index: int) -> _Run:
        key = (problem.name, kind, index)
        if key not in self._runs:
            truth = self._truth(problem, kind, index)
            self._runs[key] = self._play(problem, truth, index, self._budget())
        return self._runs[key]

    def _build_agent(
        self, problem: Problem, budget: Budget, rng: np.random.Generator
    ) -> tuple[_MeteredAgent, _CallCounter]:
        pomdp, counter = counting_pomdp(problem.build())
        try:
            agent = self.spec.build(pomdp, self.options.overrides, budget, rng)
        except Exception as exc:
            raise ConformanceError(f"{problem.name}: the factory raised {exc!r}") from exc
        if not isinstance(agent, Agent):
            raise ConformanceError(
                f"{problem.name}: the factory returned {type(agent).__name__}, not an Agent"
            )
        return _MeteredAgent(agent, counter), counter

    def _play(
        self,
        problem: Problem,
        truth: Hashable,
        index: int,
        budget: Budget,
        max_steps: int | None = None,
    ) -> _Run:
        env_rng, agent_rng = self._seeds(index)
        agent, _ = self._build_agent(problem, budget, agent_rng)
        env = problem.build()  # a separate instance: nothing is shared with the agent's copy
        steps = max_steps or self._max_steps(problem)
        try:
            episode = simulate(env, agent, truth, env_rng, max_steps=steps)
        except IllegalActionError as exc:
            raise ConformanceError(f"{problem.name}: {exc}") from exc
        except Exception as exc:
            raise ConformanceError(f"{problem.name}: the agent raised {exc!r}") from exc
        return _Run(episode, tuple(agent.gen_per_decision), truth)

    def _replay(self, problem: Problem, index: int, episode: Episode) -> list[Hashable]:
        _, agent_rng = self._seeds(index)
        agent, _ = self._build_agent(problem, self._budget(), agent_rng)
        actions: list[Hashable] = []
        for t, observation in enumerate(episode.observations):
            try:
                action = agent.act()
            except Exception as exc:
                raise ConformanceError(
                    f"{problem.name}: without an environment the agent raised {exc!r} at step {t}"
                ) from exc
            actions.append(action)
            if action != episode.actions[t]:
                break
            agent.observe(action, observation)
        return actions

    def _check_cpu(self, problem: Problem) -> float:
        """Worst CPU seconds of one decision (observe + act) under a pure time budget."""
        opts = self.options
        truth = self._truth(problem, "prior", 0)
        budget = Budget(cpu_seconds=opts.cpu_seconds)
        run = self._play(problem, truth, 0, budget, max_steps=opts.cpu_decisions)
        ep = run.episode
        worst = 0.0
        if opts.cpu_slack is None:
            allowed = float(decision_cpu_limit(opts.cpu_seconds) or 0.0)
            rule = "the leaderboard's limit"
        else:
            allowed, rule = opts.cpu_seconds + opts.cpu_slack, f"{opts.cpu_seconds} + slack {opts.cpu_slack}"
        for t, act_cpu in enumerate(ep.act_cpu_seconds):
            cpu = act_cpu + (ep.observe_cpu_seconds[t - 1] if t > 0 else 0.0)
            if cpu > allowed:
                raise ConformanceError(
                    f"{problem.name}: decision {t} used {cpu:.3f} CPU s with "
                    f"Budget(cpu_seconds={opts.cpu_seconds}); allowed {allowed:.3f} ({rule})"
                )
            worst = max(worst, cpu)
        return worst


@dataclass(frozen=True)
class CheckResult:
    """Outcome of one check: ``status`` is passed, failed or skipped; ``message`` says more."""

    check: str
    status: str
    message: str


def _bind(check: Callable[[Problem], str], problem: Problem) -> Callable[[], str]:
    return lambda: check(problem)


def _same_actions(expected: Sequence[Hashable], got: Sequence[Hashable], what: str, problem: Problem) -> None:
    for t, (a, b) in enumerate(zip(expected, got, strict=False)):
        if a != b:
            raise ConformanceError(
                f"{problem.name}: step {t}: the recorded episode chose {a!r} but {what} chose {b!r}"
                " with the same seed and observations; decisions must depend only on the seed and "
                "the observations"
            )
    if len(got) < len(expected):
        raise ConformanceError(f"{problem.name}: {what} stopped after {len(got)} actions")


def _actions_after_alarm(episode: Episode, is_alarm: Callable[[Hashable], bool]) -> int | None:
    """Number of actions taken after the first alarm observation, None without alarm."""
    for t, observation in enumerate(episode.observations):
        if is_alarm(observation):
            return episode.steps - t - 1
    return None


def spec_problems(spec: SolverSpec) -> list[str]:
    """What is incomplete or inconsistent in ``spec`` (empty list: nothing)."""
    problems: list[str] = []
    if not isinstance(spec, SolverSpec):
        return [f"expected a SolverSpec, got {type(spec).__name__}"]
    if not isinstance(spec.name, str) or not SOLVER_NAME_RE.fullmatch(spec.name):
        problems.append(f"invalid name {spec.name!r} (pattern {SOLVER_NAME_RE.pattern})")
    for attr in ("version", "description"):
        value = getattr(spec, attr)
        if not isinstance(value, str) or not value.strip():
            problems.append(f"empty {attr}")
    if isinstance(spec.description, str) and "\n" in spec.description.strip():
        problems.append("the description must be one line")
    if not callable(spec.factory):
        problems.append("factory is not callable")
    for name, param in spec.parameters.items():
        problems.extend(_parameter_problems(name, param))
    unknown = "__conformance_no_such_parameter__"
    try:
        spec.resolve({unknown: 1})
        problems.append("resolve() accepted an unknown parameter")
    except ValueError:
        pass
    return problems


def _parameter_problems(name: str, param: Any) -> list[str]:
    if not isinstance(name, str) or not name.isidentifier():
        return [f"parameter name {name!r} is not an identifier"]
    if not hasattr(param, "validate"):
        return [f"parameter {name!r}: expected a Parameter, got {type(param).__name__}"]
    problems = []
    if not isinstance(param.doc, str) or not param.doc.strip():
        problems.append(f"parameter {name!r} has no doc")
    try:
        if param.validate(name, param.default) != param.default:
            problems.append(f"parameter {name!r}: the default changes under validation")
    except ValueError as exc:
        problems.append(f"parameter {name!r}: the default does not validate ({exc})")
    return problems


# --------------------------------------------------------------------------------------- pytest


def resolve_spec(solver: str | SolverSpec) -> SolverSpec:
    """A SolverSpec as given, or the installed solver of that name."""
    if isinstance(solver, SolverSpec):
        return solver
    if isinstance(solver, str):
        registry = discover()
        try:
            return registry.spec(solver)
        except ValueError as exc:
            broken = "; ".join(f"{b.name}: {b.error}" for b in registry.broken)
            note = f" (broken plugins: {broken})" if broken else ""
            raise ConformanceError(f"{exc}{note}") from exc
    raise ValueError(f"solver: expected a solver name or a SolverSpec, got {type(solver).__name__}")


def run_conformance(
    solver: str | SolverSpec,
    problems: Iterable[Problem] | None = None,
    **options: Any,
) -> list[CheckResult]:
    """Run the whole suite without pytest; ``options`` are :class:`KitOptions` fields."""
    suite = ConformanceSuite(
        resolve_spec(solver), None if problems is None else list(problems), KitOptions(**options)
    )
    return suite.run_all()


def conformance_tests(
    solver: str | SolverSpec,
    problems: Iterable[Problem] | None = None,
    **options: Any,
) -> type:
    """A pytest test class running every check; assign it to a ``Test*`` name in a test module.

    ``solver`` is an installed solver's name or a SolverSpec, ``problems`` defaults to
    :func:`default_problems`, ``options`` are :class:`KitOptions` fields (``overrides=...``
    for small parameters). The spec is resolved and the suite built on first use, not at import.
    """
    import pytest  # only needed when generating pytest tests

    problem_list = default_problems() if problems is None else list(problems)
    kit_options = KitOptions(**options)
    ids = [p.name for p in problem_list]
    state: dict[str, ConformanceSuite] = {}

    def suite() -> ConformanceSuite:
        if "suite" not in state:
            state["suite"] = ConformanceSuite(resolve_spec(solver), problem_list, kit_options)
        return state["suite"]

    def run(check: Callable[[], str]) -> None:
        try:
            check()
        except CheckSkipped as exc:
            pytest.skip(str(exc))

    each = pytest.mark.parametrize("problem", problem_list, ids=ids)

    class TestConformance:
        """Conformance checks of ccsbench solvers (see ccsbench_core.testing)."""

        def test_spec(self) -> None:
            run(suite().check_spec)

        @each
        def test_legal_actions(self, problem: Problem) -> None:
            run(lambda: suite().check_legal_actions(problem))

        @each
        def test_deterministic(self, problem: Problem) -> None:
            run(lambda: suite().check_deterministic(problem))

        @each
        def test_budget(self, problem: Problem) -> None:
            run(lambda: suite().check_budget(problem))

        @each
        def test_alarms_and_terminals(self, problem: Problem) -> None:
            run(lambda: suite().check_alarms_and_terminals(problem))

        @each
        def test_no_true_state(self, problem: Problem) -> None:
            run(lambda: suite().check_no_true_state(problem))

    TestConformance.suite = staticmethod(suite)  # type: ignore[attr-defined]
    return TestConformance


__all__ = [
    "CCS_LEAKY_REALIZATIONS",
    "CheckResult",
    "CheckSkipped",
    "ConformanceError",
    "ConformanceSuite",
    "KitOptions",
    "Problem",
    "ProblemUnavailable",
    "ccs_leaky_truths",
    "ccs_problem",
    "conformance_tests",
    "counting_pomdp",
    "default_problems",
    "resolve_spec",
    "run_conformance",
    "spec_problems",
    "tiger_problem",
]
