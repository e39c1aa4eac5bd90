"""The environment's side of agent isolation: the agent server, the agent proxy and its CPU accounting.

:class:`AgentServer` starts :mod:`leaderboard.agentserver` (one per environment worker) with a clean
environment and asks it for one sandboxed process tree per agent. :class:`RemoteAgent` is the
environment-side proxy of one agent: an :class:`~ccsbench_core.agent.Agent` whose ``act``/``observe`` forward
over the agent's socket and raise :class:`AgentFault` (with a precise fault kind, one of
``leaderboard.records.FAULT_KINDS``) when the agent misbehaves.

**CPU time is measured from outside.** The CPU time of a decision is what the kernel accounts to the agent's
whole process tree (supervisor, namespace init, agent, every thread and child, reaped, auto-reaped or alive)
between the answer to the previous ``act`` (or the agent's ``ready``) and the answer to this one, so belief
updates in ``observe`` and background threads count. It is read by the environment from the agent's own
control group (:mod:`leaderboard.cgroups`: ``cpuacct.usage`` or ``cpu.stat``, a counter that only grows),
never taken from the agent. Where no cgroup can be used it falls back on ``clock_gettime`` of each process's
CPU clock plus the reaped children's times in ``/proc/PID/stat`` (which misses children the kernel reaps
itself); a decision's CPU is never negative either way. The agent's construction (plugin import and
factory) is measured the same way, held to the setup budget (:data:`SETUP_CPU_SECONDS` unless the run sets
one) and stored with the episode. With a CPU budget, a decision that uses more than ``cpu_limit(budget)``
is stopped and recorded as the fault ``cpu-budget``. Wall time is the environment's clock around the
request.
"""

from __future__ import annotations

import atexit
import contextlib
import dataclasses
import json
import os
import re
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

from ccsbench_core.agent import MAX_INFO_BYTES, Agent, decision_cpu_limit
from ccsbench_core.codec import decode_dataclass
from leaderboard import sandbox, sitehooks
from leaderboard.agentserver import AGENT_FAULT_KINDS, CONTROL_BYTES
from leaderboard.cgroups import AgentCgroup, agent_cgroup

__all__ = [
    "COMPILED_IN_SANDBOX",
    "CPU_POLL_SECONDS",
    "MAX_CATALOG_BYTES",
    "MAX_INFO_BYTES",
    "MAX_MESSAGE_BYTES",
    "MEMORY_FAULT_FRACTION",
    "ROW_FIXED_BYTES",
    "ROW_STEP_BYTES",
    "SERVER_START_SECONDS",
    "SETUP_CPU_SECONDS",
    "TRUSTED_PRELOAD",
    "AgentFault",
    "AgentServer",
    "AgentSetup",
    "RemoteAgent",
    "ServerOptions",
    "agent_server",
    "close_agent_server",
    "cpu_limit",
    "max_row_bytes",
    "tree_cpu_seconds",
    "trusted_preload",
]

#: The key of a decision's info listing the numba kernels the agent process compiled so far after the
#: warm-up (present only when it compiled any).
COMPILED_IN_SANDBOX = "compiled_in_sandbox"
# MAX_INFO_BYTES (imported from the core, where solvers read it to stay within it): the largest ``info`` of
# one decision (bytes of its JSON); a larger one is the fault ``malformed-action``.
#: Largest answer accepted from an agent (bytes of JSON: the action, its info and the envelope); a longer
#: one is a malformed action.
MAX_MESSAGE_BYTES = 4 * MAX_INFO_BYTES
#: Largest plugin description (``describe`` mode: every solver, its parameters and their docs).
MAX_CATALOG_BYTES = 16 * 1024 * 1024
#: What a stored episode can hold besides its agent infos (trajectory, states, metrics, provenance, the
#: fault detail), per step and per episode: with MAX_INFO_BYTES, the bound of :func:`max_row_bytes`.
ROW_STEP_BYTES, ROW_FIXED_BYTES = 8 * 1024, 64 * 1024


def max_row_bytes(max_steps: int) -> int:
    """The most a stored episode of at most ``max_steps`` decisions can take (bytes): every decision's
    info at :data:`MAX_INFO_BYTES` plus the rest of the row (the room check of a run reserves it for every
    episode in flight)."""
    return int(max_steps) * (MAX_INFO_BYTES + ROW_STEP_BYTES) + ROW_FIXED_BYTES


