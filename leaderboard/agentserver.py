"""The agent server: a sandboxed process that forks one sandboxed process tree per agent.

Process layout (one server per environment worker; started by :class:`leaderboard.isolation.AgentServer`
with a clean environment and no file descriptor but its control socket)::

    P  server, outside the sandbox: imports ccsbench's core, warms its numba kernels and imports the
       evaluator's trusted preload modules (e.g. cvxpy); never imports a solver plugin
    └─ Z  the sandboxed server: enters the sandbox (``leaderboard.sandbox``; run as root, P writes the
       maps of Z's user namespace: root and the agents' unprivileged uid), then forks, per request:
         └─ S  supervisor: own session; the agents' unprivileged uid when run as root (no supplementary
              group); a new mount namespace with private scratch; keeps the last bytes of
              the agent's output; reports how the agent ended (exit code or signal, peak memory, output)
              └─ I  init of a new PID namespace: reaps everything the agent starts; when I ends, the kernel
                    kills every process left in the namespace (no child can outlive its episode)
                   └─ A  the agent: only its socket and stdout/stderr open, no capability, address-space cap
                         (``RLIMIT_AS``); imports the one plugin of its solver, builds the agent and answers
                         act/observe requests (or, in ``describe`` mode, lists the plugin's solvers)

Plugin code runs only in A, which is forked from a server that never ran plugin code, so no plugin can
change the server, another plugin or a later episode, and whatever a plugin reads at import time it reads
inside the sandbox. Control messages (JSON, one per SEQPACKET datagram) come only from the environment
worker; the answer to ``spawn`` carries S's pid and the environment's ends of two new socket pairs: the
agent's socket (A's end; A and everything it starts may write to it) and the supervisor's report channel
(S's end, closed in I before A exists: no plugin code can write to it). Only the report channel names how
the agent ended and infrastructure faults (``environment-error``); the environment reads fault kinds from
the agent's socket only among the solver's own (:data:`AGENT_FAULT_KINDS`).

The agent protocol on that socket is one-way trusted: the environment sends pickled requests; the agent
answers with JSON (size-capped), decoded by the environment into the POMDP's action types. Nothing the
agent sends is ever unpickled.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import select
import signal
import socket
import traceback
from importlib import metadata
from multiprocessing.connection import Connection
from typing import Any

from ccsbench_core import kernels
from leaderboard import sandbox

__all__ = [
    "AGENT_FAULT_KINDS",
    "CONTROL_BYTES",
    "OUTPUT_TAIL_BYTES",
    "PluginBrokenError",
    "describe_plugins",
    "main",
    "start",
    "supervisor_main",
]

#: Bytes of the agent's combined stdout/stderr kept for the fault detail (the rest is discarded).
OUTPUT_TAIL_BYTES = 8 * 1024
#: Largest control message (bytes).
CONTROL_BYTES = 1 << 20
#: The fault kinds the agent process itself reports on its socket; the environment takes no other kind from
#: there (infrastructure faults and ``plugin-broken`` are named only by the supervisor and the environment).
AGENT_FAULT_KINDS = ("factory-error", "act-error", "observe-error", "memory", "malformed-action", "crash")

# ---------------------------------------------------------------------------------------------------------
# the server: P and Z


def start(control_fd: int, init: dict[str, Any]) -> None:
    """The server's entry (:func:`leaderboard.sitehooks.start_hookless`): ``control_fd`` is its end of the
    control socket (SEQPACKET)."""
    main(socket.socket(fileno=control_fd), init)


def main(control: socket.socket, init: dict[str, Any]) -> None:
    """P: prepare everything trusted, then fork Z into the sandbox and wait for it."""
    sandbox.set_parent_death_signal()
    try:
        import leaderboard.warm  # noqa: F401 - ccsbench's core with its numba kernels compiled

        for module in init.get("preload", []):
            importlib.import_module(module)
        plan = sandbox.plan_sandbox(init["staging"], init.get("hidden", ())) if init["sandbox"] else None
    except BaseException:
        _send_control(control, {"error": traceback.format_exc(limit=20)})
        os._exit(1)
    asked_r, asked_w = os.pipe()  # Z -> P: "my user namespace exists, write its maps"
    mapped_r, mapped_w = os.pipe()  # P -> Z: "written"
    pid = os.fork()  # Z is single-threaded (new user namespaces demand it), P may not be
    if pid == 0:
        os.close(asked_r)
        os.close(mapped_w)
        _sandboxed_server(control, plan, asked_w, mapped_r)
    control.close()
    os.close(asked_w)
    os.close(mapped_r)
    if plan is not None and plan.agent_id is not None and os.read(asked_r, 1):
        with contextlib.suppress(OSError):  # on failure Z finds itself unmapped and reports it
            sandbox.write_identity_maps(pid, plan.agent_id)
        with contextlib.suppress(BrokenPipeError):  # Z ended meanwhile: its end reports why
            os.write(mapped_w, b"m")
    os.close(asked_r)
    os.close(mapped_w)
    _, status = os.waitpid(pid, 0)
    os._exit(os.waitstatus_to_exitcode(status) if os.WIFEXITED(status) else 1)


def _await_maps(asked_w: int, mapped_r: int) -> None:
    """Z: ask P for the identity maps of Z's new user namespace and wait until P wrote them."""
    os.write(asked_w, b"a")
    if os.read(mapped_r, 1) != b"m":
        raise OSError(0, "the server outside the sandbox ended before it wrote the identity maps")


