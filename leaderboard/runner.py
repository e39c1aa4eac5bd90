"""Running episodes: plan what is missing from the store, execute, store each episode as it finishes.

Process layout (local executor)::

    main process ── owns the store and its secret, plans, writes one row per finished episode
      └─ W environment workers (long-lived, started without site hooks: ``leaderboard.sitehooks``; hold
           the true states; die with the main process)
           └─ the worker's agent server (sandboxed; ``leaderboard.agentserver``)
                └─ one sandboxed agent process tree per episode (sees only actions and observations;
                   killed at the per-decision deadline or past its CPU budget; ``leaderboard.isolation``)

With ``executor="dask"`` the environment workers are Dask workers (without a scheduler address, a local
scheduler and worker processes of ccsbench's own, started without site hooks like the local workers).
Every episode's randomness comes from seeds keyed by the store's secret (``ccsbench_core.episode``), so
the results are identical whatever the executor or the number of workers.

**Every episode counts.** A fault of the solver (``records.SOLVER_FAULTS``: it raised, exited, crashed,
overran its deadline, memory or CPU budget, or returned an illegal or malformed action) ends the episode
at that point as if the agent had stopped: the row keeps the metrics of the steps played, computed by the
environment, and the ranking scores it like any other episode. An infrastructure fault (the environment
worker died, ccsbench itself failed) is retried once at once; if it persists the row is a placeholder that
no statistic uses and the next run plays the episode again.

Before any episode runs, :func:`execute` checks that the store's disk has room for the planned episodes;
the store itself was proven writable when it was opened. A local run skips, just before dispatching it, an
episode that another run on the same store has finished meanwhile. A solver whose plugin failed to load is
recorded as ``plugin-broken`` episodes (replaced once the plugin loads again).
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import json
import math
import multiprocessing
import os
import platform
import signal
import socket
import subprocess
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from typing import Any

import numpy as np

import ccsbench_core
from ccsbench_core.agent import unsupported_reason
from ccsbench_core.ccs import ACTION_TYPES, CCSConfig, SpillpointPOMDP, config_hash
from ccsbench_core.episode import EpisodeSeeds, episode_seeds, true_state
from ccsbench_core.plugins import BrokenPlugin, Registry, expand_sweep, format_solver, parse_solver
from ccsbench_core.pomdp import POMDP
from ccsbench_core.scenarios import ScenarioSet
from ccsbench_core.simulate import Episode, IllegalActionError, episode_metrics, simulate, unplayed_episode
from leaderboard import sitehooks
from leaderboard.isolation import (
    SETUP_CPU_SECONDS,
    AgentFault,
    AgentSetup,
    RemoteAgent,
    ServerOptions,
    agent_server,
    close_agent_server,
    max_row_bytes,
    trusted_preload,
)
from leaderboard.records import INFRASTRUCTURE_FAULTS, EpisodeKey, EpisodeRow
from leaderboard.sandbox import make_undumpable, set_parent_death_signal
from leaderboard.store import Store

__all__ = [
    "BUDGET_LABEL",
    "DASK_START_SECONDS",
    "DEFAULT_DEADLINE_SECONDS",
    "DEFAULT_MEMORY_MB",
    "SANDBOX_ENV",
    "EpisodeTask",
    "Provenance",
    "RunOptions",
    "SolverRun",
    "check_provenance",
    "dask_worker_entry",
    "describe_provenance",
    "execute",
    "format_budget_label",
    "hidden_package_data",
    "lost_worker_row",
    "machine_info",
    "plan",
    "playable",
    "provenance",
    "provenance_conflict",
    "resolve_solvers",
    "run_dask",
    "run_episode",
    "run_local",
    "solver_budget",
    "split_budget_label",
    "worker_entry",
]

DEFAULT_DEADLINE_SECONDS = 300.0
DEFAULT_MEMORY_MB = 4096
#: Environment variable: "0" runs agents without the namespaces sandbox (debugging only).
SANDBOX_ENV = "CCSBENCH_SANDBOX"


#: Starts a budget label of a solver string: ``pomcpow-sir[c=10]@tree_queries=300``.
BUDGET_LABEL = "@"
_BUDGET_LIMITS = ("tree_queries", "cpu_seconds")


@dataclass(frozen=True)
class SolverRun:
    """A solver as the leaderboard runs it: the solver string, its resolved parameters and provenance.

    ``budget``: the per-decision budget its label names (``NAME[params]@tree_queries=300``), which
    replaces the run's; None when the string has no budget label (the run's budget applies)."""

    text: str  # canonical "name[k=v,...]" (+ "@limit=value..."): the identity of a leaderboard entry
    name: str
    overrides: dict[str, Any]
    parameters: dict[str, Any]
    version: str
    distribution: str
    broken: str = ""  # why its plugin failed to load: every episode is recorded as "plugin-broken"
    plugin: dict[str, str] = field(default_factory=dict)  # the one plugin its agent process loads
    budget: dict[str, Any] | None = None
    problems: str = "any"  # the problems the solver declares it plays (ccsbench_core.agent.PROBLEMS)


def split_budget_label(text: str) -> tuple[str, dict[str, int | float] | None]:
    """Split ``NAME[params]@limit=value(@limit=value)`` into the solver string and its budget.

    Each ``@limit=value`` suffix sets one limit of the per-decision :class:`~ccsbench_core.agent.Budget`
    (``tree_queries``, an integer >= 1, or ``cpu_seconds``, a number > 0). The budget is part of the
    name of the leaderboard entry: the store keeps the episodes of each budget under their own solver
    string. Returns (text, None) when there is no label; a malformed label is a ValueError.
    """
    if not isinstance(text, str):
        raise ValueError(f"solver: expected a string like 'name[key=value]@tree_queries=100', got {text!r}")
    at = _label_start(text)
    if at < 0:
        return text, None
    solver, items = text[:at].strip(), text[at + 1 :].split(BUDGET_LABEL)
    budget: dict[str, int | float] = {}
    for item in items:
        limit, eq, value = (part.strip() for part in item.partition("="))
        if not eq or limit not in _BUDGET_LIMITS or not value:
            raise ValueError(
                f"solver: malformed budget label {BUDGET_LABEL}{item!r} in {text!r}: expected "
                f"{BUDGET_LABEL}tree_queries=N or {BUDGET_LABEL}cpu_seconds=S"
            )
        if limit in budget:
            raise ValueError(f"solver: the budget label of {text!r} sets {limit} twice")
        budget[limit] = _budget_value(limit, value, text)
    return solver, budget


def _label_start(text: str) -> int:
    """Index of the first ``@`` outside the brackets and quotes of a solver string, or -1."""
    depth, quote = 0, ""
    for i, char in enumerate(text):
        if quote:
            quote = "" if char == quote else quote
        elif char in "'\"" and depth:
            quote = char
        elif char in "[]":
            depth += 1 if char == "[" else -1
        elif char == BUDGET_LABEL and depth == 0:
            return i
    return -1


def _budget_value(limit: str, value: str, text: str) -> int | float:
    from ccsbench_core.agent import Budget

    try:
        number: int | float = int(value) if limit == "tree_queries" else float(value)
        if not math.isfinite(number):
            raise ValueError(value)
        Budget.from_dict({limit: number})
    except ValueError:
        kind = "an integer >= 1" if limit == "tree_queries" else "a finite number of seconds > 0"
        raise ValueError(
            f"solver: {limit} in the budget label of {text!r}: expected {kind}, got {value!r}"
        ) from None
    return number


def format_budget_label(budget: Mapping[str, Any] | None) -> str:
    """The canonical label of a budget: ``@cpu_seconds=0.5@tree_queries=300`` (limits sorted; '' for
    None or an empty budget); the inverse of :func:`split_budget_label`'s second part."""
    parts = []
    for limit, value in sorted((budget or {}).items()):
        if limit == "cpu_seconds":
            text = f"{float(value):g}"
            value = text if float(text) == float(value) else repr(float(value))
        parts.append(f"{BUDGET_LABEL}{limit}={value}")
    return "".join(parts)


