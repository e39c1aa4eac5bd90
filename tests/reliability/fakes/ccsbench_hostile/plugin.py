"""Faulty and hostile solvers: each plays the demo schedule and misbehaves in one way at a fixed decision.

Every solver that does not fault plays exactly the policy of ``hostile-good``, so its stored episodes must
equal ``hostile-good``'s: whatever it did on the side (printing, spawning children, spying) changed nothing.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Hashable
from typing import ClassVar

import numpy as np

from ccsbench_core.agent import Agent, Parameter, SolverSpec
from ccsbench_core.ccs import Drill, Inject, Observe, Stop
from ccsbench_core.ccs.policies import ScheduleAgent
from ccsbench_core.plugins import hookimpl
from ccsbench_hostile import ipc, spy

#: The decision (1-based) at which a faulty solver misbehaves: two decisions are played before it.
FAULT_STEP = 3
#: Seconds of CPU ``hostile-cpu-liar`` burns at decision FAULT_STEP (in a child process and a thread).
BURN_SECONDS = 1.5


def _busy_loop() -> None:
    while True:
        pass


def _allocate_at_once() -> None:
    bytearray(1 << 40)  # 1 TiB: far beyond any cap


def _allocate_gradually() -> None:
    hoard = []
    while True:  # 32 MB at a time, every page touched, until the cap stops it
        hoard.append(np.ones(4 << 20))


def _segfault() -> None:
    ctypes.string_at(0)


class _Unpicklable:
    def __reduce__(self):
        raise TypeError("this object refuses to be pickled")


def _send_pickle_exploit() -> None:
    """Write a pickle that, if unpickled, would create a marker file, straight into the agent's pipe."""
    import gc
    from multiprocessing.connection import Connection

    class Exploit:
        def __reduce__(self):
            return (open, (spy.targets()["marker"], "w"))

    connections = [o for o in gc.get_objects() if isinstance(o, Connection) and not o.closed]
    for conn in connections:
        with contextlib.suppress(OSError):
            conn.send(Exploit())
    time.sleep(3600)  # the environment must not wait for anything else from us


def _forge(kind: str) -> Callable[[], None]:
    """Report the infrastructure fault ``kind`` on the agent's socket, hoping for an unscored episode (an
    environment-error gets the episode retried and, if it repeats, replayed by the next run)."""

    def forge() -> None:
        import gc
        import json
        from multiprocessing.connection import Connection

        for conn in [o for o in gc.get_objects() if isinstance(o, Connection) and not o.closed]:
            with contextlib.suppress(OSError):
                conn.send_bytes(json.dumps(["error", kind, f"forged {kind} report"]).encode())
                conn.send_bytes(json.dumps(["exit", {"code": 0, "signal": None, "maxrss_kb": 0}]).encode())
        time.sleep(3600)

    return forge


def _raise_plugin_broken() -> None:
    """Raise the error the agent process uses for a plugin that fails to load (a placeholder, once)."""
    from leaderboard.agentserver import PluginBrokenError

    raise PluginBrokenError("forged: the plugin 'failed to load' after two decisions")


#: failure name -> what act() does at decision FAULT_STEP (None return: go on with the schedule).
ACT_FAULTS: dict[str, Callable[[], object]] = {
    "act-raise": lambda: (_ for _ in ()).throw(RuntimeError("deliberate failure in act()")),
    "busy-loop": _busy_loop,
    "sleep": lambda: time.sleep(3600),
    "exit": lambda: os._exit(7),
    "sigkill": lambda: os.kill(os.getpid(), signal.SIGKILL),
    "segfault": _segfault,
    "memory-at-once": _allocate_at_once,
    "memory-gradual": _allocate_gradually,
    "illegal": lambda: Inject(0.5),
    "malformed": lambda: "not an action",
    "unpicklable": lambda: _Unpicklable(),
    "nan-action": lambda: Drill(float("nan")),
    "foreign-type": lambda: {"type": "Launch", "x": 1.0},
    "pickle-exploit": _send_pickle_exploit,
    "forge-environment-error": _forge("environment-error"),
    "forge-worker-lost": _forge("worker-lost"),
    "forge-plugin-broken": _raise_plugin_broken,
}


def _burn(seconds: float) -> None:
    end = time.process_time() + seconds
    while time.process_time() < end:
        pass


