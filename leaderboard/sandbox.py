"""The agents' sandbox: Linux namespaces that give a process an allowlisted, read-only view of the machine.

:func:`enter_sandbox` puts the calling (single-threaded) process into new user, mount and network
namespaces and replaces its root file system by a tmpfs that holds, read-only, only what Python code needs:

* the system directories ``/usr``, ``/bin``, ``/sbin``, ``/lib*``, ``/etc`` and ``/sys`` (as they exist;
  top-level symlinks are recreated, not followed), with the host's control groups (``/sys/fs/cgroup``)
  masked;
* every directory of the caller's ``sys.path`` except the working directory, and the package directories
  of editable installs (setuptools' ``__editable__`` finders);
* ``/dev/null``, ``/dev/zero``, ``/dev/full``, ``/dev/random``, ``/dev/urandom``; an empty ``/dev/shm``
  as the mount point of each agent's scratch space (``TMPDIR``); the host's ``/proc`` for the server itself
  (the kernel mounts a new PID namespace's ``/proc`` only where a proc file system is fully visible),
  which every agent covers with a ``/proc`` of its own PID namespace before any agent code runs.

Nothing else exists in it: no home directory, no working directory, no other repository, no results
database. Inside the visible directories (system directories excepted), every version-control directory
(``.git``, ``.hg``, ``.svn``), every database file (``*.sqlite``, ``*.sqlite3``, ``*.db`` and their
``-wal``/``-shm``/``-journal`` companions) and every path the caller names (the results
database, scenario-set files, ccsbench's registered scenario data) is masked: it reads as empty. The
network namespace has no interface up: no network at all. The old root is detached (``pivot_root``), so
nothing outside the new root can be reached by any path.

The sandboxed server also has an IPC namespace of its own. Per agent (:func:`enter_agent_namespaces`,
:func:`mount_private_proc`, :func:`drop_capabilities`): new user, mount and IPC namespaces and a new
session keyring (no System V object, POSIX message queue or key of one agent is visible to another, and
the kernel destroys them when the agent's processes end), a private 64 MB tmpfs as ``/dev/shm`` (its
``TMPDIR`` and ``HOME``, new for every agent), a new PID namespace whose ``/proc`` shows only the agent's
own processes, and no capability left, so nothing can be remounted or unmounted. When the caller is root,
every agent runs as the host's ``nobody`` (:data:`UNPRIVILEGED_ID`, no supplementary group): an ordinary
user whatever it does in its own namespaces.

Every failure is an :class:`OSError` naming the call (ctypes on libc); a failure half-way raises
:class:`SandboxError`, and the caller must not run agent code then.
"""

from __future__ import annotations

import contextlib
import csv
import ctypes
import os
import pathlib
import platform
import signal
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from importlib import metadata
from typing import Any

__all__ = [
    "DATABASE_SUFFIXES",
    "DEVICES",
    "ENVIRONMENT_WHITELIST",
    "MASKED_SYSTEM_DIRS",
    "PREFIX_ENTRIES",
    "PRIVATE_SEARCHED",
    "SCRATCH_DIRS",
    "SCRATCH_SIZE",
    "SYSTEM_PATHS",
    "UNPRIVILEGED_ID",
    "VCS_NAMES",
    "SandboxError",
    "SandboxPlan",
    "close_other_descriptors",
    "drop_capabilities",
    "enter_agent_namespaces",
    "enter_sandbox",
    "environment",
    "join_new_session_keyring",
    "make_undumpable",
    "mount_private_proc",
    "plan_sandbox",
    "python_paths",
    "set_parent_death_signal",
    "unowned_entries",
    "write_identity_maps",
]

