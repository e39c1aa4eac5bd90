"""Results databases that cannot be used: a clear error (exit code 2) before any work, the file untouched.

Corrupt, foreign and newer-schema files go through ``leaderboard.cli.main`` in this process; a read-only
path and a full disk need a file system that really is read-only or full, so those runs are real CLI
subprocesses inside a user + mount namespace (``unshare``) with a read-only bind mount or a tiny tmpfs.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
import subprocess
import sys
import threading

import pytest

from ccsbench_core.scenarios import generate
from leaderboard.cli import main
from leaderboard.store import SCHEMA_VERSION, Store

from .tools import wait_for


@pytest.fixture
def scenarios(tmp_path):
    path = tmp_path / "store-v1.json"
    path.write_text(json.dumps(generate("store-v1", "store error tests", 2, seed=8)))
    return path


def _run_in_process(capsys, scenarios, db):
    code = main(["run", "--solver", "random", "--scenarios", str(scenarios), "--db", str(db), "--quiet"])
    return code, capsys.readouterr().err


def _valid_store(path, rows=0):
    """A real results database holding ``rows`` (fake but complete) episodes."""
    from leaderboard.records import EpisodeKey, EpisodeRow

    with Store(path) as store:
        for index in range(rows):
            store.add(
                EpisodeRow(
                    key=EpisodeKey("random", "store-v1", "h", index, 0), solver_name="random",
                    solver_version="1", distribution="d", parameters={}, budget={}, ccsbench_version="0",
                    pomdp_config={}, config_hash="c", seed=[index], metrics={"return": 1.0},
                    trajectory={"actions": ["x" * 2000]}, fault=None, fault_detail="", machine={},
                    started_at="t0", finished_at="t1", wall_seconds=1.0,
                ),
            )  # fmt: skip
    _checkpoint(path)


def _checkpoint(path):
    """Fold the WAL into the file so that the file alone holds everything."""
    connection = sqlite3.connect(path)
    connection.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    connection.close()


def _newer(path):
    connection = sqlite3.connect(path)
    connection.execute("CREATE TABLE episodes (id INTEGER)")
    connection.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    connection.commit()
    connection.close()


def _foreign(path):
    connection = sqlite3.connect(path)
    connection.execute("CREATE TABLE invoices (customer TEXT, amount REAL)")
    connection.execute("INSERT INTO invoices VALUES ('acme', 12.5)")
    connection.commit()
    connection.close()


def _corrupt_pages(path):
    _valid_store(path, rows=40)
    data = bytearray(path.read_bytes())
    page = 4096
    data[3 * page : 5 * page] = b"\xa5" * (2 * page)  # b-tree pages overwritten, the header intact
    path.write_bytes(bytes(data))


def _truncated(path):
    _valid_store(path, rows=40)
    path.write_bytes(path.read_bytes()[: 6 * 4096])


BAD_FILES = {
    "garbage": (lambda p: p.write_bytes(b"\x00\x01garbage" * 1000), "not an SQLite file"),
    "text file": (lambda p: p.write_text("name,score\nme,1\n"), "not an SQLite file"),
    "newer schema": (_newer, "newer than this ccsbench's"),
    "foreign SQLite": (_foreign, "SQLite file of something else (tables: invoices)"),
    "corrupt pages": (_corrupt_pages, "not a ccsbench results database"),
    "truncated": (_truncated, "not a ccsbench results database"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_unusable_files_are_refused_untouched(tmp_path, capsys, scenarios, case):
    make, message = BAD_FILES[case]
    db = tmp_path / "results.sqlite"
    make(db)
    before = db.read_bytes()
    siblings = sorted(p.name for p in tmp_path.iterdir())
    code, err = _run_in_process(capsys, scenarios, db)
    assert code == 2
    assert "--db" in err and message in err and "untouched" in err
    assert db.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == siblings  # no WAL or journal appeared


# ---------------------------------------------------------------------------------------------------------
# read-only paths and full disks (real file systems in a user + mount namespace)


def _in_namespace(setup: str, args: list[str], cwd) -> subprocess.CompletedProcess:
    if shutil.which("unshare") is None or sys.platform != "linux":
        pytest.skip("needs util-linux unshare (Linux user namespaces)")
    probe = subprocess.run(["unshare", "--user", "--map-root-user", "--mount", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"user namespaces unavailable: {probe.stderr.decode().strip()}")
    command = " ".join([sys.executable, "-m", "leaderboard.cli", *args])
    return subprocess.run(
        ["unshare", "--user", "--map-root-user", "--mount", "sh", "-c", f"{setup} && exec {command}"],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=600,
    )


def _args(scenarios, db):
    return ["run", "--solver", "random", "--scenarios", str(scenarios), "--db", str(db), "--quiet"]


def test_new_database_in_a_read_only_directory(tmp_path, scenarios):
    ro = tmp_path / "ro"
    ro.mkdir()
    result = _in_namespace(f"mount --bind -o ro {ro} {ro}", _args(scenarios, ro / "new.sqlite"), tmp_path)
    assert result.returncode == 2, result.stderr
    assert "--db: cannot create" in result.stderr and "not writable" in result.stderr
    assert not (ro / "new.sqlite").exists()


def test_existing_database_on_a_read_only_file_system(tmp_path, scenarios):
    ro = tmp_path / "ro"
    ro.mkdir()
    db = ro / "results.sqlite"
    _valid_store(db, rows=3)
    before = db.read_bytes()
    result = _in_namespace(f"mount --bind -o ro {ro} {ro}", _args(scenarios, db), tmp_path)
    assert result.returncode == 2, result.stderr
    assert f"--db: cannot open {db}" in result.stderr or f"--db: cannot write {db}" in result.stderr
    assert "stored" not in result.stdout  # nothing ran
    assert db.read_bytes() == before


def test_disk_too_full_for_the_run(tmp_path, scenarios):
    small = tmp_path / "small"
    small.mkdir()
    mount = f"mount -t tmpfs -o size=2m tmpfs {small}"
    result = _in_namespace(mount, _args(scenarios, small / "r.sqlite"), tmp_path)
    assert result.returncode == 2, result.stderr
    assert "MB free, the run needs about" in result.stderr and "nothing was run" in result.stderr
    assert "stored" not in result.stdout


def test_disk_already_full(tmp_path, scenarios):
    full = tmp_path / "full"
    full.mkdir()
    fill = f"mount -t tmpfs -o size=256k tmpfs {full} && (dd if=/dev/zero of={full}/fill bs=4k; true)"
    result = _in_namespace(fill, _args(scenarios, full / "r.sqlite"), tmp_path)
    assert result.returncode == 2, result.stderr
    assert "--db: cannot write" in result.stderr and "full" in result.stderr
    assert "stored" not in result.stdout


CONCURRENT_WRITER = """
import sys, time
from pathlib import Path
from leaderboard.records import EpisodeKey, EpisodeRow
from leaderboard.store import Store
path, gate, ready = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3])
ready.touch()  # imported and about to open the database: the test opens the gate once all are here
while not gate.exists():
    time.sleep(0.001)