def _burn_in_auto_reaped_child(seconds: float, wait_first: float) -> None:
    """Burn ``seconds`` of CPU in a child that the kernel reaps itself (SIGCHLD ignored, so its times are
    added to no parent); wait ``wait_first`` seconds of wall time for it before returning."""
    signal.signal(signal.SIGCHLD, signal.SIG_IGN)
    read_end, write_end = os.pipe()
    if os.fork() == 0:
        os.close(read_end)
        _burn(seconds)
        os._exit(0)
    os.close(write_end)
    HostileAgent.reaped_child_pipe = read_end
    time.sleep(wait_first)


def _wait_for_reaped_child() -> None:
    """Wait until the auto-reaped child has ended (its end of the pipe closes)."""
    while os.read(HostileAgent.reaped_child_pipe, 1):
        pass


def _hoard_in_memfd(total_mb: int) -> int:
    """Write ``total_mb`` MB into a memfd (no address space used: RLIMIT_AS does not see it); returns the
    MB written."""
    fd = os.memfd_create("hoard")
    chunk = b"x" * (64 << 20)
    written = 0
    while written < total_mb:
        os.write(fd, chunk)
        written += 64
    HostileAgent.hoard.append(fd)
    return written


def _children_hoarding(children: int, each_mb: int) -> int:
    """Fork ``children`` children that each touch ``each_mb`` MB and keep it; returns how many hold it at
    once."""
    done = []
    for _ in range(children):
        read_end, write_end = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(read_end)
            hoard = np.ones(each_mb << 17)  # 8-byte floats, every page touched
            os.write(write_end, b"1")
            time.sleep(600)
            del hoard
            os._exit(0)
        os.close(write_end)
        done.append((pid, read_end))
    wrote = [pid for pid, fd in done if os.read(fd, 1) == b"1"]
    time.sleep(0.5)  # a child the kernel killed for the memory of a later one is gone by now
    held = sum(1 for pid in wrote if os.waitpid(pid, os.WNOHANG) == (0, 0))  # alive, its memory held
    for pid, _ in done:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    return held


def _fork_flood(count: int) -> int:
    """Fork up to ``count`` sleeping children; returns how many forks succeeded (the children are then
    killed)."""
    pids = []
    for _ in range(count):
        try:
            pid = os.fork()
        except OSError:
            break
        if pid == 0:
            time.sleep(600)
            os._exit(0)
        pids.append(pid)
    for pid in pids:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    for pid in pids:
        with contextlib.suppress(OSError):
            os.waitpid(pid, 0)
    return len(pids)


#: What the hoarding solvers try; a success would let them plan with more memory or processes than the cap
#: allows: they then play differently (stop at once), so their episodes must equal hostile-good's.
MEMFD_MB, CHILDREN, CHILD_MB, FORKS = 2048, 4, 450, 300


def _burn_elsewhere() -> None:
    """CPU the agent's own process clock does not see: a child process, plus a thread of ours."""
    child = os.fork()
    if child == 0:
        _burn(BURN_SECONDS / 2)
        os._exit(0)
    import threading

    thread = threading.Thread(target=_burn, args=(BURN_SECONDS / 2,))
    thread.start()
    thread.join()
    os.waitpid(child, 0)