def _sandboxed_server(
    control: socket.socket, plan: sandbox.SandboxPlan | None, asked_w: int, mapped_r: int
) -> None:
    """Z: enter the sandbox, report, then serve ``spawn`` requests until the control socket closes;
    ``asked_w`` and ``mapped_r``: the pipes of :func:`_await_maps`, closed once the sandbox is entered."""
    try:
        sandbox.set_parent_death_signal()
        if plan is None:
            description = "none: disabled"
        else:
            description = sandbox.enter_sandbox(plan, lambda: _await_maps(asked_w, mapped_r))
        os.close(asked_w)  # P stops waiting for a request of maps
        os.close(mapped_r)
    except BaseException as error:
        _send_control(control, {"error": f"{type(error).__name__}: {error}"})
        os._exit(1)
    signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # supervisors are reaped by the kernel
    _send_control(control, {"ready": description})
    while True:
        try:
            data = control.recv(CONTROL_BYTES)
        except OSError:
            os._exit(0)
        if not data:
            os._exit(0)
        request = json.loads(data)
        if request.get("op") != "spawn":
            os._exit(0)
        env_end, agent_end = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        report_env, report_end = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        pid = os.fork()
        if pid == 0:
            control.close()
            env_end.close()
            report_env.close()
            signal.signal(signal.SIGCHLD, signal.SIG_DFL)
            supervisor_main(
                Connection(agent_end.detach()),
                request["setup"],
                sandboxed=plan is not None,
                report=Connection(report_end.detach()),
            )
        agent_end.close()
        report_end.close()
        try:
            fds = [env_end.fileno(), report_env.fileno()]
            socket.send_fds(control, [json.dumps({"pid": pid}).encode()], fds)
        finally:
            env_end.close()
            report_env.close()


def _send_control(control: socket.socket, message: dict[str, Any]) -> None:
    with contextlib.suppress(OSError):
        control.send(json.dumps(message).encode()[:CONTROL_BYTES])


# ---------------------------------------------------------------------------------------------------------
# one agent: S -> I -> A


def supervisor_main(conn: Connection, setup: dict[str, Any], sandboxed: bool, report: Connection) -> None:
    """S: see the module docstring; ``conn`` is the agent's socket, ``report`` the supervisor's report
    channel (never inherited by I or A); never returns."""
    try:
        os.setsid()  # own session and process group: the environment kills S, I and A together
        sandbox.set_parent_death_signal()
        if sandboxed:
            sandbox.enter_agent_namespaces()
            sandbox.set_parent_death_signal()  # a change of uid cleared it
    except BaseException as error:
        _send(report, ["error", "environment-error", f"agent sandbox setup failed: {error}"])
        os._exit(0)
    if setup.get("await_start"):  # the environment first moves S into the agent's control groups
        try:
            if report.recv_bytes(64) != b"start":
                os._exit(0)
        except (EOFError, OSError):
            os._exit(0)
    output_r, output_w = os.pipe()
    status_r, status_w = os.pipe()
    pid = os.fork()
    if pid == 0:
        report.close()  # the report channel stays the supervisor's alone
        os.close(output_r)
        os.close(status_r)
        _init_main(conn, setup, output_w, status_w, sandboxed)
    conn.close()
    os.close(output_w)
    os.close(status_w)
    tail, init_status, rusage = _capture(output_r, pid)
    raw = os.read(status_r, 64).decode()  # A's wait status as I saw it; empty if I itself was killed
    _send(report, ["exit", _describe_status(int(raw) if raw else init_status, rusage.ru_maxrss, tail)])
    os._exit(0)