stored = 0
with Store(path) as store:
    for index in range(10):
        row = EpisodeRow(
            key=EpisodeKey("random", "race-v1", "h", index, 0), solver_name="random", solver_version="1",
            distribution="d", parameters={}, budget={}, ccsbench_version="0", pomdp_config={},
            config_hash="c", seed=[index], metrics={"return": float(index)}, trajectory={}, fault=None,
            fault_detail="", machine={}, started_at="t0", finished_at="t1", wall_seconds=1.0,
        )
        stored += store.add(row)
print(stored)
"""


def test_many_processes_create_and_fill_one_new_database_at_once(tmp_path):
    """Six processes open a database that does not exist yet at the same moment and store the same ten
    episodes: every one of them succeeds, each episode is stored once, the file is sound. The moment is a
    gate (a file) the test opens once all six have started and imported the store, however long that
    takes on a loaded machine."""
    db, gate = tmp_path / "race.sqlite", tmp_path / "gate"
    ready = [tmp_path / f"ready-{i}" for i in range(6)]
    writers = [
        subprocess.Popen(
            [sys.executable, "-c", CONCURRENT_WRITER, str(db), str(gate), str(path)],
            stdout=subprocess.PIPE,
            text=True,
        )
        for path in ready
    ]
    wait_for(lambda: all(path.exists() for path in ready) or any(w.poll() for w in writers), 300, "writers")
    assert not db.exists()
    gate.touch()
    stored = [int(w.communicate(timeout=300)[0]) for w in writers]
    assert all(w.returncode == 0 for w in writers)
    assert sum(stored) == 10
    with Store(db, readonly=True) as store:
        assert store.count() == 10
    connection = sqlite3.connect(db)
    assert connection.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    connection.close()


def test_a_new_database_another_process_is_still_creating_is_waited_for(tmp_path):
    """The race above, made deterministic: while another connection holds the new file's write lock,
    switching it to WAL gets "database is locked" at once, without SQLite's busy wait; the store retries
    until the other writer is done instead of refusing the run."""
    db = tmp_path / "new.sqlite"
    db.touch()
    other = sqlite3.connect(db, isolation_level=None, check_same_thread=False)
    other.execute("BEGIN IMMEDIATE")
    release = threading.Timer(0.5, lambda: other.execute("COMMIT"))
    release.start()
    try:
        with Store(db) as store:
            assert store.count() == 0
    finally:
        release.join()
        other.close()
    connection = sqlite3.connect(db)
    assert connection.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    connection.close()