#: Directories bound read-only as they are (not searched for masks: they hold no results of ours).
SYSTEM_PATHS = ("/usr", "/bin", "/sbin", "/lib", "/lib32", "/lib64", "/libx32", "/etc", "/sys")
#: System directories masked: the host's control groups (their names and counters would show the host's
#: layout and, read by one agent while another runs, be a channel between concurrent agents).
MASKED_SYSTEM_DIRS = ("/sys/fs/cgroup",)
#: Device nodes bound into the sandbox's /dev.
DEVICES = ("null", "zero", "full", "random", "urandom")
#: Names masked wherever they occur in a visible directory.
VCS_NAMES = frozenset({".git", ".hg", ".svn"})
#: File name endings masked wherever they occur in a visible directory.
DATABASE_SUFFIXES = (
    ".sqlite", ".sqlite3", ".db", ".sqlite-wal", ".sqlite-shm", ".sqlite-journal", ".db-wal", ".db-shm",
    ".db-journal",
)  # fmt: skip
#: Each agent's private scratch file system (TMPDIR and HOME) and its size. Not /tmp: Python directories
#: of the host may lie below /tmp (they are shown there read-only).
SCRATCH_DIRS = ("/dev/shm",)
SCRATCH_SIZE = "64m"
#: Environment variables an agent may see (all others are dropped), besides TMPDIR and HOME (scratch).
ENVIRONMENT_WHITELIST = (
    "PATH", "LANG", "LANGUAGE", "LC_ALL", "LC_CTYPE", "LC_NUMERIC", "TZ", "PYTHONHASHSEED",
    "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS",
    "CCSBENCH_TEST_TOKEN",  # a random marker the test suite uses to find leftover processes
)  # fmt: skip

_CLONE_NEWNS, _CLONE_NEWUSER, _CLONE_NEWPID, _CLONE_NEWNET = 0x00020000, 0x10000000, 0x20000000, 0x40000000
_CLONE_NEWIPC = 0x08000000
_MS_RDONLY, _MS_NOSUID, _MS_NODEV, _MS_NOEXEC = 1, 2, 4, 8
_MS_BIND, _MS_REC, _MS_PRIVATE = 4096, 16384, 1 << 18
_MNT_DETACH = 2
_PR_SET_PDEATHSIG, _PR_CAPBSET_DROP, _PR_SET_NO_NEW_PRIVS, _PR_SET_DUMPABLE = 1, 24, 38, 4
_SYS_MOUNT_SETATTR, _AT_FDCWD, _AT_RECURSIVE, _MOUNT_ATTR_RDONLY = 442, -100, 0x8000, 1
_SYS_PIVOT_ROOT = {"x86_64": 155, "aarch64": 41, "ppc64le": 203, "s390x": 217, "riscv64": 41}
_SYS_KEYCTL = {"x86_64": 250, "aarch64": 219, "ppc64le": 271, "s390x": 280, "riscv64": 219}
_KEYCTL_JOIN_SESSION_KEYRING = 1


class SandboxError(RuntimeError):
    """Entering the sandbox failed half-way: agent code must not run in this process."""


def environment(scratch: str = SCRATCH_DIRS[0]) -> dict[str, str]:
    """The environment of sandboxed processes: the whitelisted variables of this one, TMPDIR and HOME."""
    env = {name: os.environ[name] for name in ENVIRONMENT_WHITELIST if name in os.environ}
    return env | {"TMPDIR": scratch, "HOME": scratch}


# ---------------------------------------------------------------------------------------------------------
# Linux primitives (ctypes; every failure is an OSError naming the call)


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


def _read_only_recursive(path: str, read_only: bool = True) -> None:
    libc = _libc()
    libc.syscall.restype = ctypes.c_long
    attr = _MountAttr(_MOUNT_ATTR_RDONLY, 0, 0, 0) if read_only else _MountAttr(0, _MOUNT_ATTR_RDONLY, 0, 0)
    result = libc.syscall(
        _SYS_MOUNT_SETATTR, _AT_FDCWD, path.encode(), _AT_RECURSIVE, ctypes.byref(attr), ctypes.c_size_t(32)
    )
    _check(int(result), f"mount_setattr {path}")