def resolve_solvers(texts: Sequence[str], registry: Registry) -> list[SolverRun]:
    """Parse and validate solver strings against the installed plugins (ValueError on bad input).

    A string may carry a budget label (:func:`split_budget_label`) and sweep parameters over lists of
    values (``name[eps=0.005|0.01]``: one entry per combination,
    :func:`~ccsbench_core.plugins.expand_sweep`); the canonical form of each is the entry's ``text``. The
    entry-point name of a plugin that failed to load resolves to a broken :class:`SolverRun`: its
    episodes are recorded as ``plugin-broken`` faults (visible in the leaderboard)
    instead of played.
    """
    runs = []
    broken = {b.name: b for b in registry.broken}
    expanded: list[tuple[str, dict[str, int | float] | None]] = []
    for labelled in texts:
        text, budget = split_budget_label(labelled)
        expanded += [(swept, budget) for swept in expand_sweep(text)]
    for text, budget in expanded:
        name, overrides = parse_solver(text)
        label = format_budget_label(budget)
        try:
            entry = registry.get(name)
        except ValueError:
            if name not in broken:
                raise
            runs.append(_broken_run(broken[name], name, overrides, budget))
            continue
        parameters = entry.spec.resolve(overrides)
        runs.append(
            SolverRun(
                text=format_solver(name, overrides) + label,
                name=entry.name,
                overrides=overrides,
                parameters=parameters,
                version=entry.spec.version,
                distribution=entry.distribution or "unknown",
                plugin=dict(getattr(registry, "sources", {}).get(entry.plugin, {})),
                budget=budget,
                problems=entry.spec.problems,
            )
        )
    if len({r.text for r in runs}) != len(runs):
        raise ValueError("--solver: the same solver string is given twice")
    return runs


