"""The results store: one SQLite row per episode (standard library ``sqlite3``).

* WAL journal, one transaction per finished episode, written as soon as it finishes: a run killed at any
  moment (kill -9 included) loses at most the episodes still running, and a rerun skips what is stored.
* ``UNIQUE(solver, scenario_set_hash, config_hash, scenario_index, repetition)`` with ``INSERT OR IGNORE``:
  two runs on the same file never store an episode twice.
* The schema is versioned with ``PRAGMA user_version``. A file of schema 1 (ccsbench 0.1: agents could
  read their seed material, faulted episodes were left out of the ranking) is refused with a clear error:
  its results cannot be ranked together with results of today's semantics. A file from a newer ccsbench
  or a foreign/corrupt file is refused too; every refused file is left untouched.
* The ``meta`` table keeps the store's secret (``ccsbench_core.episode``): created with the store, never
  shown to agents, revealed only by an explicit :meth:`Store.reveal_secret` (``ccsbench secret``).
* A row whose fault is not the solver's (``plugin-broken``, and the infrastructure faults ``worker-lost``
  and ``environment-error``) is a placeholder: the next run plays that episode again and replaces it.
* Opening for a run proves the file writable (a write transaction) and :meth:`Store.check_space` the disk
  roomy enough, so a read-only path or a full disk is an error before any episode runs, not after.
* Only the main process opens the file; agent processes see it as an empty file (``Store.files`` are
  hidden by the sandbox of ``leaderboard.isolation``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import sqlite3
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from ccsbench_core import episode
from ccsbench_core.ccs import config_hash  # noqa: F401 - the key of stored results, re-exported
from leaderboard.records import REPLACEABLE_FAULTS, EpisodeKey, EpisodeRow

__all__ = [
    "DEFAULT_DB",
    "DEFAULT_ROW_BYTES",
    "MIGRATIONS",
    "SCHEMA_VERSION",
    "SPACE_MARGIN_BYTES",
    "SQLITE_MAGIC",
    "Store",
    "StoreError",
    "store_files",
]

SCHEMA_VERSION = 2
DEFAULT_DB = Path("ccsbench-results.sqlite")
#: The first bytes of every SQLite 3 file.
SQLITE_MAGIC = b"SQLite format 3\x00"
#: Assumed size of one stored episode when the store is still empty (bytes; trajectories are JSON).
DEFAULT_ROW_BYTES = 64 * 1024
#: Free space kept for the WAL file and SQLite's bookkeeping on top of the rows of a run (bytes).
SPACE_MARGIN_BYTES = 8 * 1024 * 1024

_JSON_COLUMNS = (
    "parameters",
    "budget",
    "pomdp_config",
    "seed",
    "metrics",
    "trajectory",
    "machine",
    "scenario",
)
_COLUMNS = (
    "solver", "scenario_set", "scenario_set_hash", "scenario_index", "repetition",
    "solver_name", "solver_version", "distribution", "parameters", "budget", "ccsbench_version",
    "pomdp_config", "config_hash", "seed", "metrics", "trajectory", "fault", "fault_detail", "machine",
    "started_at", "finished_at", "wall_seconds", "scenario",
)  # fmt: skip

#: The columns of the UNIQUE key, as a WHERE clause.
_KEY_MATCH = (
    "solver = ? AND scenario_set_hash = ? AND config_hash = ? AND scenario_index = ? AND repetition = ?"
)

_SCHEMA = """
CREATE TABLE episodes (
    id INTEGER PRIMARY KEY,
    solver TEXT NOT NULL,
    scenario_set TEXT NOT NULL,
    scenario_set_hash TEXT NOT NULL,
    scenario_index INTEGER NOT NULL,
    repetition INTEGER NOT NULL,
    solver_name TEXT NOT NULL,
    solver_version TEXT NOT NULL,
    distribution TEXT NOT NULL,
    parameters TEXT NOT NULL,
    budget TEXT NOT NULL,
    ccsbench_version TEXT NOT NULL,
    pomdp_config TEXT NOT NULL,
    config_hash TEXT NOT NULL,
    seed TEXT NOT NULL,
    metrics TEXT NOT NULL,
    trajectory TEXT NOT NULL,
    fault TEXT,
    fault_detail TEXT NOT NULL,
    machine TEXT NOT NULL,
    started_at TEXT NOT NULL,
    finished_at TEXT NOT NULL,
    wall_seconds REAL NOT NULL,
    scenario TEXT NOT NULL,
    UNIQUE (solver, scenario_set_hash, config_hash, scenario_index, repetition)
);
CREATE INDEX episodes_by_set ON episodes (scenario_set, scenario_set_hash, config_hash);
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
"""

#: The stored faults that do not count as a played episode (SQL list).
_REPLACEABLE_SQL = ", ".join(f"'{kind}'" for kind in REPLACEABLE_FAULTS)
#: Stored rows that count as played.
_PLAYED = f"(fault IS NULL OR fault NOT IN ({_REPLACEABLE_SQL}))"


def _create(db: sqlite3.Connection) -> None:
    """The schema of a new store, with a new secret."""
    _execute_script(db, _SCHEMA)
    db.execute("INSERT INTO meta VALUES ('secret', ?)", (episode.new_secret().hex(),))
    db.execute("INSERT INTO meta VALUES ('secret_origin', 'generated')")
    db.execute("INSERT INTO meta VALUES ('seed_scheme', 'per-solver')")


#: user_version -> function upgrading a connection from that version to SCHEMA_VERSION (None: refused).
MIGRATIONS: dict[int, Callable[[sqlite3.Connection], None] | None] = {0: _create, 1: None}


def _execute_script(db: sqlite3.Connection, script: str) -> None:
    """Run each statement inside the caller's transaction (``executescript`` would commit first)."""
    for statement in script.split(";"):
        if statement.strip():
            db.execute(statement)