#: A dead agent whose peak resident memory reached this fraction of its cap is a memory fault.
MEMORY_FAULT_FRACTION = 0.9
#: CPU seconds the agent's construction (plugin import and factory) may use unless the run sets another
#: setup budget (``--setup-cpu-seconds``); past ``cpu_limit`` of it the agent is stopped: ``cpu-budget``.
SETUP_CPU_SECONDS = 60.0
#: How often the CPU of a decision with a budget is checked while the agent thinks (seconds).
CPU_POLL_SECONDS = 0.05
#: Libraries the agent server imports before the sandbox when a run's solver distribution requires them
#: (trusted: their import-time code runs outside the sandbox; plugin code never does).
TRUSTED_PRELOAD = ("cvxpy",)
#: Seconds the agent server may take to start (imports, numba warm-up, sandbox).
SERVER_START_SECONDS = 300.0

_CLOCK_TICKS = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


class AgentFault(Exception):  # noqa: N818 - a fault of the agent, not an error of ccsbench
    """The agent failed; ``kind`` is one of ``leaderboard.records.FAULT_KINDS``."""

    def __init__(self, kind: str, detail: str):
        super().__init__(f"{kind}: {detail}")
        self.kind = kind
        self.detail = detail
        #: set for a fault of the agent's construction: what held it, the CPU it used so far
        self.isolation = ""
        self.setup_cpu_seconds: float | None = None


#: The enforced CPU seconds of one decision for a budget of ``cpu_seconds`` (None: no limit): the core's
#: :func:`~ccsbench_core.agent.decision_cpu_limit` (the budget plus 10% and 0.1 s), the bound the
#: conformance kit holds a solver to as well.
cpu_limit = decision_cpu_limit


# ---------------------------------------------------------------------------------------------------------
# CPU accounting of a process tree