def _pivot_root(new_root: str) -> None:
    """Make ``new_root`` the root and detach the old one (the ``pivot_root(".", ".")`` idiom)."""
    number = _SYS_PIVOT_ROOT.get(platform.machine())
    if number is None:
        raise OSError(0, f"pivot_root: unknown syscall number on {platform.machine()}")
    libc = _libc()
    libc.syscall.restype = ctypes.c_long
    os.chdir(new_root)
    _check(int(libc.syscall(number, b".", b".")), "pivot_root")
    _check(libc.umount2(b".", _MNT_DETACH), "umount2 old root")
    os.chdir("/")


def _write(path: str, text: str) -> None:
    with open(path, "w") as handle:
        handle.write(text)


# ---------------------------------------------------------------------------------------------------------
# what the sandbox shows


#: The host uid and gid of every agent when the leaderboard runs as root (``nobody`` and ``nogroup``): the
#: agent then has no more rights on the host's files and processes than any other user.
UNPRIVILEGED_ID = 65534


@dataclass(frozen=True)
class SandboxPlan:
    """The root a sandboxed process gets: what is bound, what is masked, where the root is built, and the
    host uid of its agents (None: the caller's own)."""

    staging: str  # an empty directory of the host: the new root's tmpfs is mounted on it
    system: tuple[str, ...]  # bound as they are (or recreated as symlinks)
    binds: tuple[str, ...]  # bound read-only at the same path
    masked_dirs: tuple[str, ...] = ()
    masked_files: tuple[str, ...] = ()
    agent_id: int | None = None  # UNPRIVILEGED_ID when the caller is root and every bind is world-readable
    agent_id_note: str = ""  # why agents keep the caller's uid, when the caller is root and they do


def python_paths() -> list[str]:
    """Directories the running Python needs: ``sys.path`` (without the working directory), the package
    directories of setuptools' editable finders, its prefix and the directory of its executable."""
    cwd = os.path.realpath(os.getcwd())
    paths = []
    for entry in sys.path:
        if entry and os.path.isdir(entry) and os.path.realpath(entry) != cwd:
            paths.append(os.path.abspath(entry))
    # the interpreter itself, so that an agent can start Python subprocesses (multiprocessing, say)
    executable = os.path.abspath(sys.executable)
    for path in (
        sys.prefix,
        sys.exec_prefix,
        os.path.dirname(executable),
        os.path.dirname(os.path.realpath(executable)),
    ):
        if os.path.isdir(path):
            paths.append(os.path.abspath(path))
    for name, module in list(sys.modules.items()):
        mapping = getattr(module, "MAPPING", None) if name.startswith("__editable__") else None
        if isinstance(mapping, dict):
            paths += [
                os.path.abspath(p) for p in mapping.values() if isinstance(p, str) and os.path.exists(p)
            ]
    return paths


def _outermost(paths: Iterable[str], covered: Sequence[str]) -> list[str]:
    """``paths`` without duplicates and without those inside another path or inside ``covered``."""
    chosen: list[str] = []
    for path in sorted(set(paths), key=len):
        if not any(path == c or path.startswith(c.rstrip("/") + "/") for c in [*covered, *chosen]):
            chosen.append(path)
    return chosen


#: System directories searched, when the sandbox is built by root, for files and directories that other
#: users may not read (``/etc/shadow``, private keys): masked, so that an agent mapped to root reads no
#: more of them than an unprivileged user would.
PRIVATE_SEARCHED = ("/etc",)


def _private(path: str) -> bool:
    """True for a file or directory (not a symlink) that other users may not read."""
    try:
        mode = os.lstat(path).st_mode
    except OSError:
        return False
    return not (mode & 0o004) and not os.path.islink(path)


def _sensitive(root: str, private: bool = False) -> tuple[list[str], list[str]]:
    """Version-control directories and database files below ``root`` (not following symlinks); with
    ``private``, also what other users may not read."""
    dirs, files = [], []
    for parent, subdirs, names in os.walk(root):
        for name in list(subdirs):
            if name in VCS_NAMES or (private and _private(os.path.join(parent, name))):
                dirs.append(os.path.join(parent, name))
                subdirs.remove(name)
        for name in names:
            path = os.path.join(parent, name)
            if name in VCS_NAMES or name.endswith(DATABASE_SUFFIXES) or (private and _private(path)):
                files.append(path)
    return dirs, files