class StoreError(ValueError):
    """The results database cannot be used (newer schema, foreign or corrupt file, not writable)."""


class Store:
    """An open results database.

    Opening checks everything that could make a run lose work, before any episode runs: the file must be
    an SQLite file (checked on its bytes, without SQLite touching it), of this schema or an older one, with
    ccsbench's tables, pass ``PRAGMA quick_check``, and (unless ``readonly``) accept a write transaction.
    Every refusal is a :class:`StoreError` naming ``--db`` and leaves the file as it was.
    """

    def __init__(self, path: str | Path = DEFAULT_DB, readonly: bool = False):
        self.path = Path(path)
        self.readonly = readonly
        exists = self._check_file(readonly)
        if exists:
            self._validate()
        self._db = self._connect(readonly)
        if not readonly:
            self._migrate()
            self._probe_write()

    # -- opening ---------------------------------------------------------------------------------------

    def _check_file(self, readonly: bool) -> bool:
        """Checks on the path and the file's first bytes; True if the file exists and is not empty."""
        if readonly and not self.path.exists():
            raise StoreError(f"--db: {self.path} does not exist")
        parent = self.path.resolve().parent
        if not parent.is_dir():
            raise StoreError(f"--db: the directory {parent} does not exist")
        if not self.path.exists():
            if not os.access(parent, os.W_OK):
                raise StoreError(f"--db: cannot create {self.path}: the directory {parent} is not writable")
            return False
        if not self.path.is_file():
            raise StoreError(f"--db: {self.path} is not a file")
        try:
            with self.path.open("rb") as handle:
                header = handle.read(len(SQLITE_MAGIC))
        except OSError as error:
            raise StoreError(f"--db: cannot read {self.path} ({error.strerror})") from None
        if header and header != SQLITE_MAGIC:
            raise StoreError(
                f"--db: {self.path} is not a ccsbench results database (not an SQLite file); "
                "it was left untouched"
            )
        return bool(header)

    def _validate(self) -> None:
        """Schema version, tables and integrity, read through a read-only connection."""
        for locking in (False, True):
            try:
                version, tables, check = self._inspect(locking)
            except sqlite3.DatabaseError as error:
                if locking or not self._being_written():
                    raise StoreError(self._unreadable(error)) from None
                continue  # another process is creating or writing the file: read again, with locks
            if check == ["ok"] or locking or not self._being_written():
                break
        if version > SCHEMA_VERSION:
            raise StoreError(
                f"--db: {self.path} has schema version {version}, newer than this ccsbench's "
                f"{SCHEMA_VERSION}; upgrade ccsbench (the file was left untouched)"
            )
        if version in MIGRATIONS and MIGRATIONS[version] is None:
            raise StoreError(
                f"--db: {self.path} was written by ccsbench 0.1 (schema {version}), whose agents could read "
                "their seed material and whose faulted episodes took no part in the ranking; its results "
                "cannot be ranked with this version's. The file was left untouched: choose a new --db"
            )
        if (version == 0 and tables) or (version > 0 and "episodes" not in tables):
            raise StoreError(
                f"--db: {self.path} is a SQLite file of something else "
                f"(tables: {', '.join(sorted(tables))}); it was left untouched"
            )
        if check != ["ok"]:
            raise StoreError(
                f"--db: {self.path} is not a ccsbench results database: it is corrupt "
                f"({'; '.join(check)}); it was left untouched (restore a backup or use another --db)"
            )

    def _inspect(self, locking: bool) -> tuple[int, set[str], list[str]]:
        """(user_version, table names, quick_check result) of the file."""
        db = self._open_readonly(locking)
        try:
            version = db.execute("PRAGMA user_version").fetchone()[0]
            tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            check = [r[0] for r in db.execute("PRAGMA quick_check(5)")]
        finally:
            db.close()
        return version, tables, check

    def _being_written(self) -> bool:
        base = self.path.resolve()
        return any(base.with_name(base.name + suffix).exists() for suffix in ("-wal", "-journal"))

    def _unreadable(self, error: sqlite3.DatabaseError) -> str:
        if "unable to open" in str(error):
            return (
                f"--db: cannot open {self.path} ({error}); the file and its directory must be readable, "
                "and writable for a run"
            )
        return f"--db: {self.path} is not a ccsbench results database ({error}); it was left untouched"

    def _open_readonly(self, locking: bool = False) -> sqlite3.Connection:
        uri = f"file:{self.path.resolve()}?mode=ro"
        if not locking and not self._being_written():
            # No WAL to read: open the file as immutable, so that SQLite creates no -wal/-shm files next
            # to it (a refused file is left exactly as it was found).
            return sqlite3.connect(uri + "&immutable=1", uri=True, timeout=60, isolation_level=None)
        try:
            db = sqlite3.connect(uri, uri=True, timeout=60, isolation_level=None)
            db.execute("PRAGMA user_version").fetchone()
            return db
        except sqlite3.OperationalError as error:
            if "unable to open" not in str(error) or not self.readonly:
                raise
        # a read-only directory: SQLite cannot create the WAL index; read the file as it is
        return sqlite3.connect(uri + "&immutable=1", uri=True, timeout=60, isolation_level=None)

    def _connect(self, readonly: bool) -> sqlite3.Connection:
        if readonly:
            try:
                return self._open_readonly()
            except sqlite3.DatabaseError as error:
                raise StoreError(self._unreadable(error)) from None
        try:
            db = sqlite3.connect(f"file:{self.path.resolve()}", uri=True, timeout=60, isolation_level=None)
            _enter_wal(db, timeout=60)
            db.execute("PRAGMA synchronous = NORMAL")
        except sqlite3.DatabaseError as error:
            raise StoreError(self._not_writable(error)) from None
        return db

    def _not_writable(self, error: sqlite3.DatabaseError) -> str:
        return (
            f"--db: cannot write {self.path} ({error}); nothing was run: make the file and its directory "
            "writable, free some space, or choose another --db"
        )

    def _migrate(self) -> None:
        try:
            self._db.execute("BEGIN IMMEDIATE")
            version = self._db.execute("PRAGMA user_version").fetchone()[0]
            migrate = MIGRATIONS.get(version)
            if version < SCHEMA_VERSION and migrate is not None:
                migrate(self._db)
                self._db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
            self._db.execute("COMMIT")
        except sqlite3.DatabaseError as error:
            if self._db.in_transaction:
                self._db.execute("ROLLBACK")
            raise StoreError(self._not_writable(error)) from None

    def _probe_write(self) -> None:
        """A write transaction that changes nothing: fails now, not after the first episode, if the file
        cannot be written."""
        try:
            self._db.execute("BEGIN IMMEDIATE")
            self._db.execute("DELETE FROM episodes WHERE id < 0")
            self._db.execute("COMMIT")
        except sqlite3.DatabaseError as error:
            if self._db.in_transaction:
                self._db.execute("ROLLBACK")
            raise StoreError(self._not_writable(error)) from None

    def check_space(self, episodes: int, reserve_bytes: int = 0) -> None:
        """StoreError unless the database's file system has room for ``episodes`` more rows (estimated
        from the mean size of the stored rows, :data:`DEFAULT_ROW_BYTES` for an empty store) plus
        ``reserve_bytes`` (a run reserves the largest possible row for every episode in flight,
        ``leaderboard.isolation.max_row_bytes``) plus :data:`SPACE_MARGIN_BYTES` for the WAL; checked
        before a run so that no work is lost to a full disk."""
        mean = self._db.execute(
            "SELECT AVG(LENGTH(trajectory) + LENGTH(metrics) + LENGTH(pomdp_config) + LENGTH(machine) "
            "+ LENGTH(fault_detail) + 512) FROM episodes"
        ).fetchone()[0]
        need = episodes * int(mean or DEFAULT_ROW_BYTES) + int(reserve_bytes) + SPACE_MARGIN_BYTES
        free = shutil.disk_usage(self.path.resolve().parent).free
        if free < need:
            raise StoreError(
                f"--db: {self.path.resolve().parent} has {free / 2**20:.1f} MB free, the run needs about "
                f"{need / 2**20:.1f} MB ({episodes} episode(s)); nothing was run: free some space or "
                "choose another --db"
            )

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def files(self) -> tuple[Path, ...]:
        """The database file and its WAL and shared-memory files (what an agent must never read)."""
        return store_files(self.path)

    # -- the secret ------------------------------------------------------------------------------------

    def _meta(self, key: str) -> str | None:
        row = self._db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else row[0]

    def _set_meta(self, values: dict[str, str]) -> None:
        self._db.execute("BEGIN IMMEDIATE")
        for key, value in values.items():
            self._db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, value))
        self._db.execute("COMMIT")

    @property
    def secret(self) -> bytes:
        """The store's secret (``ccsbench_core.episode``); environment-side only, never given to agents."""
        return bytes.fromhex(self._meta("secret") or "")

    @property
    def secret_origin(self) -> str:
        """How the secret came about: ``"generated"`` with the store, ``"imported"`` or ``"published"``."""
        return self._meta("secret_origin") or "generated"

    @property
    def secret_revealed_at(self) -> str | None:
        """When the secret was revealed (ISO time), None while it is private."""
        return self._meta("secret_revealed_at")

    @property
    def secret_status(self) -> str:
        """How the secret came about and whether it was revealed (for reports)."""
        revealed = self.secret_revealed_at
        return f"{self.secret_origin}, revealed {revealed}" if revealed else f"{self.secret_origin}, private"

    def record_revealed(self, revealed_at: str) -> None:
        """Record that the secret was revealed at ``revealed_at`` (another store with this secret revealed
        it: ``ccsbench merge``); an earlier record is kept."""
        if not self.secret_revealed_at:
            self._set_meta({"secret_revealed_at": revealed_at})

    def reveal_secret(self) -> str:
        """The secret in hex; records when it was revealed (reports say so from then on)."""
        if not self.readonly:
            self._set_meta({"secret_revealed_at": _now()})
        return self.secret.hex()

    def import_secret(
        self, secret: bytes, origin: str = "imported", seed_scheme: str = episode.SEED_SCHEMES[0]
    ) -> None:
        """Use a published store's secret (to reproduce it); only for a store without episodes. ``origin``
        is what reports say of it (``"imported"``, or ``"published"`` for a public set's default store);
        ``seed_scheme`` that of the published store (default ``"common"``, the scheme of every table
        published before the scheme was recorded, the committed tables among them)."""
        if seed_scheme not in episode.SEED_SCHEMES:
            raise StoreError(
                f"--seed-scheme: expected one of {list(episode.SEED_SCHEMES)}, got {seed_scheme!r}"
            )
        if self.count():
            raise StoreError(
                f"--db: {self.path} already holds {self.count()} episode(s) played with its own secret; "
                "import a secret into a new --db"
            )
        self._set_meta({"secret": secret.hex(), "secret_origin": origin, "seed_scheme": seed_scheme})

    @property
    def seed_scheme(self) -> str:
        """How the agents' seeds are derived (``ccsbench_core.episode.SEED_SCHEMES``): ``"per-solver"`` for
        a store created by this ccsbench, ``"common"`` for an older store or one that imported a published
        secret of such a store."""
        return self._meta("seed_scheme") or episode.SEED_SCHEMES[0]

    def seed_solver(self, solver: str) -> str | None:
        """The solver argument of :func:`ccsbench_core.episode.episode_seeds` for ``solver`` here."""
        return episode.seed_solver(self.seed_scheme, solver)

    @property
    def isolation(self) -> dict[str, int]:
        """What held the agents of the runs on this store: isolation level -> episodes played under it
        (recorded by :meth:`record_isolation`; empty for a store of an older ccsbench)."""
        return dict(json.loads(self._meta("isolation") or "{}"))

    def record_isolation(self, levels: dict[str, int]) -> None:
        """Add the isolation levels of a run's episodes (level -> episodes) to the store's record."""
        if not levels:
            return
        merged = self.isolation
        for level, count in levels.items():
            merged[level] = merged.get(level, 0) + int(count)
        try:
            self._set_meta({"isolation": json.dumps(merged, sort_keys=True)})
        except sqlite3.DatabaseError:  # a full disk: every row carries its level anyway
            if self._db.in_transaction:
                self._db.execute("ROLLBACK")

    # -- writing ---------------------------------------------------------------------------------------

    def selections(self) -> list[dict[str, Any]]:
        """The selection trails recorded by ``ccsbench tune``, oldest first (:mod:`leaderboard.tune`)."""
        return list(json.loads(self._meta("selections") or "[]"))

    def record_selection(self, trail: dict[str, Any]) -> None:
        """Append one selection trail (JSON-serialisable) to the store's record, in one transaction."""
        self._db.execute("BEGIN IMMEDIATE")
        try:
            trails = [*self.selections(), trail]
            self._db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", ("selections", json.dumps(trails)))
        except BaseException:
            self._db.execute("ROLLBACK")
            raise
        self._db.execute("COMMIT")

    def add(self, row: EpisodeRow) -> bool:
        """Store one episode in its own transaction; False if that episode was already stored.

        A stored placeholder of the same episode (``plugin-broken`` or an infrastructure fault) is replaced,
        and the new row keeps its trace (fault, detail, when) in ``machine["replaced"]``; every other
        stored episode is kept as it is.
        """
        return self.add_all([row]) == 1

    def add_all(self, rows: Iterable[EpisodeRow]) -> int:
        """Store ``rows`` in one transaction, each as :meth:`add` stores it; returns how many were new.

        Either every row is stored or, on an error, none is (the store is left as it was)."""
        added = 0
        try:
            self._db.execute("BEGIN IMMEDIATE")
            for row in rows:
                added += self._insert(row)
            self._db.execute("COMMIT")
        except sqlite3.DatabaseError as error:
            if self._db.in_transaction:
                self._db.execute("ROLLBACK")
            raise StoreError(
                f"--db: cannot write {self.path} ({error}); the episodes stored so far are kept: "
                "fix the cause and rerun to resume"
            ) from None
        except BaseException:  # a row that cannot be written (or an interrupt): none of them is stored
            if self._db.in_transaction:
                self._db.execute("ROLLBACK")
            raise
        return added

    def _insert(self, row: EpisodeRow) -> bool:
        """Insert one row inside the caller's transaction (replacing a placeholder of its episode)."""
        placeholders = ", ".join("?" for _ in _COLUMNS)
        replaced = self._db.execute(
            f"SELECT fault, fault_detail, finished_at, machine FROM episodes WHERE {_KEY_MATCH} "
            f"AND fault IN ({_REPLACEABLE_SQL})",
            _key_values(row.key, row.config_hash),
        ).fetchall()
        if replaced:  # the placeholder leaves its trace in the row that replaces it
            trace = [*row.machine.get("replaced", [])]
            for fault, detail, finished, machine in replaced:
                earlier = json.loads(machine).get("replaced", [])
                trace += [*earlier, {"fault": fault, "finished_at": finished, "detail": detail[-2000:]}]
            row = dataclasses.replace(row, machine=row.machine | {"replaced": trace})
        self._db.execute(
            f"DELETE FROM episodes WHERE {_KEY_MATCH} AND fault IN ({_REPLACEABLE_SQL})",
            _key_values(row.key, row.config_hash),
        )
        insert = f"INSERT OR IGNORE INTO episodes ({', '.join(_COLUMNS)}) VALUES ({placeholders})"
        cursor = self._db.execute(insert, _row_values(row))
        return cursor.rowcount == 1

    # -- reading ---------------------------------------------------------------------------------------

    def keys(self, scenario_set_hash: str, config_hash_: str) -> set[tuple[str, int, int]]:
        """(solver, scenario index, repetition) of every stored episode of a set and config (a placeholder
        does not count: the next run plays the episode again)."""
        rows = self._db.execute(
            "SELECT solver, scenario_index, repetition FROM episodes "
            f"WHERE scenario_set_hash = ? AND config_hash = ? AND {_PLAYED}",
            (scenario_set_hash, config_hash_),
        )
        return {(s, i, r) for s, i, r in rows}

    def provenance(self, scenario_set_hash: str, config_hash_: str) -> dict[str, set[tuple[str, str, str]]]:
        """Per solver string: the (solver version, parameters, budget) its stored episodes of a set and
        config were played with (parameters and budget as canonical JSON); placeholders do not count."""
        rows = self._db.execute(
            "SELECT DISTINCT solver, solver_version, parameters, budget FROM episodes "
            f"WHERE scenario_set_hash = ? AND config_hash = ? AND {_PLAYED}",
            (scenario_set_hash, config_hash_),
        )
        out: dict[str, set[tuple[str, str, str]]] = {}
        for solver, version, parameters, budget in rows:
            canonical = (
                json.dumps(json.loads(parameters), sort_keys=True),
                json.dumps(json.loads(budget), sort_keys=True),
            )
            out.setdefault(solver, set()).add((version, *canonical))
        return out

    def contains(self, key: EpisodeKey, config_hash_: str) -> bool:
        """True if episode ``key`` is stored (e.g. by another run on the same file meanwhile)."""
        row = self._db.execute(
            f"SELECT 1 FROM episodes WHERE {_KEY_MATCH} AND {_PLAYED}",
            _key_values(key, config_hash_),
        ).fetchone()
        return row is not None

    def rows(self, scenario_set: str | None = None) -> list[EpisodeRow]:
        """Every stored episode (of one scenario set id if given), in a stable order."""
        query = f"SELECT {', '.join(_COLUMNS)} FROM episodes"
        args: tuple[Any, ...] = ()
        if scenario_set is not None:
            query += " WHERE scenario_set = ?"
            args = (scenario_set,)
        query += " ORDER BY scenario_set, solver, scenario_index, repetition, id"
        return [_row_from_values(values) for values in self._db.execute(query, args)]

    def count(self) -> int:
        return self._db.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]