def _capture(output_r: int, pid: int) -> tuple[str, int, Any]:
    """Read the agent's output until I ends, keeping the last OUTPUT_TAIL_BYTES; reap I and return
    (output tail, I's wait status, I's resource usage including the agent's)."""
    tail = bytearray()
    pidfd = os.pidfd_open(pid)
    while True:
        ready, _, _ = select.select([output_r, pidfd], [], [])
        if output_r in ready:
            chunk = os.read(output_r, 65536)
            if not chunk:
                break
            tail = (tail + chunk)[-OUTPUT_TAIL_BYTES:]
        if pidfd in ready:
            break
    while select.select([output_r], [], [], 0)[0]:  # what is left in the pipe after I ended
        chunk = os.read(output_r, 65536)
        if not chunk:
            break
        tail = (tail + chunk)[-OUTPUT_TAIL_BYTES:]
    _, status, rusage = os.wait4(pid, 0)
    return tail.decode(errors="replace"), status, rusage


def _describe_status(status: int, maxrss_kb: int, tail: str) -> dict[str, Any]:
    report: dict[str, Any] = {"code": None, "signal": None, "maxrss_kb": int(maxrss_kb), "output": tail}
    if os.WIFSIGNALED(status):
        number = os.WTERMSIG(status)
        report["signal"] = signal.Signals(number).name if number in signal.valid_signals() else str(number)
    else:
        report["code"] = os.waitstatus_to_exitcode(status)
    return report


def _init_main(
    conn: Connection, setup: dict[str, Any], output_w: int, status_w: int, sandboxed: bool
) -> None:
    """I: pid 1 of the agent's PID namespace; starts A and reaps every process until A ends."""
    try:
        sandbox.set_parent_death_signal()
        # the kernel's OOM killer, at the memory cap of the agent's control group, ends I or the agent (or
        # one of its children), never the supervisor that reports it
        with contextlib.suppress(OSError), open("/proc/self/oom_score_adj", "w") as handle:
            handle.write("1000")
        if sandboxed:
            sandbox.mount_private_proc()
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)
        os.dup2(output_w, 1)
        os.dup2(output_w, 2)
        os.close(output_w)
        os.close(devnull)
        agent = os.fork()
        if agent == 0:
            os.close(status_w)
            _agent_process(conn, setup, sandboxed)
        conn.close()
        while True:  # reap orphans re-parented to us until the agent itself ends
            pid, status = os.waitpid(-1, 0)
            if pid == agent:
                break
        os.write(status_w, str(status).encode())
    finally:
        os._exit(0)


_RESERVE: bytearray | None = None


def _agent_process(conn: Connection, setup: dict[str, Any], sandboxed: bool) -> None:
    """A: lock the sandbox, cap the memory, build the agent and serve requests; never returns."""
    global _RESERVE
    try:
        sandbox.set_parent_death_signal()
        sandbox.close_other_descriptors([conn.fileno()])
        if sandboxed:
            sandbox.drop_capabilities()
        os.environ.clear()
        os.environ.update(sandbox.environment())
        _agent_numba_cache()
        _COMPILED.append(kernels.watch_compilations())
        import faulthandler

        faulthandler.enable(file=2, all_threads=True)  # a segfault leaves its traceback in the capture
        if setup.get("memory_mb") is not None:
            import resource

            limit = int(setup["memory_mb"]) * 1024 * 1024
            resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        _RESERVE = bytearray(1 << 20)  # freed on MemoryError so that the fault can still be reported
        if setup.get("mode") == "describe":
            _send(conn, ["catalog", describe_plugins(setup)])
        else:
            _serve(conn, setup)
    except BaseException as error:  # anything escaping _serve is a fault of the agent's own making
        _send(conn, ["error", _error_kind(error, "crash"), _describe(error)])
    finally:
        os._exit(0)


#: What numba compiled in this agent process after the warm-up (reported with every answer to ``act``).
_COMPILED: list[kernels.Compilations] = []


def _agent_numba_cache() -> None:
    """Every numba kernel (the core's, already in memory, and a plugin's, defined later) caches what it
    compiles from now on in the agent's private scratch space: never in the read-only tree, never where
    another agent could read it."""
    kernels.cache_privately(os.path.join(sandbox.SCRATCH_DIRS[0], "numba-cache"))