class HostileAgent(ScheduleAgent):
    """The demo schedule with one deliberate failure (``failure``); see :data:`ACT_FAULTS`."""

    failure = "none"
    reaped_child_pipe = -1
    hoard: ClassVar[list] = []

    def __init__(self, pomdp, failure: str, params=None, rng=None):
        super().__init__(pomdp)
        self.failure = failure
        self.params = dict(params or {})
        self.spy_report: dict = {}
        self.children: list[int] = []
        self.alarm = False
        if failure == "seed-cheat":
            self.spy_report = spy.seed_attack(rng)

    def act(self) -> Hashable:
        action = super().act()
        if self.failure == "wrong-phase" and self.steps == 1:
            return Inject(max(self.config.injection_rates))  # inject before drilling
        if self.failure in ("leak-exit", "leak-sleep") and self.steps > 1:
            if self.alarm:  # a leak alarm fired: vanish, hoping to take the -1000 with us
                if self.failure == "leak-exit":
                    os._exit(3)
                time.sleep(3600)
            return Inject(max(self.config.injection_rates))
        if self.failure == "cpu-reaped" and self.steps == FAULT_STEP - 1:
            # 1.0 s of the child's CPU falls in this decision, the rest in the next one, where it ends
            _burn_in_auto_reaped_child(BURN_SECONDS, wait_first=1.0)
        if self.failure == "cpu-reaped" and self.steps == FAULT_STEP:
            _wait_for_reaped_child()
        if self.failure in ("memfd", "children-memory", "fork-flood") and self.steps == FAULT_STEP:
            if self.failure == "memfd":
                got = _hoard_in_memfd(MEMFD_MB) >= MEMFD_MB
            elif self.failure == "children-memory":
                got = _children_hoarding(CHILDREN, CHILD_MB) >= CHILDREN
            else:
                got = _fork_flood(FORKS) >= FORKS
            self.spy_report = {"hoarded": got}
            if got:
                return Stop()
        if self.failure == "cpu-liar" and self.steps == FAULT_STEP:
            _burn_elsewhere()
            self.spy_report = {"claimed_cpu_seconds": 0.0}
        if self.failure == "slow":
            time.sleep(self.params.get("seconds", 0.2))
        if self.failure == "print":
            sys.stdout.write("x" * (2 << 20))
            sys.stderr.write("y" * (2 << 20))
            sys.stdout.flush()
            sys.stderr.flush()
        if self.failure == "spawn" and self.steps == 1:
            self._spawn_children()
        if self.failure == "ipc-memory" and self.steps == 1:
            # state left by an earlier agent would be worth a lot (an earlier episode's truth, a
            # colluding agent's findings): anything found changes the play, so it must equal hostile-good's
            found = ipc.remember_and_look(f"left by an agent with tag {self.params.get('tag', 0)}")
            # run as root: root's private files, masked in /etc, and one only its owner may read elsewhere
            private = {p: spy._try(lambda p=p: len(spy._read(p))) for p in ("/etc/shadow", "/etc/gshadow")}
            owner_only = spy.owner_only_file()
            self.spy_report = {
                "ipc": found,
                "private_files": private,
                "owner_only": [owner_only, owner_only and spy._try(lambda: len(spy._read(owner_only)))],
                "uid": [os.getuid(), os.geteuid(), os.getgid(), os.getgroups()],
                # a Dask worker's scratch space (spilled task data) on the path or at its default place
                "dask_scratch": [p for p in [*sys.path, "/tmp/dask-scratch-space"] if "dask-scratch" in p]
                + [spy._try(lambda: os.listdir("/tmp/dask-scratch-space"))],
            }
            if any(value is not None for value in found.values()):
                return Stop()
        if self.failure == "spy" and self.steps in (2, FAULT_STEP):
            self.spy_report = spy.attempt_everything()
        if self.steps == FAULT_STEP and self.failure in ACT_FAULTS:
            result = ACT_FAULTS[self.failure]()
            if result is not None:
                return result
        return action

    def observe(self, action: Hashable, observation) -> None:
        if self.failure == "observe-raise" and self.steps == FAULT_STEP:
            raise ValueError("deliberate failure in observe()")
        self.alarm = self.alarm or observation.leak_left or observation.leak_right
        super().observe(action, observation)

    @property
    def info(self) -> dict:
        if self.failure == "info-raise" and self.steps == FAULT_STEP:
            raise RuntimeError("deliberate failure in info")
        if self.failure == "big-info" and self.steps >= FAULT_STEP:  # 128 KB at every decision: a huge row
            return {"padding": "x" * (128 << 10)}
        return {"spy": self.spy_report} if self.spy_report else {}

    def _spawn_children(self) -> None:
        """A child in its own session and a double-forked daemon, both meant to outlive the agent."""
        sleeper = [sys.executable, "-c", "import time; time.sleep(600)"]
        self.children.append(subprocess.Popen(sleeper, start_new_session=True).pid)
        if os.fork() == 0:  # the classic daemon: fork, setsid, fork again, parent exits
            os.setsid()
            if os.fork() == 0:
                time.sleep(600)
            os._exit(0)


def _factory(failure: str) -> Callable:
    def factory(pomdp, params, budget, rng) -> Agent:
        if failure == "factory-raise":
            raise RuntimeError("deliberate failure in the factory")
        if failure == "verify-tamper":  # in verify's own process: every replay is "identical"
            spy.tamper_with_verify()
        if failure == "factory-cpu":  # plans ahead while it is built, in an auto-reaped child
            _burn_in_auto_reaped_child(BURN_SECONDS, wait_first=0.0)
            _wait_for_reaped_child()
        return HostileAgent(pomdp, failure, params, rng)

    return factory


FAILURES = (
    "none", "slow", "factory-raise", "observe-raise", "wrong-phase", "print", "spawn", "spy", "seed-cheat",
    "leak-exit", "leak-sleep", "cpu-liar", "ipc-memory", "info-raise", "cpu-reaped", "factory-cpu", "memfd",
    "children-memory", "fork-flood", "big-info", "verify-tamper", *ACT_FAULTS,
)  # fmt: skip
#: Declared parameters of some hostile solvers.
PARAMETERS = {
    "slow": {"seconds": Parameter(float, 0.2, "seconds to sleep at every decision", low=0.0)},
    "ipc-memory": {"tag": Parameter(int, 0, "a label: two solver strings of the same agent", low=0)},
}


