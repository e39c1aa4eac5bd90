"""Replaying a stored episode in this process, and comparing it with the stored one step by step.

A leaderboard episode is a function of its seeds, its solver and the installed code: the environment's
noise and the agent's Generator come from seeds keyed by the store's secret
(:func:`ccsbench_core.episode.episode_seeds`), and the runner plays the agent in a sandbox that passes it
only actions and observations. :func:`replay` plays the same episode again without the sandbox: the seeds
are derived from the secret exactly as :func:`leaderboard.runner.plan` derives them (and must equal the
row's own), the agent is built as the sandboxed agent process builds it (the row's solver string,
overrides and budget; the agent's Generator seeded with the plain integer seed), the truth is the row's
realization and the episode is :func:`ccsbench_core.simulate.simulate` with the environment's stream. For a
deterministic solver, whose decisions depend on its seed and its observations only, the replayed actions,
observations and rewards are bit-identical to the stored ones (:func:`first_difference` compares them as
the store keeps them, JSON numbers in their shortest exact form).

Where an episode cannot be bit-identical, :func:`replay` says so instead of playing it
(:class:`Replay` ``status``):

* ``time-dependent``: the row's budget has ``cpu_seconds``; the solver stops searching when its CPU time
  runs out, so how far it searched, hence its decisions, depend on the machine and its load;
* ``not-replayable``: the episode ended in a fault that the sandbox or the machine decides (``deadline``,
  ``cpu-budget``, ``memory``, ``crash``, ``malformed-action``: the sandbox decodes the agent's answer), or a
  placeholder that was never played (``plugin-broken``, infrastructure faults);
* ``unavailable``: the solver is not installed here, or another version of it, or its parameters resolve
  otherwise (the installed code is not the code that played).

A fault of the solver's own code (``factory-error``, ``act-error``, ``observe-error``, ``illegal-action``)
is replayed: the replay must end in the same fault after the same steps.
"""

from __future__ import annotations

import json
from collections.abc import Hashable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ccsbench_core.agent import Agent, Budget
from ccsbench_core.ccs import CCSConfig, SpillpointPOMDP, config_hash
from ccsbench_core.episode import EpisodeSeeds, episode_seeds, seed_solver, true_state
from ccsbench_core.plugins import Registry, discover, entry_point_sources, parse_solver
from ccsbench_core.simulate import Episode, IllegalActionError, simulate
from leaderboard.records import EpisodeRow
from leaderboard.runner import split_budget_label

__all__ = [
    "COMPARED",
    "REPLAYED_FAULTS",
    "Difference",
    "Replay",
    "expected_seeds",
    "first_difference",
    "installed_registry",
    "replay",
]

#: The parts of every step that a replay must reproduce bit for bit.
COMPARED = ("actions", "observations", "rewards")
#: Faults of the solver's own code, which a replay in this process reproduces (the others are decided by
#: the sandbox or the machine).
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


def installed_registry(distribution: str) -> Registry:
    """The solvers of the installed plugins of ``distribution``, loaded in this process (entry points of
    other distributions are not imported)."""
    wanted = _normalized(distribution)
    sources = [s for s in entry_point_sources() if _normalized(s.distribution or "") == wanted]
    return discover(sources, entry_points=False)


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


class _PhaseAgent(Agent):
    """Passes every call on to ``agent`` and remembers which one raised (the fault's kind)."""

    def __init__(self, agent: Agent) -> None:
        self.agent = agent
        self.failed_in = ""

    @property
    def info(self) -> dict[str, Any]:
        return self.agent.info

    def act(self) -> Hashable:
        try:
            return self.agent.act()
        except Exception:
            self.failed_in = "act-error"
            raise

    def observe(self, action: Hashable, observation: Hashable) -> None:
        try:
            self.agent.observe(action, observation)
        except Exception:
            self.failed_in = "observe-error"
            raise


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


def _agent(row: EpisodeRow, registry: Registry, config: CCSConfig, seeds: EpisodeSeeds) -> Agent | Replay:
    """The row's agent, built as the sandboxed agent process builds it (on a POMDP of its own), or why it
    cannot be."""
    text, _ = split_budget_label(row.key.solver)
    name, overrides = parse_solver(text)
    try:
        spec = registry.spec(name)
    except ValueError as error:
        return Replay("unavailable", f"{row.distribution} offers no solver {name!r} here ({error})")
    if spec.version != row.solver_version:
        return Replay(
            "unavailable",
            f"{name} {spec.version} is installed, the episode was played by {name} {row.solver_version}",
        )
    if _jsonable(spec.resolve(overrides)) != _jsonable(row.parameters):
        return Replay(
            "unavailable",
            f"{name}'s parameters resolve to {_jsonable(spec.resolve(overrides))} here, the episode's were "
            f"{row.parameters}",
        )
    agent_pomdp = SpillpointPOMDP(config)
    return spec.build(
        agent_pomdp, overrides, Budget.from_dict(row.budget), np.random.default_rng(seeds.agent)
    )


def _played(episode: Episode | None) -> dict[str, Any]:
    return _jsonable(episode.to_json_dict()) if episode is not None else {part: [] for part in COMPARED}


def replay(
    row: EpisodeRow, secret: bytes, seed_scheme: str, config_name: str, registry: Registry | None = None
) -> Replay:
    """Play the episode of ``row`` again in this process and compare it with the stored one (module
    docstring). ``secret`` and ``seed_scheme`` are the store's; ``config_name`` the preset of the row's
    scenario set; ``registry`` the installed solvers (default: those of the row's distribution,
    :func:`installed_registry`)."""
    seeds = expected_seeds(row, secret, seed_scheme)
    if seeds.to_dict() != row.seed:
        detail = f"the row's seeds {row.seed} are not the secret's {seeds.to_dict()}"
        return Replay("differs", difference=Difference(0, ("seed",), detail))
    unreplayable = _unreplayable(row)
    if unreplayable is not None:
        return unreplayable
    config = CCSConfig.preset(config_name)
    if config_hash(config) != row.config_hash:
        raise ValueError(f"config_name: {config_name!r} does not hash to the row's {row.config_hash}")
    pomdp = SpillpointPOMDP(config)
    built: Agent | Replay
    try:
        built = _agent(row, registry or installed_registry(row.distribution), config, seeds)
    except Exception as error:  # the factory raised: the sandbox records a factory-error
        return _compare(row, None, "factory-error", error)
    if isinstance(built, Replay):
        return built
    agent = _PhaseAgent(built)
    state = true_state(pomdp, row.scenario)
    try:
        episode = simulate(pomdp, agent, state, seeds.environment_rng(), config.max_steps)
    except IllegalActionError as error:
        return _compare(row, getattr(error, "partial_episode", None), "illegal-action", error)
    except Exception as error:
        return _compare(row, getattr(error, "partial_episode", None), agent.failed_in or "act-error", error)
    return _compare(row, episode, None, None)


def _compare(row: EpisodeRow, episode: Episode | None, fault: str | None, error: Exception | None) -> Replay:
    replayed = _played(episode)
    difference = first_difference(row.trajectory, replayed)
    if difference is None and fault != row.fault:
        steps = len(replayed["actions"])
        ended = f"in the fault {fault!r} ({error})" if fault else "without a fault"
        difference = Difference(
            steps, ("fault",), f"the stored episode ended in {row.fault!r}, the replay {ended}"
        )
    if difference is not None:
        return Replay("differs", difference=difference)
    return Replay("identical", steps=len(replayed["actions"]))