def store_files(path: str | Path) -> tuple[Path, ...]:
    """The database file at ``path`` and its WAL and shared-memory files, resolved (they need not exist)."""
    base = Path(path).resolve()
    return (base, base.with_name(base.name + "-wal"), base.with_name(base.name + "-shm"))


def _now() -> str:
    import datetime as dt

    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


def _key_values(key: EpisodeKey, config_hash_: str) -> tuple[Any, ...]:
    return (key.solver, key.scenario_set_hash, config_hash_, key.scenario_index, key.repetition)


def _row_values(row: EpisodeRow) -> tuple[Any, ...]:
    data = {
        "solver": row.key.solver,
        "scenario_set": row.key.scenario_set,
        "scenario_set_hash": row.key.scenario_set_hash,
        "scenario_index": row.key.scenario_index,
        "repetition": row.key.repetition,
    }
    for name in _COLUMNS[5:]:
        value = getattr(row, name)
        data[name] = json.dumps(value, sort_keys=True) if name in _JSON_COLUMNS else value
    return tuple(data[name] for name in _COLUMNS)


def _row_from_values(values: Iterable[Any]) -> EpisodeRow:
    data = dict(zip(_COLUMNS, values, strict=True))
    for name in _JSON_COLUMNS:
        data[name] = json.loads(data[name])
    key = EpisodeKey(
        *(
            data.pop(name)
            for name in ("solver", "scenario_set", "scenario_set_hash", "scenario_index", "repetition")
        )
    )
    return EpisodeRow(key=key, **data)


def _enter_wal(db: sqlite3.Connection, timeout: float) -> None:
    """``PRAGMA journal_mode = WAL``, retried for up to ``timeout`` seconds while the file is locked.

    Switching the journal mode needs an exclusive lock, and when another process is switching the same new
    file at the same moment SQLite answers "database is locked" at once instead of waiting in its busy
    handler (it would otherwise risk a deadlock); several runs creating one store together hit this."""
    deadline = time.monotonic() + timeout
    delay = 0.001
    while True:
        try:
            db.execute("PRAGMA journal_mode = WAL")
            return
        except sqlite3.OperationalError as error:
            if "locked" not in str(error) or time.monotonic() > deadline:
                raise
        time.sleep(delay)
        delay = min(2 * delay, 0.1)