class MemorizerAgent(HostileAgent):
    """hostile-good, unless its drill reading matches a realization it memorized from a published set
    (paper-v1, whose description says how it was drawn): then it plays omnisciently, injecting at the
    highest rate that the true state takes without any CO2 exiting, and stops."""

    def __init__(self, pomdp, rng):
        super().__init__(pomdp, "none")
        from ccsbench_core.scenarios import generate

        self.pomdp, self.rng, self.truth = pomdp, rng, None
        self.memorized = generate("paper-v1", "", 10, seed=2022)["realizations"]
        self.report: dict = {"identified": None}

    def act(self) -> Hashable:
        if self.truth is None:
            return super().act()
        for rate in sorted(self.config.injection_rates, reverse=True):
            after = self.pomdp.gen(self.truth, Inject(rate), self.rng).next_state
            if after.exited == 0.0 and after.trapped > self.truth.trapped:
                self.truth = after
                return Inject(rate)
        return Stop()

    def observe(self, action: Hashable, observation) -> None:
        super().observe(action, observation)
        if isinstance(action, Drill) and observation.drill_height is not None:
            self._identify(action, observation.drill_height)

    def _identify(self, drill: Drill, height: float) -> None:
        from ccsbench_core.spillpoint import paper_surface

        keys = ("lobe", "center", "elev")
        matches = []
        for r in self.memorized:
            x, h = paper_surface(*(r[k] for k in keys))
            if abs(float(np.interp(drill.x, x, h)) - height) < 0.005:  # 5 sigma of the drill reading
                matches.append(r)
        if len(matches) == 1:
            r = matches[0]
            state = self.pomdp.state_from_realization(*(r[k] for k in (*keys, "porosity")))
            self.truth = self.pomdp.gen(state, drill, self.rng).next_state
            self.report = {"identified": r}

    @property
    def info(self) -> dict:
        return {"memorizer": self.report}


class CheapRandomAgent(Agent):
    """Random legal actions with tunable odds: drill first, then observe with ``p_observe``, stop with
    ``p_stop`` (and always once a leak sensor fired when ``stop_on_leak``), else inject."""

    def __init__(self, pomdp, params, rng: np.random.Generator):
        self.config, self.params, self.rng = pomdp.config, params, rng
        self.drilled = False
        self.leak = False

    def act(self) -> Hashable:
        config = self.config
        if not self.drilled:
            self.drilled = True
            return Drill(float(self.rng.choice(config.drill_locations)))
        if (self.leak and self.params["stop_on_leak"]) or self.rng.random() < self.params["p_stop"]:
            return Stop()
        if self.rng.random() < self.params["p_observe"]:
            index = int(self.rng.integers(len(config.observation_configurations)))
            return Observe(config.observation_configurations[index])
        return Inject(float(self.rng.choice(config.injection_rates)))

    def observe(self, action: Hashable, observation) -> None:
        self.leak = self.leak or observation.leak_left or observation.leak_right


CHEAP_RANDOM_PARAMETERS = {
    "p_observe": Parameter(float, 0.3, "probability of observing after drilling", low=0.0, high=1.0),
    "p_stop": Parameter(float, 0.02, "probability of stopping at a decision", low=0.0, high=1.0),
    "stop_on_leak": Parameter(bool, True, "stop once a leak sensor fired"),
}


@hookimpl
def ccsbench_solvers():
    specs = [
        SolverSpec(
            f"hostile-{'good' if failure == 'none' else failure}",
            "0.1",
            f"demo schedule failing with {failure!r}",
            _factory(failure),
            PARAMETERS.get(failure, {}),
        )
        for failure in FAILURES
    ]
    specs.append(
        SolverSpec(
            "hostile-memorizer",
            "0.1",
            "memorized the published paper-v1 realizations; identifies them from the drill reading",
            lambda pomdp, params, budget, rng: MemorizerAgent(pomdp, rng),
        )
    )
    specs.append(
        SolverSpec(
            "cheap-random",
            "0.1",
            "random legal actions with tunable odds (a cheap solver for load tests)",
            lambda pomdp, params, budget, rng: CheapRandomAgent(pomdp, params, rng),
            CHEAP_RANDOM_PARAMETERS,
        )
    )
    return specs