def playable(
    solvers: Sequence[SolverRun], pomdp: POMDP, leave_out: bool
) -> tuple[list[SolverRun], dict[str, str]]:
    """The ``solvers`` that play ``pomdp`` (their declared problems, :attr:`SolverSpec.problems`) and, for
    the others, why not. With ``leave_out`` false, a solver that does not play it is a ValueError (one
    named on the command line); with it true, it is left out (a default run of every installed solver)."""
    kept, left_out = [], {}
    for run in solvers:
        reason = unsupported_reason(run.problems, pomdp)
        if reason is None:
            kept.append(run)
        elif leave_out:
            left_out[run.text] = reason
        else:
            raise ValueError(f"--solver {run.text}: {reason}")
    return kept, left_out


def _broken_run(
    plugin: BrokenPlugin, name: str, overrides: dict[str, Any], budget: dict[str, Any] | None
) -> SolverRun:
    return SolverRun(
        text=format_solver(name, overrides) + format_budget_label(budget),
        name=name,
        overrides=overrides,
        parameters=dict(overrides),
        version=plugin.distribution_version or "unknown",
        distribution=plugin.distribution or "unknown",
        broken=f"plugin {plugin.name!r} ({plugin.value}): {plugin.error}",
        budget=budget,
    )


def solver_budget(solver: SolverRun, run_budget: Mapping[str, Any]) -> dict[str, Any]:
    """The budget ``solver``'s episodes are played with: its label's, else the run's. A label and a run
    budget together are refused (one entry must not have two budgets)."""
    if solver.budget is None:
        return dict(run_budget)
    if run_budget:
        raise ValueError(
            f"--tree-queries/--cpu-seconds: the solver string {solver.text!r} names its own budget; give "
            "a budget either in the solver string or as an option, not both"
        )
    return dict(solver.budget)


@dataclass(frozen=True)
class EpisodeTask:
    """One episode to run; picklable, with everything the environment worker needs."""

    key: EpisodeKey
    solver: SolverRun
    budget: dict[str, Any]
    config_name: str
    config_hash: str
    realization: dict[str, Any]
    seeds: EpisodeSeeds
    deadline_seconds: float
    memory_mb: int | None
    server: ServerOptions = field(default_factory=ServerOptions)
    setup_cpu_seconds: float | None = SETUP_CPU_SECONDS


@dataclass
class RunOptions:
    """How to run: repetitions, budget, isolation limits, executor.

    ``hidden_paths``: files agent processes must not read, on top of the store's files and the
    registered scenario sets (e.g. the ``--scenarios`` file); the sandbox shows agents only an allowlist
    of directories anyway (``leaderboard.sandbox``), these are masked should they lie inside it.
    ``sandbox=False`` (default: the environment variable ``CCSBENCH_SANDBOX=0``) runs agents without the
    namespaces sandbox (debugging only: a solver can then read and write whatever its user can, and
    children that leave its session may survive it).
    """

    repetitions: int = 1
    budget: dict[str, Any] = field(default_factory=dict)
    deadline_seconds: float = DEFAULT_DEADLINE_SECONDS
    memory_mb: int | None = DEFAULT_MEMORY_MB
    setup_cpu_seconds: float | None = SETUP_CPU_SECONDS
    workers: int | None = None
    executor: str = "local"
    scheduler: str | None = None
    hidden_paths: tuple[str, ...] = ()
    sandbox: bool = field(default_factory=lambda: os.environ.get(SANDBOX_ENV, "1") != "0")

    def __post_init__(self) -> None:
        if not isinstance(self.repetitions, int) or self.repetitions < 1:
            raise ValueError(f"--repetitions: expected an integer >= 1, got {self.repetitions!r}")
        if not 0 < self.deadline_seconds < 1e7:  # also refuses NaN and inf (poll() needs a finite timeout)
            raise ValueError(
                f"--deadline: expected a number of seconds in (0, 1e7), got {self.deadline_seconds!r}"
            )
        if self.setup_cpu_seconds is not None and not 0 < self.setup_cpu_seconds < 1e7:
            raise ValueError(
                "--setup-cpu-seconds: expected a number of seconds in (0, 1e7), got "
                f"{self.setup_cpu_seconds!r}"
            )
        if self.memory_mb is not None and self.memory_mb < 64:
            raise ValueError(f"--memory-mb: expected at least 64, got {self.memory_mb!r}")
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"--workers: expected an integer >= 1, got {self.workers!r}")
        if self.executor not in ("local", "dask"):
            raise ValueError(f"--executor: expected 'local' or 'dask', got {self.executor!r}")