def plan_sandbox(staging: str, hidden: Iterable[str] = (), extra_paths: Iterable[str] = ()) -> SandboxPlan:
    """The plan of :func:`enter_sandbox` for this Python: see the module docstring.

    ``hidden``: files or directories to mask on top of the version-control directories and databases found
    (nonexistent ones are ignored); ``extra_paths``: more directories to show read-only.
    """
    system = tuple(p for p in SYSTEM_PATHS if os.path.lexists(p))
    binds = _outermost([*python_paths(), *map(os.path.abspath, extra_paths)], system)
    masked_dirs, masked_files = [], []
    as_root = os.geteuid() == 0  # the agent is root mapped into its namespaces: hide root's private files
    searched = [*binds, *(p for p in PRIVATE_SEARCHED if as_root and p in system and not os.path.islink(p))]
    for path in searched:
        dirs, files = _sensitive(path, private=as_root)
        masked_dirs += dirs
        masked_files += files
    masked_dirs += [path for path in MASKED_SYSTEM_DIRS if os.path.isdir(path) and not os.path.islink(path)]
    for path in unowned_entries(binds):
        (masked_dirs if os.path.isdir(path) else masked_files).append(path)
    inside = [*system, *binds]
    for path in map(os.path.abspath, hidden):
        if _within(path, inside):
            if os.path.isdir(path) and not os.path.islink(path):
                masked_dirs.append(path)
            elif os.path.isfile(path):
                masked_files.append(path)
    masked_dirs = _outermost(masked_dirs, ())
    masked_files = _outermost(masked_files, masked_dirs)  # a file in a masked directory is gone already
    note = _why_agents_keep_root(binds) if as_root else ""
    return SandboxPlan(
        staging=staging,
        system=system,
        binds=tuple(binds),
        masked_dirs=tuple(masked_dirs),
        masked_files=tuple(masked_files),
        agent_id=UNPRIVILEGED_ID if as_root and not note else None,
        agent_id_note=note,
    )


#: Entries of a Python prefix (a virtual environment's root) shown although no distribution lists them.
PREFIX_ENTRIES = frozenset({"bin", "include", "lib", "lib64", "pyvenv.cfg", "__pycache__"})


def unowned_entries(binds: Iterable[str]) -> list[str]:
    """What the visible tree masks because no installed distribution owns it: in every visible directory
    that holds distributions (``*.dist-info``, ``*.egg-info``), each top-level entry that no distribution
    there lists in its RECORD (and is no distribution's metadata); in the Python prefix, each top-level
    entry beyond :data:`PREFIX_ENTRIES` that no distribution's files reach. A stray file next to the
    packages (a results table, a scenario set, a planted directory) is then out of view, as is anything
    outside the installed distributions' own files at the top of those directories. Symlinks are left."""
    binds = list(binds)
    owned: dict[str, set[str]] = {}  # directory -> its owned top-level names
    for prefix in {os.path.abspath(p) for p in (sys.prefix, sys.exec_prefix)}:
        if _within(prefix, binds):  # not a system directory
            owned[prefix] = set(PREFIX_ENTRIES)
    for directory, entries in _site_directories(binds).items():
        names = owned.setdefault(directory, {"__pycache__"})
        names.update(n for n in entries if n.endswith((".dist-info", ".egg-info")))
        for file in _distribution_files(directory, entries):
            if not file.startswith(("..", "/")):
                names.add(file.split("/", 1)[0])
                continue
            where = os.path.normpath(os.path.join(directory, file))  # a script in bin/, data files
            for root, names_of_root in owned.items():
                if where.startswith(root + os.sep):
                    names_of_root.add(where[len(root) + 1 :].split(os.sep, 1)[0])
    unowned = []
    for directory, names in owned.items():
        with contextlib.suppress(OSError):
            for name in sorted(os.listdir(directory)):
                path = os.path.join(directory, name)
                if name not in names and not os.path.islink(path):
                    unowned.append(path)
    return unowned


