"""The agent in its own sandboxed process: only actions and observations cross the boundary.

Process layout of one episode's agent (all started from the environment's clean fork server, which never
held any episode's state)::

    S  supervisor: own session; enters the sandbox; keeps the last bytes of the agent's output;
       reports how the agent ended (exit code or signal, peak memory, output tail)
    └─ I  init of a new PID namespace: reaps everything the agent starts; when I ends, the kernel kills
          every process left in the namespace (no child can outlive its episode)
         └─ A  the agent: capabilities dropped, address-space cap (``RLIMIT_AS``), stdout/stderr into
               S's bounded capture; builds the solver's agent and answers act/observe requests

The sandbox (Linux user, mount and PID namespaces; entered without privileges): the whole filesystem is
read-only for the agent, the results database and the scenario-set files (``AgentSetup.hidden_paths``)
read as empty, ``/dev/shm`` is a private 64 MB scratch space (``TMPDIR``), ``/proc`` shows only the
agent's own processes, and other processes' memory, environment and file descriptors are out of reach
(no capability outside its user namespace). Where namespaces are unavailable the agent still runs in
its own process and session; ``RemoteAgent.sandbox`` says which protection was in force.

The protocol is one-way trusted: the environment sends pickled requests; the agent answers with JSON
(size-capped), decoded into the POMDP's action types. Nothing the agent sends is ever unpickled, so a
hostile agent cannot run code in the environment process.

:class:`RemoteAgent` is the environment-side proxy: an :class:`~ccsbench_core.agent.Agent` whose
``act``/``observe`` forward over the pipe and raise :class:`AgentFault` (with a precise fault kind, one of
``leaderboard.records.FAULT_KINDS``) when the agent misbehaves. A per-call deadline kills the process
group of S (and with it the PID namespace).
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import json
import multiprocessing
import os
import select
import signal
import sys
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
#: Largest answer accepted from an agent (bytes of JSON); a longer one is a malformed action.
MAX_MESSAGE_BYTES = 16 * 1024 * 1024
#: Bytes of the agent's combined stdout/stderr kept for the fault detail (the rest is discarded).
OUTPUT_TAIL_BYTES = 8 * 1024
#: A dead agent whose peak resident memory reached this fraction of its cap is a memory fault.
MEMORY_FAULT_FRACTION = 0.9
#: Size of the agent's private scratch file system (``TMPDIR``).
SCRATCH = "/dev/shm"
SCRATCH_SIZE = "64m"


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
    hidden_paths: tuple[str, ...] = field(default=())  # files the agent must not read (store, scenario sets)
    sandbox: bool = True  # enter the namespaces sandbox when the platform allows it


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
# Linux primitives (ctypes; every failure is an OSError naming the call)

_CLONE_NEWNS, _CLONE_NEWUSER, _CLONE_NEWPID = 0x00020000, 0x10000000, 0x20000000
_MS_RDONLY, _MS_NOSUID, _MS_NODEV, _MS_NOEXEC = 1, 2, 4, 8
_MS_BIND, _MS_REC, _MS_PRIVATE = 4096, 16384, 1 << 18
_PR_SET_PDEATHSIG, _PR_CAPBSET_DROP, _PR_SET_NO_NEW_PRIVS, _PR_SET_DUMPABLE = 1, 24, 38, 4
_SYS_MOUNT_SETATTR, _AT_FDCWD, _AT_RECURSIVE, _MOUNT_ATTR_RDONLY = 442, -100, 0x8000, 1


def _libc() -> Any:
    return ctypes.CDLL(None, use_errno=True)


def _check(result: int, what: str) -> None:
    if result != 0:
        errno = ctypes.get_errno()
        raise OSError(errno, f"{what}: {os.strerror(errno)}")


def _prctl(option: int, arg: int) -> None:
    _check(_libc().prctl(option, ctypes.c_ulong(arg), 0, 0, 0), f"prctl({option})")


def set_parent_death_signal() -> None:
    """Linux: be killed when the parent dies (no orphan keeps running after a kill -9 of its parent)."""
    if sys.platform != "linux":
        return
    parent = os.getppid()
    with contextlib.suppress(OSError):
        _prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)


def make_undumpable() -> None:
    """Linux: forbid other unprivileged processes of the same user to read this process's memory."""
    if sys.platform == "linux":
        with contextlib.suppress(OSError):
            _prctl(_PR_SET_DUMPABLE, 0)


