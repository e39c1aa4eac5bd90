"""Control groups of agent process trees: the kernel's own accounting and limits of a whole tree.

:func:`agent_cgroup` creates, below the calling process's own control groups, one group per agent for each
of three controllers, and the environment moves the agent's supervisor into them before the supervisor
starts anything (every later process of the agent inherits them, and no process can leave them: the agent
has no capability in the host's namespaces):

* **cpu** (cgroup v1 ``cpuacct.usage``, or cgroup v2 ``cpu.stat`` ``usage_usec``): the CPU time of every
  task that was ever in the group, threads and children included, also children the kernel reaped itself
  (``SIGCHLD`` ignored) and children that exited mid-decision. The counter only grows, so a measured CPU
  time is never negative.
* **memory** (v1 ``memory.limit_in_bytes`` and ``memory.memsw.limit_in_bytes`` where swap is accounted,
  or v2 ``memory.max`` and ``memory.swap.max``): one cap for the whole tree, shared memory, ``memfd``
  files and the scratch tmpfs included; past it the kernel's OOM killer ends a process of the tree, and
  the group's OOM count (v1 ``memory.oom_control``, v2 ``memory.events``) says so.
* **pids** (v1 or v2 ``pids.max``): at most :data:`PIDS_MAX` processes and threads in the tree at once.

A controller that cannot be used (no cgroup file system, not writable, not delegated: a non-root user
without cgroup delegation) is left out and :attr:`AgentCgroup.level` says which ones are in force; the
environment then falls back on the per-process measures of :mod:`leaderboard.isolation` (``/proc``
accounting of the process tree, ``RLIMIT_AS`` per process, no process limit).
"""

from __future__ import annotations

import contextlib
import os
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["CGROUPS_ENV", "PIDS_MAX", "PREFIX", "AgentCgroup", "agent_cgroup"]

#: Processes and threads an agent's tree may hold at once (``pids.max``); numba, BLAS and a multiprocessing
#: pool of a few workers fit in easily.
PIDS_MAX = 256
#: Environment variable: "0" disables control groups (the per-process fallback is used then).
CGROUPS_ENV = "CCSBENCH_CGROUPS"
#: The name prefix of the groups ccsbench creates.
PREFIX = "ccsbench-agent-"
_V1 = {"cpu": "cpuacct", "memory": "memory", "pids": "pids"}


def _mounts() -> tuple[dict[str, Path], Path | None]:
    """(v1 controller -> mount point, the v2 mount point or None) from ``/proc/self/mounts``."""
    v1: dict[str, Path] = {}
    v2 = None
    with contextlib.suppress(OSError), open("/proc/self/mounts") as handle:
        for line in handle:
            parts = line.split()
            if len(parts) < 4:
                continue
            if parts[2] == "cgroup2" and v2 is None:
                v2 = Path(parts[1])
            elif parts[2] == "cgroup":
                for option in parts[3].split(","):
                    if option in _V1.values():
                        v1.setdefault(option, Path(parts[1]))
    return v1, v2


def _own_groups() -> tuple[dict[str, str], str | None]:
    """(v1 controller -> this process's group path, its v2 group path or None) from /proc/self/cgroup."""
    v1: dict[str, str] = {}
    v2 = None
    with contextlib.suppress(OSError), open("/proc/self/cgroup") as handle:
        for line in handle:
            number, controllers, path = line.rstrip("\n").split(":", 2)
            if number == "0" and not controllers:
                v2 = path
            for controller in controllers.split(","):
                v1[controller] = path
    return v1, v2


def _read(path: Path) -> str:
    with open(path) as handle:
        return handle.read()


def _write(path: Path, text: str) -> None:
    with open(path, "w") as handle:
        handle.write(text)