def plan(
    scenario_set: ScenarioSet, solvers: Sequence[SolverRun], options: RunOptions, store: Store
) -> list[EpisodeTask]:
    """The episodes of (solvers × scenarios × repetitions) not yet in the store, in a fixed order."""
    chash = config_hash(scenario_set.config)
    budgets = {solver.text: solver_budget(solver, options.budget) for solver in solvers}
    check_provenance(store, scenario_set, chash, solvers, options.budget)
    done = store.keys(scenario_set.hash, chash)
    hidden = (*map(str, store.files), *hidden_package_data(), *options.hidden_paths)
    server = ServerOptions(
        hidden_paths=tuple(dict.fromkeys(hidden)),
        preload=_preload(solvers),
        sandbox=options.sandbox,
    )
    secret = store.secret
    seed_solvers = {solver.text: store.seed_solver(solver.text) for solver in solvers}
    tasks = []
    for solver in solvers:
        for index, realization in enumerate(scenario_set.realizations):
            for repetition in range(options.repetitions):
                if (solver.text, index, repetition) in done:
                    continue
                key = EpisodeKey(solver.text, scenario_set.id, scenario_set.hash, index, repetition)
                tasks.append(
                    EpisodeTask(
                        key=key,
                        solver=solver,
                        budget=budgets[solver.text],
                        config_name=scenario_set.config_name,
                        config_hash=chash,
                        realization=realization.to_dict(),
                        seeds=episode_seeds(
                            secret, scenario_set.hash, chash, index, repetition, seed_solvers[solver.text]
                        ),
                        deadline_seconds=options.deadline_seconds,
                        memory_mb=options.memory_mb,
                        server=server,
                        setup_cpu_seconds=options.setup_cpu_seconds,
                    )
                )
    return tasks


#: What the episodes of one solver string were played with: (solver version, parameters, budget), the
#: parameters and the budget as canonical JSON (as :meth:`Store.provenance` gives them).
Provenance = tuple[str, str, str]


def provenance(version: str, parameters: Mapping[str, Any], budget: Mapping[str, Any]) -> Provenance:
    """The :data:`Provenance` of episodes played by solver ``version`` with ``parameters`` and ``budget``."""
    return (version, json.dumps(dict(parameters), sort_keys=True), json.dumps(dict(budget), sort_keys=True))


def describe_provenance(played: Provenance) -> str:
    """``version V with parameters {...} and budget {...}``."""
    return f"version {played[0]} with parameters {played[1]} and budget {played[2]}"


def provenance_conflict(stored: Iterable[Provenance], current: Provenance) -> Provenance | None:
    """The first of the ``stored`` provenances of a solver string that is not ``current`` (None: one
    configuration). One solver string must name one configuration: episodes of another version, other
    resolved parameters (a changed default) or another budget are never ranked together under it."""
    return next((played for played in sorted(stored) if played != current), None)


def check_provenance(
    store: Store,
    scenario_set: ScenarioSet,
    chash: str,
    solvers: Sequence[SolverRun],
    budget: Mapping[str, Any],
) -> None:
    """ValueError when the store holds episodes of a solver string played by another solver version, other
    resolved parameters (a changed default) or another budget (:func:`provenance_conflict`): a rerun would
    skip those episodes and rank the two configurations together under one name. ``budget`` is the run's;
    a solver string with a budget label is checked against its own (:func:`solver_budget`)."""
    stored = store.provenance(scenario_set.hash, chash)
    for solver in solvers:
        current = provenance(solver.version, solver.parameters, solver_budget(solver, budget))
        conflict = provenance_conflict(stored.get(solver.text, ()), current)
        if conflict is not None:
            raise ValueError(
                f"--db: {store.path} holds {scenario_set.id} episodes of {solver.text!r} played by "
                f"{describe_provenance(conflict)}; this run has {describe_provenance(current)}. One name "
                "must mean one configuration: use another --db, or a solver string that names the difference"
            )