def _mount(source: str | None, target: str, fstype: str | None, flags: int, data: str | None = None) -> None:
    enc = [None if s is None else s.encode() for s in (source, target, fstype, data)]
    _check(_libc().mount(enc[0], enc[1], enc[2], ctypes.c_ulong(flags), enc[3]), f"mount {target}")


class _MountAttr(ctypes.Structure):
    _fields_ = [(n, ctypes.c_uint64) for n in ("attr_set", "attr_clr", "propagation", "userns_fd")]


def _read_only_recursive(path: str) -> None:
    libc = _libc()
    libc.syscall.restype = ctypes.c_long
    attr = _MountAttr(_MOUNT_ATTR_RDONLY, 0, 0, 0)
    result = libc.syscall(
        _SYS_MOUNT_SETATTR, _AT_FDCWD, path.encode(), _AT_RECURSIVE, ctypes.byref(attr), ctypes.c_size_t(32)
    )
    _check(int(result), f"mount_setattr {path}")


def _write(path: str, text: str) -> None:
    with open(path, "w") as handle:
        handle.write(text)


def _enter_sandbox(hidden_paths: tuple[str, ...]) -> str:
    """Enter new user + mount namespaces, make the filesystem read-only, hide ``hidden_paths``, give a
    private scratch file system, and unshare the PID namespace for the next child. Returns a description
    of what is in force (prefixed "none:" when the platform refuses)."""
    if sys.platform != "linux":
        return f"none: namespaces need Linux (this is {sys.platform})"
    uid, gid = os.geteuid(), os.getegid()
    try:
        _check(_libc().unshare(_CLONE_NEWUSER | _CLONE_NEWNS), "unshare(user, mount)")
    except OSError as error:
        return f"none: {error.strerror}"
    try:  # from here on a failure leaves a partial sandbox: never run the agent in it
        _write("/proc/self/setgroups", "deny")
        _write("/proc/self/uid_map", f"0 {uid} 1")
        _write("/proc/self/gid_map", f"0 {gid} 1")
        _mount(None, "/", None, _MS_REC | _MS_PRIVATE)
        hidden = 0
        for path in hidden_paths:
            if os.path.isfile(path):
                _mount("/dev/null", path, None, _MS_BIND)
                hidden += 1
        _read_only_recursive("/")
        _mount("tmpfs", SCRATCH, "tmpfs", _MS_NOSUID | _MS_NODEV, f"size={SCRATCH_SIZE},mode=1777")
        _check(_libc().unshare(_CLONE_NEWPID), "unshare(pid)")
    except OSError as error:
        raise SandboxError(f"sandbox setup failed: {error}") from None
    return f"user+mount+pid namespaces, read-only filesystem, {hidden} path(s) hidden"


class SandboxError(RuntimeError):
    """Entering the sandbox failed half-way: the agent must not run."""


def _drop_capabilities() -> None:
    """Give up every capability (in the agent's own user namespace) for good: no remount, no unmount."""
    libc = _libc()
    for cap in range(64):  # past the last capability the call fails with EINVAL: harmless
        libc.prctl(_PR_CAPBSET_DROP, ctypes.c_ulong(cap), 0, 0, 0)
    _prctl(_PR_SET_NO_NEW_PRIVS, 1)

    class Header(ctypes.Structure):
        _fields_ = [("version", ctypes.c_uint32), ("pid", ctypes.c_int)]

    class Data(ctypes.Structure):
        _fields_ = [(n, ctypes.c_uint32) for n in ("effective", "permitted", "inheritable")]

    header, data = Header(0x20080522, 0), (Data * 2)()  # _LINUX_CAPABILITY_VERSION_3, all zero
    _check(libc.capset(ctypes.byref(header), data), "capset")


# ---------------------------------------------------------------------------------------------------------
# agent side: S (supervisor) -> I (namespace init) -> A (agent)


def agent_main(conn: Connection, setup: AgentSetup) -> None:
    """Entry point of the agent's supervisor S (see the module docstring)."""
    os.setsid()  # own session and process group: the environment kills S, I and A together
    set_parent_death_signal()
    try:
        sandbox = _enter_sandbox(setup.hidden_paths) if setup.sandbox else "none: disabled"
    except SandboxError as error:
        _send(conn, ["error", "environment-error", str(error)])
        return
    output_r, output_w = os.pipe()
    status_r, status_w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(output_r)
        os.close(status_r)
        _init_main(conn, setup, output_w, status_w, sandbox)
    os.close(output_w)
    os.close(status_w)
    tail, init_status, rusage = _capture(output_r, pid)
    raw = os.read(status_r, 64).decode()  # A's wait status as I saw it; empty if I itself was killed
    _send(conn, ["exit", _describe_status(int(raw) if raw else init_status, rusage.ru_maxrss, tail)])
    os._exit(0)


