"""Replaying a stored episode through the leaderboard's sandbox, and comparing it with the stored one.

A leaderboard episode is a function of its seeds, its solver and the installed code: the environment's
noise and the agent's Generator come from seeds keyed by the store's secret
(:func:`ccsbench_core.episode.episode_seeds`), and the runner plays the agent in a sandbox that passes it
only actions and observations. :func:`replay_rows` plays the same episodes again the same way: each is an
:class:`~leaderboard.runner.EpisodeTask` (:func:`replay_task`: the seeds derived from the secret exactly as
:func:`leaderboard.runner.plan` derives them, and equal to the row's own; the row's solver string,
parameters and budget, resolved against the installed plugins as the sandbox describes them; the truth
from the row's realization), played by :func:`leaderboard.runner.run_local`: environment workers started
without site hooks hold the truth, and each agent runs in its own sandboxed process tree
(``leaderboard.isolation``) that sees the actions and observations and nothing else. The agents cannot
see the bundle (``hidden_paths``), the stored rows or this process: the comparison of each replay with
its stored episode (:func:`compare`, :func:`first_difference`, on the JSON forms the store keeps) runs
here, where no solver code ever runs. For a deterministic solver, whose decisions depend on its seed and
its observations only, the replayed actions, observations and rewards are bit-identical to the stored
ones. Without the agent sandbox nothing is replayed (:class:`SandboxUnavailableError`).

Where an episode cannot be bit-identical, :func:`replay_task` says so instead of playing it
(:class:`Replay` ``status``):

* ``time-dependent``: the row's budget has ``cpu_seconds``; the solver stops searching when its CPU time
  runs out, so how far it searched, hence its decisions, depend on the machine and its load;
* ``not-replayable``: the episode ended in a fault that the sandbox or the machine decides (``deadline``,
  ``cpu-budget``, ``memory``, ``crash``, ``malformed-action``), or a placeholder that was never played
  (``plugin-broken``, infrastructure faults);
* ``unavailable``: the solver is not installed here, or another version of it, or its parameters resolve
  otherwise (the installed code is not the code that played), or ccsbench itself failed to replay it.

A fault of the solver's own code (``factory-error``, ``act-error``, ``observe-error``, ``illegal-action``)
is replayed: the replay must end in the same fault after the same steps. A replay that ends in another
fault, or in one where the stored episode has none, differs (``"fault"``).
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import metadata
from typing import Any

from ccsbench_core.ccs import CCSConfig, config_hash
from ccsbench_core.episode import EpisodeSeeds, episode_seeds, seed_solver
from ccsbench_core.plugins import Registry, format_solver, parse_solver
from leaderboard.catalog import sandboxed_registry
from leaderboard.isolation import ServerOptions, trusted_preload
from leaderboard.records import INFRASTRUCTURE_FAULTS, EpisodeKey, EpisodeRow
from leaderboard.runner import (
    EpisodeTask,
    RunOptions,
    SolverRun,
    hidden_package_data,
    resolve_solvers,
    run_local,
    split_budget_label,
)

__all__ = [
    "COMPARED",
    "REPLAYED_FAULTS",
    "Difference",
    "Replay",
    "SandboxUnavailableError",
    "compare",
    "expected_seeds",
    "first_difference",
    "replay",
    "replay_rows",
    "replay_task",
]

#: The parts of every step that a replay must reproduce bit for bit.
COMPARED = ("actions", "observations", "rewards")
#: Faults of the solver's own code, which a replay reproduces (the others are decided by the sandbox or the
#: machine).
REPLAYED_FAULTS = ("factory-error", "act-error", "observe-error", "illegal-action")


@dataclass(frozen=True)
class Difference:
    """Where a replay first departs from the stored episode: step ``step`` (0-based), which of
    :data:`COMPARED` differ there (``"length"`` when one episode ends before the other, ``"fault"`` when
    they end in different faults, ``"seed"`` when the row's seeds are not the secret's), and a detail."""

    step: int
    parts: tuple[str, ...]
    detail: str

    def describe(self) -> str:
        """One line: the step, the parts and the detail."""
        return f"differs at step {self.step} ({', '.join(self.parts)}): {self.detail}"


@dataclass(frozen=True)
class Replay:
    """The outcome of replaying one stored episode.

    ``status``: ``identical``, ``differs`` (see ``difference``), ``time-dependent``, ``not-replayable`` or
    ``unavailable`` (module docstring); ``detail`` says why for the last three; ``steps`` is the number of
    steps compared."""

    status: str
    detail: str = ""
    difference: Difference | None = None
    steps: int = 0

    def describe(self) -> str:
        """One line: ``identical (N steps)``, the difference, or the status and why."""
        if self.status == "identical":
            return f"identical ({self.steps} steps)"
        if self.difference is not None:
            return self.difference.describe()
        return f"{self.status}: {self.detail}"


def _normalized(name: str) -> str:
    """A distribution name as packaging compares them (PEP 503: case, ``-``, ``_`` and ``.`` alike)."""
    return "-".join(name.lower().replace("_", "-").replace(".", "-").split("-"))


def expected_seeds(row: EpisodeRow, secret: bytes, seed_scheme: str) -> EpisodeSeeds:
    """The seeds the runner gives the episode of ``row`` in a store with ``secret`` and ``seed_scheme``
    (:meth:`leaderboard.store.Store.seed_solver`, :func:`leaderboard.runner.plan`)."""
    key, solver = row.key, seed_solver(seed_scheme, row.key.solver)
    return episode_seeds(
        secret, key.scenario_set_hash, row.config_hash, key.scenario_index, key.repetition, solver
    )


def _jsonable(value: Any) -> Any:
    """``value`` as the store keeps it: through the same JSON round trip as a stored row."""
    return json.loads(json.dumps(value, sort_keys=True))


def first_difference(stored: Mapping[str, Any], replayed: Mapping[str, Any]) -> Difference | None:
    """The first step where two trajectories (their JSON form: lists ``actions``, ``observations``,
    ``rewards``) differ in any of :data:`COMPARED`, None when they are identical."""
    lengths = {part: (len(stored.get(part) or []), len(replayed.get(part) or [])) for part in COMPARED}
    shortest = min(min(pair) for pair in lengths.values())
    for step in range(shortest):
        parts = tuple(p for p in COMPARED if stored[p][step] != replayed[p][step])
        if parts:
            shown = "; ".join(
                f"{p}: stored {stored[p][step]!r}, replayed {replayed[p][step]!r}" for p in parts
            )
            return Difference(step, parts, shown)
    if any(a != b for a, b in lengths.values()):
        stored_steps, replayed_steps = lengths["actions"]
        return Difference(
            shortest, ("length",), f"the stored episode has {stored_steps} steps, the replay {replayed_steps}"
        )
    return None


def _unreplayable(row: EpisodeRow) -> Replay | None:
    """Why ``row`` cannot be replayed bit for bit, None when it can (module docstring)."""
    if row.budget.get("cpu_seconds") is not None:
        return Replay(
            "time-dependent",
            f"the budget {row.budget} limits CPU seconds per decision: how far the solver searches depends "
            "on the machine, so its decisions are not bit-reproducible",
        )
    if row.fault is not None and row.fault not in REPLAYED_FAULTS:
        return Replay(
            "not-replayable",
            f"the episode ended in the fault {row.fault!r}, which the sandbox or the machine decides",
        )
    return None


def _solver(row: EpisodeRow, registry: Registry) -> SolverRun | Replay:
    """The row's solver as the runner resolves it against the installed plugins (described from the
    sandbox), or why it is not the solver that played."""
    text, _ = split_budget_label(row.key.solver)
    name, overrides = parse_solver(text)
    try:
        (solver,) = resolve_solvers([format_solver(name, overrides)], registry)
    except ValueError as error:
        return Replay("unavailable", f"{row.distribution} offers no solver {name!r} here ({error})")
    if solver.broken:
        return Replay("unavailable", f"{name}'s plugin fails to load here: {solver.broken}")
    if _normalized(solver.distribution) != _normalized(row.distribution):
        return Replay(
            "unavailable",
            f"{name} is offered by {solver.distribution} here, the episode's by {row.distribution}",
        )
    if solver.version != row.solver_version:
        return Replay(
            "unavailable",
            f"{name} {solver.version} is installed, the episode was played by {name} {row.solver_version}",
        )
    if _jsonable(solver.parameters) != _jsonable(row.parameters):
        return Replay(
            "unavailable",
            f"{name}'s parameters resolve to {_jsonable(solver.parameters)} here, the episode's were "
            f"{row.parameters}",
        )
    return solver


def replay_task(
    row: EpisodeRow,
    secret: bytes,
    seed_scheme: str,
    config_name: str,
    registry: Registry,
    options: RunOptions,
) -> EpisodeTask | Replay:
    """The runner's task that plays the episode of ``row`` again, or the :class:`Replay` that says why it
    is not played (its seeds are not the secret's, it cannot be bit-identical, its solver is not the one
    installed here). ``registry``: the installed solvers as the sandbox describes them
    (:func:`leaderboard.catalog.sandboxed_registry`); ``options``: the agents' limits and what they must
    not read (``hidden_paths``, on top of ccsbench's scenario data and committed results)."""
    seeds = expected_seeds(row, secret, seed_scheme)
    if seeds.to_dict() != row.seed:
        detail = f"the row's seeds {row.seed} are not the secret's {seeds.to_dict()}"
        return Replay("differs", difference=Difference(0, ("seed",), detail))
    unreplayable = _unreplayable(row)
    if unreplayable is not None:
        return unreplayable
    chash = config_hash(CCSConfig.preset(config_name))
    if chash != row.config_hash:
        raise ValueError(f"config_name: {config_name!r} does not hash to the row's {row.config_hash}")
    solver = _solver(row, registry)
    if isinstance(solver, Replay):
        return solver
    hidden = tuple(dict.fromkeys((*hidden_package_data(), *options.hidden_paths)))
    server = ServerOptions(hidden, preload=_preload(solver.distribution), sandbox=options.sandbox)
    return EpisodeTask(
        key=row.key, solver=solver, budget=dict(row.budget), config_name=config_name, config_hash=chash,
        realization=dict(row.scenario), seeds=seeds, deadline_seconds=options.deadline_seconds,
        memory_mb=options.memory_mb, server=server, setup_cpu_seconds=options.setup_cpu_seconds,
    )  # fmt: skip


def _preload(distribution: str) -> tuple[str, ...]:
    """The trusted modules ``distribution`` requires, which the agent server imports before the sandbox
    (as :func:`leaderboard.runner.plan` has them imported for a run)."""
    try:
        requirements = metadata.requires(distribution) or []
    except metadata.PackageNotFoundError:
        requirements = []
    return trusted_preload(requirements)


def compare(row: EpisodeRow, replayed: EpisodeRow) -> Replay:
    """The stored episode ``row`` against its replay ``replayed`` (a row the runner played in the
    sandbox): identical, or where they first differ (:func:`first_difference`; ``"fault"`` when the steps
    agree and the episodes end otherwise). A replay that ccsbench itself failed to play (an infrastructure
    fault) is ``unavailable``; one played without the agent sandbox is a :class:`SandboxUnavailableError`."""
    sandbox = str(replayed.machine.get("agent_sandbox", "none: not recorded"))
    if replayed.fault not in INFRASTRUCTURE_FAULTS and sandbox.startswith("none"):
        raise SandboxUnavailableError(sandbox)
    if replayed.fault in INFRASTRUCTURE_FAULTS:
        detail = replayed.fault_detail[-2000:]
        return Replay("unavailable", f"ccsbench failed to replay it ({replayed.fault}): {detail}")
    ours = {part: replayed.trajectory.get(part) or [] for part in COMPARED}
    difference = first_difference(row.trajectory, ours)
    if difference is None and replayed.fault != row.fault:
        steps = len(ours["actions"])
        ended = f"in the fault {replayed.fault!r}" if replayed.fault else "without a fault"
        detail = replayed.fault_detail.strip().splitlines()[-1:] if replayed.fault else []
        difference = Difference(
            steps,
            ("fault",),
            f"the stored episode ended in {row.fault!r}, the replay {ended}"
            + (f" ({detail[0][:300]})" if detail else ""),
        )
    if difference is not None:
        return Replay("differs", difference=difference)
    return Replay("identical", steps=len(ours["actions"]))


class SandboxUnavailableError(ValueError):
    """The agent sandbox is not in force here (``description``, ``"none: <why>"``): no replay is played
    outside it."""

    def __init__(self, description: str) -> None:
        super().__init__(
            f"the replays play each solver in the agent sandbox, which is not in force here ({description}). "
            "Replay where Linux user namespaces are allowed (and CCSBENCH_SANDBOX is not 0), or check "
            "everything but the replays with --sample 0"
        )
        self.description = description


def replay_rows(
    played: Sequence[tuple[EpisodeRow, str]],
    secret: bytes,
    seed_scheme: str,
    registry: Registry,
    options: RunOptions,
) -> list[Replay]:
    """Replay each ``(row, config_name)`` of ``played`` through the runner's sandboxed agents
    (:func:`replay_task`, :func:`leaderboard.runner.run_local` on ``options.workers`` environment
    workers, default one per core) and compare it with the stored one in this process
    (:func:`compare`); the outcomes in the order of ``played``."""
    outcomes: list[Replay | EpisodeTask] = [
        replay_task(row, secret, seed_scheme, config_name, registry, options) for row, config_name in played
    ]
    tasks = [task for task in outcomes if isinstance(task, EpisodeTask)]
    replayed: dict[EpisodeKey, EpisodeRow] = {}
    if tasks:  # one agent server's options for all, as in a run (another would restart the server)
        preload = tuple(dict.fromkeys(module for task in tasks for module in task.server.preload))
        server = dataclasses.replace(tasks[0].server, preload=preload)
        tasks = [dataclasses.replace(task, server=server) for task in tasks]
        workers = min(options.workers or os.cpu_count() or 1, len(tasks))
        replayed = {row.key: row for row in run_local(tasks, workers)}
    return [
        compare(row, replayed[outcome.key]) if isinstance(outcome, EpisodeTask) else outcome
        for (row, _), outcome in zip(played, outcomes, strict=True)
    ]


def replay(
    row: EpisodeRow,
    secret: bytes,
    seed_scheme: str,
    config_name: str,
    registry: Registry | None = None,
    options: RunOptions | None = None,
) -> Replay:
    """Play the episode of ``row`` again through the sandbox and compare it with the stored one (module
    docstring; :func:`replay_rows` of one row). ``secret`` and ``seed_scheme`` are the store's;
    ``config_name`` the preset of the row's scenario set; ``registry`` the installed solvers as the sandbox
    describes them (default: :func:`leaderboard.catalog.sandboxed_registry`); ``options`` the agents'
    limits (default: the runner's)."""
    options = options or RunOptions(workers=1)
    if registry is None:
        registry = sandboxed_registry(sandbox=options.sandbox, hidden_paths=options.hidden_paths)
    return replay_rows([(row, config_name)], secret, seed_scheme, registry, options)[0]
