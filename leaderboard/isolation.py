"""The agent in its own process: only actions and observations cross the boundary.

The environment process (which holds the true state) starts the agent process *before* it builds the true
state, from a clean fork server that never held any episode's state, so nothing the agent can reach in its
own memory (``gc.get_objects()``, its parent's memory is not mapped) or on disk (the results database is
opened only by the main process) yields the truth. The agent process

* runs in its own session (its children are killed with it), with stdout/stderr sent to /dev/null,
* has an address-space cap (``RLIMIT_AS``) so a runaway allocation costs only its episode,
* answers each request under a per-call deadline; past it the environment kills the whole process group.

:class:`RemoteAgent` is the environment-side proxy: an :class:`~ccsbench_core.agent.Agent` whose
``act``/``observe`` forward over a pipe and raise :class:`AgentFault` (with a precise fault kind) when the
agent misbehaves.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import time
import traceback
from collections.abc import Hashable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from ccsbench_core.agent import Agent, Budget

#: Modules the fork server imports (and whose numba kernels it warms) once for all agent processes.
PRELOAD = ["leaderboard.warm"]


class AgentFault(Exception):  # noqa: N818 - a fault of the agent, not an error of ccsbench
    """The agent failed; ``kind`` is one of ``leaderboard.records.FAULT_KINDS``."""

    def __init__(self, kind: str, detail: str):
        super().__init__(f"{kind}: {detail}")
        self.kind = kind
        self.detail = detail


@dataclass(frozen=True)
class AgentSetup:
    """Everything the agent process needs to build its agent (and nothing about the true state)."""

    solver_name: str
    overrides: dict[str, Any]
    budget: dict[str, Any]
    config_name: str
    seed: np.random.SeedSequence
    memory_mb: int | None = 4096
    extra_plugins: tuple[str, ...] = field(default=())  # "module" names registered without entry points


_CONTEXT: multiprocessing.context.BaseContext | None = None


def context() -> multiprocessing.context.BaseContext:
    """The fork-server context shared by all agent processes of this process."""
    global _CONTEXT
    if _CONTEXT is None:
        try:
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(PRELOAD)
        except ValueError:  # platforms without fork server
            ctx = multiprocessing.get_context("spawn")
        _CONTEXT = ctx
    return _CONTEXT


# ---------------------------------------------------------------------------------------------------------
# agent side


def _isolate(memory_mb: int | None) -> None:
    os.setsid()  # own session and process group: the environment kills children too
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    if memory_mb is not None:
        import resource

        limit = int(memory_mb) * 1024 * 1024
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def _build_agent(setup: AgentSetup) -> Agent:
    import importlib

    from ccsbench_core.ccs import CCSConfig, SpillpointPOMDP
    from ccsbench_core.plugins import discover

    registry = discover({m: importlib.import_module(m) for m in setup.extra_plugins})
    spec = registry.spec(setup.solver_name)
    pomdp = SpillpointPOMDP(CCSConfig.preset(setup.config_name))
    return spec.build(pomdp, setup.overrides, Budget(**setup.budget), np.random.default_rng(setup.seed))


def _error_kind(error: BaseException, default: str) -> str:
    return "memory" if isinstance(error, MemoryError) else default


def agent_main(conn: Connection, setup: AgentSetup) -> None:
    """Entry point of the agent process: build the agent, then serve act/observe requests."""
    _isolate(setup.memory_mb)
    from ccsbench_core.simulate import to_jsonable

    try:
        agent = _build_agent(setup)
    except BaseException as error:
        conn.send(("error", _error_kind(error, "factory-error"), traceback.format_exc(limit=20)))
        return
    conn.send(("ready",))
    while True:
        try:
            message = conn.recv()
        except EOFError:
            return
        if message[0] == "close":
            return
        wall, cpu = time.perf_counter(), time.process_time()
        try:
            if message[0] == "act":
                action = agent.act()
                reply: tuple = ("action", action, to_jsonable(dict(agent.info)))
            else:
                agent.observe(message[1], message[2])
                reply = ("observed",)
        except BaseException as error:
            kind = "act-error" if message[0] == "act" else "observe-error"
            conn.send(("error", _error_kind(error, kind), traceback.format_exc(limit=20)))
            return
        timing = (time.perf_counter() - wall, time.process_time() - cpu)
        try:
            conn.send((*reply, timing))
        except Exception as error:
            conn.send(("error", "malformed-action", f"cannot send the action: {error!r}"))
            return


# ---------------------------------------------------------------------------------------------------------
# environment side


class RemoteAgent(Agent):
    """Environment-side proxy of an agent running in its own process."""

    def __init__(self, setup: AgentSetup, deadline_seconds: float, action_types: tuple[type, ...] = ()):
        self.deadline = deadline_seconds
        self.action_types = action_types
        self._info: dict[str, Any] = {}
        self._closed = False
        self.agent_cpu_seconds: list[float] = []
        ctx = context()
        self._conn, child = ctx.Pipe(duplex=True)
        self._process = ctx.Process(target=agent_main, args=(child, setup), daemon=True)
        self._process.start()
        child.close()
        self._expect("ready", "factory-error")

    @property
    def info(self) -> dict[str, Any]:
        return self._info

    def act(self) -> Hashable:
        self._send(("act",))
        _, action, info, timing = self._expect("action", "act-error")
        if self.action_types and not isinstance(action, self.action_types):
            self.close()
            raise AgentFault("malformed-action", f"act() returned {action!r} ({type(action).__name__})")
        self._info = {**info, "agent_act_cpu_seconds": timing[1]}
        self.agent_cpu_seconds.append(timing[1])
        return action

    def observe(self, action: Hashable, observation: Hashable) -> None:
        self._send(("observe", action, observation))
        self._expect("observed", "observe-error")

    def _send(self, message: tuple) -> None:
        try:
            self._conn.send(message)
        except (BrokenPipeError, ConnectionResetError, EOFError):
            raise self._died() from None

    def _expect(self, tag: str, during: str) -> tuple:
        if not self._conn.poll(self.deadline):
            self.close()
            raise AgentFault("deadline", f"no answer within {self.deadline:g} s ({during.split('-')[0]})")
        try:
            message = self._conn.recv()
        except (EOFError, ConnectionResetError, OSError):
            raise self._died() from None
        except Exception as error:
            self.close()
            raise AgentFault("malformed-action", f"cannot read the agent's answer: {error!r}") from None
        if message[0] == "error":
            self.close()
            raise AgentFault(message[1], message[2])
        if message[0] != tag:
            self.close()
            raise AgentFault("malformed-action", f"unexpected message {message[0]!r}")
        return message

    def _died(self) -> AgentFault:
        self._process.join(timeout=5)
        code = self._process.exitcode
        self.close()
        if code is not None and code < 0:
            name = signal.Signals(-code).name if -code in signal.Signals.__members__.values() else str(-code)
            return AgentFault("crash", f"agent process killed by signal {name}")
        return AgentFault("crash", f"agent process exited with code {code}")

    def close(self) -> None:
        """Stop the agent process and everything it started."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._process.is_alive():
                with contextlib.suppress(OSError):
                    self._conn.send(("close",))
                self._process.join(timeout=0.5)
        finally:
            for kill in (lambda: os.killpg(self._process.pid, signal.SIGKILL), self._process.kill):
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    kill()
            self._process.join(timeout=5)
            self._conn.close()