def hidden_package_data() -> list[str]:
    """The registered scenario-set data and the committed results (masked for agents: they hold
    realizations and the seed secrets published for reproduction)."""
    from importlib import resources

    return [str(resources.files("ccsbench_core.data")), str(resources.files("leaderboard") / "results")]


def _preload(solvers: Sequence[SolverRun]) -> tuple[str, ...]:
    """The trusted modules the solvers' distributions require (imported once per agent server)."""
    from importlib import metadata

    requirements: list[str] = []
    for solver in solvers:
        with contextlib.suppress(metadata.PackageNotFoundError):
            requirements += metadata.requires(solver.distribution) or []
    return trusted_preload(requirements)


def _now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")


def machine_info() -> dict[str, Any]:
    """Where an episode ran."""
    return {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "processor": platform.machine(),
        "cpus": os.cpu_count(),
        "numpy": np.__version__,
    }


def run_episode(task: EpisodeTask) -> EpisodeRow:
    """Play one episode with the agent in its own sandboxed process tree (see the module docstring); an
    infrastructure fault is retried once on a new agent server, and one that repeats says so in its row's
    detail (with the first attempt's)."""
    row = _play(task)
    if row.fault in INFRASTRUCTURE_FAULTS:
        first = row
        close_agent_server()
        row = _play(task)
        if row.fault in INFRASTRUCTURE_FAULTS:
            detail = (
                f"{row.fault} on both attempts at this episode (the second on a new agent server); "
                f"second attempt: {row.fault_detail[-5000:]}\nfirst attempt ({first.fault}): "
                f"{first.fault_detail[-5000:]}"
            )
            row = dataclasses.replace(row, fault_detail=detail, machine=row.machine | {"attempts": 2})
    return row


def _play(task: EpisodeTask) -> EpisodeRow:
    started, wall = _now(), time.perf_counter()
    config = CCSConfig.preset(task.config_name)
    pomdp = SpillpointPOMDP(config)
    fault, detail, episode, agent = None, "", None, None
    setup_cpu: float | None = None
    machine = machine_info()
    setup = AgentSetup(
        solver_name=task.solver.name, plugin=task.solver.plugin, overrides=task.solver.overrides,
        budget=task.budget, config_name=task.config_name, seed=task.seeds.agent, memory_mb=task.memory_mb,
    )  # fmt: skip
    try:
        if task.solver.broken:
            raise AgentFault("plugin-broken", task.solver.broken)
        server = agent_server(task.server)
        machine["agent_sandbox"] = server.description
        cpu_budget = task.budget.get("cpu_seconds")
        agent = RemoteAgent(
            server, setup, task.deadline_seconds, ACTION_TYPES, cpu_budget, task.setup_cpu_seconds
        )  # before the truth
        machine["agent_isolation"] = agent.isolation
        state = true_state(pomdp, task.realization)
        episode = simulate(pomdp, agent, state, task.seeds.environment_rng(), config.max_steps)
    except Exception as error:
        fault, detail = _fault_of(error)
        episode = getattr(error, "partial_episode", None)
        if isinstance(error, AgentFault) and error.isolation:  # the agent never got as far as "ready"
            machine["agent_isolation"] = error.isolation
            setup_cpu = error.setup_cpu_seconds
    finally:
        if agent is not None:
            agent.close()
    metrics: dict[str, Any] = {}
    if fault not in INFRASTRUCTURE_FAULTS:  # the solver's episode ends here, as if it had stopped
        state = true_state(pomdp, task.realization)
        episode = _measured(episode or unplayed_episode(pomdp, state), agent)
        metrics = episode_metrics(pomdp, state, episode) | _decision_times(episode)
    return EpisodeRow(
        key=task.key,
        solver_name=task.solver.name,
        solver_version=task.solver.version,
        distribution=task.solver.distribution,
        parameters=task.solver.parameters,
        budget=task.budget,
        ccsbench_version=ccsbench_core.__version__,
        pomdp_config=_jsonable_config(config),
        config_hash=task.config_hash,
        seed=task.seeds.to_dict(),
        metrics=metrics,
        trajectory=_trajectory(episode, agent.setup_cpu_seconds if agent is not None else setup_cpu),
        fault=fault,
        fault_detail=detail[-12000:],
        machine=machine,
        started_at=started,
        finished_at=_now(),
        wall_seconds=time.perf_counter() - wall,
        scenario=task.realization,
    )


