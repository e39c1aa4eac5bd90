"""Run one episode: the environment holds the true state, the agent sees only (action, observation).

For t = 0, 1, ... while s_t is not terminal and t < ``max_steps``::

    a_t = agent.act()                       # timed: wall clock and process CPU
    check a_t ∈ A(s_t)                      # else IllegalActionError
    s_{t+1}, o_t, r_t = pomdp.gen(s_t, a_t, rng)
    agent.observe(a_t, o_t)                 # timed as well (belief updates often live here)

The result is an :class:`Episode`: the trajectory (actions, observations, rewards), per-step
records of the state when the POMDP offers ``state_record(state) -> dict[str, float]`` (one for
s_0 and one after each step), decision times, the agent's ``info`` after each decision, and
metrics: the POMDP's own ``episode_metrics(initial_state, episode)`` when it has one, else the
generic
{``return`` = Σ r_t, ``discounted_return`` = Σ γ^t r_t, ``steps``}. A constrained POMDP's steps carry
cost vectors (:class:`~ccsbench_core.pomdp.CostStep`): the episode keeps them (``costs``) and its metrics
add the constraint metrics (:func:`~ccsbench_core.metrics.constraint_metrics`) where the POMDP's own do
not have them.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ccsbench_core.agent import Agent
from ccsbench_core.codec import to_jsonable
from ccsbench_core.metrics import constraint_metrics
from ccsbench_core.pomdp import POMDP, constraint_of, step_cost

__all__ = [
    "MAX_STEPS",
    "Episode",
    "IllegalActionError",
    "episode_metrics",
    "generic_metrics",
    "simulate",
    "unplayed_episode",
]

#: Default episode length cap (the paper's CCS episodes have at most 50 steps).
MAX_STEPS = 50


class IllegalActionError(RuntimeError):
    """The agent chose an action that is not in A(s) of the true state."""

    def __init__(self, action: Hashable, step: int, legal: Sequence[Hashable]) -> None:
        self.action = action
        self.step = step
        self.legal = tuple(legal)
        shown = ", ".join(repr(a) for a in self.legal[:10])
        more = f", ... ({len(self.legal)} in all)" if len(self.legal) > 10 else ""
        super().__init__(f"step {step}: illegal action {action!r}; legal actions: {shown}{more}")


@dataclass(frozen=True)
class Episode:
    """One simulated episode.

    ``actions[t]``, ``observations[t]``, ``rewards[t]`` belong to step t; ``state_records`` has one
    entry more than there are steps (s_0 first) or is empty when the POMDP has no ``state_record``;
    ``act_*_seconds[t]`` time ``agent.act()`` of step t and ``observe_*_seconds[t]`` the following
    ``agent.observe``; ``agent_info[t]`` is ``agent.info`` right after ``act()`` of step t (already
    converted by :func:`to_jsonable`). ``terminated``: the last state is terminal; ``truncated``:
    the episode hit ``max_steps`` first. ``costs[t]`` is the cost vector of step t for a constrained POMDP
    (empty for an unconstrained one).
    """

    actions: tuple[Hashable, ...]
    observations: tuple[Hashable, ...]
    rewards: tuple[float, ...]
    state_records: tuple[dict[str, float], ...]
    act_wall_seconds: tuple[float, ...]
    act_cpu_seconds: tuple[float, ...]
    observe_wall_seconds: tuple[float, ...]
    observe_cpu_seconds: tuple[float, ...]
    agent_info: tuple[dict[str, Any], ...]
    terminated: bool
    truncated: bool
    discount: float
    metrics: dict[str, Any] = field(default_factory=dict)
    costs: tuple[tuple[float, ...], ...] = ()

    @property
    def steps(self) -> int:
        """Number of actions taken."""
        return len(self.actions)

    @property
    def undiscounted_return(self) -> float:
        """Σ_t r_t."""
        return float(sum(self.rewards))

    @property
    def discounted_return(self) -> float:
        """Σ_t γ^t r_t."""
        return float(sum(r * self.discount**t for t, r in enumerate(self.rewards)))

    def to_json_dict(self) -> dict[str, Any]:
        """All fields as JSON-serialisable values (converted by :func:`to_jsonable`)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        if not self.costs:
            del out["costs"]  # an unconstrained episode's JSON is what it was before costs existed
        out["steps"] = self.steps
        return to_jsonable(out)


def generic_metrics(episode: Episode) -> dict[str, float]:
    """The metrics of any POMDP: undiscounted return, discounted return and number of steps."""
    return {
        "return": episode.undiscounted_return,
        "discounted_return": episode.discounted_return,
        "steps": episode.steps,
    }


