"""The results store: one SQLite row per episode (standard library ``sqlite3``).

* WAL journal, one transaction per finished episode, written as soon as it finishes: a run killed at any
  moment (kill -9 included) loses at most the episodes still running, and a rerun skips what is stored.
* ``UNIQUE(solver, scenario_set_hash, config_hash, scenario_index, repetition)`` with ``INSERT OR IGNORE``:
  two runs on the same file never store an episode twice.
* The schema is versioned with ``PRAGMA user_version``; :data:`MIGRATIONS` upgrades older files in place,
  a file from a newer ccsbench or a foreign/corrupt file is refused with a clear error and left untouched.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from ccsbench_core.ccs import CCSConfig
from leaderboard.records import EpisodeKey, EpisodeRow

SCHEMA_VERSION = 1
DEFAULT_DB = Path("ccsbench-results.sqlite")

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

_SCHEMA_V1 = """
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
"""

#: user_version -> function upgrading a connection from that version to the next.
MIGRATIONS: dict[int, Callable[[sqlite3.Connection], None]] = {
    0: lambda db: _execute_script(db, _SCHEMA_V1),
}


def _execute_script(db: sqlite3.Connection, script: str) -> None:
    """Run each statement inside the caller's transaction (``executescript`` would commit first)."""
    for statement in script.split(";"):
        if statement.strip():
            db.execute(statement)


class StoreError(ValueError):
    """The results database cannot be used (newer schema, foreign or corrupt file, not writable)."""


def config_hash(config: CCSConfig | dict[str, Any]) -> str:
    """SHA-256 of the canonical JSON of a POMDP configuration."""
    data = config.to_dict() if isinstance(config, CCSConfig) else config
    return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


class Store:
    """An open results database."""

    def __init__(self, path: str | Path = DEFAULT_DB, readonly: bool = False):
        self.path = Path(path)
        self._db = self._connect(readonly)
        if not readonly:
            self._migrate()

    # -- opening ---------------------------------------------------------------------------------------

    def _connect(self, readonly: bool) -> sqlite3.Connection:
        if readonly and not self.path.exists():
            raise StoreError(f"--db: {self.path} does not exist")
        if not readonly:
            parent = self.path.resolve().parent
            if not parent.is_dir():
                raise StoreError(f"--db: the directory {parent} does not exist")
        uri = f"file:{self.path.resolve()}" + ("?mode=ro" if readonly else "")
        try:
            db = sqlite3.connect(uri, uri=True, timeout=60, isolation_level=None)
            version = db.execute("PRAGMA user_version").fetchone()[0]
            tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        except sqlite3.DatabaseError as error:
            raise StoreError(f"--db: {self.path} is not a ccsbench results database ({error})") from None
        if version > SCHEMA_VERSION:
            db.close()
            raise StoreError(
                f"--db: {self.path} has schema version {version}, newer than this ccsbench's "
                f"{SCHEMA_VERSION}; upgrade ccsbench (the file was left untouched)"
            )
        if (version == 0 and tables) or (version > 0 and "episodes" not in tables):
            db.close()
            raise StoreError(
                f"--db: {self.path} is a SQLite file of something else "
                f"(tables: {', '.join(sorted(tables))}); "
                "it was left untouched"
            )
        if not readonly:
            try:
                db.execute("PRAGMA journal_mode = WAL")
                db.execute("PRAGMA synchronous = NORMAL")
            except sqlite3.OperationalError as error:
                db.close()
                raise StoreError(f"--db: {self.path} is not writable ({error})") from None
        return db

    def _migrate(self) -> None:
        try:
            self._db.execute("BEGIN IMMEDIATE")
            version = self._db.execute("PRAGMA user_version").fetchone()[0]
            while version < SCHEMA_VERSION:
                MIGRATIONS[version](self._db)
                version += 1
                self._db.execute(f"PRAGMA user_version = {version}")
            self._db.execute("COMMIT")
        except sqlite3.OperationalError as error:
            if self._db.in_transaction:
                self._db.execute("ROLLBACK")
            raise StoreError(f"--db: cannot write {self.path} ({error})") from None

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- writing ---------------------------------------------------------------------------------------

    def add(self, row: EpisodeRow) -> bool:
        """Store one episode in its own transaction; False if that episode was already stored."""
        values = _row_values(row)
        placeholders = ", ".join("?" for _ in _COLUMNS)
        try:
            cursor = self._db.execute(
                f"INSERT OR IGNORE INTO episodes ({', '.join(_COLUMNS)}) VALUES ({placeholders})", values
            )
        except sqlite3.OperationalError as error:
            raise StoreError(f"--db: cannot write {self.path} ({error})") from None
        return cursor.rowcount == 1

    # -- reading ---------------------------------------------------------------------------------------

    def keys(self, scenario_set_hash: str, config_hash_: str) -> set[tuple[str, int, int]]:
        """(solver, scenario index, repetition) of every stored episode of a set and config."""
        rows = self._db.execute(
            "SELECT solver, scenario_index, repetition FROM episodes "
            "WHERE scenario_set_hash = ? AND config_hash = ?",
            (scenario_set_hash, config_hash_),
        )
        return {(s, i, r) for s, i, r in rows}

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