def _distribution_files(directory: str, entries: Iterable[str]) -> list[str]:
    """The files (relative to ``directory``) of the distributions installed there (``entries``: its
    listing): every ``RECORD`` of a ``*.dist-info`` read directly (importlib.metadata takes about 1 s for
    300 distributions), and the files importlib.metadata lists for an ``*.egg-info``."""
    files: list[str] = []
    for name in sorted(entries):
        if name.endswith(".dist-info"):
            with contextlib.suppress(OSError), open(os.path.join(directory, name, "RECORD"), newline="") as f:
                files += [row[0] for row in csv.reader(f) if row]
        elif name.endswith(".egg-info"):
            dist = metadata.PathDistribution(pathlib.Path(directory, name))
            files += [str(file) for file in dist.files or ()]
    return files


def _site_directories(binds: Sequence[str]) -> dict[str, list[str]]:
    """The directories of ``sys.path`` inside ``binds`` that hold installed distributions, each with its
    listing."""
    found = {}
    for entry in dict.fromkeys(os.path.abspath(e) for e in sys.path if e and os.path.isdir(e)):
        if not _within(entry, binds):
            continue
        with contextlib.suppress(OSError):
            entries = os.listdir(entry)
            if any(n.endswith((".dist-info", ".egg-info")) for n in entries):
                found[entry] = entries
    return found


def _within(path: str, directories: Iterable[str]) -> bool:
    """True if ``path`` is one of ``directories`` or lies below one."""
    return any(path == d or path.startswith(d.rstrip("/") + "/") for d in directories)


def _why_agents_keep_root(binds: Iterable[str]) -> str:
    """Run as root: why the agents cannot run as :data:`UNPRIVILEGED_ID` ("" if they can)."""
    if not _mapped(UNPRIVILEGED_ID):
        return f"uid {UNPRIVILEGED_ID} is not mapped in this user namespace"
    closed = [path for path in binds if not _others_may_enter(path)]
    return f"{closed[0]} is not readable by other users" if closed else ""


def _mapped(identity: int) -> bool:
    """True if uid and gid ``identity`` exist in this process's user namespace (its uid and gid maps)."""
    for name in ("uid_map", "gid_map"):
        try:
            with open(f"/proc/self/{name}") as handle:
                ranges = [tuple(map(int, line.split())) for line in handle if line.strip()]
        except (OSError, ValueError):
            return False
        if not any(inside <= identity < inside + count for inside, _, count in ranges):
            return False
    return True