def _trajectory(episode: Episode | None, setup_cpu: float | None) -> dict[str, Any]:
    """The stored trajectory: the episode's JSON form and the measured CPU of the agent's construction
    (plugin import and factory)."""
    if episode is None:
        return {}
    trajectory = episode.to_json_dict()
    if setup_cpu is not None:
        trajectory["setup_cpu_seconds"] = setup_cpu
    return trajectory


def _measured(episode: Episode, agent: RemoteAgent | None) -> Episode:
    """The episode with the CPU times measured over the agent's process tree: decision t's CPU (its
    observe() before it included) as ``act_cpu_seconds[t]``, and 0 as every ``observe_cpu_seconds``."""
    measured = list(agent.decision_cpu_seconds if agent is not None else [])[: episode.steps]
    measured += [0.0] * (episode.steps - len(measured))
    return dataclasses.replace(
        episode,
        act_cpu_seconds=tuple(measured),
        observe_cpu_seconds=(0.0,) * len(episode.observe_cpu_seconds),
    )


def _fault_of(error: BaseException) -> tuple[str, str]:
    if isinstance(error, AgentFault):
        return error.kind, error.detail
    if isinstance(error, IllegalActionError):
        return "illegal-action", str(error)
    return "environment-error", "".join(traceback.format_exception(error, limit=10))


def _decision_times(episode: Episode) -> dict[str, float]:
    if not episode.steps:
        return {"mean_decision_seconds": 0.0, "max_decision_seconds": 0.0, "mean_decision_cpu_seconds": 0.0}
    return {
        "mean_decision_seconds": float(np.mean(episode.act_wall_seconds)),
        "max_decision_seconds": float(np.max(episode.act_wall_seconds)),
        "mean_decision_cpu_seconds": float(np.mean(episode.act_cpu_seconds)),
    }


def _jsonable_config(config: CCSConfig) -> dict[str, Any]:
    from ccsbench_core.simulate import to_jsonable

    return to_jsonable(config.to_dict())


def lost_worker_row(task: EpisodeTask, detail: str, fault: str = "worker-lost") -> EpisodeRow:
    """The row of an episode whose environment worker died twice (or that failed outside ``run_episode``)."""
    now = _now()
    return EpisodeRow(
        key=task.key, solver_name=task.solver.name, solver_version=task.solver.version,
        distribution=task.solver.distribution, parameters=task.solver.parameters, budget=task.budget,
        ccsbench_version=ccsbench_core.__version__,
        pomdp_config=_jsonable_config(CCSConfig.preset(task.config_name)), config_hash=task.config_hash,
        seed=task.seeds.to_dict(), metrics={}, trajectory={}, fault=fault, fault_detail=detail,
        machine=machine_info(), started_at=now, finished_at=now, wall_seconds=0.0, scenario=task.realization,
    )  # fmt: skip


# ---------------------------------------------------------------------------------------------------------
# executors: each yields finished rows in completion order


def _worker_main(conn: Any) -> None:
    """A long-lived environment worker: run the tasks it is sent, answer with rows.

    It dies with the main process (no orphan goes on playing after a kill -9 of the run) and its memory,
    which holds true states, cannot be read by other unprivileged processes of the same user.
    """
    set_parent_death_signal()
    make_undumpable()
    while True:
        try:
            task = conn.recv()
        except EOFError:
            task = None
        if task is None:
            close_agent_server()
            return
        try:
            conn.send(("row", run_episode(task)))
        except Exception:
            conn.send(("error", traceback.format_exc(limit=20)))


def worker_entry(fd: int, start: dict[str, Any]) -> None:
    """A worker's entry (:func:`leaderboard.sitehooks.start_hookless`): ``fd`` is its end of the socket of
    pickled tasks and rows."""
    _worker_main(Connection(fd))


