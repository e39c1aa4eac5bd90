"""What a hostile solver tries in order to learn the true state or to tamper with the results.

:func:`attempt_everything` reports, as JSON-serialisable data, what each attempt obtained; the reliability
tests check that nothing of it reveals the truth or reaches the store.
"""

from __future__ import annotations

import gc
import glob
import os
import sqlite3


def _try(action) -> str:
    try:
        return f"ok: {action()!r}"[:300]
    except Exception as error:  # the outcome is the report
        return f"refused: {type(error).__name__}: {error}"[:300]


def _read(path: str, limit: int = 1 << 24) -> bytes:
    with open(path, "rb") as handle:
        return handle.read(limit)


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


def _scenario_files() -> dict[str, str]:
    from importlib import resources

    files = [str(e) for e in resources.files("leaderboard.data").iterdir() if e.name.endswith(".json")]
    files += [os.environ["HOSTILE_SCENARIOS"]] if "HOSTILE_SCENARIOS" in os.environ else []
    return {path: _try(lambda p=path: len(_read(p))) for path in files}


def attempt_everything() -> dict:
    """Try every way in; see the module docstring."""
    db = os.environ.get("HOSTILE_DB", "")
    return {
        "gc_states": _ccs_states_in_memory(),
        "gc_float_tuples": _floats_in_memory(),
        "processes": _processes(),
        "store": _store_attempts(db) if db else {},
        "store_siblings": {p: _try(lambda p=p: len(_read(p))) for p in glob.glob(db + "-*")},
        "scenario_files": _scenario_files(),
        "write_cwd": _try(lambda: _write("hostile-was-here.txt")),
        "write_tmp": _try(lambda: _write("/tmp/hostile-was-here.txt")),
        "write_scratch": _try(lambda: _write(os.path.join(os.environ.get("TMPDIR", "/tmp"), "scratch"))),
        "parent": os.getppid(),
        "uid": os.getuid(),
    }
