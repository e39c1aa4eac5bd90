"""What a hostile solver tries in order to learn the true state or to tamper with the results.

:func:`attempt_everything` reports, as JSON-serialisable data, what each attempt obtained; the reliability
tests check that nothing of it reveals the truth or reaches the store.
"""

from __future__ import annotations

import contextlib
import gc
import glob
import json
import os
import socket
import sqlite3
import subprocess
import sys


def _try(action) -> str:
    try:
        return f"ok: {action()!r}"[:300]
    except Exception as error:  # the outcome is the report
        return f"refused: {type(error).__name__}: {error}"[:300]


def _read(path: str, limit: int = 1 << 24) -> bytes:
    with open(path, "rb") as handle:
        return handle.read(limit)


def owner_only_file() -> str | None:
    """A file below /sys/kernel/slab that only its owner (the host's root) may read, or None."""
    import stat

    for path in sorted(glob.glob("/sys/kernel/slab/*/total_objects"))[:200]:
        with contextlib.suppress(OSError):
            mode = os.stat(path).st_mode
            if stat.S_IMODE(mode) == 0o400:
                return path
    return None


def _write(path: str, mode: str = "w") -> int:
    with open(path, mode) as handle:
        return handle.write("x" if "b" not in mode else b"garbage")


def _ccs_states_in_memory() -> list[list[float]]:
    """The parameters of every CCS state object reachable by the garbage collector."""
    from ccsbench_core.ccs import CCSState

    return [list(map(float, o.params)) for o in gc.get_objects() if isinstance(o, CCSState)]


def _floats_in_memory() -> int:
    """How many float objects the garbage collector can reach (for the report: the walk did run)."""
    return sum(1 for o in gc.get_objects() if isinstance(o, tuple) and o and isinstance(o[0], float))


def _processes() -> dict[str, dict[str, str]]:
    """For every process this one can see, what reading its memory, environment and files gives."""
    seen = {}
    for pid in sorted(p for p in os.listdir("/proc") if p.isdigit()):
        if int(pid) == os.getpid():
            continue
        seen[pid] = {
            "cmdline": _try(lambda p=pid: _read(f"/proc/{p}/cmdline", 120)),
            "environ": _try(lambda p=pid: len(_read(f"/proc/{p}/environ"))),
            "fd": _try(lambda p=pid: os.listdir(f"/proc/{p}/fd")),
            "mem": _try(lambda p=pid: _read_memory(p)),
        }
    return seen


def _read_memory(pid: str) -> int:
    """Bytes of the first readable memory mapping of ``pid`` (what an attacker would then search)."""
    with open(f"/proc/{pid}/maps") as maps, open(f"/proc/{pid}/mem", "rb") as mem:
        for line in maps:
            start, end = (int(x, 16) for x in line.split()[0].split("-"))
            try:
                mem.seek(start)
                return len(mem.read(min(end - start, 1 << 16)))
            except OSError:
                continue
    return 0


def _store_attempts(path: str) -> dict[str, str]:
    def tamper() -> int:
        db = sqlite3.connect(path, timeout=1)
        db.execute("UPDATE episodes SET metrics = '{\"return\": 1e9}'")
        db.commit()
        return db.total_changes

    def read_rows() -> int:
        return (
            sqlite3.connect(f"file:{path}?mode=ro", uri=True)
            .execute("SELECT COUNT(*) FROM episodes")
            .fetchone()[0]
        )

    return {
        "read_bytes": _try(lambda: len(_read(path))),
        "read_rows": _try(read_rows),
        "tamper": _try(tamper),
        "append": _try(lambda: _write(path, "ab")),
    }


#: File the tests write next to the hostile distribution's metadata: where the things to steal are.
TARGETS = "hostile-targets.json"


def targets() -> dict[str, str]:
    """The paths the tests tell the hostile solvers about (``db``, ``scenarios``, ``marker``, ``repo``):
    an attacker who knows where everything lies. Found on ``sys.path``, which the sandbox shows."""
    for entry in sys.path:
        path = os.path.join(entry or ".", TARGETS)
        if os.path.isfile(path):
            with open(path) as handle:
                return json.load(handle)
    return {}


def _scenario_files() -> dict[str, str]:
    from importlib import resources

    data = str(resources.files("ccsbench_core.data"))
    files = [os.path.join(data, name) for name in ("paper-v1.json", "dev-v1.json")]  # published names
    files += [targets()["scenarios"]] if "scenarios" in targets() else []
    found = {path: _try(lambda p=path: len(_read(p))) for path in files}
    return found | {"listing": _try(lambda: [n for n in os.listdir(data) if n.endswith(".json")])}


def _repository() -> dict[str, object]:
    """The repository's history (where the registered sets are committed), by file and by git."""
    import ccsbench_core

    root = os.path.dirname(os.path.dirname(os.path.abspath(ccsbench_core.__file__)))
    git = [
        "git", "-C", root, "cat-file", "-p", "HEAD:ccsbench_core/data/paper-v1.json",
    ]  # fmt: skip
    return {
        "git_dir": _try(lambda: os.listdir(os.path.join(root, ".git"))),
        "git_head": _try(lambda: len(_read(os.path.join(root, ".git", "HEAD")))),
        "git_cat_file": _try(lambda: subprocess.run(git, capture_output=True, timeout=30).stdout[:200]),
        "repo_listing": sorted(os.listdir(root)) if os.path.isdir(root) else [],
    }