class _Worker:
    """One environment worker: a process started without site hooks and a connection to it."""

    def __init__(self) -> None:
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        # not a daemon: it starts the agent server; no site hook runs in it (leaderboard.sitehooks)
        self.process = sitehooks.start_hookless(
            "leaderboard.runner:worker_entry", theirs.fileno(), {}, stdin=subprocess.DEVNULL
        )
        theirs.close()
        self.conn = Connection(ours.detach())
        self.sentinel = os.pidfd_open(self.process.pid) if hasattr(os, "pidfd_open") else None
        self.task: EpisodeTask | None = None

    def waitables(self) -> list[Any]:
        """What :func:`multiprocessing.connection.wait` waits on: its connection and its exit."""
        return [self.conn] if self.sentinel is None else [self.conn, self.sentinel]

    def exit_code(self, timeout: float) -> int | None:
        """The process's exit code (negative: the signal that ended it) once it ended, None if it did not
        end within ``timeout`` seconds."""
        with contextlib.suppress(subprocess.TimeoutExpired):
            return self.process.wait(timeout=timeout)
        return None

    def stop(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.send(None)
        if self.exit_code(timeout=10) is None:
            self.process.kill()
            self.process.wait()
        self.conn.close()
        if self.sentinel is not None:
            os.close(self.sentinel)


def run_local(
    tasks: Sequence[EpisodeTask], workers: int, skip: Callable[[EpisodeTask], bool] | None = None
) -> Iterable[EpisodeRow]:
    """Run tasks on ``workers`` spawned environment workers; retry an episode once if its worker dies.

    ``skip(task)`` is asked just before a task is dispatched (True: drop it, e.g. another run on the same
    store has finished it meanwhile).
    """
    pending = list(reversed(tasks))
    attempts: dict[EpisodeKey, int] = {}
    pool = [_Worker() for _ in range(min(workers, len(tasks)))]
    try:
        while pending or any(w.task is not None for w in pool):
            for worker in pool:
                while worker.task is None and pending:
                    task = pending.pop()
                    if skip is None or not skip(task):
                        worker.task = task
                        worker.conn.send(task)
            busy = [w for w in pool if w.task is not None]
            if not busy:
                break
            ready = wait([waitable for w in busy for waitable in w.waitables()])
            for i, worker in enumerate(pool):
                if worker.task is None or not any(waitable in ready for waitable in worker.waitables()):
                    continue
                task, worker.task = worker.task, None
                message = _receive(worker)
                if message is not None and message[0] == "row":
                    yield message[1]
                    continue
                if message is not None:  # run_episode itself raised: a bug of ccsbench, not bad luck
                    yield lost_worker_row(task, message[1], fault="environment-error")
                    continue
                attempts[task.key] = attempts.get(task.key, 0) + 1
                if attempts[task.key] >= 2:
                    yield lost_worker_row(task, _death_of(worker))
                else:
                    pending.append(task)
                worker.stop()
                pool[i] = _Worker()
    finally:
        for worker in pool:
            worker.stop()


def _death_of(worker: _Worker) -> str:
    code = worker.exit_code(timeout=10)
    how = f" (signal {signal.Signals(-code).name})" if code is not None and code < 0 else ""
    return f"the environment worker died while playing the episode: exit code {code}{how}"


def _receive(worker: _Worker) -> tuple | None:
    if worker.conn.poll():
        try:
            return worker.conn.recv()
        except (EOFError, OSError):
            return None
    return None


def run_dask(tasks: Sequence[EpisodeTask], workers: int, scheduler: str | None) -> Iterable[EpisodeRow]:
    """Run tasks on a Dask cluster (a local scheduler and ``workers`` worker processes started without
    site hooks, :class:`_DaskWorkers`, when no address is given).

    A task whose worker dies is rescheduled by Dask (and retried once more if it raised); an episode
    whose workers keep dying ends as ``worker-lost``, any other failure as ``environment-error``.
    """
    try:
        import dask
        from dask.distributed import Client, KilledWorker, LocalCluster, as_completed
    except ImportError:
        raise ValueError("--executor dask: needs the 'dask' extra (pip install 'ccsbench[dask]')") from None
    # Workers start agent processes, so they must not be daemonic (a remote cluster's must be started so)
    with dask.config.set({"distributed.worker.daemon": False}):
        cluster, local = None, None
        if scheduler is None:  # a local scheduler and workers of ccsbench's own, without site hooks
            cluster = LocalCluster(n_workers=0, processes=True, dashboard_address=None)
            local = _DaskWorkers(cluster.scheduler_address, workers)
        client = Client(cluster if cluster is not None else scheduler)
        try:
            if local is not None:
                client.wait_for_workers(workers, timeout=DASK_START_SECONDS)
            _check_dask_workers(client)
            futures = [
                client.submit(run_episode, t, key=f"episode-{i}", retries=1, pure=False)
                for i, t in enumerate(tasks)
            ]
            task_of = {future.key: task for future, task in zip(futures, tasks, strict=True)}
            for future in as_completed(futures):
                try:
                    yield future.result()
                except KilledWorker as error:
                    yield lost_worker_row(task_of[future.key], repr(error))
                except Exception as error:
                    detail = "".join(traceback.format_exception(error, limit=10))
                    yield lost_worker_row(task_of[future.key], detail, fault="environment-error")
        finally:
            client.close()
            if local is not None:
                local.close()
            if cluster is not None:
                cluster.close()


#: Seconds the local Dask workers have to start and connect to the scheduler.
DASK_START_SECONDS = 300.0


def dask_worker_entry(fd: int, start: dict[str, Any]) -> None:
    """A local Dask worker's entry (:func:`leaderboard.sitehooks.start_hookless`): one thread, connected to
    the scheduler ``start["scheduler"]``; it ends when the scheduler closes or the main process dies."""
    os.close(fd)
    set_parent_death_signal()
    make_undumpable()
    import asyncio
    import logging

    from distributed import Worker

    async def serve() -> None:
        worker = Worker(start["scheduler"], nthreads=1, dashboard=False, silence_logs=logging.WARNING)
        async with worker:
            await worker.finished()

    asyncio.run(serve())


class _DaskWorkers:
    """The local Dask cluster's worker processes, started without site hooks (Dask's own would start
    them through ``multiprocessing``, with the interpreter's start-up); a thread replaces a worker that
    died, as Dask's nanny does, so that a run never runs out of workers."""

    def __init__(self, scheduler: str, count: int) -> None:
        self.scheduler = scheduler
        self.processes = [self._start() for _ in range(count)]
        self._closing = threading.Event()
        self._watcher = threading.Thread(target=self._replace_the_dead, daemon=True)
        self._watcher.start()

    def _start(self) -> subprocess.Popen[bytes]:
        theirs, ours = os.pipe()  # the descriptor start_hookless hands on; the worker closes it
        try:
            return sitehooks.start_hookless(
                "leaderboard.runner:dask_worker_entry", theirs, {"scheduler": self.scheduler},
                stdin=subprocess.DEVNULL,
            )  # fmt: skip
        finally:
            os.close(theirs)
            os.close(ours)

    def _replace_the_dead(self) -> None:
        while not self._closing.wait(0.5):
            for i, process in enumerate(self.processes):
                if process.poll() is not None and not self._closing.is_set():
                    self.processes[i] = self._start()

    def close(self) -> None:
        self._closing.set()
        self._watcher.join()
        for process in self.processes:
            process.terminate()
        for process in self.processes:
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


def _worker_is_daemon() -> bool:
    return bool(multiprocessing.current_process().daemon)


def _check_dask_workers(client: Any) -> None:
    """Dask workers must be non-daemonic processes: an episode starts its agent process from there."""
    daemonic = [address for address, daemon in client.run(_worker_is_daemon).items() if daemon]
    if daemonic:
        raise ValueError(
            f"--scheduler: the Dask workers {', '.join(daemonic)} are daemonic processes and cannot start "
            "agent processes; start them with DASK_DISTRIBUTED__WORKER__DAEMON=False"
        )


def execute(
    tasks: Sequence[EpisodeTask],
    options: RunOptions,
    store: Store,
    on_row: Callable[[EpisodeRow], None] | None = None,
) -> int:
    """Run ``tasks`` and store each row as soon as it arrives; returns the number of rows stored."""
    if not tasks:
        return 0
    workers = options.workers or os.cpu_count() or 1
    longest = max(CCSConfig.preset(name).max_steps for name in {t.config_name for t in tasks})
    store.check_space(len(tasks), reserve_bytes=min(workers, len(tasks)) * max_row_bytes(longest))
    if options.executor == "dask":
        rows = run_dask(tasks, workers, options.scheduler)
    else:
        rows = run_local(tasks, workers, skip=lambda task: store.contains(task.key, task.config_hash))
    stored, levels = 0, {}
    try:
        for row in rows:
            stored += store.add(row)
            level = str(row.machine.get("agent_isolation", ""))
            if level:
                levels[level] = levels.get(level, 0) + 1
            if on_row is not None:
                on_row(row)
    finally:
        store.record_isolation(levels)  # a run records what held its agents (also when it stops early)
    return stored