def simulate(
    pomdp: POMDP,
    agent: Agent,
    initial_state: Hashable,
    rng: np.random.Generator,
    max_steps: int = MAX_STEPS,
) -> Episode:
    """Play one episode of ``agent`` against the truth ``initial_state``; see the module docstring.

    ``rng`` drives the environment only (the agent has its own generator). Raises
    :class:`IllegalActionError` when the agent picks an action outside A(s_t); exceptions of the
    agent propagate unchanged, carrying the steps played so far as ``error.partial_episode`` (an
    :class:`Episode` without metrics). A step is played once the environment has applied its action: a
    failure in the ``observe()`` that follows keeps it; a failure in ``act()`` leaves no step.
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 0:
        raise ValueError(f"max_steps: expected an integer >= 0, got {max_steps!r}")
    recorder = _Recorder(pomdp)
    state = initial_state
    recorder.record_state(state)
    try:
        while not pomdp.is_terminal(state) and recorder.steps < max_steps:
            step = recorder.steps
            action = recorder.timed_act(agent)
            legal = pomdp.actions(state)
            if action not in legal:
                raise IllegalActionError(action, step, legal)
            step_result = pomdp.gen(state, action, rng)
            state, observation, reward = step_result
            # played, whatever observe() does
            recorder.record_step(state, observation, float(reward), step_cost(step_result))
            recorder.timed_observe(agent, action, observation)
    except Exception as error:
        # keep what was played: a harness records the partial trajectory of a failed episode
        error.partial_episode = recorder.partial_episode()  # type: ignore[attr-defined]
        raise
    terminated = bool(pomdp.is_terminal(state))
    episode = recorder.episode(terminated=terminated, truncated=not terminated)
    return dataclasses.replace(episode, metrics=episode_metrics(pomdp, initial_state, episode))


def unplayed_episode(pomdp: POMDP, initial_state: Hashable) -> Episode:
    """The episode of an agent that stopped before its first action: no steps, s_0 recorded."""
    recorder = _Recorder(pomdp)
    recorder.record_state(initial_state)
    return recorder.episode(terminated=bool(pomdp.is_terminal(initial_state)), truncated=False)


def episode_metrics(pomdp: POMDP, initial_state: Hashable, episode: Episode) -> dict[str, Any]:
    """The POMDP's ``episode_metrics(initial_state, episode)`` if it has one, else the generic."""
    own = getattr(pomdp, "episode_metrics", None)
    metrics = generic_metrics(episode) if own is None else to_jsonable(dict(own(initial_state, episode)))
    spec = constraint_of(pomdp)
    if spec is not None and "constraint_exceeded" not in metrics:
        metrics |= constraint_metrics(spec, episode.costs)
    return metrics


class _Recorder:
    """Accumulates the per-step lists of an episode while it runs."""

    def __init__(self, pomdp: POMDP) -> None:
        self.discount = float(pomdp.discount)
        self.state_record = getattr(pomdp, "state_record", None)
        self.actions: list[Hashable] = []
        self.observations: list[Hashable] = []
        self.rewards: list[float] = []
        self.records: list[dict[str, float]] = []
        self.times: dict[str, list[float]] = {
            k: [] for k in ("act_wall", "act_cpu", "observe_wall", "observe_cpu")
        }
        self.infos: list[dict[str, Any]] = []
        self.costs: list[tuple[float, ...]] = []

    @property
    def steps(self) -> int:
        return len(self.actions)

    def record_state(self, state: Hashable) -> None:
        if self.state_record is not None:
            self.records.append({k: float(v) for k, v in self.state_record(state).items()})

    def timed_act(self, agent: Agent) -> Hashable:
        wall, cpu = time.perf_counter(), time.process_time()
        action = agent.act()
        self.times["act_cpu"].append(time.process_time() - cpu)
        self.times["act_wall"].append(time.perf_counter() - wall)
        # Converted at once: info dicts are often reused and mutated by the agent.
        self.infos.append(_info_snapshot(agent.info, self.steps))
        self.actions.append(action)
        return action

    def record_step(
        self, state: Hashable, observation: Hashable, reward: float, cost: tuple[float, ...] = ()
    ) -> None:
        self.observations.append(observation)
        self.rewards.append(reward)
        if cost:
            self.costs.append(tuple(float(c) for c in cost))
        self.record_state(state)

    def timed_observe(self, agent: Agent, action: Hashable, observation: Hashable) -> None:
        wall, cpu = time.perf_counter(), time.process_time()
        try:
            agent.observe(action, observation)
        finally:
            self.times["observe_cpu"].append(time.process_time() - cpu)
            self.times["observe_wall"].append(time.perf_counter() - wall)

    def partial_episode(self) -> Episode:
        """The played steps only (an action the environment did not apply is dropped)."""
        steps = len(self.observations)
        self.actions, self.infos = self.actions[:steps], self.infos[:steps]
        for name in ("act_wall", "act_cpu"):
            self.times[name] = self.times[name][:steps]
        return self.episode(terminated=False, truncated=False)

    def episode(self, terminated: bool, truncated: bool) -> Episode:
        return Episode(
            actions=tuple(self.actions),
            observations=tuple(self.observations),
            rewards=tuple(self.rewards),
            state_records=tuple(self.records),
            act_wall_seconds=tuple(self.times["act_wall"]),
            act_cpu_seconds=tuple(self.times["act_cpu"]),
            observe_wall_seconds=tuple(self.times["observe_wall"]),
            observe_cpu_seconds=tuple(self.times["observe_cpu"]),
            agent_info=tuple(self.infos),
            terminated=terminated,
            truncated=truncated,
            discount=self.discount,
            costs=tuple(self.costs),
        )


def _info_snapshot(info: Mapping[str, Any], step: int) -> dict[str, Any]:
    if not isinstance(info, Mapping):
        raise TypeError(f"agent.info at step {step}: expected a dict, got {type(info).__name__}")
    try:
        return to_jsonable(dict(info))
    except TypeError as exc:
        raise TypeError(f"agent.info at step {step} is not JSON-serialisable: {exc}") from None
