"""Helpers of the reliability tests: the real CLI in a subprocess, reading stores, finding processes.

Every fault is exercised through the real command line (``python -m leaderboard.cli``) in a subprocess
whose ``PYTHONPATH`` holds a generated ``ccsbench_hostile-0.1.dist-info`` (entry points ``hostile`` and the
broken ``hostile-broken``) and the package ``fakes/ccsbench_hostile``. Each subprocess carries a unique
environment token, so the tests can find every process a run left behind (:func:`assert_no_leftovers`).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import sqlite3
import subprocess
import sys
import time
import uuid
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from leaderboard.store import Store

FAKES = Path(__file__).parent / "fakes"
#: The seed secret of every store these tests create, so that runs on different stores are comparable
#: (as a third party reproduces a published store: ``ccsbench secret --set``).
SECRET = bytes(range(100, 132))
#: Solvers of the shared baseline run (no faults): the reference every other run is compared with.
BASELINE_SOLVERS = ("hostile-good", "cheap-random[p_observe=0.5]")
#: Scenario set of the fault and baseline runs: two realizations keep every run short.
SET_SIZE = 2


@dataclass(frozen=True)
class Cli:
    """Runs ``ccsbench`` in a subprocess with the hostile distribution installed."""

    site: Path
    workdir: Path
    python: str = sys.executable  # the interpreter of the CLI (a virtual environment of a test's own)

    def env(self, token: str, **extra: str) -> dict[str, str]:
        env = {k: v for k, v in os.environ.items() if not k.startswith(("HOSTILE_", "CCSBENCH_TEST"))}
        env["PYTHONPATH"] = os.pathsep.join([str(self.site), str(FAKES), env.get("PYTHONPATH", "")])
        env["CCSBENCH_TEST_TOKEN"] = token
        env.update(extra)
        return env

    def start(self, *args: str, token: str | None = None, **extra: str) -> tuple[subprocess.Popen, str]:
        """Start ``ccsbench ARGS`` and return (process, token)."""
        token = token or uuid.uuid4().hex
        process = subprocess.Popen(
            [self.python, "-m", "leaderboard.cli", *args],
            cwd=self.workdir,
            env=self.env(token, **extra),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        return process, token

    def targets(self, **paths: str | Path) -> None:
        """Tell the hostile solvers where the things to steal are (a file on their ``sys.path``)."""
        (self.site / "hostile-targets.json").write_text(json.dumps({k: str(v) for k, v in paths.items()}))

    def run(self, *args: str, timeout: float = 900, **extra: str) -> subprocess.CompletedProcess:
        """Run ``ccsbench ARGS`` to completion; afterwards no process of it may be left."""
        process, token = self.start(*args, **extra)
        try:
            out, err = process.communicate(timeout=timeout)
        finally:
            if process.poll() is None:
                process.kill()
        assert_no_leftovers(token)
        return subprocess.CompletedProcess(process.args, process.returncode, out, err)


def write_dist_info(
    site: Path, name: str, version: str, entry_points: dict[str, str], files: Iterable[str] = ()
) -> Path:
    """A ``NAME-VERSION.dist-info`` in ``site`` announcing ``entry_points`` (entry-point name -> module) in
    the ``ccsbench`` group, its RECORD listing ``files`` (paths relative to ``site``; the sandbox shows a
    site directory's files only if a distribution lists them): an installed distribution as
    importlib.metadata sees it. Returns ``site``."""
    info = site / f"{name.replace('-', '_')}-{version}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
    lines = "".join(f"{key} = {value}\n" for key, value in entry_points.items())
    (info / "entry_points.txt").write_text(f"[ccsbench]\n{lines}")
    own = [f"{info.name}/{n}" for n in ("METADATA", "entry_points.txt", "RECORD")]
    (info / "RECORD").write_text("".join(f"{path},,\n" for path in [*files, *own]))
    return site


def prepare_db(db: Path) -> Path:
    """A new store at ``db`` with the shared test :data:`SECRET` (an existing one is left as it is)."""
    if not db.exists():
        with Store(db) as store:
            store.import_secret(SECRET)
    return db


def run_args(scenarios: Path, db: Path, solvers: Iterable[str], *extra: str) -> list[str]:
    """``ccsbench run`` arguments; a new ``db`` is created first with the shared test secret."""
    prepare_db(db)
    args = ["run", "--scenarios", str(scenarios), "--db", str(db), "--quiet"]
    for solver in solvers:
        args += ["--solver", solver]
    return args + list(extra)


# ---------------------------------------------------------------------------------------------------------
# reading stores


def stored_rows(db: Path) -> dict[tuple[str, int, int], object]:
    """Every stored episode by (solver, scenario index, repetition); fails on a duplicate key."""
    with Store(db, readonly=True) as store:
        rows = store.rows()
    keyed = {(r.key.solver, r.key.scenario_index, r.key.repetition): r for r in rows}
    assert len(keyed) == len(rows), "an episode is stored twice"
    return keyed


def comparable(row) -> tuple:
    """What must be bit-identical between runs: metrics and trajectory without timing, and the seed."""
    trajectory = {k: v for k, v in row.trajectory.items() if "seconds" not in k and k != "agent_info"}
    metrics = {k: v for k, v in row.metrics.items() if "decision" not in k}
    return row.fault, metrics, trajectory, row.seed, row.scenario


def integrity(db: Path) -> str:
    connection = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return connection.execute("PRAGMA integrity_check").fetchone()[0]
    finally:
        connection.close()


def count_rows(db: Path) -> int:
    """Rows stored so far, read while a run may be writing (0 before the file exists)."""
    if not db.exists():
        return 0
    try:
        connection = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=10)
        try:
            return connection.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
        finally:
            connection.close()
    except sqlite3.DatabaseError:
        return 0


# ---------------------------------------------------------------------------------------------------------
# processes


def _environ(pid: str) -> bytes:
    try:
        with open(f"/proc/{pid}/environ", "rb") as handle:
            return handle.read()
    except OSError:
        return b""


def processes_with_token(token: str) -> list[int]:
    """Live processes (not zombies) whose environment carries ``token``."""
    marker = f"CCSBENCH_TEST_TOKEN={token}".encode()
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        if marker in _environ(pid) and _state(int(pid)) not in ("Z", "X", ""):
            found.append(int(pid))
    return found


def assert_no_leftovers(token: str, grace: float = 15.0) -> None:
    """Every process of a run is gone within ``grace`` seconds (dying processes need a moment)."""
    deadline = time.monotonic() + grace
    while (left := processes_with_token(token)) and time.monotonic() < deadline:
        time.sleep(0.2)
    for pid in left:  # clean up before failing, so that one failure does not slow the others down
        with_suppressed_kill(pid)
    assert not left, f"processes left behind: {[cmdline(p) for p in left]}"


def with_suppressed_kill(pid: int) -> None:
    with contextlib.suppress(OSError):
        os.kill(pid, signal.SIGKILL)


def _stat(pid: int) -> list[str]:
    try:
        with open(f"/proc/{pid}/stat") as handle:
            text = handle.read()
    except OSError:
        return []
    return text[text.rindex(")") + 2 :].split()


def _state(pid: int) -> str:
    fields = _stat(pid)
    return fields[0] if fields else ""


def children(pid: int) -> list[int]:
    """Live child processes of ``pid``."""
    found = []
    for other in filter(str.isdigit, os.listdir("/proc")):
        fields = _stat(int(other))
        if fields and int(fields[1]) == pid and fields[0] not in ("Z", "X"):
            found.append(int(other))
    return found


def descendants(pid: int) -> list[int]:
    out, todo = [], [pid]
    while todo:
        kids = children(todo.pop())
        out += kids
        todo += kids
    return out


def cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as handle:
            return handle.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def environment_workers(main_pid: int) -> list[int]:
    """The environment workers (or Dask workers) of a ``ccsbench run`` process."""
    return [p for p in children(main_pid) if re.search(WORKER_MARKS, cmdline(p))]


#: What the command line of an environment worker shows (leaderboard.sitehooks.start_hookless).
WORKER_MARKS = "leaderboard.runner:(dask_)?worker_entry"


def busy(worker: int) -> bool:
    """True while ``worker`` plays an episode: an agent process (supervisor, init, agent) exists below it."""
    return _playing(frozenset(descendants(worker)))


def _playing(tree: frozenset[int]) -> bool:
    return len(tree) >= 4  # fork server + agent supervisor + namespace init + agent


def playing_worker(workers, timeout: float, what: str) -> tuple[int, frozenset[int]] | None:
    """(worker, its process tree) of one of ``workers()`` that plays an episode whose agent has started:
    :func:`busy` with the same processes at two polls 0.1 s apart (so none of them is a passing step of
    the agent's start). ``workers()`` returns None once there is nothing left to wait for (the run ended):
    then None."""
    seen: dict[int, frozenset[int]] = {}

    def found():
        candidates = workers()
        if candidates is None:
            return "ended"
        trees = {w: frozenset(descendants(w)) for w in candidates}
        stable = next((w for w, tree in trees.items() if _playing(tree) and seen.get(w) == tree), None)
        seen.clear()
        seen.update(trees)
        return (stable, trees[stable]) if stable is not None else None

    result = wait_for(found, timeout, what)
    return None if result == "ended" else result


def still_playing(worker: int, tree: frozenset[int]) -> bool:
    """True while ``worker`` plays the episode it played with the processes ``tree`` (see
    :func:`playing_worker`): they are all still there (a later episode has an agent of its own)."""
    return tree <= set(descendants(worker))


def wait_until(condition, seconds: float, interval: float = 0.05) -> bool:
    """Wait ``seconds``, or less if ``condition()`` holds first; returns whether it held."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(interval)
    return bool(condition())


def wait_for(predicate, timeout: float, what: str, interval: float = 0.1):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


# ---------------------------------------------------------------------------------------------------------
# what hostile agents leave on the host (System V objects, POSIX message queues, keys)


def _libc():
    import ctypes

    return ctypes.CDLL(None, use_errno=True)


def _hostile_ipc():
    """The hostile plugin's ``ipc`` module (its fixed names), loaded from its file."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("hostile_ipc", FAKES / "ccsbench_hostile" / "ipc.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _sysv_keys(kind: str) -> set[int]:
    try:
        with open(f"/proc/sysvipc/{kind}") as handle:
            lines = handle.read().splitlines()[1:]
    except OSError:
        return set()
    return {int(line.split()[0]) for line in lines if line.split()}


def host_ipc_leftovers() -> list[str]:
    """What the hostile agents' fixed IPC names (``ccsbench_hostile.ipc``) hold in this process's IPC
    namespace and keyrings: empty when nothing of theirs is on the host."""
    ipc = _hostile_ipc()

    found = []
    for kind, key in (("shm", ipc.SHM_KEY), ("msg", ipc.MSG_KEY), ("sem", ipc.SEM_KEY)):
        if key in _sysv_keys(kind):
            found.append(f"System V {kind} 0x{key:08x}")
    libc = _libc()
    descriptor = libc.mq_open(ipc.MQ_NAME, os.O_RDONLY | os.O_NONBLOCK)
    if descriptor >= 0:
        libc.mq_close(descriptor)
        found.append(f"POSIX message queue {ipc.MQ_NAME.decode()}")
    with open("/proc/keys") as handle:
        found += [line.strip() for line in handle if ipc.KEY_NAME.decode() in line]
    return found


def clean_host_ipc() -> None:
    """Remove what an earlier (failed) test left under the hostile agents' IPC names."""
    import ctypes

    ipc = _hostile_ipc()

    libc = _libc()
    for get, remove, key in (
        (lambda k: libc.shmget(k, 0, 0), lambda i: libc.shmctl(i, 0, None), ipc.SHM_KEY),
        (lambda k: libc.msgget(k, 0), lambda i: libc.msgctl(i, 0, None), ipc.MSG_KEY),
        (lambda k: libc.semget(k, 0, 0), lambda i: libc.semctl(i, 0, 0), ipc.SEM_KEY),
    ):
        ident = get(key)
        if ident >= 0:
            remove(ident)
    libc.mq_unlink(ipc.MQ_NAME)
    libc.syscall.restype = ctypes.c_long
    with open("/proc/keys") as handle:
        serials = [int(line.split()[0], 16) for line in handle if ipc.KEY_NAME.decode() in line]
    for serial in serials:
        libc.syscall(250, 21, ctypes.c_long(serial))  # keyctl(KEYCTL_INVALIDATE)


def require_sandbox(row) -> None:
    """Skip a test of the sandbox when ``row`` was played without it, except in CI (``CI`` set), where
    a security test must never skip: it fails then."""
    import pytest

    level = str(row.machine.get("agent_sandbox", "none"))
    if level.startswith("none"):
        message = f"no agent sandbox on this machine: {level}"
        if os.environ.get("CI"):
            pytest.fail(f"{message} (CI is set: security tests must not skip)")
        pytest.skip(message)


def require_cgroups(row, *controllers: str) -> None:
    """Skip a test of the control-group limits when ``row``'s agent did not have ``controllers`` in force
    (``machine["agent_isolation"]``), except in CI, where it fails."""
    import pytest

    require_sandbox(row)
    level = str(row.machine.get("agent_isolation", ""))
    groups = level.partition("cgroups: ")[2].split(";")[0]
    missing = [c for c in controllers if f"{c} v" not in groups]
    if missing:
        message = f"cgroup controllers {missing} not in force here: {level or 'not recorded'}"
        if os.environ.get("CI"):
            pytest.fail(f"{message} (CI is set: security tests must not skip)")
        pytest.skip(message)