def _others_may_enter(path: str) -> bool:
    """True if users other than the owner may list and enter directory ``path`` (or read file ``path``)."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    needed = 0o005 if os.path.isdir(path) else 0o004
    return mode & needed == needed


def _bind(source: str, target: str) -> None:
    if os.path.isdir(source):
        os.makedirs(target, exist_ok=True)
    else:
        os.makedirs(os.path.dirname(target), exist_ok=True)
        if not os.path.exists(target):
            open(target, "w").close()
    _mount(source, target, None, _MS_BIND | _MS_REC)


def _build_root(plan: SandboxPlan) -> None:
    root = plan.staging
    _mount("tmpfs", root, "tmpfs", _MS_NOSUID | _MS_NODEV, "size=16m,mode=755")
    for path in plan.system:
        if os.path.islink(path):
            os.symlink(os.readlink(path), root + path)
        else:
            _bind(path, root + path)
    for path in plan.binds:
        _bind(path, root + path)
    os.makedirs(root + "/dev", exist_ok=True)
    for device in DEVICES:
        if os.path.exists(f"/dev/{device}"):
            _bind(f"/dev/{device}", f"{root}/dev/{device}")
    links = {"fd": "/proc/self/fd", "stdin": "/proc/self/fd/0", "stdout": "/proc/self/fd/1"}
    for name, target in (links | {"stderr": "/proc/self/fd/2"}).items():
        os.symlink(target, f"{root}/dev/{name}")
    # the server's own /proc is the host's: the kernel lets a new PID namespace mount its /proc only where
    # a proc file system is fully visible; every agent covers it with its own (mount_private_proc)
    _bind("/proc", root + "/proc")
    for path in SCRATCH_DIRS:
        os.makedirs(root + path, exist_ok=True)
    for path in plan.masked_dirs:
        _mount("tmpfs", root + path, "tmpfs", _MS_NOSUID | _MS_NODEV | _MS_RDONLY, "size=4k,mode=0")
    for path in plan.masked_files:
        _mount("/dev/null", root + path, None, _MS_BIND)
    _read_only_recursive(root)
    # the server's /proc stays writable for its own files: each supervisor writes the uid and gid maps of
    # its agent's user namespace there (the kernel's permission checks of /proc still apply)
    _read_only_recursive(root + "/proc", read_only=False)


def enter_sandbox(plan: SandboxPlan, await_maps: Callable[[], None] | None = None) -> str:
    """Enter new user, mount and network namespaces and make ``plan``'s root the root of this process.

    The process must be single-threaded (a kernel condition of new user namespaces). With
    ``plan.agent_id`` set, the new user namespace maps root to root and ``agent_id`` to itself; only a
    process outside it may write such a map (:func:`write_identity_maps`), so ``await_maps`` is called
    right after the namespace exists and returns once the parent wrote it. Returns a description of what
    is in force, prefixed ``"none:"`` when the platform refuses namespaces (nothing changed then).
    """
    global _AGENT_ID
    if sys.platform != "linux":
        return f"none: namespaces need Linux (this is {sys.platform})"
    uid, gid = os.geteuid(), os.getegid()
    try:
        flags = _CLONE_NEWUSER | _CLONE_NEWNS | _CLONE_NEWNET | _CLONE_NEWIPC
        _check(_libc().unshare(flags), "unshare(user, mount, net, ipc)")
    except OSError as error:
        return f"none: {error.strerror}"
    try:  # from here on a failure leaves a partial sandbox: never run agent code in it
        if plan.agent_id is not None:
            if await_maps is None:
                raise OSError(0, "the plan names an agent uid but nobody writes the identity maps")
            await_maps()
            if os.geteuid() != 0:
                raise OSError(0, "the parent did not map this process's uid")
        else:
            _write("/proc/self/setgroups", "deny")
            _write("/proc/self/uid_map", f"0 {uid} 1")
            _write("/proc/self/gid_map", f"0 {gid} 1")
        _mount(None, "/", None, _MS_REC | _MS_PRIVATE)
        _build_root(plan)
        _pivot_root(plan.staging)
    except OSError as error:
        raise SandboxError(f"sandbox setup failed: {error}") from None
    _AGENT_ID = plan.agent_id
    masked = len(plan.masked_dirs) + len(plan.masked_files)
    return (
        "user+mount+net+ipc+pid namespaces and a keyring per agent, allowlisted read-only root "
        f"({len(plan.binds)} Python director{'y' if len(plan.binds) == 1 else 'ies'}), "
        f"{masked} path(s) masked, no network, {_identity(plan, uid)}"
    )


def _identity(plan: SandboxPlan, uid: int) -> str:
    if plan.agent_id is not None:
        return f"agents run as host uid {plan.agent_id}"
    if uid == 0:
        return f"agents run as root without capabilities ({plan.agent_id_note}; root-only files masked)"
    return f"agents run as host uid {uid}"


def write_identity_maps(pid: int, agent_id: int = UNPRIVILEGED_ID) -> None:
    """Map, in the user namespace of process ``pid``, root to the host's root and ``agent_id`` to itself
    (uid and gid): the maps :func:`enter_sandbox` awaits. Needs root outside that namespace."""
    for name in ("uid_map", "gid_map"):
        _write(f"/proc/{pid}/{name}", f"0 0 1\n{agent_id} {agent_id} 1\n")


#: The host uid of the agents of this sandboxed process (set by :func:`enter_sandbox`; None: its own).
_AGENT_ID: int | None = None


def enter_agent_namespaces() -> None:
    """For one agent: new user, mount and IPC namespaces and a new session keyring, private scratch file
    systems, and a new PID namespace for the next child (which becomes its init).

    When the sandbox names an agent uid (the leaderboard runs as root), the process first becomes that
    uid and gid, with no supplementary group, in the sandbox's namespace: the agent is then an ordinary
    user on the host, whatever its capabilities in its own namespace. The user namespace maps the agent's
    uid and gid to themselves (nothing else): it gives the agent user and session keyrings of its own (the
    kernel keeps user keyrings per user namespace). The IPC namespace holds the agent's System V segments,
    semaphores and message queues and its POSIX message queues; the kernel destroys them with the
    namespace when the agent's last process ends, so nothing an agent creates there survives its episode
    or reaches another agent. Changing the uid clears the parent-death signal: the caller sets it again.
    Needs the capabilities of the sandbox's user namespace and a single-threaded caller.
    """
    if _AGENT_ID is not None:
        os.setgroups([])
        os.setresgid(_AGENT_ID, _AGENT_ID, _AGENT_ID)
        os.setresuid(_AGENT_ID, _AGENT_ID, _AGENT_ID)
        # a change of uid makes the process undumpable, which hands its /proc files (the maps written
        # below, oom_score_adj) to root; an ordinary process of the agent's uid owns them
        _prctl(_PR_SET_DUMPABLE, 1)
    uid, gid = os.geteuid(), os.getegid()
    _check(_libc().unshare(_CLONE_NEWUSER | _CLONE_NEWNS | _CLONE_NEWIPC), "unshare(user, mount, ipc)")
    _write("/proc/self/setgroups", "deny")
    _write("/proc/self/uid_map", f"{uid} {uid} 1")
    _write("/proc/self/gid_map", f"{gid} {gid} 1")
    join_new_session_keyring()
    _mount(None, "/", None, _MS_REC | _MS_PRIVATE)
    for path in SCRATCH_DIRS:
        _mount("tmpfs", path, "tmpfs", _MS_NOSUID | _MS_NODEV, f"size={SCRATCH_SIZE},mode=1777")
    _check(_libc().unshare(_CLONE_NEWPID), "unshare(pid)")


def join_new_session_keyring() -> None:
    """Replace this process's session keyring by a new, empty, anonymous one (``keyctl(2)``)."""
    number = _SYS_KEYCTL.get(platform.machine())
    if number is None:
        raise OSError(0, f"keyctl: unknown syscall number on {platform.machine()}")
    libc = _libc()
    libc.syscall.restype = ctypes.c_long
    if int(libc.syscall(number, _KEYCTL_JOIN_SESSION_KEYRING, None)) < 0:
        errno = ctypes.get_errno()
        raise OSError(errno, f"keyctl(JOIN_SESSION_KEYRING): {os.strerror(errno)}")


def mount_private_proc() -> None:
    """Mount a ``/proc`` of the current PID namespace (only its own processes are visible)."""
    _mount("proc", "/proc", "proc", _MS_RDONLY | _MS_NOSUID | _MS_NODEV | _MS_NOEXEC)


def drop_capabilities() -> None:
    """Give up every capability (in the sandbox's user namespace) for good: no remount, no unmount."""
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


def close_other_descriptors(keep: Iterable[int]) -> None:
    """Close every file descriptor of this process except ``keep`` (and 0, 1, 2)."""
    keep = sorted({0, 1, 2, *keep})
    start = 0
    for fd in [*keep, 1 << 20]:
        if fd > start:
            os.closerange(start, min(fd, os.sysconf("SC_OPEN_MAX")))
        start = fd + 1