def _capture(output_r: int, pid: int) -> tuple[str, int, Any]:
    """Read the agent's output until I ends, keeping the last OUTPUT_TAIL_BYTES; reap I and return
    (output tail, I's wait status, I's resource usage including the agent's)."""
    tail = bytearray()
    pidfd = os.pidfd_open(pid) if hasattr(os, "pidfd_open") else None
    watched = [output_r] + ([pidfd] if pidfd is not None else [])
    while True:
        ready, _, _ = select.select(watched, [], [], None if pidfd is not None else 0.1)
        if output_r in ready:
            chunk = os.read(output_r, 65536)
            if not chunk:
                break
            tail = (tail + chunk)[-OUTPUT_TAIL_BYTES:]
        if _ended(pid, pidfd, ready):
            break
    while select.select([output_r], [], [], 0)[0]:  # what is left in the pipe after I ended
        chunk = os.read(output_r, 65536)
        if not chunk:
            break
        tail = (tail + chunk)[-OUTPUT_TAIL_BYTES:]
    _, status, rusage = os.wait4(pid, 0)
    return tail.decode(errors="replace"), status, rusage


def _ended(pid: int, pidfd: int | None, ready: list[int]) -> bool:
    if pidfd is not None:
        return pidfd in ready
    return os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None


def _describe_status(status: int, maxrss_kb: int, tail: str) -> dict[str, Any]:
    report: dict[str, Any] = {"code": None, "signal": None, "maxrss_kb": int(maxrss_kb), "output": tail}
    if os.WIFSIGNALED(status):
        number = os.WTERMSIG(status)
        report["signal"] = signal.Signals(number).name if number in signal.valid_signals() else str(number)
    else:
        report["code"] = os.waitstatus_to_exitcode(status)
    return report


def _init_main(conn: Connection, setup: AgentSetup, output_w: int, status_w: int, sandbox: str) -> None:
    """I: pid 1 of the agent's PID namespace (when there is one); starts A and reaps every process."""
    try:
        set_parent_death_signal()
        if not sandbox.startswith("none"):
            with contextlib.suppress(OSError):  # a private /proc: only the namespace's own processes
                _mount("proc", "/proc", "proc", _MS_RDONLY | _MS_NOSUID | _MS_NODEV | _MS_NOEXEC)
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)
        os.dup2(output_w, 1)
        os.dup2(output_w, 2)
        os.close(output_w)
        agent = os.fork()
        if agent == 0:
            os.close(status_w)
            _agent_process(conn, setup, sandbox)
        conn.close()
        while True:  # reap orphans re-parented to us until the agent itself ends
            pid, status = os.waitpid(-1, 0)
            if pid == agent:
                break
        os.write(status_w, str(status).encode())
    finally:
        os._exit(0)


_RESERVE: bytearray | None = None


def _agent_process(conn: Connection, setup: AgentSetup, sandbox: str) -> None:
    """A: lock the sandbox, cap the memory, build the agent and serve requests; never returns."""
    global _RESERVE
    try:
        set_parent_death_signal()  # without a PID namespace: still dies with I, even in its own session
        if not sandbox.startswith("none"):
            _drop_capabilities()
            os.environ["TMPDIR"] = SCRATCH
        import faulthandler

        faulthandler.enable(file=2, all_threads=True)  # a segfault leaves its traceback in the capture
        if setup.memory_mb is not None:
            import resource

            limit = int(setup.memory_mb) * 1024 * 1024
            resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        _RESERVE = bytearray(1 << 20)  # freed on MemoryError so that the fault can still be reported
        _serve(conn, setup, sandbox)
    except BaseException as error:  # anything escaping _serve is a fault of the agent's own making
        _send(conn, ["error", _error_kind(error, "crash"), _describe(error)])
    finally:
        os._exit(0)