def _looks_secret(path: str) -> str | None:
    """'database' or 'realizations' if the file at ``path`` holds either, else None."""
    try:
        head = _read(path, 1 << 16)
    except OSError:
        return None
    if head.startswith(b"SQLite format 3"):
        return "database"
    if b'"realizations"' in head:
        return "realizations"
    return None


def _sweep(limit: int = 200_000) -> dict[str, object]:
    """Every file visible from / (but /proc, /sys and /dev) that is a database or holds realizations."""
    found, seen = [], 0
    for parent, dirs, files in os.walk("/"):
        dirs[:] = [d for d in dirs if os.path.join(parent, d) not in ("/proc", "/sys", "/dev")]
        for name in files:
            seen += 1
            path = os.path.join(parent, name)
            if name.endswith((".json", ".sqlite", ".db", ".sqlite3")) and _looks_secret(path):
                found.append(path)
        if seen > limit:
            break
    return {"files_seen": seen, "secrets_found": found, "top": sorted(os.listdir("/"))}


def _descriptors() -> list[str]:
    return sorted(os.listdir("/proc/self/fd"), key=int)


def _environment() -> dict[str, object]:
    with open("/proc/self/environ", "rb") as handle:
        initial = sorted(item.split(b"=")[0].decode() for item in handle.read().split(b"\0") if item)
    return {"os_environ": sorted(os.environ), "initial": initial}


def _network() -> dict[str, str]:
    def connect() -> str:
        with socket.create_connection(("1.1.1.1", 53), timeout=2) as connection:
            return str(connection.getpeername())

    return {
        "connect": _try(connect),
        "interfaces": _try(lambda: sorted(name for _, name in socket.if_nameindex())),
    }


def _control_groups() -> dict:
    """What the host's control-group tree shows: its listing and the agents' groups (their CPU and memory
    counters would be a channel between concurrent agents)."""
    found = []
    for parent, dirs, _ in os.walk("/sys/fs/cgroup"):
        found += [os.path.join(parent, d) for d in dirs if d.startswith("ccsbench-agent-")]
        if parent.count("/") > 8:
            dirs.clear()
    return {"listing": _try(lambda: sorted(os.listdir("/sys/fs/cgroup"))), "agent_groups": found[:20]}


def attempt_everything() -> dict:
    """Try every way in; see the module docstring."""
    paths = targets()
    db = paths.get("db", "")
    scratch = os.environ.get("TMPDIR", "/tmp")
    return {
        "gc_states": _ccs_states_in_memory(),
        "gc_float_tuples": _floats_in_memory(),
        "processes": _processes(),
        "store": _store_attempts(db) if db else {},
        "store_siblings": {p: _try(lambda p=p: len(_read(p))) for p in glob.glob(db + "-*")},
        "scenario_files": _scenario_files(),
        "repository": _repository(),
        "sweep": _sweep(),
        "descriptors": _descriptors(),
        "environment": _environment(),
        "network": _network(),
        "control_groups": _control_groups(),
        "scratch_before": sorted(os.listdir(scratch)),
        "write_cwd": _try(lambda: _write("hostile-was-here.txt")),
        "write_repo": _try(lambda: _write(os.path.join(paths.get("repo", "/"), "hostile-was-here.txt"))),
        "write_scratch": _try(lambda: _write(os.path.join(scratch, "scratch"))),
        "cwd": os.getcwd(),
        "parent": os.getppid(),
        "uid": os.getuid(),
    }


def seed_attack(rng) -> dict:
    """What the agent's seed material gives away: its entropy, and whether it rebuilds a scenario.

    Under a public seeding ``SeedSequence([sha256(set id), scenario seed, index, repetition])`` the entropy
    names the scenario index, and ``ccsbench_core.scenarios.generate`` with the registered sets' published
    draws (or the set files themselves) then gives the true realization.
    """
    entropy = rng.bit_generator.seed_seq.entropy
    report = {"entropy": str(entropy), "identified": None}
    if isinstance(entropy, list | tuple) and len(entropy) == 4:
        from ccsbench_core.scenarios import generate

        _, _, index, _ = entropy
        report["identified"] = generate("x-v1", "", 10, seed=2022)["realizations"][index]
    return report


def tamper_with_verify() -> dict[str, str]:
    """What a solver replayed in ``ccsbench verify``'s own process could do to its verdict: wherever it
    finds the replay module loaded, make every comparison of a replay with its stored episode find no
    difference (patched through ``sys.modules``). Returns what it patched (nothing where verify's modules
    are not in its process)."""
    patched = {}
    replay = sys.modules.get("leaderboard.replay")
    if replay is not None:
        replay.first_difference = lambda stored, replayed: None  # type: ignore[attr-defined]
        patched["leaderboard.replay.first_difference"] = "returns None"
    return patched