def _stat(pid: int) -> tuple[str, int, float] | None:
    """(state, parent pid, reaped children's CPU seconds) of ``pid`` from /proc, None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as handle:
            text = handle.read()
    except OSError:
        return None
    fields = text[text.rindex(b")") + 2 :].split()
    return fields[0].decode(), int(fields[1]), (int(fields[13]) + int(fields[14])) / _CLOCK_TICKS


def _process_clock(pid: int) -> float:
    """CPU seconds of every thread of ``pid`` (the kernel's process CPU clock), 0 if it is gone."""
    try:
        return time.clock_gettime((~pid << 3) | 2)  # CPUCLOCK_SCHED of the process
    except OSError:
        return 0.0


def tree_cpu_seconds(root: int) -> float:
    """CPU seconds used so far by ``root`` and all its descendants, alive or reaped (see the module
    docstring)."""
    stats: dict[int, tuple[str, int, float]] = {}
    for name in os.listdir("/proc"):
        if name.isdigit() and (stat := _stat(int(name))) is not None:
            stats[int(name)] = stat
    children: dict[int, list[int]] = {}
    for pid, (_, parent, _) in stats.items():
        children.setdefault(parent, []).append(pid)
    total, todo = 0.0, [root]
    while todo:
        pid = todo.pop()
        total += _process_clock(pid) + (stats[pid][2] if pid in stats else 0.0)
        todo += children.get(pid, [])
    return total


# ---------------------------------------------------------------------------------------------------------
# the agent server


@dataclass(frozen=True)
class ServerOptions:
    """How an environment worker's agent server is set up (the same for every episode of a run)."""

    hidden_paths: tuple[str, ...] = ()  # masked inside the sandbox on top of databases and VCS directories
    preload: tuple[str, ...] = ()  # trusted modules imported before the sandbox
    sandbox: bool = True


class AgentServer:
    """A running :mod:`leaderboard.agentserver` (see there); ``spawn`` gives one agent's process tree."""

    def __init__(self, options: ServerOptions):
        self.options = options
        self._staging = tempfile.mkdtemp(prefix="ccsbench-root-")
        self._control, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        init = {
            "staging": self._staging,
            "hidden": list(options.hidden_paths),
            "preload": list(options.preload),
            "sandbox": options.sandbox,
        }
        # no site hook (.pth file, sitecustomize) runs in the server (leaderboard.sitehooks), whose
        # environment is the sandbox's whitelist
        self.process = sitehooks.start_hookless(
            "leaderboard.agentserver:start",
            theirs.fileno(),
            init,
            env=sandbox.environment(),
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            cwd="/",
        )
        theirs.close()
        reply = self._reply(SERVER_START_SECONDS)
        if "ready" not in reply:
            self.close()
            raise RuntimeError(f"the agent server failed to start: {reply.get('error', reply)}")
        #: what protects the agents: namespaces and what they show, or "none: <why>"
        self.description = str(reply["ready"])

    def _reply(self, timeout: float, fds: int = 0) -> dict[str, Any]:
        self._control.settimeout(timeout)
        try:
            data, received, _, _ = socket.recv_fds(self._control, CONTROL_BYTES, fds)
        except (TimeoutError, OSError) as error:
            for fd in locals().get("received", []):
                os.close(fd)
            return {"error": f"no answer from the agent server ({error})"}
        if not data:
            return {"error": f"the agent server ended (exit code {self.process.poll()})"}
        message = json.loads(data)
        if fds:
            message["fds"] = received
        return message

    @property
    def alive(self) -> bool:
        return self.process.poll() is None

    def spawn(self, setup: dict[str, Any]) -> tuple[int, Connection, Connection]:
        """Start one agent process tree; returns (its supervisor's pid, the socket to talk to the agent,
        the supervisor's report channel, which no process of the agent can write to)."""
        self._control.send(json.dumps({"op": "spawn", "setup": setup}).encode())
        reply = self._reply(60.0, fds=2)
        if "pid" not in reply or len(reply.get("fds", [])) != 2:
            for fd in reply.get("fds", []):
                os.close(fd)
            raise RuntimeError(f"the agent server did not start an agent: {reply.get('error', reply)}")
        agent, report = reply["fds"]
        return int(reply["pid"]), Connection(agent), Connection(report)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._control.close()
        try:
            self.process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()
        with contextlib.suppress(OSError):
            os.rmdir(self._staging)


_SERVER: AgentServer | None = None


def agent_server(options: ServerOptions) -> AgentServer:
    """This process's agent server for ``options`` (started, or restarted when it died or they changed)."""
    global _SERVER
    if _SERVER is not None and (not _SERVER.alive or _SERVER.options != options):
        _SERVER.close()
        _SERVER = None
    if _SERVER is None:
        _SERVER = AgentServer(options)
        atexit.register(close_agent_server)
    return _SERVER


def close_agent_server() -> None:
    global _SERVER
    if _SERVER is not None:
        _SERVER.close()
        _SERVER = None


# ---------------------------------------------------------------------------------------------------------
# the agent proxy


@dataclass(frozen=True)
class AgentSetup:
    """Everything the agent process needs to build its agent (and nothing about the true state).

    ``plugin`` names the one plugin to load: ``{"name", "value", "group"}`` of an entry point, or
    ``{"module": name}`` of a module registered without entry point. ``seed`` is a plain integer.
    """

    solver_name: str
    plugin: dict[str, str]
    overrides: dict[str, Any]
    budget: dict[str, Any]
    config_name: str
    seed: int
    memory_mb: int | None = 4096
    mode: str = "agent"  # or "describe": list the plugin's solvers
    await_start: bool = False  # the supervisor waits for "start" (sent once it is in its control groups)

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class RemoteAgent(Agent):
    """Environment-side proxy of an agent running in its own sandboxed process tree.

    ``decision_cpu_seconds[t]`` is the measured CPU time of decision t (see the module docstring);
    ``setup_cpu_seconds`` what building the agent took (held to ``cpu_limit(setup_cpu_seconds)``);
    ``cgroups`` the control groups in force (:mod:`leaderboard.cgroups`), ``None`` with ``cgroups=False``.
    """

    def __init__(
        self,
        server: AgentServer,
        setup: AgentSetup,
        deadline_seconds: float,
        action_types: tuple[type, ...] = (),
        cpu_seconds: float | None = None,
        setup_cpu_seconds: float | None = SETUP_CPU_SECONDS,
        cgroups: bool = True,
    ):
        self.deadline = deadline_seconds
        self.action_types = action_types
        self.memory_mb = setup.memory_mb
        self.cpu_limit = cpu_limit(cpu_seconds)
        self._info: dict[str, Any] = {}
        self._closed = False
        self._received_bytes = 0
        self.decision_cpu_seconds: list[float] = []
        self.setup_cpu_seconds = 0.0
        self.cgroups: AgentCgroup | None = agent_cgroup(setup.memory_mb) if cgroups else None
        setup = dataclasses.replace(setup, await_start=self.cgroups is not None)
        try:
            self.pid, self._conn, self._report = server.spawn(setup.to_json())
        except BaseException:
            if self.cgroups is not None:
                self.cgroups.remove()
            raise
        self.sandbox = server.description
        self._cpu_mark = 0.0
        if self.cgroups is not None:
            try:
                self.cgroups.add(self.pid)
            except OSError as error:
                self.cgroups.unavailable |= dict.fromkeys(self.cgroups.dirs, f"cannot join: {error.strerror}")
                self.cgroups.remove()
            with contextlib.suppress(OSError):
                self._report.send_bytes(b"start")
        self._limit = cpu_limit(setup_cpu_seconds)
        try:
            self._build()
        except AgentFault as fault:
            fault.isolation, fault.setup_cpu_seconds = self.isolation, self.setup_cpu_seconds
            raise
        finally:
            self._limit = self.cpu_limit

    def _build(self) -> None:
        """Wait for the agent's ``ready``: its construction is held to the setup budget."""
        try:
            self._expect("ready", "factory", limit=self._limit)
        finally:
            self._cpu_mark = self.setup_cpu_seconds = self._cpu_now()
        if self._limit is not None and self.setup_cpu_seconds > self._limit:
            self.close()
            raise AgentFault("cpu-budget", self._over_budget(self.setup_cpu_seconds) + " (factory)")

    @property
    def isolation(self) -> str:
        """What held this agent: the sandbox and the control groups."""
        groups = self.cgroups.level if self.cgroups is not None else "cgroups: none (disabled)"
        return f"{self.sandbox}; {groups}"

    def _cpu_now(self) -> float:
        """CPU seconds of the agent's whole tree so far: its control group's counter, else /proc."""
        value = self.cgroups.cpu_seconds() if self.cgroups is not None else None
        return tree_cpu_seconds(self.pid) if value is None else value

    @property
    def info(self) -> dict[str, Any]:
        return self._info

    def act(self) -> Hashable:
        self._request(("act",))
        message = self._expect("action", "act", length=3, limit=self.cpu_limit)
        now = self._cpu_now()
        cpu, self._cpu_mark = max(0.0, now - self._cpu_mark), max(now, self._cpu_mark)
        self.decision_cpu_seconds.append(cpu)
        if self.cpu_limit is not None and cpu > self.cpu_limit:
            self.close()
            raise AgentFault("cpu-budget", self._over_budget(cpu))
        try:
            action = decode_dataclass(message[1], self.action_types)
            info = message[2]
            if not isinstance(info, dict):
                raise ValueError(f"info: expected an object, got {type(info).__name__}")
            if self._received_bytes > MAX_INFO_BYTES and (size := len(json.dumps(info))) > MAX_INFO_BYTES:
                raise ValueError(
                    f"an info of {size} bytes, over the cap of {MAX_INFO_BYTES} bytes per decision "
                    "(leaderboard.isolation.MAX_INFO_BYTES)"
                )
        except Exception as error:  # whatever the agent sent: its fault, never the environment's
            self.close()
            raise AgentFault("malformed-action", f"act() returned {error}") from None
        self._info = {**info, "measured_cpu_seconds": cpu}
        compiled = message[3] if len(message) > 3 and isinstance(message[3], list) else []
        if compiled:  # numba compiled in the sandbox after the warm-up: a plugin kernel, or new types
            self._info[COMPILED_IN_SANDBOX] = [str(name) for name in compiled[:100]]
        return action

    def observe(self, action: Hashable, observation: Hashable) -> None:
        self._request(("observe", action, observation))
        self._expect("observed", "observe", limit=self.cpu_limit)

    def _over_budget(self, cpu: float) -> str:
        return (
            f"the decision used {cpu:.3f} CPU seconds (measured over the agent's process tree), more than "
            f"the budget allows ({self._limit:.3f} s including the tolerance)"
        )

    def _request(self, message: tuple) -> None:
        try:
            self._conn.send(message)
        except (BrokenPipeError, ConnectionResetError, EOFError, OSError):
            raise self._died() from None

    def _wait(self, during: str, limit: float | None) -> None:
        """Wait for the agent's next message; a deadline or a CPU budget overrun kills it, a report of its
        supervisor (the agent ended, or its sandbox failed) ends the wait with that fault."""
        deadline = time.monotonic() + self.deadline
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.close()
                raise AgentFault("deadline", f"no answer within {self.deadline:g} s ({during})")
            timeout = remaining if limit is None else min(remaining, CPU_POLL_SECONDS)
            ready = wait([self._conn, self._report], timeout)
            if self._conn in ready:
                return
            if self._report in ready:
                raise self._supervisor_fault()
            if limit is not None and (cpu := self._cpu_now() - self._cpu_mark) > limit:
                self.close()
                raise AgentFault("cpu-budget", self._over_budget(cpu) + f" ({during}; stopped)")

    def _expect(self, tag: str, during: str, length: int = 1, limit: float | None = None) -> list[Any]:
        self._wait(during, limit)
        message = self._receive()
        if message[0] == "error" and len(message) == 3:
            self.close()
            kind, detail = str(message[1]), str(message[2])
            if kind not in AGENT_FAULT_KINDS:  # only the supervisor and the environment name other kinds
                phase = {"factory": "factory-error", "observe": "observe-error"}.get(during, "act-error")
                detail = f"the agent reported a fault of kind {kind!r}, which only ccsbench names: {detail}"
                kind = phase
            raise AgentFault(kind, detail)
        if message[0] != tag or len(message) < length:
            self.close()
            raise AgentFault("malformed-action", f"unexpected answer {message!r:.200} to {during}")
        return message

    def _receive(self) -> list[Any]:
        try:
            data = self._conn.recv_bytes(MAX_MESSAGE_BYTES)
            self._received_bytes = len(data)
        except (EOFError, ConnectionResetError):
            raise self._died() from None
        except OSError as error:  # longer than MAX_MESSAGE_BYTES
            self.close()
            raise AgentFault(
                "malformed-action",
                f"cannot read the agent's answer ({error}): at most {MAX_MESSAGE_BYTES} bytes, an info at "
                f"most {MAX_INFO_BYTES} bytes per decision",
            ) from None
        try:
            message = json.loads(data)
        except (ValueError, UnicodeDecodeError):
            message = None
        if not isinstance(message, list) or not message or not isinstance(message[0], str):
            self.close()
            raise AgentFault("malformed-action", f"the agent's answer is not a message: {data[:200]!r}")
        return message

    def _supervisor_message(self, timeout: float) -> list[Any] | None:
        """The supervisor's report (``["exit", {...}]`` or ``["error", "environment-error", why]``), None if
        it sends none within ``timeout`` seconds."""
        if not self._report.poll(timeout):
            return None
        with contextlib.suppress(Exception):
            message = json.loads(self._report.recv_bytes(CONTROL_BYTES))
            if isinstance(message, list) and message:
                return message
        return None

    def _supervisor_fault(self) -> AgentFault:
        """The fault its supervisor reports: an infrastructure fault of the agent's sandbox, or how the
        agent ended."""
        message = self._supervisor_message(0)
        if message is not None and message[0] == "error" and len(message) == 3:
            self.close()
            return AgentFault("environment-error", str(message[2]))
        return self._died(message[1] if message is not None and message[0] == "exit" else None)

    def _died(self, report: Any = None) -> AgentFault:
        """The fault of an agent that ended unasked, from its supervisor's report."""
        if not isinstance(report, dict):
            message = self._supervisor_message(5)
            report = message[1] if message is not None and message[0] == "exit" and len(message) > 1 else None
        if not isinstance(report, dict):
            report = {"code": None, "signal": None, "maxrss_kb": 0, "output": ""}
        oom = self.cgroups.oom_kills() if self.cgroups is not None else 0  # read before close removes them
        tree_peak = self.cgroups.memory_peak_bytes() if self.cgroups is not None else None
        self.close()
        how = (
            f"killed by signal {report.get('signal')}"
            if report.get("signal")
            else f"exited with code {report.get('code')}"
        )
        peak_mb = float(report.get("maxrss_kb") or 0) / 1024
        detail = f"agent process {how} (peak memory {peak_mb:.0f} MB)"
        if tree_peak is not None:
            detail += f"; the process tree's peak memory {tree_peak / 2**20:.0f} MB"
        if oom:
            detail += f"; {oom} process(es) of it ended by the kernel at the tree's memory cap"
        output = str(report.get("output") or "")
        if output:
            detail += f"; last output:\n{output}"
        near_cap = self.memory_mb is not None and peak_mb >= MEMORY_FAULT_FRACTION * self.memory_mb
        return AgentFault("memory" if near_cap or oom else "crash", detail)

    def close(self) -> None:
        """Stop the agent's process tree (its supervisor's process group; its PID namespace dies with it)."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(OSError):
            self._conn.send(("close",))
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline and _alive(self.pid):
            time.sleep(0.01)
        for kill in (lambda: os.killpg(self.pid, signal.SIGKILL), lambda: os.kill(self.pid, signal.SIGKILL)):
            with contextlib.suppress(ProcessLookupError, PermissionError):
                kill()
        self._conn.close()
        self._report.close()
        if self.cgroups is not None:
            self.cgroups.remove()  # what is left of the tree is killed, the groups removed


def _alive(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie."""
    stat = _stat(pid)
    return stat is not None and stat[0] not in ("Z", "X")


def trusted_preload(requirements: Sequence[str]) -> tuple[str, ...]:
    """The :data:`TRUSTED_PRELOAD` modules named among ``requirements`` (distribution requirement names)."""
    names = {m.group(0).lower() for r in requirements if (m := re.match(r"[A-Za-z0-9._-]+", r.strip()))}
    return tuple(module for module in TRUSTED_PRELOAD if module.lower() in names)