def _build_agent(setup: AgentSetup) -> Agent:
    import importlib

    from ccsbench_core.ccs import CCSConfig, SpillpointPOMDP
    from ccsbench_core.plugins import discover

    registry = discover({m: importlib.import_module(m) for m in setup.extra_plugins})
    try:
        spec = registry.spec(setup.solver_name)
    except ValueError as error:
        if registry.broken:
            broken = "; ".join(f"{b.name}: {b.error}" for b in registry.broken)
            raise _PluginBrokenError(f"{error}; broken plugins in the agent process: {broken}") from None
        raise
    pomdp = SpillpointPOMDP(CCSConfig.preset(setup.config_name))
    return spec.build(pomdp, setup.overrides, Budget(**setup.budget), np.random.default_rng(setup.seed))


class _PluginBrokenError(Exception):
    pass


def _error_kind(error: BaseException, default: str) -> str:
    if isinstance(error, MemoryError):
        return "memory"
    if isinstance(error, _PluginBrokenError):
        return "plugin-broken"
    return default


def _describe(error: BaseException) -> str:
    """The traceback of ``error``; under memory pressure only its type and the innermost frame."""
    global _RESERVE
    if isinstance(error, MemoryError):
        _RESERVE = None
        frames = traceback.extract_tb(error.__traceback__)
        traceback.clear_frames(error.__traceback__)  # release what the failing frames hold
        where = f" at {frames[-1].filename}:{frames[-1].lineno}" if frames else ""
        return f"MemoryError{where}: {error}"
    return "".join(traceback.format_exception(error, limit=20))


def _send(conn: Connection, message: list[Any]) -> None:
    """Send a JSON message; a closed pipe (the environment has gone) is not an error here."""
    with contextlib.suppress(OSError, ValueError):
        conn.send_bytes(json.dumps(message, allow_nan=False).encode())


def _serve(conn: Connection, setup: AgentSetup, sandbox: str) -> None:
    from ccsbench_core.simulate import to_jsonable

    try:
        agent = _build_agent(setup)
    except BaseException as error:
        _send(conn, ["error", _error_kind(error, "factory-error"), _describe(error)])
        return
    _send(conn, ["ready", sandbox])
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
            else:
                agent.observe(message[1], message[2])
        except BaseException as error:
            kind = "act-error" if message[0] == "act" else "observe-error"
            _send(conn, ["error", _error_kind(error, kind), _describe(error)])
            return
        timing = [time.perf_counter() - wall, time.process_time() - cpu]
        if message[0] != "act":
            _send(conn, ["observed", timing])
            continue
        try:
            text = json.dumps(["action", to_jsonable(action), to_jsonable(dict(agent.info)), timing])
        except Exception as error:
            _send(conn, ["error", "malformed-action", f"act() returned {type(action).__name__}: {error}"])
            return
        conn.send_bytes(text.encode())


# ---------------------------------------------------------------------------------------------------------
# environment side


def decode_action(data: Any, action_types: tuple[type, ...]) -> Hashable:
    """The action the agent's JSON ``data`` stands for: ``{"type": name, field: value, ...}`` of one of
    ``action_types`` (dataclasses), with numbers and lists of numbers as values; ValueError otherwise.
    Without ``action_types`` the JSON value itself (lists as tuples)."""
    if not action_types:
        return _frozen(data)
    if not isinstance(data, dict) or not isinstance(data.get("type"), str):
        raise ValueError(f"expected an action object {{'type': ..., ...}}, got {data!r:.200}")
    classes = {cls.__name__: cls for cls in action_types}
    cls = classes.get(data["type"])
    if cls is None:
        raise ValueError(f"unknown action type {data['type']!r:.100} (expected one of {', '.join(classes)})")
    names = {f.name for f in dataclasses.fields(cls)}
    if set(data) - {"type"} != names:
        raise ValueError(f"{cls.__name__}: expected the fields {sorted(names)}, got {sorted(data)[:20]}")
    values = {name: _number_tree(data[name], f"{cls.__name__}.{name}") for name in names}
    try:
        return cls(**values)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{cls.__name__}: {error}") from None


def _number_tree(value: Any, where: str) -> Any:
    if isinstance(value, list):
        return tuple(_number_tree(v, where) for v in value)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{where}: expected a number or a list of numbers, got {value!r:.100}")
    return value


def _frozen(value: Any) -> Any:
    if isinstance(value, list):
        return tuple(_frozen(v) for v in value)
    if isinstance(value, dict):
        raise ValueError("expected a hashable action, got an object")
    return value