@dataclass
class AgentCgroup:
    """One agent's control groups (see the module docstring); ``dirs`` maps cpu/memory/pids to a group
    directory and its version (1 or 2)."""

    dirs: dict[str, tuple[Path, int]] = field(default_factory=dict)
    unavailable: dict[str, str] = field(default_factory=dict)  # controller -> why it is not in force
    memory_bytes: int | None = None
    final_cpu: float | None = None  # the CPU counter's last value, read when the groups were removed

    @property
    def level(self) -> str:
        """What is in force, for the store and the reports: e.g. ``cgroups: cpu v1, memory v1 (1024 MB
        for the tree), pids v1 (256)``, or ``cgroups: none (...)``."""
        parts = []
        for controller in ("cpu", "memory", "pids"):
            if controller in self.dirs:
                text = f"{controller} v{self.dirs[controller][1]}"
                if controller == "memory" and self.memory_bytes is not None:
                    text += f" ({self.memory_bytes >> 20} MB for the tree)"
                if controller == "pids":
                    text += f" ({PIDS_MAX})"
                parts.append(text)
        if not parts:
            why = "; ".join(sorted(set(self.unavailable.values()))) or "disabled"
            return f"cgroups: none ({why})"
        missing = [c for c in ("cpu", "memory", "pids") if c not in self.dirs]
        return "cgroups: " + ", ".join(parts) + (f"; not in force: {', '.join(missing)}" if missing else "")

    def add(self, pid: int) -> None:
        """Move process ``pid`` (not yet started anything) into every group."""
        for directory, _ in self.dirs.values():
            _write(directory / "cgroup.procs", str(pid))

    def cpu_seconds(self) -> float | None:
        """CPU seconds of every task ever in the group (None without the cpu group; after
        :meth:`remove`, the last value)."""
        if "cpu" not in self.dirs:
            return self.final_cpu
        directory, version = self.dirs["cpu"]
        try:
            if version == 1:
                return int(_read(directory / "cpuacct.usage")) / 1e9
            for line in _read(directory / "cpu.stat").splitlines():
                key, _, value = line.partition(" ")
                if key == "usage_usec":
                    return int(value) / 1e6
        except (OSError, ValueError):
            return None
        return None

    def memory_peak_bytes(self) -> int | None:
        """The tree's peak memory (v1 ``max_usage_in_bytes``, v2 ``memory.peak``), None if unknown."""
        if "memory" not in self.dirs:
            return None
        directory, version = self.dirs["memory"]
        name = "memory.max_usage_in_bytes" if version == 1 else "memory.peak"
        with contextlib.suppress(OSError, ValueError):
            return int(_read(directory / name))
        return None

    def oom_kills(self) -> int:
        """How many processes of the tree the kernel's OOM killer ended at the group's memory cap."""
        if "memory" not in self.dirs:
            return 0
        directory, version = self.dirs["memory"]
        name = "memory.oom_control" if version == 1 else "memory.events"
        with contextlib.suppress(OSError, ValueError):
            for line in _read(directory / name).splitlines():
                key, _, value = line.partition(" ")
                if key == "oom_kill":
                    return int(value)
        return 0

    def remove(self) -> None:
        """Kill whatever is left in the groups, then remove them (the CPU counter's last value is kept)."""
        if "cpu" in self.dirs:
            self.final_cpu = self.cpu_seconds()
        for directory, _ in self.dirs.values():
            for _ in range(100):
                try:
                    pids = [int(p) for p in _read(directory / "cgroup.procs").split()]
                except OSError:
                    break
                for pid in pids:
                    with contextlib.suppress(OSError):
                        os.kill(pid, signal.SIGKILL)
                try:
                    os.rmdir(directory)
                    break
                except FileNotFoundError:
                    break
                except OSError:
                    time.sleep(0.01)  # the killed tasks leave the group a moment later
        self.dirs.clear()


_COUNTER = 0


def _parent(
    controller: str,
    v1_mounts: dict[str, Path],
    v2: Path | None,
    own1: dict[str, str],
    own2: str | None,
    versions: tuple[int, ...] = (1, 2),
) -> tuple[Path, int] | str:
    """The directory below which this process may create ``controller``'s group, trying the cgroup
    ``versions`` in order, or why it cannot."""
    name = _V1[controller]
    why = []
    for version in versions:
        if version == 1 and name in v1_mounts and name in own1:
            return v1_mounts[name] / own1[name].lstrip("/"), 1
        if version == 2 and v2 is not None and own2 is not None:
            base = v2 / own2.lstrip("/")
            if controller == "cpu":
                return base, 2  # cpu.stat's usage is kept for every v2 group, no controller needed
            with contextlib.suppress(OSError):
                if controller in _read(base / "cgroup.subtree_control").split():
                    return base, 2
            why.append(f"cgroup v2 {controller} controller not delegated to {base}")
    return "; ".join(why) or f"no cgroup file system for {controller}"


def agent_cgroup(memory_mb: int | None, versions: tuple[int, ...] = (1, 2)) -> AgentCgroup:
    """New groups for one agent below this process's own (see the module docstring); a controller that
    cannot be used is recorded in :attr:`AgentCgroup.unavailable`, never an error. ``versions``: the
    cgroup versions tried for each controller, in order (where a machine mounts both hierarchies, v1
    holds the controllers and v2 only the CPU counter)."""
    if not versions or any(v not in (1, 2) for v in versions):
        raise ValueError(f"versions: expected cgroup versions 1 and/or 2, got {versions!r}")
    global _COUNTER
    group = AgentCgroup(memory_bytes=None if memory_mb is None else int(memory_mb) << 20)
    if os.environ.get(CGROUPS_ENV, "1") == "0":
        group.unavailable = dict.fromkeys(_V1, f"disabled ({CGROUPS_ENV}=0)")
        return group
    v1_mounts, v2 = _mounts()
    own1, own2 = _own_groups()
    _COUNTER += 1
    name = f"{PREFIX}{os.getpid()}-{_COUNTER}"
    for controller in _V1:
        parent = _parent(controller, v1_mounts, v2, own1, own2, versions)
        if isinstance(parent, str):
            group.unavailable[controller] = parent
            continue
        base, version = parent
        directory = base / name
        try:
            directory.mkdir()
        except OSError as error:
            group.unavailable[controller] = f"cannot create a group in {base}: {error.strerror}"
            continue
        group.dirs[controller] = (directory, version)
        try:
            _limit(controller, directory, version, group.memory_bytes)
        except OSError as error:
            group.unavailable[controller] = f"cannot set the limit in {directory}: {error.strerror}"
            del group.dirs[controller]
            with contextlib.suppress(OSError):
                directory.rmdir()
    return group


def _limit(controller: str, directory: Path, version: int, memory_bytes: int | None) -> None:
    if controller == "pids":
        _write(directory / "pids.max", str(PIDS_MAX))
    elif controller == "memory" and memory_bytes is not None:
        if version == 1:
            _write(directory / "memory.limit_in_bytes", str(memory_bytes))
            if (directory / "memory.memsw.limit_in_bytes").exists():
                _write(directory / "memory.memsw.limit_in_bytes", str(memory_bytes))
        else:
            _write(directory / "memory.max", str(memory_bytes))
            if (directory / "memory.swap.max").exists():
                _write(directory / "memory.swap.max", "0")