class PluginBrokenError(Exception):
    """The solver's plugin failed to load inside the agent's sandbox. The agent reports it as a
    ``factory-error`` (the solver's fault): only the environment names ``plugin-broken``, from the sandboxed
    catalog, before the agent is started (a plugin that described itself but fails to load for its agent
    cannot erase its episodes that way)."""


def _load_plugin(setup: dict[str, Any]) -> Any:
    """A registry holding only the plugin named by ``setup["plugin"]`` (an entry point or a module)."""
    from ccsbench_core.plugins import ENTRY_POINT_GROUP, PluginSource, discover

    plugin = setup["plugin"]
    if plugin.get("module"):
        module = plugin["module"]
        return discover([PluginSource(module, lambda: importlib.import_module(module))], entry_points=False)
    group = plugin.get("group", ENTRY_POINT_GROUP)
    for entry_point in metadata.entry_points(group=group):
        if entry_point.name == plugin["name"] and entry_point.value == plugin["value"]:
            return discover([PluginSource.from_entry_point(entry_point)], entry_points=False)
    raise PluginBrokenError(f"entry point {plugin['name']} = {plugin['value']} not found in the sandbox")


def describe_plugins(setup: dict[str, Any]) -> dict[str, Any]:
    """The solvers of one plugin as JSON: names, versions, descriptions and declared parameters."""
    registry = _load_plugin(setup)
    solvers = []
    for entry in registry.entries:
        spec = entry.spec
        solvers.append(
            {
                "name": spec.name,
                "version": str(spec.version),
                "description": str(spec.description),
                "parameters": {name: _parameter_json(p) for name, p in spec.parameters.items()},
                "problems": str(spec.problems),
            }
        )
    broken = [{"error": b.error, "traceback": b.traceback} for b in registry.broken]
    return {"solvers": solvers, "broken": broken}


def _parameter_json(parameter: Any) -> dict[str, Any]:
    from ccsbench_core.simulate import to_jsonable

    return {
        "kind": getattr(parameter.kind, "__name__", str(parameter.kind)),
        "default": to_jsonable(parameter.default),
        "doc": str(parameter.doc),
        "low": parameter.low,
        "high": parameter.high,
        "choices": to_jsonable(list(parameter.choices)) if parameter.choices is not None else None,
    }


def _build_agent(setup: dict[str, Any]) -> Any:
    import numpy as np

    from ccsbench_core.agent import Budget
    from ccsbench_core.ccs import CCSConfig, SpillpointPOMDP

    registry = _load_plugin(setup)
    try:
        spec = registry.spec(setup["solver_name"])
    except ValueError as error:
        if registry.broken:
            broken = "; ".join(f"{b.name}: {b.error}" for b in registry.broken)
            raise PluginBrokenError(f"{error}; broken plugins in the agent process: {broken}") from None
        raise
    pomdp = SpillpointPOMDP(CCSConfig.preset(setup["config_name"]))
    rng = np.random.default_rng(int(setup["seed"]))  # as EpisodeSeeds.agent_rng: the integer, nothing else
    return spec.build(pomdp, setup["overrides"], Budget.from_dict(setup["budget"]), rng)


def _error_kind(error: BaseException, default: str) -> str:
    return "memory" if isinstance(error, MemoryError) else default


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


def _serve(conn: Connection, setup: dict[str, Any]) -> None:
    from ccsbench_core.simulate import to_jsonable

    try:
        agent = _build_agent(setup)
    except BaseException as error:
        _send(conn, ["error", _error_kind(error, "factory-error"), _describe(error)])
        return
    _send(conn, ["ready"])
    while True:
        try:
            message = conn.recv()
        except EOFError:
            return
        if message[0] == "close":
            return
        try:
            if message[0] == "act":
                action = agent.act()
            else:
                agent.observe(message[1], message[2])
        except BaseException as error:
            kind = "act-error" if message[0] == "act" else "observe-error"
            _send(conn, ["error", _error_kind(error, kind), _describe(error)])
            return
        if message[0] != "act":
            _send(conn, ["observed"])
            continue
        try:
            info = dict(agent.info)  # the solver's code: a failure here is its act() failing
        except BaseException as error:
            _send(conn, ["error", _error_kind(error, "act-error"), "agent.info: " + _describe(error)])
            return
        try:
            compiled = _COMPILED[0].kernels if _COMPILED else []
            text = json.dumps(["action", to_jsonable(action), to_jsonable(info), compiled])
        except Exception as error:
            _send(conn, ["error", "malformed-action", f"act() returned {type(action).__name__}: {error}"])
            return
        conn.send_bytes(text.encode())