class RemoteAgent(Agent):
    """Environment-side proxy of an agent running in its own sandboxed process."""

    def __init__(self, setup: AgentSetup, deadline_seconds: float, action_types: tuple[type, ...] = ()):
        self.deadline = deadline_seconds
        self.action_types = action_types
        self.memory_mb = setup.memory_mb
        self._info: dict[str, Any] = {}
        self._closed = False
        self.agent_cpu_seconds: list[float] = []
        ctx = context()
        self._conn, child = ctx.Pipe(duplex=True)
        self._process = ctx.Process(target=agent_main, args=(child, setup), daemon=True)
        self._process.start()
        child.close()
        #: what protected this agent: namespaces and what they hide, or "none: <why>"
        self.sandbox: str = str(self._expect("ready", "factory")[1])

    @property
    def info(self) -> dict[str, Any]:
        return self._info

    def act(self) -> Hashable:
        self._request(("act",))
        message = self._expect("action", "act", length=4)
        try:
            action = decode_action(message[1], self.action_types)
            info, cpu = message[2], float(message[3][1])
            if not isinstance(info, dict):
                raise ValueError(f"info: expected an object, got {type(info).__name__}")
        except (ValueError, TypeError, IndexError) as error:
            self.close()
            raise AgentFault("malformed-action", f"act() returned {error}") from None
        self._info = {**info, "agent_act_cpu_seconds": cpu}
        self.agent_cpu_seconds.append(cpu)
        return action

    def observe(self, action: Hashable, observation: Hashable) -> None:
        self._request(("observe", action, observation))
        self._expect("observed", "observe")

    def _request(self, message: tuple) -> None:
        try:
            self._conn.send(message)
        except (BrokenPipeError, ConnectionResetError, EOFError, OSError):
            raise self._died() from None

    def _expect(self, tag: str, during: str, length: int = 1) -> list[Any]:
        if not self._conn.poll(self.deadline):
            self.close()
            raise AgentFault("deadline", f"no answer within {self.deadline:g} s ({during})")
        message = self._receive()
        if message[0] == "error" and len(message) == 3:
            self.close()
            raise AgentFault(str(message[1]), str(message[2]))
        if message[0] == "exit":
            raise self._died(message[1] if len(message) > 1 else None)
        if message[0] != tag or len(message) < length:
            self.close()
            raise AgentFault("malformed-action", f"unexpected answer {message!r:.200} to {during}")
        return message

    def _receive(self) -> list[Any]:
        try:
            data = self._conn.recv_bytes(MAX_MESSAGE_BYTES)
        except (EOFError, ConnectionResetError):
            raise self._died() from None
        except OSError as error:  # longer than MAX_MESSAGE_BYTES
            self.close()
            raise AgentFault("malformed-action", f"cannot read the agent's answer: {error}") from None
        try:
            message = json.loads(data)
        except (ValueError, UnicodeDecodeError):
            message = None
        if not isinstance(message, list) or not message or not isinstance(message[0], str):
            self.close()
            raise AgentFault("malformed-action", f"the agent's answer is not a message: {data[:200]!r}")
        return message

    def _died(self, report: Any = None) -> AgentFault:
        """The fault of an agent process that ended unasked, from S's report (or S's own exit code)."""
        if not isinstance(report, dict):
            self._process.join(timeout=5)
            code = self._process.exitcode
            report = {"code": code, "signal": None, "maxrss_kb": 0, "output": ""}
            if code is not None and code < 0:
                report = {**report, "code": None, "signal": signal.Signals(-code).name}
        self.close()
        how = (
            f"killed by signal {report.get('signal')}"
            if report.get("signal")
            else f"exited with code {report.get('code')}"
        )
        peak_mb = float(report.get("maxrss_kb") or 0) / 1024
        detail = f"agent process {how} (peak memory {peak_mb:.0f} MB)"
        output = str(report.get("output") or "")
        if output:
            detail += f"; last output:\n{output}"
        near_cap = self.memory_mb is not None and peak_mb >= MEMORY_FAULT_FRACTION * self.memory_mb
        return AgentFault("memory" if near_cap else "crash", detail)

    def close(self) -> None:
        """Stop the agent process and everything it started."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._process.is_alive():
                with contextlib.suppress(OSError):
                    self._conn.send(("close",))
                self._process.join(timeout=1.0)
        finally:
            for kill in (lambda: os.killpg(self._process.pid, signal.SIGKILL), self._process.kill):
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    kill()
            self._process.join(timeout=5)
            self._conn.close()
